//! `RenderScene` (a scene's meshes in GPU buffers) and `Renderer` (pipelines, the key light's
//! shadow map, per-frame instance data): one frame is a shadow pass from the key light and one
//! colour pass into the caller's texture view with one or more viewports (cameras), all in one
//! command encoder. The per-frame buffers are allocated once and reused.

use std::num::NonZeroU64;

use nalgebra::{Matrix4, Vector3};

use crate::spatial::Se3;

use super::camera::{CameraView, to_columns_f32, to_matrix4};
use super::mesh::Vertex;
use super::scene::{
    Attachment, DrawItem, MeshId, SceneGeometry, SceneState, Surface, UNIT_CYLINDER, UNIT_DISK,
    rotation_z_to,
};
use super::{Gpu, RenderError, SCENE_SHADER_WGSL};

/// The pointing cue's reach: rays longer than this show no marker, metres.
pub const MAX_POINTING_DISTANCE_M: f64 = 2.0;
/// The cue's line alternates colour every band, so distance can be counted: metres per band.
pub const POINTING_BAND_M: f64 = 0.05;
const MAX_CUE_INSTANCES: usize = (MAX_POINTING_DISTANCE_M / POINTING_BAND_M) as usize + 4;
const CUE_LINE_RADIUS_M: f64 = 0.0025;

/// The pointing cue's distance code (linear RGB): green at contact, yellow at 5 cm, red at
/// 15 cm, blue from 30 cm on, interpolated in between.
pub fn pointing_distance_color(distance_m: f64) -> [f32; 3] {
    const STOPS: [(f64, [f32; 3]); 4] = [
        (0.0, [0.0, 0.85, 0.15]),
        (0.05, [1.0, 0.8, 0.0]),
        (0.15, [1.0, 0.1, 0.0]),
        (0.30, [0.1, 0.35, 1.0]),
    ];
    let d = distance_m.max(0.0);
    for pair in STOPS.windows(2) {
        let ((d0, c0), (d1, c1)) = (pair[0], pair[1]);
        if d <= d1 {
            let t = ((d - d0) / (d1 - d0)) as f32;
            return [0, 1, 2].map(|k| c0[k] + (c1[k] - c0[k]) * t);
        }
    }
    STOPS[STOPS.len() - 1].1
}

/// Shadow-map side for observation renderers (84x84 images): 8.6 mm texels over the 2.2 m
/// shadowed region, about half an 84x84 agentview pixel on the table (15 mm); 512 gives the
/// same images at 84x84 and costs more on lavapipe.
pub const OBSERVATION_SHADOW_MAP_SIZE: u32 = 256;

/// Settings fixed for a renderer's lifetime.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RendererOptions {
    /// Side of the square shadow map, texels (1024 for the monitor view: 2.1 mm texels, softened
    /// by the bilinear comparison; `OBSERVATION_SHADOW_MAP_SIZE` at 84x84). On lavapipe a
    /// 2048 map costs a third of a 1280x720 frame.
    pub shadow_map_size: u32,
    /// Most viewports one frame may draw.
    pub max_viewports: usize,
    /// Draw the fine meshes into the shadow map (smoother shadow edges, smoother self-shadows
    /// on the robot); the coarse ones otherwise (on lavapipe the fine casters cost about a
    /// tenth of a 1280x720 frame).
    pub fine_shadow_casters: bool,
}

impl RendererOptions {
    /// For the monitor view on this GPU: a 1024-texel shadow map, fine shadow casters unless
    /// the adapter is a software rasteriser.
    pub fn monitor(gpu: &Gpu) -> Self {
        Self {
            fine_shadow_casters: !gpu.is_software(),
            ..Self::default()
        }
    }

    /// For dataset observations: a 256-texel shadow map of the coarse meshes and `cameras`
    /// viewports.
    pub fn observation(cameras: usize) -> Self {
        Self {
            shadow_map_size: OBSERVATION_SHADOW_MAP_SIZE,
            max_viewports: cameras,
            fine_shadow_casters: false,
        }
    }
}

impl Default for RendererOptions {
    fn default() -> Self {
        Self {
            shadow_map_size: 1024,
            max_viewports: 4,
            fine_shadow_casters: true,
        }
    }
}

