//! The renderer's view of a scene, independent of the simulator: `SceneGeometry` (built once from
//! the robot model, the task and an episode layout: meshes, what each is attached to, ray-cast
//! targets, cameras) and `SceneState` (per frame: the world poses of the robot's bodies, of the
//! task's bodies and of the gripper).

use std::sync::Arc;

use crate::model::{self, Model};
use crate::spatial::{Se3, Vector3, rotation_about_axis};
use crate::tasks::{self, BodyId, BodyKind, Layout, TaskSpec};

use super::RenderError;
use super::camera::CameraView;
use super::mesh::{self, MeshData};
use super::raycast::{RayShape, ray_shape};

/// Index into `SceneGeometry::meshes`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MeshId(pub usize);

/// The generated unit box ([-1, 1]^3).
pub const UNIT_BOX: MeshId = MeshId(0);
/// The generated unit cylinder (radius 1, z in [-1, 1]).
pub const UNIT_CYLINDER: MeshId = MeshId(1);
/// The generated unit disk (radius 1, z = 0, facing +z).
pub const UNIT_DISK: MeshId = MeshId(2);
/// The unit cylinder with 12 sides instead of 32: its coarse detail.
pub const UNIT_CYLINDER_COARSE: MeshId = MeshId(3);

/// The frame a draw item or ray target moves with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Attachment {
    World,
    /// A body of the robot model (0 = the base, `panda_link0`).
    RobotBody(usize),
    /// A body of the task (`TaskSpec::bodies`).
    TaskBody(BodyId),
}

/// How a surface is shaded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Surface {
    /// Lit and shadowed.
    Lit,
    /// Lit and shadowed, with a 0.25 m checker pattern in world x/y (the floor).
    Checker,
}

/// One mesh placed on an attachment: `attach_from_mesh * diag(scale)` maps mesh coordinates
/// into the attachment's frame.
#[derive(Clone, Debug, PartialEq)]
pub struct DrawItem {
    pub mesh: MeshId,
    /// The same shape with fewer triangles: for small viewports and the shadow map.
    pub coarse_mesh: MeshId,
    pub attachment: Attachment,
    pub attach_from_mesh: Se3,
    pub scale: Vector3<f64>,
    /// Linear RGBA multiplier of the mesh's vertex colours.
    pub color: [f32; 4],
    pub surface: Surface,
    /// Whether it is drawn into the shadow map (the floor is not: nothing lies below it).
    pub casts_shadow: bool,
}

/// A primitive the pointing cue's ray can hit.
#[derive(Clone, Debug, PartialEq)]
pub struct RayTarget {
    pub attachment: Attachment,
    pub attach_from_shape: Se3,
    pub shape: RayShape,
}

/// A task camera resolved against the robot model.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneCamera {
    pub name: String,
    pub attachment: Attachment,
    /// `attach_from_camera` (MuJoCo camera frame: looks along -z, image up is +y).
    pub attach_from_camera: Se3,
    pub fovy_deg: f64,
}

/// Where the pointing ray hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayHit {
    /// Along the ray from its origin, metres.
    pub distance_m: f64,
    pub point_world: Vector3<f64>,
    /// Outward surface normal, world frame.
    pub normal_world: Vector3<f64>,
    /// The task body hit, `None` for the floor.
    pub body: Option<BodyId>,
}

/// The floor: z = 0, drawn as a 6 x 6 m checkered slab.
pub const FLOOR_HALF_EXTENT_M: f64 = 3.0;
/// The robot's mount: a column from the floor up to the base (robosuite stands the Panda on a
/// pedestal); radius in metres.
pub const MOUNT_RADIUS_M: f64 = 0.1;

