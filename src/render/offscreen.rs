//! `Offscreen`: camera observations for datasets. Several cameras are drawn into one texture
//! (stacked vertically, one viewport each) in one submission and read back with one copy into
//! caller-owned RGB8 bytes, rows top to bottom (robomimic's layout), undoing wgpu's 256-byte
//! row padding. The texture and the readback buffer are allocated once.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};

use super::camera::CameraView;
use super::renderer::{FrameOptions, RenderScene, Renderer, Viewport};
use super::scene::SceneState;
use super::{Gpu, RenderError};

/// sRGB-encoded RGBA8: readback bytes are display values, like MuJoCo's renderer gives.
pub const OFFSCREEN_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;

const MAP_PENDING: u8 = 0;
const MAP_DONE: u8 = 1;
const MAP_FAILED: u8 = 2;

/// An offscreen target for `cameras` images of width x height pixels each.
#[derive(Debug)]
pub struct Offscreen {
    width: u32,
    height: u32,
    cameras: usize,
    view: wgpu::TextureView,
    texture: wgpu::Texture,
    readback: wgpu::Buffer,
    /// Bytes per texture row in the readback buffer (a multiple of 256).
    padded_row_bytes: u32,
    map_state: Arc<AtomicU8>,
}

impl Offscreen {
    pub fn new(
        gpu: &Gpu,
        width: u32,
        height: u32,
        cameras: usize,
    ) -> Result<Offscreen, RenderError> {
        let limit = gpu.device.limits().max_texture_dimension_2d;
        let atlas_height = (height as u64) * cameras as u64;
        if width == 0 || height == 0 || cameras == 0 {
            return Err(RenderError::Size {
                width,
                height,
                reason: format!("{cameras} cameras of a zero size"),
            });
        }
        if width > limit || atlas_height > limit as u64 {
            return Err(RenderError::Size {
                width,
                height,
                reason: format!(
                    "{cameras} stacked images exceed the device's {limit}-pixel texture limit"
                ),
            });
        }
        let atlas_height = atlas_height as u32;
        let texture = gpu.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("offscreen"),
            size: wgpu::Extent3d {
                width,
                height: atlas_height,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: OFFSCREEN_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let view = texture.create_view(&Default::default());
        let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let padded_row_bytes = (width * 4).div_ceil(align) * align;
        let readback = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("offscreen readback"),
            size: padded_row_bytes as u64 * atlas_height as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Ok(Offscreen {
            width,
            height,
            cameras,
            view,
            texture,
            readback,
            padded_row_bytes,
            map_state: Arc::new(AtomicU8::new(MAP_PENDING)),
        })
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// How many cameras one `render_rgb` call draws.
    pub fn cameras(&self) -> usize {
        self.cameras
    }

    /// Bytes of one camera's RGB image: width * height * 3.
    pub fn image_bytes(&self) -> usize {
        self.width as usize * self.height as usize * 3
    }

    /// Draws `cameras` (exactly `self.cameras()` of them) for one state and writes their images
    /// into `out` (`cameras() * image_bytes()` bytes): camera k's image starts at
    /// `k * image_bytes()`, rows top to bottom, pixels left to right, r g b. Blocks until the
    /// GPU is done.
    pub fn render_rgb(
        &mut self,
        gpu: &Gpu,
        renderer: &mut Renderer,
        scene: &RenderScene,
        state: &SceneState,
        cameras: &[CameraView],
        options: &FrameOptions,
        out: &mut [u8],
    ) -> Result<(), RenderError> {
        if cameras.len() != self.cameras {
            return Err(RenderError::State(format!(
                "{} cameras given to an offscreen target made for {}",
                cameras.len(),
                self.cameras
            )));
        }
        if out.len() != self.cameras * self.image_bytes() {
            return Err(RenderError::State(format!(
                "output buffer of {} bytes; {} cameras of {}x{} RGB need {}",
                out.len(),
                self.cameras,
                self.width,
                self.height,
                self.cameras * self.image_bytes()
            )));
        }
        // one viewport per camera, stacked top to bottom (at most 8 cameras without allocating)
        let mut viewports = [Viewport {
            camera: cameras[0],
            x: 0,
            y: 0,
            width: self.width,
            height: self.height,
        }; 8];
        if cameras.len() > viewports.len() {
            return Err(RenderError::State(format!(
                "{} cameras; an offscreen frame draws at most {}",
                cameras.len(),
                viewports.len()
            )));
        }
        for (k, (viewport, camera)) in viewports.iter_mut().zip(cameras).enumerate() {
            viewport.camera = *camera;
            viewport.y = k as u32 * self.height;
        }
        let mut encoder = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("offscreen"),
            });
        renderer.encode(
            gpu,
            &mut encoder,
            scene,
            state,
            &self.view,
            &viewports[..cameras.len()],
            options,
        )?;
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &self.texture,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &self.readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(self.padded_row_bytes),
                    rows_per_image: None,
                },
            },
            self.texture.size(),
        );
        let index = gpu.queue.submit([encoder.finish()]);
        self.map_state.store(MAP_PENDING, Ordering::Release);
        let state_flag = Arc::clone(&self.map_state);
        self.readback
            .slice(..)
            .map_async(wgpu::MapMode::Read, move |result| {
                state_flag.store(
                    if result.is_ok() { MAP_DONE } else { MAP_FAILED },
                    Ordering::Release,
                );
            });
        gpu.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(index),
                timeout: None,
            })
            .map_err(|e| RenderError::Gpu(format!("waiting for the frame: {e}")))?;
        if let Some(error) = gpu.take_error() {
            if self.map_state.load(Ordering::Acquire) == MAP_DONE {
                self.readback.unmap();
            }
            return Err(error);
        }
        if self.map_state.load(Ordering::Acquire) != MAP_DONE {
            return Err(RenderError::Gpu(
                "the readback buffer could not be mapped".into(),
            ));
        }
        {
            let mapped = self
                .readback
                .slice(..)
                .get_mapped_range()
                .map_err(|e| RenderError::Gpu(format!("readback: {e}")))?;
            let row_pixels = self.width as usize;
            for (row, dst) in out.chunks_exact_mut(row_pixels * 3).enumerate() {
                let start = row * self.padded_row_bytes as usize;
                let src = &mapped[start..start + row_pixels * 4];
                for (d, s) in dst.chunks_exact_mut(3).zip(src.chunks_exact(4)) {
                    d.copy_from_slice(&s[..3]);
                }
            }
        }
        self.readback.unmap();
        Ok(())
    }
}