/// Per-frame choices.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameOptions {
    /// Draw the pointing cue (line, marker, distance code); never in dataset observations.
    pub pointing_cue: bool,
    /// Background colour, linear RGB.
    pub clear_color: [f64; 3],
    /// The format of the target view when it differs from its texture's (an sRGB view of a
    /// window surface whose texture is UNORM); None: the texture's.
    pub target_view_format: Option<wgpu::TextureFormat>,
}

impl Default for FrameOptions {
    fn default() -> Self {
        Self {
            pointing_cue: false,
            clear_color: [0.32, 0.36, 0.42],
            target_view_format: None,
        }
    }
}

/// One camera drawn into a rectangle of the target (pixels, origin at the top left).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Viewport {
    pub camera: CameraView,
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
}

#[derive(Clone, Copy, Debug)]
struct MeshRange {
    first_index: u32,
    index_count: u32,
    base_vertex: i32,
}

/// A scene's meshes uploaded once: one vertex and one index buffer for all of them.
#[derive(Debug)]
pub struct RenderScene {
    pub geometry: SceneGeometry,
    vertex_buffer: wgpu::Buffer,
    index_buffer: wgpu::Buffer,
    ranges: Vec<MeshRange>,
    /// Per mesh: a bounding sphere (centre in mesh coordinates, radius), for view culling.
    bounding_spheres: Vec<(Vector3<f64>, f64)>,
}

impl RenderScene {
    pub fn new(gpu: &Gpu, geometry: SceneGeometry) -> RenderScene {
        use wgpu::util::DeviceExt;
        let mut vertices: Vec<Vertex> = Vec::new();
        let mut indices: Vec<u32> = Vec::new();
        let mut ranges = Vec::with_capacity(geometry.meshes.len());
        let mut bounding_spheres = Vec::with_capacity(geometry.meshes.len());
        for mesh in &geometry.meshes {
            let (lo, hi) = mesh.bounds_m();
            let lo = Vector3::new(lo[0] as f64, lo[1] as f64, lo[2] as f64);
            let hi = Vector3::new(hi[0] as f64, hi[1] as f64, hi[2] as f64);
            bounding_spheres.push(((lo + hi) / 2.0, (hi - lo).norm() / 2.0));
            ranges.push(MeshRange {
                first_index: indices.len() as u32,
                index_count: mesh.indices.len() as u32,
                base_vertex: vertices.len() as i32,
            });
            vertices.extend_from_slice(&mesh.vertices);
            indices.extend_from_slice(&mesh.indices);
        }
        let vertex_buffer = gpu
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("scene vertices"),
                contents: bytemuck::cast_slice(&vertices),
                usage: wgpu::BufferUsages::VERTEX,
            });
        let index_buffer = gpu
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("scene indices"),
                contents: bytemuck::cast_slice(&indices),
                usage: wgpu::BufferUsages::INDEX,
            });
        RenderScene {
            geometry,
            vertex_buffer,
            index_buffer,
            ranges,
            bounding_spheres,
        }
    }
}