/// Everything needed to draw a task with the robot, built once per episode layout.
#[derive(Clone, Debug)]
pub struct SceneGeometry {
    /// `meshes[id.0]`; the first four are `UNIT_BOX`, `UNIT_CYLINDER`, `UNIT_DISK`,
    /// `UNIT_CYLINDER_COARSE`.
    pub meshes: Vec<Arc<MeshData>>,
    pub items: Vec<DrawItem>,
    pub ray_targets: Vec<RayTarget>,
    pub cameras: Vec<SceneCamera>,
    /// Number of robot bodies (model.nv + 1).
    pub robot_body_count: usize,
    /// `world_from_base` of the robot (panda_link0).
    pub world_from_base: Se3,
    /// The gripper frame the pointing cue starts from: (robot body, body_from_gripper); its +z
    /// is the approach axis (robosuite's grip site, `model::GRIP_SITE_FRAME`).
    pub gripper: (usize, Se3),
    /// Start poses of the task bodies (the layout's object poses; links at hinge angle 0).
    pub initial_world_from_task_body: Vec<Se3>,
}

/// The gripper frame of the Panda model: between the finger pads, +z out of the hand.
pub const GRIPPER_FRAME: &str = crate::model::GRIP_SITE_FRAME;

fn rgba32(rgba: [f64; 4]) -> [f32; 4] {
    rgba.map(|c| c as f32)
}

/// Task colours are given like MuJoCo's rgba (display values); shading is linear.
fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

fn display_rgba(rgba: [f64; 4]) -> [f32; 4] {
    let c = rgba32(rgba);
    [
        srgb_to_linear(c[0]),
        srgb_to_linear(c[1]),
        srgb_to_linear(c[2]),
        c[3],
    ]
}

impl SceneGeometry {
    /// Builds the scene: the robot's visual meshes (each file loaded once per process), the
    /// table (top and four legs), fixtures, the layout's objects at their sampled sizes, object
    /// links, the floor and the robot's mount; ray targets for every task primitive and the
    /// floor; the task's cameras.
    pub fn new(
        model: &Model,
        spec: &TaskSpec,
        layout: &Layout,
    ) -> Result<SceneGeometry, RenderError> {
        let mut geometry = SceneGeometry {
            meshes: vec![
                Arc::new(mesh::unit_box()),
                Arc::new(mesh::unit_cylinder(32)),
                Arc::new(mesh::unit_disk(24)),
                Arc::new(mesh::unit_cylinder(12)),
            ],
            items: Vec::new(),
            ray_targets: Vec::new(),
            cameras: Vec::new(),
            robot_body_count: model.nv + 1,
            world_from_base: spec.robot.world_from_base,
            gripper: (0, Se3::identity()),
            initial_world_from_task_body: vec![Se3::identity(); spec.bodies.len()],
        };
        // nearest first, the floor last: fewer pixels shaded twice
        geometry.add_robot(model)?;
        geometry.add_task(spec, layout)?;
        geometry.add_environment();
        geometry.add_cameras(model, spec)?;
        Ok(geometry)
    }

    fn add_robot(&mut self, model: &Model) -> Result<(), RenderError> {
        let mut loaded: Vec<(std::path::PathBuf, MeshId, MeshId)> = Vec::new();
        for visual in &model.visuals {
            let (mesh, coarse_mesh, scale) = match &visual.shape {
                model::Shape::Mesh { uri, path, scale } => {
                    let path = path.as_ref().ok_or_else(|| {
                        RenderError::Mesh(format!("robot mesh `{uri}` did not resolve to a file"))
                    })?;
                    let (fine, coarse) = match loaded.iter().find(|(p, _, _)| p == path) {
                        Some((_, fine, coarse)) => (*fine, *coarse),
                        None => {
                            let fine = MeshId(self.meshes.len());
                            self.meshes
                                .push(mesh::load_collada_cached(path, mesh::FINE_DETAIL)?);
                            let coarse = MeshId(self.meshes.len());
                            self.meshes
                                .push(mesh::load_collada_cached(path, mesh::COARSE_DETAIL)?);
                            loaded.push((path.clone(), fine, coarse));
                            (fine, coarse)
                        }
                    };
                    (fine, coarse, *scale)
                }
                model::Shape::Box { half_extents } => (UNIT_BOX, UNIT_BOX, *half_extents),
                model::Shape::Cylinder { radius, length } => (
                    UNIT_CYLINDER,
                    UNIT_CYLINDER_COARSE,
                    Vector3::new(*radius, *radius, length / 2.0),
                ),
                // capsules and spheres are drawn as their bounding cylinders (the Panda has none)
                model::Shape::Capsule { radius, length } => (
                    UNIT_CYLINDER,
                    UNIT_CYLINDER_COARSE,
                    Vector3::new(*radius, *radius, length / 2.0 + radius),
                ),
                model::Shape::Sphere { radius } => (
                    UNIT_CYLINDER,
                    UNIT_CYLINDER_COARSE,
                    Vector3::new(*radius, *radius, *radius),
                ),
            };
            self.items.push(DrawItem {
                mesh,
                coarse_mesh,
                casts_shadow: true,
                attachment: Attachment::RobotBody(visual.body),
                attach_from_mesh: visual.body_from_geometry,
                scale,
                color: [1.0; 4],
                surface: Surface::Lit,
            });
        }
        let frame = model
            .frame_index(GRIPPER_FRAME)
            .map(|f| &model.frames[f])
            .ok_or_else(|| {
                RenderError::Scene(format!(
                    "robot model `{}` has no frame `{GRIPPER_FRAME}` for the pointing cue",
                    model.name
                ))
            })?;
        self.gripper = (frame.body, frame.body_from_frame);
        Ok(())
    }