/// Writes an RGB8 image (rows top to bottom) as a PNG.
pub fn write_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), RenderError> {
    image::save_buffer_with_format(
        path,
        rgb,
        width,
        height,
        image::ExtendedColorType::Rgb8,
        image::ImageFormat::Png,
    )
    .map_err(|e| RenderError::Io(format!("cannot write {}: {e}", path.display())))
}

/// Reads a PNG as RGB8 (rows top to bottom): (width, height, bytes).
pub fn read_png(path: &Path) -> Result<(u32, u32, Vec<u8>), RenderError> {
    let image = image::open(path)
        .map_err(|e| RenderError::Io(format!("cannot read {}: {e}", path.display())))?
        .into_rgb8();
    Ok((image.width(), image.height(), image.into_raw()))
}

/// Dataset observations in one object: named task cameras at one size, drawn together each
/// step from the state that is recorded (robomimic keys: `<camera>_image`).
#[derive(Debug)]
pub struct ObservationRenderer {
    renderer: Renderer,
    offscreen: Offscreen,
    camera_names: Vec<String>,
    /// This step's camera views (reused).
    views: Vec<CameraView>,
}

impl ObservationRenderer {
    /// Cameras by name (e.g. `["agentview", "robot0_eye_in_hand"]`), images width x height.
    pub fn new(
        gpu: &Gpu,
        scene: &RenderScene,
        camera_names: &[&str],
        width: u32,
        height: u32,
    ) -> Result<ObservationRenderer, RenderError> {
        // resolve every name now, so a typo fails here and not mid-episode
        let known: Vec<&str> = scene.geometry.camera_names().collect();
        for name in camera_names {
            if !known.contains(name) {
                return Err(RenderError::UnknownCamera {
                    name: name.to_string(),
                    known: known.iter().map(|k| k.to_string()).collect(),
                });
            }
        }
        Ok(ObservationRenderer {
            renderer: Renderer::new(gpu, super::RendererOptions::observation(camera_names.len())),
            offscreen: Offscreen::new(gpu, width, height, camera_names.len())?,
            camera_names: camera_names.iter().map(|n| n.to_string()).collect(),
            views: Vec::with_capacity(camera_names.len()),
        })
    }

    pub fn camera_names(&self) -> &[String] {
        &self.camera_names
    }

    /// Bytes of one camera's image (width * height * 3).
    pub fn image_bytes(&self) -> usize {
        self.offscreen.image_bytes()
    }

    pub fn width(&self) -> u32 {
        self.offscreen.width()
    }

    pub fn height(&self) -> u32 {
        self.offscreen.height()
    }

    /// Renders every camera for `state` into `out` (`camera_names().len() * image_bytes()`):
    /// camera k at `k * image_bytes()`, rows top to bottom, RGB8. No pointing cue.
    pub fn render(
        &mut self,
        gpu: &Gpu,
        scene: &RenderScene,
        state: &SceneState,
        out: &mut [u8],
    ) -> Result<(), RenderError> {
        self.views.clear();
        for name in &self.camera_names {
            self.views.push(scene.geometry.camera_view(state, name)?);
        }
        self.offscreen.render_rgb(
            gpu,
            &mut self.renderer,
            scene,
            state,
            &self.views,
            &FrameOptions::default(),
            out,
        )
    }
}