/// Per draw: world_from_local, the normal matrix, colour and flags (shaders/scene.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct Instance {
    world_from_local: [[f32; 4]; 4],
    normal_from_local: [[f32; 4]; 3],
    color: [f32; 4],
    /// x: lit, y: checker, z: receives shadows.
    flags: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct CameraUniform {
    clip_from_world: [[f32; 4]; 4],
    eye_world: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct LightUniform {
    light_clip_from_world: [[f32; 4]; 4],
    to_key_world: [f32; 4],
    key_color: [f32; 4],
    to_fill_world: [f32; 4],
    fill_color: [f32; 4],
    sky_ambient: [f32; 4],
    ground_ambient: [f32; 4],
    shadow_params: [f32; 4],
}

/// Viewports up to this height (pixels) draw the coarse meshes.
pub const COARSE_VIEWPORT_MAX_HEIGHT: u32 = 240;

/// Camera uniforms sit at multiples of this offset (wgpu's minimum uniform alignment).
const CAMERA_SLOT_BYTES: u64 = 256;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// Unit direction towards the key light, world frame: mostly overhead, a little from the front
/// (+x) and from -y, so the gripper's shadow falls just behind and beside it on the table.
pub fn to_key_light() -> Vector3<f64> {
    Vector3::new(0.25, -0.2, 1.0).normalize()
}

/// The region the shadow map covers: centre and radius, metres (the table and the robot).
const SHADOW_CENTER_M: [f64; 3] = [-0.15, 0.0, 0.8];
const SHADOW_RADIUS_M: f64 = 1.1;

fn light_clip_from_world() -> Matrix4<f64> {
    let center = Vector3::from(SHADOW_CENTER_M);
    let eye = center + to_key_light() * 3.0;
    let light = CameraView::look_at(eye, center, 45.0);
    let r = SHADOW_RADIUS_M;
    let (near, far) = (0.5, 6.0);
    // orthographic, right-handed, depth (-z - near) / (far - near) in [0, 1]
    let ortho = Matrix4::new(
        1.0 / r,
        0.0,
        0.0,
        0.0,
        0.0,
        1.0 / r,
        0.0,
        0.0,
        0.0,
        0.0,
        -1.0 / (far - near),
        -near / (far - near),
        0.0,
        0.0,
        0.0,
        1.0,
    );
    ortho * light.view_matrix()
}

struct DepthTarget {
    width: u32,
    height: u32,
    view: wgpu::TextureView,
}

/// Pipelines, the shadow map and the per-frame buffers.
pub struct Renderer {
    options: RendererOptions,
    shader: wgpu::ShaderModule,
    main_layout: wgpu::PipelineLayout,
    /// Per target format: (two-sided, back faces culled for the closed primitives).
    pipelines: Vec<(
        wgpu::TextureFormat,
        wgpu::RenderPipeline,
        wgpu::RenderPipeline,
    )>,
    shadow_pipeline: wgpu::RenderPipeline,
    shadow_view: wgpu::TextureView,
    camera_buffer: wgpu::Buffer,
    camera_bind_group: wgpu::BindGroup,
    light_bind_group: wgpu::BindGroup,
    shadow_light_bind_group: wgpu::BindGroup,
    instance_buffer: wgpu::Buffer,
    instance_capacity: usize,
    /// CPU copy of this frame's instances: scene items, then the pointing cue.
    instances: Vec<Instance>,
    /// The mesh of each pointing-cue instance.
    cue_meshes: Vec<MeshId>,
    /// Per scene item this frame: world bounding sphere (centre, radius), for view culling.
    item_spheres: Vec<(Vector3<f64>, f64)>,
    depth_targets: Vec<DepthTarget>,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("options", &self.options)
            .field("instance_capacity", &self.instance_capacity)
            .finish_non_exhaustive()
    }
}

fn vertex_layouts() -> [wgpu::VertexBufferLayout<'static>; 2] {
    const VERTEX: [wgpu::VertexAttribute; 3] =
        wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x4];
    const INSTANCE: [wgpu::VertexAttribute; 9] = wgpu::vertex_attr_array![
        3 => Float32x4, 4 => Float32x4, 5 => Float32x4, 6 => Float32x4,
        7 => Float32x4, 8 => Float32x4, 9 => Float32x4, 10 => Float32x4, 11 => Float32x4
    ];
    [
        wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<Vertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &VERTEX,
        },
        wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<Instance>() as u64,
            step_mode: wgpu::VertexStepMode::Instance,
            attributes: &INSTANCE,
        },
    ]
}

fn uniform_entry(binding: u32, dynamic: bool, size: u64) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: dynamic,
            min_binding_size: NonZeroU64::new(size),
        },
        count: None,
    }
}