    fn add_environment(&mut self) {
        // the mount: a dark column from the floor to just under the base
        let base = self.world_from_base.translation;
        let height_m = (base.z - 0.01).max(0.0);
        if height_m > 0.0 {
            self.items.push(DrawItem {
                mesh: UNIT_CYLINDER,
                coarse_mesh: UNIT_CYLINDER_COARSE,
                casts_shadow: true,
                attachment: Attachment::World,
                attach_from_mesh: Se3::from_translation(Vector3::new(
                    base.x,
                    base.y,
                    height_m / 2.0,
                )),
                scale: Vector3::new(MOUNT_RADIUS_M, MOUNT_RADIUS_M, height_m / 2.0),
                color: display_rgba([0.15, 0.15, 0.17, 1.0]),
                surface: Surface::Lit,
            });
        }
        let floor_from_slab = Se3::from_translation(Vector3::new(0.0, 0.0, -0.01));
        let floor_half = Vector3::new(FLOOR_HALF_EXTENT_M, FLOOR_HALF_EXTENT_M, 0.01);
        self.items.push(DrawItem {
            mesh: UNIT_BOX,
            coarse_mesh: UNIT_BOX,
            casts_shadow: false,
            attachment: Attachment::World,
            attach_from_mesh: floor_from_slab,
            scale: floor_half,
            color: display_rgba([0.55, 0.55, 0.58, 1.0]),
            surface: Surface::Checker,
        });
        self.ray_targets.push(RayTarget {
            attachment: Attachment::World,
            attach_from_shape: floor_from_slab,
            shape: RayShape::Box {
                half_extents_m: floor_half,
            },
        });
    }

    fn add_primitive(
        &mut self,
        attachment: Attachment,
        attach_from_geom: Se3,
        shape: &tasks::Shape,
        color: [f32; 4],
    ) {
        let (mesh, coarse_mesh, scale, ray) = match *shape {
            tasks::Shape::Box { half_size_m } => (
                UNIT_BOX,
                UNIT_BOX,
                half_size_m,
                RayShape::Box {
                    half_extents_m: half_size_m,
                },
            ),
            tasks::Shape::Cylinder {
                radius_m,
                half_height_m,
            } => (
                UNIT_CYLINDER,
                UNIT_CYLINDER_COARSE,
                Vector3::new(radius_m, radius_m, half_height_m),
                RayShape::Cylinder {
                    radius_m,
                    half_height_m,
                },
            ),
        };
        self.items.push(DrawItem {
            mesh,
            coarse_mesh,
            casts_shadow: true,
            attachment,
            attach_from_mesh: attach_from_geom,
            scale,
            color,
            surface: Surface::Lit,
        });
        self.ray_targets.push(RayTarget {
            attachment,
            attach_from_shape: attach_from_geom,
            shape: ray,
        });
    }