impl Renderer {
    pub fn new(gpu: &Gpu, options: RendererOptions) -> Renderer {
        let device = &gpu.device;
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("scene.wgsl"),
            source: wgpu::ShaderSource::Wgsl(SCENE_SHADER_WGSL.into()),
        });
        let camera_size = std::mem::size_of::<CameraUniform>() as u64;
        let light_size = std::mem::size_of::<LightUniform>() as u64;
        let camera_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("camera"),
            entries: &[uniform_entry(0, true, camera_size)],
        });
        let light_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("light + shadow map"),
            entries: &[
                uniform_entry(0, false, light_size),
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Depth,
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 2,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Comparison),
                    count: None,
                },
            ],
        });
        // the shadow pass reads the light only (the shadow map is its target)
        let shadow_light_layout =
            device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("light"),
                entries: &[uniform_entry(0, false, light_size)],
            });
        let main_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scene"),
            bind_group_layouts: &[Some(&camera_layout), Some(&light_layout)],
            immediate_size: 0,
        });
        let shadow_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("shadow"),
            bind_group_layouts: &[Some(&camera_layout), Some(&shadow_light_layout)],
            immediate_size: 0,
        });
        let layouts = vertex_layouts();
        let shadow_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("shadow"),
            layout: Some(&shadow_layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some("vs_shadow"),
                compilation_options: Default::default(),
                buffers: &[Some(layouts[0].clone()), Some(layouts[1].clone())],
            },
            primitive: wgpu::PrimitiveState {
                cull_mode: None,
                ..Default::default()
            },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::LessEqual),
                stencil: Default::default(),
                bias: wgpu::DepthBiasState {
                    constant: 2,
                    slope_scale: 2.0,
                    clamp: 0.0,
                },
            }),
            multisample: Default::default(),
            fragment: None,
            multiview_mask: None,
            cache: None,
        });
        let size = options.shadow_map_size.max(16);
        let shadow_texture = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("shadow map"),
            size: wgpu::Extent3d {
                width: size,
                height: size,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: DEPTH_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
            view_formats: &[],
        });
        let shadow_view = shadow_texture.create_view(&Default::default());
        let shadow_sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("shadow comparison"),
            address_mode_u: wgpu::AddressMode::ClampToEdge,
            address_mode_v: wgpu::AddressMode::ClampToEdge,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            compare: Some(wgpu::CompareFunction::LessEqual),
            ..Default::default()
        });
        let light = LightUniform {
            light_clip_from_world: to_columns_f32(&light_clip_from_world()),
            to_key_world: vec4(&to_key_light(), 0.0),
            key_color: [0.62, 0.6, 0.56, 0.0],
            to_fill_world: vec4(&Vector3::new(-0.6, 0.5, 0.4).normalize(), 0.0),
            fill_color: [0.14, 0.15, 0.18, 0.0],
            sky_ambient: [0.24, 0.25, 0.28, 0.0],
            ground_ambient: [0.12, 0.11, 0.1, 0.0],
            shadow_params: [1.0 / size as f32, 0.004, 0.0, 0.0],
        };
        let light_buffer = {
            use wgpu::util::DeviceExt;
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("light"),
                contents: bytemuck::bytes_of(&light),
                usage: wgpu::BufferUsages::UNIFORM,
            })
        };
        let light_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("light + shadow map"),
            layout: &light_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: light_buffer.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(&shadow_view),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: wgpu::BindingResource::Sampler(&shadow_sampler),
                },
            ],
        });
        let shadow_light_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("light"),
            layout: &shadow_light_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: light_buffer.as_entire_binding(),
            }],
        });
        // one 256-byte slot per viewport (the shadow pass binds slot 0 and reads nothing of it)
        let max_viewports = options.max_viewports.max(1);
        let camera_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("cameras"),
            size: CAMERA_SLOT_BYTES * max_viewports as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let camera_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("cameras"),
            layout: &camera_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &camera_buffer,
                    offset: 0,
                    size: NonZeroU64::new(camera_size),
                }),
            }],
        });
        let options = RendererOptions {
            max_viewports,
            ..options
        };
        Renderer {
            options,
            shader,
            main_layout,
            pipelines: Vec::new(),
            shadow_pipeline,
            shadow_view,
            camera_buffer,
            camera_bind_group,
            light_bind_group,
            shadow_light_bind_group,
            instance_buffer: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("instances"),
                size: 16,
                usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            instance_capacity: 0,
            instances: Vec::new(),
            cue_meshes: Vec::new(),
            item_spheres: Vec::new(),
            depth_targets: Vec::new(),
        }
    }

    pub fn options(&self) -> RendererOptions {
        self.options
    }

    fn pipeline_for(&mut self, gpu: &Gpu, format: wgpu::TextureFormat) -> usize {
        if let Some(k) = self.pipelines.iter().position(|(f, _, _)| *f == format) {
            return k;
        }
        let two_sided = self.create_pipeline(gpu, format, None);
        let culled = self.create_pipeline(gpu, format, Some(wgpu::Face::Back));
        self.pipelines.push((format, two_sided, culled));
        self.pipelines.len() - 1
    }

    fn create_pipeline(
        &self,
        gpu: &Gpu,
        format: wgpu::TextureFormat,
        cull_mode: Option<wgpu::Face>,
    ) -> wgpu::RenderPipeline {
        let layouts = vertex_layouts();
        gpu.device
            .create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some("scene"),
                layout: Some(&self.main_layout),
                vertex: wgpu::VertexState {
                    module: &self.shader,
                    entry_point: Some("vs_main"),
                    compilation_options: Default::default(),
                    buffers: &[Some(layouts[0].clone()), Some(layouts[1].clone())],
                },
                primitive: wgpu::PrimitiveState {
                    cull_mode,
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(true),
                    depth_compare: Some(wgpu::CompareFunction::Less),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &self.shader,
                    entry_point: Some("fs_main"),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format,
                        blend: None,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
    }

    fn depth_for(&mut self, gpu: &Gpu, width: u32, height: u32) -> usize {
        if let Some(k) = self
            .depth_targets
            .iter()
            .position(|d| d.width == width && d.height == height)
        {
            return k;
        }
        // keep a few sizes (a resized window drops the oldest)
        if self.depth_targets.len() >= 4 {
            self.depth_targets.remove(0);
        }
        let texture = gpu.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("depth"),
            size: wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: DEPTH_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            view_formats: &[],
        });
        self.depth_targets.push(DepthTarget {
            width,
            height,
            view: texture.create_view(&Default::default()),
        });
        self.depth_targets.len() - 1
    }

    /// Fills `self.instances` for the state: scene items, then (when asked) the pointing cue.
    /// Returns the number of scene items.
    fn build_instances(&mut self, scene: &RenderScene, state: &SceneState, cue: bool) -> usize {
        self.instances.clear();
        self.cue_meshes.clear();
        self.item_spheres.clear();
        for item in &scene.geometry.items {
            let world_from_attach = state.world_from(item.attachment);
            self.instances.push(item_instance(&world_from_attach, item));
            let (centre, radius) = scene.bounding_spheres[item.mesh.0];
            let world_from_mesh = world_from_attach * item.attach_from_mesh;
            let scale = item.scale.abs().max();
            self.item_spheres.push((
                world_from_mesh.transform_point(&item.scale.component_mul(&centre)),
                radius * scale,
            ));
        }
        let scene_items = self.instances.len();
        if cue {
            self.push_pointing_cue(&scene.geometry, state);
        }
        scene_items
    }

    fn push_pointing_cue(&mut self, geometry: &SceneGeometry, state: &SceneState) {
        let hit = geometry.cast_pointing_ray(state, MAX_POINTING_DISTANCE_M);
        let gripper = &state.world_from_gripper;
        let origin = gripper.translation;
        let direction = gripper.rotation.column(2).normalize();
        let length_m = hit.map_or(MAX_POINTING_DISTANCE_M, |h| h.distance_m);
        let code = match hit {
            Some(h) => pointing_distance_color(h.distance_m),
            None => [0.6, 0.6, 0.6],
        };
        let code = [code[0], code[1], code[2], 1.0];
        let white = [0.95, 0.95, 0.95, 1.0];
        let rotation = rotation_z_to(&direction);
        // bands of POINTING_BAND_M from the gripper, alternating code colour and white
        let bands = ((length_m / POINTING_BAND_M).ceil() as usize).min(MAX_CUE_INSTANCES - 3);
        for band in 0..bands {
            let start = band as f64 * POINTING_BAND_M;
            let end = (start + POINTING_BAND_M).min(length_m);
            let half = 0.5 * (end - start);
            if half <= 0.0 {
                break;
            }
            let centre = origin + direction * (start + half);
            let item = DrawItem {
                mesh: UNIT_CYLINDER,
                coarse_mesh: UNIT_CYLINDER,
                casts_shadow: false,
                attachment: Attachment::World,
                attach_from_mesh: Se3::new(rotation, centre),
                scale: Vector3::new(CUE_LINE_RADIUS_M, CUE_LINE_RADIUS_M, half),
                color: if band % 2 == 0 { code } else { white },
                surface: Surface::Lit,
            };
            self.instances
                .push(unlit(item_instance(&Se3::identity(), &item)));
            self.cue_meshes.push(UNIT_CYLINDER);
        }
        // the marker: a dark rim and a disk in the code colour, lifted off the surface
        if let Some(hit) = hit {
            let rotation = rotation_z_to(&hit.normal_world);
            let radius_m = 0.008 + 0.02 * hit.distance_m.min(1.0);
            for (lift_m, radius_m, color) in [
                (0.0008, radius_m * 1.35, [0.02, 0.02, 0.02, 1.0]),
                (0.0012, radius_m, code),
            ] {
                let item = DrawItem {
                    mesh: UNIT_DISK,
                    coarse_mesh: UNIT_DISK,
                    casts_shadow: false,
                    attachment: Attachment::World,
                    attach_from_mesh: Se3::new(
                        rotation,
                        hit.point_world + hit.normal_world * lift_m,
                    ),
                    scale: Vector3::new(radius_m, radius_m, 1.0),
                    color,
                    surface: Surface::Lit,
                };
                self.instances
                    .push(unlit(item_instance(&Se3::identity(), &item)));
                self.cue_meshes.push(UNIT_DISK);
            }
        }
    }

    fn upload_instances(&mut self, gpu: &Gpu) {
        let needed = self.instances.len().max(1);
        if needed > self.instance_capacity {
            let capacity = needed.max(64).next_power_of_two();
            self.instance_buffer = gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("instances"),
                size: (capacity * std::mem::size_of::<Instance>()) as u64,
                usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            self.instance_capacity = capacity;
        }
        if !self.instances.is_empty() {
            gpu.queue.write_buffer(
                &self.instance_buffer,
                0,
                bytemuck::cast_slice(&self.instances),
            );
        }
    }

    /// Records one frame into `encoder`: the shadow pass, then the colour pass into `target`
    /// (cleared) with each viewport's camera. The caller submits.
    pub fn encode(
        &mut self,
        gpu: &Gpu,
        encoder: &mut wgpu::CommandEncoder,
        scene: &RenderScene,
        state: &SceneState,
        target: &wgpu::TextureView,
        viewports: &[Viewport],
        options: &FrameOptions,
    ) -> Result<(), RenderError> {
        let size = target.texture().size();
        if viewports.is_empty() || viewports.len() > self.options.max_viewports {
            return Err(RenderError::State(format!(
                "{} viewports; this renderer draws 1 to {}",
                viewports.len(),
                self.options.max_viewports
            )));
        }
        for v in viewports {
            if v.width == 0
                || v.height == 0
                || v.x + v.width > size.width
                || v.y + v.height > size.height
            {
                return Err(RenderError::Size {
                    width: v.width,
                    height: v.height,
                    reason: format!(
                        "viewport at ({}, {}) does not fit the {}x{} target",
                        v.x, v.y, size.width, size.height
                    ),
                });
            }
        }
        if state.world_from_robot_body.len() != scene.geometry.robot_body_count {
            return Err(RenderError::State(format!(
                "state has {} robot bodies, the scene {}",
                state.world_from_robot_body.len(),
                scene.geometry.robot_body_count
            )));
        }
        if state.world_from_task_body.len() != scene.geometry.initial_world_from_task_body.len() {
            return Err(RenderError::State(format!(
                "state has {} task bodies, the scene {}",
                state.world_from_task_body.len(),
                scene.geometry.initial_world_from_task_body.len()
            )));
        }
        let scene_items = self.build_instances(scene, state, options.pointing_cue);
        self.upload_instances(gpu);
        for (slot, v) in viewports.iter().enumerate() {
            let camera = CameraUniform {
                clip_from_world: to_columns_f32(
                    &v.camera.clip_from_world(v.width as f64 / v.height as f64),
                ),
                eye_world: vec4(&v.camera.world_from_camera.translation, 1.0),
            };
            gpu.queue.write_buffer(
                &self.camera_buffer,
                slot as u64 * CAMERA_SLOT_BYTES,
                bytemuck::bytes_of(&camera),
            );
        }
        let format = options
            .target_view_format
            .unwrap_or_else(|| target.texture().format());
        let pipeline = self.pipeline_for(gpu, format);
        let depth = self.depth_for(gpu, size.width, size.height);

        {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("shadow"),
                color_attachments: &[],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &self.shadow_view,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Store,
                    }),
                    stencil_ops: None,
                }),
                ..Default::default()
            });
            pass.set_pipeline(&self.shadow_pipeline);
            pass.set_bind_group(0, &self.camera_bind_group, &[0]);
            pass.set_bind_group(1, &self.shadow_light_bind_group, &[]);
            pass.set_vertex_buffer(0, scene.vertex_buffer.slice(..));
            pass.set_vertex_buffer(1, self.instance_buffer.slice(..));
            pass.set_index_buffer(scene.index_buffer.slice(..), wgpu::IndexFormat::Uint32);
            let fine = self.options.fine_shadow_casters;
            for (k, item) in scene.geometry.items.iter().enumerate() {
                if item.casts_shadow {
                    let mesh = if fine { item.mesh } else { item.coarse_mesh };
                    draw_iter(&mut pass, scene, k..k + 1, std::iter::once(mesh));
                }
            }
        }
        {
            let [r, g, b] = options.clear_color;
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("scene"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: target,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color { r, g, b, a: 1.0 }),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &self.depth_targets[depth].view,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                ..Default::default()
            });
            let (_, two_sided, culled) = &self.pipelines[pipeline];
            pass.set_bind_group(1, &self.light_bind_group, &[]);
            pass.set_vertex_buffer(0, scene.vertex_buffer.slice(..));
            pass.set_vertex_buffer(1, self.instance_buffer.slice(..));
            pass.set_index_buffer(scene.index_buffer.slice(..), wgpu::IndexFormat::Uint32);
            for (slot, v) in viewports.iter().enumerate() {
                pass.set_bind_group(
                    0,
                    &self.camera_bind_group,
                    &[(slot as u64 * CAMERA_SLOT_BYTES) as u32],
                );
                pass.set_viewport(
                    v.x as f32,
                    v.y as f32,
                    v.width as f32,
                    v.height as f32,
                    0.0,
                    1.0,
                );
                pass.set_scissor_rect(v.x, v.y, v.width, v.height);
                let coarse = v.height <= COARSE_VIEWPORT_MAX_HEIGHT;
                let planes =
                    frustum_planes(&v.camera.clip_from_world(v.width as f64 / v.height as f64));
                // items wholly outside the view are skipped
                let mut culling = None;
                for (k, item) in scene.geometry.items.iter().enumerate() {
                    let (centre, radius) = self.item_spheres[k];
                    if planes.iter().any(|p| p.xyz().dot(&centre) + p.w < -radius) {
                        continue;
                    }
                    // closed, outward-wound meshes (the primitives and the Panda's) lose their back
                    // faces; a mirroring scale would flip the winding, so those stay two-sided
                    let closed = item.scale.iter().all(|s| *s > 0.0);
                    if culling != Some(closed) {
                        pass.set_pipeline(if closed { culled } else { two_sided });
                        culling = Some(closed);
                    }
                    let mesh = if coarse { item.coarse_mesh } else { item.mesh };
                    draw_iter(&mut pass, scene, k..k + 1, std::iter::once(mesh));
                }
                pass.set_pipeline(two_sided);
                draw_iter(
                    &mut pass,
                    scene,
                    scene_items..self.instances.len(),
                    self.cue_meshes.iter().copied(),
                );
            }
        }
        Ok(())
    }

    /// Draws one frame with one camera filling `target`, and submits it.
    pub fn render(
        &mut self,
        gpu: &Gpu,
        scene: &RenderScene,
        state: &SceneState,
        camera: &CameraView,
        target: &wgpu::TextureView,
        options: &FrameOptions,
    ) -> Result<wgpu::SubmissionIndex, RenderError> {
        let size = target.texture().size();
        let viewport = Viewport {
            camera: *camera,
            x: 0,
            y: 0,
            width: size.width,
            height: size.height,
        };
        let mut encoder = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("frame"),
            });
        self.encode(
            gpu,
            &mut encoder,
            scene,
            state,
            target,
            &[viewport],
            options,
        )?;
        let index = gpu.queue.submit([encoder.finish()]);
        match gpu.take_error() {
            Some(error) => Err(error),
            None => Ok(index),
        }
    }
}

fn draw_iter(
    pass: &mut wgpu::RenderPass<'_>,
    scene: &RenderScene,
    instances: std::ops::Range<usize>,
    meshes: impl Iterator<Item = MeshId>,
) {
    for (k, mesh) in instances.zip(meshes) {
        let range = scene.ranges[mesh.0];
        pass.draw_indexed(
            range.first_index..range.first_index + range.index_count,
            range.base_vertex,
            k as u32..k as u32 + 1,
        );
    }
}

/// The six planes (a, b, c, d) of a clip transform's view volume (wgpu: depth in [0, 1]),
/// normalised so a . p + d is the signed distance, positive inside.
fn frustum_planes(clip_from_world: &Matrix4<f64>) -> [nalgebra::Vector4<f64>; 6] {
    let row = |r: usize| clip_from_world.row(r).transpose();
    let (r0, r1, r2, r3) = (row(0), row(1), row(2), row(3));
    [r3 + r0, r3 - r0, r3 + r1, r3 - r1, r2, r3 - r2].map(|p| {
        let n = p.xyz().norm();
        if n > 0.0 { p / n } else { p }
    })
}

fn vec4(v: &Vector3<f64>, w: f32) -> [f32; 4] {
    [v.x as f32, v.y as f32, v.z as f32, w]
}