    fn add_task(&mut self, spec: &TaskSpec, layout: &Layout) -> Result<(), RenderError> {
        for (index, body) in spec.bodies.iter().enumerate() {
            let id = BodyId(index);
            let attachment = Attachment::TaskBody(id);
            match body.kind {
                BodyKind::Table => {
                    let Some(table) = &spec.table else { continue };
                    let world_from_table = table.world_from_center();
                    self.initial_world_from_task_body[index] = world_from_table;
                    let color = display_rgba(table.rgba);
                    self.add_primitive(
                        attachment,
                        Se3::identity(),
                        &tasks::Shape::Box {
                            half_size_m: table.full_size_m / 2.0,
                        },
                        color,
                    );
                    // four legs from the floor to the table's underside, 0.1 m in from the corners
                    let half = table.full_size_m / 2.0;
                    let bottom_z = world_from_table.translation.z - half.z;
                    if bottom_z > 0.0 {
                        let leg_half_height = bottom_z / 2.0;
                        for (sx, sy) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                            let inset = |h: f64| (h - 0.1).max(h * 0.5);
                            let offset = Vector3::new(
                                sx * inset(half.x),
                                sy * inset(half.y),
                                -half.z - leg_half_height,
                            );
                            self.add_primitive(
                                attachment,
                                Se3::from_translation(offset),
                                &tasks::Shape::Cylinder {
                                    radius_m: 0.025,
                                    half_height_m: leg_half_height,
                                },
                                display_rgba([0.5, 0.5, 0.5, 1.0]),
                            );
                        }
                    }
                }
                BodyKind::Fixture(f) => {
                    let fixture = &spec.fixtures[f];
                    self.initial_world_from_task_body[index] = fixture.world_from_fixture;
                    for geom in &fixture.geoms {
                        self.add_primitive(
                            attachment,
                            geom.body_from_geom,
                            &geom.shape,
                            display_rgba(fixture.rgba),
                        );
                    }
                    self.add_fixture_legs(spec, fixture);
                }
                BodyKind::Object(o) => {
                    let object = &spec.objects[o];
                    let placed = layout
                        .objects
                        .iter()
                        .find(|p| p.body == id)
                        .ok_or_else(|| {
                            RenderError::Scene(format!(
                                "layout (seed {}) has no placement for object `{}`",
                                layout.seed, object.name
                            ))
                        })?;
                    self.initial_world_from_task_body[index] = placed.world_from_object;
                    for geom in &placed.geoms {
                        self.add_primitive(
                            attachment,
                            geom.body_from_geom,
                            &geom.shape,
                            display_rgba(object.rgba),
                        );
                    }
                }
                BodyKind::Link { object, link } => {
                    let link = &spec.objects[object].links[link];
                    for geom in &link.geoms {
                        self.add_primitive(
                            attachment,
                            geom.body_from_geom,
                            &geom.shape,
                            display_rgba(link.rgba),
                        );
                    }
                }
            }
        }
        // links at hinge angle 0, parents first (a link's parent precedes it in `bodies`)
        for (index, body) in spec.bodies.iter().enumerate() {
            if let BodyKind::Link { object, link } = body.kind {
                let link = &spec.objects[object].links[link];
                self.initial_world_from_task_body[index] =
                    self.initial_world_from_task_body[link.parent.0] * link.parent_from_link;
            }
        }
        Ok(())
    }

    /// Four legs under a fixture that stands in the air beside the table (robosuite's bins):
    /// drawn only, the simulator does not know them.
    fn add_fixture_legs(&mut self, spec: &TaskSpec, fixture: &tasks::Fixture) {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for geom in &fixture.geoms {
            let half = match geom.shape {
                tasks::Shape::Box { half_size_m } => half_size_m,
                tasks::Shape::Cylinder {
                    radius_m,
                    half_height_m,
                } => Vector3::new(radius_m, radius_m, half_height_m),
            };
            let world_from_geom = fixture.world_from_fixture * geom.body_from_geom;
            for corner in 0..8 {
                let sign = |bit: usize| if corner & bit == 0 { -1.0 } else { 1.0 };
                let local = Vector3::new(sign(1) * half.x, sign(2) * half.y, sign(4) * half.z);
                let p = world_from_geom.transform_point(&local);
                lo = lo.inf(&p);
                hi = hi.sup(&p);
            }
        }
        let centre = (lo + hi) / 2.0;
        let over_table = spec.table.as_ref().is_some_and(|t| {
            (centre.x - t.top_center_m.x).abs() <= t.full_size_m.x / 2.0
                && (centre.y - t.top_center_m.y).abs() <= t.full_size_m.y / 2.0
        });
        if over_table || lo.z < 0.05 || !lo.iter().all(|v| v.is_finite()) {
            return;
        }
        let leg_half_height = lo.z / 2.0;
        for (x, y) in [(lo.x, lo.y), (lo.x, hi.y), (hi.x, lo.y), (hi.x, hi.y)] {
            let inset = |v: f64, c: f64| v + (c - v).signum() * 0.04;
            let world_from_leg = Se3::from_translation(Vector3::new(
                inset(x, centre.x),
                inset(y, centre.y),
                leg_half_height,
            ));
            self.add_primitive(
                Attachment::World,
                world_from_leg,
                &tasks::Shape::Cylinder {
                    radius_m: 0.02,
                    half_height_m: leg_half_height,
                },
                display_rgba([0.5, 0.5, 0.5, 1.0]),
            );
        }
    }

    fn add_cameras(&mut self, model: &Model, spec: &TaskSpec) -> Result<(), RenderError> {
        for camera in &spec.cameras {
            let parent_from_camera = camera.parent_from_camera();
            let (attachment, attach_from_camera) = if camera.attached_to == "world" {
                (Attachment::World, parent_from_camera)
            } else {
                let frame = model
                    .frame_index(&camera.attached_to)
                    .map(|f| &model.frames[f])
                    .ok_or_else(|| {
                        RenderError::Scene(format!(
                            "camera `{}` is attached to `{}`, which is no frame of robot `{}`",
                            camera.name, camera.attached_to, model.name
                        ))
                    })?;
                (
                    Attachment::RobotBody(frame.body),
                    frame.body_from_frame * parent_from_camera,
                )
            };
            self.cameras.push(SceneCamera {
                name: camera.name.clone(),
                attachment,
                attach_from_camera,
                fovy_deg: camera.fovy_deg,
            });
        }
        Ok(())
    }

    /// Names of the task's cameras, in file order.
    pub fn camera_names(&self) -> impl Iterator<Item = &str> {
        self.cameras.iter().map(|c| c.name.as_str())
    }

    /// The named task camera in the given state.
    pub fn camera_view(&self, state: &SceneState, name: &str) -> Result<CameraView, RenderError> {
        let camera = self
            .cameras
            .iter()
            .find(|c| c.name == name)
            .ok_or_else(|| RenderError::UnknownCamera {
                name: name.to_string(),
                known: self.cameras.iter().map(|c| c.name.clone()).collect(),
            })?;
        Ok(CameraView::new(
            state.world_from(camera.attachment) * camera.attach_from_camera,
            camera.fovy_deg,
        ))
    }

    /// The first task surface (or the floor) hit by the ray `origin + t direction`,
    /// t in (0, max_distance_m]; the robot itself is not a target. `direction_world` need not
    /// be unit length.
    pub fn cast_ray(
        &self,
        state: &SceneState,
        origin_world: &Vector3<f64>,
        direction_world: &Vector3<f64>,
        max_distance_m: f64,
    ) -> Option<RayHit> {
        let norm = direction_world.norm();
        if !(norm > 0.0 && norm.is_finite()) {
            return None;
        }
        let direction = direction_world / norm;
        let mut best: Option<RayHit> = None;
        for target in &self.ray_targets {
            let world_from_shape = state.world_from(target.attachment) * target.attach_from_shape;
            let limit = best.map_or(max_distance_m, |b| b.distance_m);
            if let Some(hit) = ray_shape(
                &world_from_shape,
                &target.shape,
                origin_world,
                &direction,
                limit,
            ) {
                best = Some(RayHit {
                    distance_m: hit.distance_m,
                    point_world: origin_world + direction * hit.distance_m,
                    normal_world: hit.normal,
                    body: match target.attachment {
                        Attachment::TaskBody(body) => Some(body),
                        _ => None,
                    },
                });
            }
        }
        best
    }

    /// The pointing ray: from the gripper frame's origin along its +z (the approach axis).
    pub fn cast_pointing_ray(&self, state: &SceneState, max_distance_m: f64) -> Option<RayHit> {
        let gripper = &state.world_from_gripper;
        self.cast_ray(
            state,
            &gripper.translation,
            &gripper.rotation.column(2).into_owned(),
            max_distance_m,
        )
    }

    /// Total triangles of one frame's scene items at the fine and the coarse detail.
    pub fn triangle_counts(&self) -> (usize, usize) {
        let count = |id: MeshId| self.meshes[id.0].triangle_count();
        (
            self.items.iter().map(|item| count(item.mesh)).sum(),
            self.items.iter().map(|item| count(item.coarse_mesh)).sum(),
        )
    }
}