/// The instance of a draw item on an attachment at `world_from_attach`.
fn item_instance(world_from_attach: &Se3, item: &DrawItem) -> Instance {
    let world_from_mesh = world_from_attach * &item.attach_from_mesh;
    let mut model = to_matrix4(&world_from_mesh);
    for c in 0..3 {
        for r in 0..3 {
            model[(r, c)] *= item.scale[c];
        }
    }
    // inverse transpose of R diag(s) is R diag(1 / s)
    let mut normal = [[0.0f32; 4]; 3];
    for (c, column) in normal.iter_mut().enumerate() {
        let inv = 1.0 / item.scale[c].abs().max(1e-12);
        for r in 0..3 {
            column[r] = (world_from_mesh.rotation[(r, c)] * inv) as f32;
        }
    }
    Instance {
        world_from_local: to_columns_f32(&model),
        normal_from_local: normal,
        color: item.color,
        flags: [
            1.0,
            if item.surface == Surface::Checker {
                1.0
            } else {
                0.0
            },
            1.0,
            // the robot's curved surfaces get the softer four-tap shadow lookup
            if matches!(item.attachment, Attachment::RobotBody(_)) {
                1.0
            } else {
                0.0
            },
        ],
    }
}

fn unlit(mut instance: Instance) -> Instance {
    instance.flags[0] = 0.0;
    instance.flags[2] = 0.0;
    instance
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frustum_planes_keep_what_the_camera_sees() {
        let camera = CameraView::look_at(
            Vector3::new(1.0, 0.0, 1.0),
            Vector3::new(0.0, 0.0, 1.0),
            45.0,
        );
        let planes = frustum_planes(&camera.clip_from_world(1.0));
        let inside =
            |p: Vector3<f64>, r: f64| planes.iter().all(|pl| pl.xyz().dot(&p) + pl.w >= -r);
        assert!(inside(Vector3::new(0.0, 0.0, 1.0), 0.0));
        // behind the camera, and beside it beyond the 22.5 degree half angle at 1 m
        assert!(!inside(Vector3::new(2.0, 0.0, 1.0), 0.1));
        assert!(!inside(Vector3::new(0.0, 0.5, 1.0), 0.05));
        // ... unless its bounding sphere reaches into the view
        assert!(inside(Vector3::new(0.0, 0.5, 1.0), 0.2));
        // distances are metric: the left plane is 1 * tan(22.5 deg) = 0.414 m from the axis at 1 m
        let left_distance = planes
            .iter()
            .map(|pl| pl.xyz().dot(&Vector3::new(0.0, 0.0, 1.0)) + pl.w);
        let nearest_side = left_distance.take(4).fold(f64::INFINITY, f64::min);
        assert!(
            (nearest_side - (22.5f64).to_radians().sin()).abs() < 1e-9,
            "{nearest_side}"
        );
    }

    #[test]
    fn distance_code_runs_green_yellow_red_blue() {
        let close = |a: [f32; 3], b: [f32; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6);
        assert!(close(pointing_distance_color(0.0), [0.0, 0.85, 0.15]));
        assert!(close(pointing_distance_color(0.05), [1.0, 0.8, 0.0]));
        assert!(close(pointing_distance_color(0.15), [1.0, 0.1, 0.0]));
        assert!(close(pointing_distance_color(0.30), [0.1, 0.35, 1.0]));
        assert!(close(pointing_distance_color(5.0), [0.1, 0.35, 1.0]));
        // half way from green to yellow
        assert!(close(pointing_distance_color(0.025), [0.5, 0.825, 0.075]));
        // never grey: some channel stays far from the others
        for k in 0..=40 {
            let c = pointing_distance_color(k as f64 * 0.01);
            let spread = c.iter().cloned().fold(f32::MIN, f32::max)
                - c.iter().cloned().fold(f32::MAX, f32::min);
            assert!(spread > 0.25, "{c:?} at {k} cm");
        }
    }
}