/// The poses of one frame: what the simulator (or a replayed dataset) reports each step.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneState {
    /// Robot bodies (`SceneGeometry::robot_body_count`), world frame.
    pub world_from_robot_body: Vec<Se3>,
    /// Task bodies (`TaskSpec::bodies`), world frame.
    pub world_from_task_body: Vec<Se3>,
    /// The gripper frame (origin between the fingertips, +z the approach axis), world frame;
    /// set with the robot poses.
    pub world_from_gripper: Se3,
}

impl SceneState {
    /// The task bodies at their start poses and the robot at `base_from_body` (the model's
    /// body placements relative to its base: `Data::world_from_body` after
    /// `frames_forward_kinematics`, whose world is the robot base).
    pub fn new(
        geometry: &SceneGeometry,
        base_from_body: &[Se3],
    ) -> Result<SceneState, RenderError> {
        let mut state = SceneState {
            world_from_robot_body: vec![geometry.world_from_base; geometry.robot_body_count],
            world_from_task_body: geometry.initial_world_from_task_body.clone(),
            world_from_gripper: Se3::identity(),
        };
        state.set_robot(geometry, base_from_body)?;
        Ok(state)
    }

    /// The task bodies at their start poses and the robot at configuration `q` (model.nv
    /// values; runs forward kinematics on a scratch `Data`).
    pub fn for_configuration(
        geometry: &SceneGeometry,
        model: &Model,
        q: &[f64],
    ) -> Result<SceneState, RenderError> {
        if q.len() != model.nv {
            return Err(RenderError::State(format!(
                "{} joint positions given, robot `{}` has {}",
                q.len(),
                model.name,
                model.nv
            )));
        }
        let mut data = model::Data::new(model);
        model::algo::frames_forward_kinematics(model, &mut data, q);
        SceneState::new(geometry, &data.world_from_body)
    }

    /// Sets every robot body from its placement relative to the base (`Data::world_from_body`)
    /// and the gripper frame with them. Does not allocate.
    pub fn set_robot(
        &mut self,
        geometry: &SceneGeometry,
        base_from_body: &[Se3],
    ) -> Result<(), RenderError> {
        if base_from_body.len() != self.world_from_robot_body.len() {
            return Err(RenderError::State(format!(
                "{} robot body poses given, the scene's robot has {}",
                base_from_body.len(),
                self.world_from_robot_body.len()
            )));
        }
        for (world, base) in self.world_from_robot_body.iter_mut().zip(base_from_body) {
            *world = geometry.world_from_base * *base;
        }
        let (body, body_from_gripper) = geometry.gripper;
        self.world_from_gripper = self.world_from_robot_body[body] * body_from_gripper;
        Ok(())
    }

    /// Sets one task body's world pose (objects and links; the table and fixtures are static).
    pub fn set_task_body(&mut self, body: BodyId, world_from_body: Se3) -> Result<(), RenderError> {
        let count = self.world_from_task_body.len();
        let slot = self.world_from_task_body.get_mut(body.0).ok_or_else(|| {
            RenderError::State(format!(
                "task body {} out of range ({count} bodies)",
                body.0
            ))
        })?;
        *slot = world_from_body;
        Ok(())
    }

    /// Copies every movable task body's pose (objects and links) from the simulated world, as
    /// the task code sees it. Does not allocate.
    pub fn set_task_bodies_from(
        &mut self,
        spec: &TaskSpec,
        scene: &impl tasks::TaskScene,
    ) -> Result<(), RenderError> {
        if spec.bodies.len() != self.world_from_task_body.len() {
            return Err(RenderError::State(format!(
                "task `{}` has {} bodies, the scene {}",
                spec.name,
                spec.bodies.len(),
                self.world_from_task_body.len()
            )));
        }
        for (index, body) in spec.bodies.iter().enumerate() {
            if body.kind.is_movable() {
                self.world_from_task_body[index] = scene.world_from_body(BodyId(index));
            }
        }
        Ok(())
    }

    /// The world pose of an attachment.
    pub fn world_from(&self, attachment: Attachment) -> Se3 {
        match attachment {
            Attachment::World => Se3::identity(),
            Attachment::RobotBody(b) => self.world_from_robot_body[b],
            Attachment::TaskBody(id) => self.world_from_task_body[id.0],
        }
    }
}

/// A rotation taking +z to the unit vector `z_axis` (for placing disks and cylinders).
pub fn rotation_z_to(z_axis: &Vector3<f64>) -> crate::spatial::Matrix3<f64> {
    let z = Vector3::z();
    let axis = z.cross(z_axis);
    let s = axis.norm();
    let c = z.dot(z_axis);
    if s < 1e-12 {
        if c > 0.0 {
            crate::spatial::Matrix3::identity()
        } else {
            rotation_about_axis(&Vector3::x(), std::f64::consts::PI)
        }
    } else {
        rotation_about_axis(&(axis / s), s.atan2(c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Data, algo::frames_forward_kinematics};
    use crate::tasks::{load_builtin, sample_layout};

    fn lift_scene() -> (SceneGeometry, SceneState, TaskSpec) {
        let model = Model::panda_full9();
        let spec = load_builtin("lift").unwrap();
        let layout = sample_layout(&spec, 7).unwrap();
        let geometry = SceneGeometry::new(&model, &spec, &layout).unwrap();
        let mut data = Data::new(&model);
        let q = [0.0, 0.196, 0.0, -2.618, 0.0, 2.94, 0.785, 0.04, 0.04];
        frames_forward_kinematics(&model, &mut data, &q);
        let state = SceneState::new(&geometry, &data.world_from_body).unwrap();
        (geometry, state, spec)
    }

    #[test]
    fn lift_scene_has_robot_meshes_table_cube_and_cameras() {
        let (geometry, state, spec) = lift_scene();
        // 11 robot visuals, floor, mount, table top + 4 legs, cube
        assert_eq!(geometry.items.len(), 11 + 2 + 5 + 1);
        // 10 distinct .dae files (the fingers share one) at two detail levels after the four
        // primitives
        assert_eq!(geometry.meshes.len(), 4 + 2 * 10);
        assert_eq!(
            geometry.camera_names().collect::<Vec<_>>(),
            [
                "agentview",
                "frontview",
                "birdview",
                "sideview",
                "robot0_robotview",
                "robot0_eye_in_hand"
            ]
        );
        // agentview: MuJoCo pose from the task file
        let view = geometry.camera_view(&state, "agentview").unwrap();
        assert!((view.world_from_camera.translation - Vector3::new(0.5, 0.0, 1.35)).norm() < 1e-12);
        // it looks along its -z: towards -x (the robot) and down
        let forward = -view.world_from_camera.rotation.column(2);
        assert!(forward.x < -0.6 && forward.z < -0.5 && forward.y.abs() < 1e-9);
        // the eye-in-hand camera rides 5 cm off the hand and looks along the approach axis
        let hand = geometry.camera_view(&state, "robot0_eye_in_hand").unwrap();
        let approach = state.world_from_gripper.rotation.column(2);
        let forward = -hand.world_from_camera.rotation.column(2);
        assert!((forward - approach).norm() < 1e-5);
        assert_eq!(hand.fovy_deg, 75.0);
        assert!(geometry.camera_view(&state, "leftview").is_err());
        // the cube starts on the table: its centre 0.8 + half size + 0.01 z offset (sampled size)
        let cube = spec.body_id("cube").unwrap();
        let z = state.world_from_task_body[cube.0].translation.z;
        assert!(z > 0.8 + 0.02 && z < 0.8 + 0.022 + 0.011, "{z}");
    }

    /// A simulated world in which every movable body sits 0.1 m above the origin per id.
    struct RaisedScene;

    impl tasks::TaskScene for RaisedScene {
        fn world_from_body(&self, body: BodyId) -> Se3 {
            Se3::from_translation(Vector3::new(0.0, 0.0, 0.1 * body.0 as f64))
        }
        fn world_from_gripper(&self) -> Se3 {
            Se3::identity()
        }
        fn in_contact(&self, _a: BodyId, _b: BodyId) -> bool {
            false
        }
        fn is_grasped(&self, _body: BodyId) -> bool {
            false
        }
        fn joint_position_rad(&self, _joint: tasks::JointId) -> f64 {
            0.0
        }
    }

    #[test]
    fn task_bodies_follow_the_simulated_world_but_static_ones_stay() {
        let model = Model::panda_full9();
        let spec = load_builtin("door").unwrap();
        let layout = sample_layout(&spec, 1).unwrap();
        let geometry = SceneGeometry::new(&model, &spec, &layout).unwrap();
        let mut state = SceneState::new(&geometry, &vec![Se3::identity(); model.nv + 1]).unwrap();
        let table = spec.body_id("table").unwrap();
        let table_before = state.world_from_task_body[table.0];
        state.set_task_bodies_from(&spec, &RaisedScene).unwrap();
        for name in ["door", "door_panel", "door_latch"] {
            let id = spec.body_id(name).unwrap();
            assert_eq!(
                state.world_from_task_body[id.0].translation.z,
                0.1 * id.0 as f64,
                "{name}"
            );
        }
        assert_eq!(state.world_from_task_body[table.0], table_before);
        // a spec of another task is refused
        let lift = load_builtin("lift").unwrap();
        assert!(state.set_task_bodies_from(&lift, &RaisedScene).is_err());
    }

    #[test]
    fn pointing_ray_hits_the_cube_below_the_gripper_then_the_table() {
        let (geometry, mut state, spec) = lift_scene();
        let cube = spec.body_id("cube").unwrap();
        let table = spec.body_id("table").unwrap();
        let world_from_cube = state.world_from_task_body[cube.0];
        // a gripper 0.25 m above the cube's centre pointing straight down
        let above = world_from_cube.translation + Vector3::new(0.0, 0.0, 0.25);
        state.world_from_gripper = Se3::new(
            rotation_about_axis(&Vector3::x(), std::f64::consts::PI),
            above,
        );
        let hit = geometry.cast_pointing_ray(&state, 2.0).unwrap();
        assert_eq!(hit.body, Some(cube));
        // the cube's half height lies in [0.020, 0.022]
        assert!(hit.distance_m > 0.25 - 0.022 - 1e-9 && hit.distance_m < 0.25 - 0.020 + 1e-9);
        assert!((hit.normal_world - Vector3::z()).norm() < 1e-9);
        // moved 0.2 m sideways: the table top at z = 0.8
        state.world_from_gripper.translation += Vector3::new(0.0, 0.2, 0.0);
        let hit = geometry.cast_pointing_ray(&state, 2.0).unwrap();
        assert_eq!(hit.body, Some(table));
        assert!((hit.point_world.z - 0.8).abs() < 1e-12);
        // beyond the table's edge (0.4 m): the floor at z = 0
        state.world_from_gripper.translation = Vector3::new(0.0, 0.6, 1.0);
        let hit = geometry.cast_pointing_ray(&state, 2.0).unwrap();
        assert_eq!(hit.body, None);
        assert!((hit.distance_m - 1.0).abs() < 1e-12);
        // pointing up: nothing
        state.world_from_gripper.rotation = crate::spatial::Matrix3::identity();
        assert!(geometry.cast_pointing_ray(&state, 2.0).is_none());
    }
}
