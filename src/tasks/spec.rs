//! `TaskSpec`: a validated task with every name resolved to an id, ready to place objects
//! and to evaluate success, reward and observations against a `TaskScene`.

use crate::spatial::{Se3, Vector3};

pub use super::file::{Axes, BaseKind, Combine};

/// Index of a body in `TaskSpec::bodies` (table, fixtures, objects, links, in that order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct BodyId(pub usize);

/// Index of a hinge in `TaskSpec::joints`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct JointId(pub usize);

/// A validated task.
#[derive(Debug, Clone)]
pub struct TaskSpec {
    /// Where it came from: the path given to `load_task`, or `tasks/<name>.toml` for a
    /// built-in task.
    pub source: String,
    pub name: String,
    pub description: String,
    pub horizon_steps: u32,
    /// Consecutive control steps the success check must hold for an episode to succeed.
    pub success_hold_steps: u32,
    pub table: Option<Table>,
    pub fixtures: Vec<Fixture>,
    pub objects: Vec<ObjectSpec>,
    /// Every body by id: `bodies[id.0]`.
    pub bodies: Vec<BodyInfo>,
    /// Every hinge by id: `joints[id.0]`.
    pub joints: Vec<JointInfo>,
    pub sites: Vec<Site>,
    pub robot: RobotBase,
    pub cameras: Vec<Camera>,
    pub success: Predicate,
    pub reward: Reward,
    pub observation: ObjectObservation,
}

impl TaskSpec {
    /// The id of a body (table, fixture, object or link) by name.
    pub fn body_id(&self, name: &str) -> Option<BodyId> {
        self.bodies.iter().position(|b| b.name == name).map(BodyId)
    }

    /// The id of a hinge by name.
    pub fn joint_id(&self, name: &str) -> Option<JointId> {
        self.joints.iter().position(|j| j.name == name).map(JointId)
    }

    pub fn object(&self, name: &str) -> Option<&ObjectSpec> {
        self.objects.iter().find(|o| o.name == name)
    }

    pub fn fixture(&self, name: &str) -> Option<&Fixture> {
        self.fixtures.iter().find(|f| f.name == name)
    }

    pub fn camera(&self, name: &str) -> Option<&Camera> {
        self.cameras.iter().find(|c| c.name == name)
    }

    pub fn site(&self, name: &str) -> Option<&Site> {
        self.sites.iter().find(|s| s.name == name)
    }

    /// Length of the `object` observation vector.
    pub fn object_observation_size(&self) -> usize {
        self.observation.size
    }
}

/// What a body id stands for.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyInfo {
    pub name: String,
    pub kind: BodyKind,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BodyKind {
    Table,
    /// `fixtures[i]`.
    Fixture(usize),
    /// `objects[i]`'s root body.
    Object(usize),
    /// `objects[object].links[link]`.
    Link {
        object: usize,
        link: usize,
    },
}

impl BodyKind {
    /// Whether the body can move (objects and their links).
    pub fn is_movable(self) -> bool {
        matches!(self, BodyKind::Object(_) | BodyKind::Link { .. })
    }
}

/// A hinge: which link it moves.
#[derive(Debug, Clone, PartialEq)]
pub struct JointInfo {
    pub name: String,
    pub object: usize,
    pub link: usize,
}

/// A named point fixed in a body.
#[derive(Debug, Clone, PartialEq)]
pub struct Site {
    pub name: String,
    pub body: BodyId,
    pub body_from_site_m: Vector3<f64>,
}

/// The table: a box whose top face is centred at `top_center_m`.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub full_size_m: Vector3<f64>,
    /// robosuite's `table_offset`: the centre of the top face, world frame.
    pub top_center_m: Vector3<f64>,
    pub friction: f64,
    pub rgba: [f64; 4],
}

impl Table {
    /// z of the top face, metres.
    pub fn top_height_m(&self) -> f64 {
        self.top_center_m.z
    }

    /// `world_from_table` for the box's centre.
    pub fn world_from_center(&self) -> Se3 {
        Se3::from_translation(self.top_center_m - Vector3::new(0.0, 0.0, self.full_size_m.z / 2.0))
    }
}

/// A primitive shape, sizes in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    Box {
        half_size_m: Vector3<f64>,
    },
    /// Axis along the geom's local z.
    Cylinder {
        radius_m: f64,
        half_height_m: f64,
    },
}

impl Shape {
    pub fn volume_m3(&self) -> f64 {
        match *self {
            Shape::Box { half_size_m } => 8.0 * half_size_m.x * half_size_m.y * half_size_m.z,
            Shape::Cylinder {
                radius_m,
                half_height_m,
            } => std::f64::consts::PI * radius_m * radius_m * 2.0 * half_height_m,
        }
    }
}

/// A geom with a fixed size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geom {
    pub shape: Shape,
    pub body_from_geom: Se3,
}

/// A geom whose size may be a range: `min` and `max` have the same kind; each dimension is
/// sampled uniformly and independently (robosuite's `size_min` / `size_max`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeomRange {
    pub min: Shape,
    pub max: Shape,
    pub body_from_geom: Se3,
}

impl GeomRange {
    pub fn is_fixed(&self) -> bool {
        self.min == self.max
    }
}

/// A static body of the arena.
#[derive(Debug, Clone, PartialEq)]
pub struct Fixture {
    pub name: String,
    pub body: BodyId,
    pub world_from_fixture: Se3,
    pub friction: f64,
    pub rgba: [f64; 4],
    pub geoms: Vec<Geom>,
    pub support_half_extent_m: Option<[f64; 2]>,
}

/// How mass is given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MassSpec {
    DensityKgM3(f64),
    MassKg(f64),
}

/// A placed object (free, or welded where placed), with optional hinged links.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectSpec {
    pub name: String,
    pub body: BodyId,
    pub base: BaseKind,
    pub mass: MassSpec,
    pub friction: f64,
    /// Viscous damping of a free body (MuJoCo's free-joint damping), N s/m and N m s/rad.
    pub linear_damping_n_s_per_m: f64,
    pub angular_damping_n_m_s_per_rad: f64,
    pub rgba: [f64; 4],
    pub geoms: Vec<GeomRange>,
    pub links: Vec<LinkSpec>,
    /// Overrides of the geometry-derived offsets (robosuite's sites); `None` = derived.
    pub bottom_offset_m: Option<f64>,
    pub top_offset_m: Option<f64>,
    pub horizontal_radius_m: Option<f64>,
    pub placement: Placement,
}

/// A body hinged to its parent.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkSpec {
    pub name: String,
    pub body: BodyId,
    pub parent: BodyId,
    /// `parent_from_link` at hinge angle zero.
    pub parent_from_link: Se3,
    pub mass_kg: f64,
    /// The mass distribution in the link frame when the file gives it; `None`: the geoms at
    /// uniform density.
    pub inertia: Option<crate::spatial::Inertia>,
    pub friction: f64,
    pub rgba: [f64; 4],
    pub geoms: Vec<Geom>,
    pub hinge: Hinge,
}

/// A revolute joint, axis and anchor in the link frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Hinge {
    pub name: String,
    pub joint: JointId,
    pub axis: Vector3<f64>,
    pub anchor_m: Vector3<f64>,
    pub lower_rad: f64,
    pub upper_rad: f64,
    pub damping_n_m_s_per_rad: f64,
    pub friction_loss_n_m: f64,
    pub stiffness_n_m_per_rad: f64,
    pub spring_ref_rad: f64,
}

/// Where an object's placement samples are measured from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// The reference point (table top centre, or the fixture origin), world frame.
    pub reference_m: Vector3<f64>,
    /// The surface the reference lies on: centre (x, y) and half extents (x, y).
    pub support_center_xy_m: [f64; 2],
    pub support_half_extent_m: [f64; 2],
    pub x_range_m: [f64; 2],
    pub y_range_m: [f64; 2],
    pub z_rotation_rad: [f64; 2],
    pub z_offset_m: f64,
    pub keep_inside: bool,
    pub avoid_overlap: bool,
}

/// The arm's base pose, `world_from_base` (panda_link0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotBase {
    pub world_from_base: Se3,
}

/// A camera, MuJoCo convention: looks along its -z, image up is its +y.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub name: String,
    /// `"world"` or the robot link it rides on.
    pub attached_to: String,
    pub pos_m: Vector3<f64>,
    /// Unit quaternion w, x, y, z (normalised on load).
    pub quat_wxyz: [f64; 4],
    pub fovy_deg: f64,
}

impl Camera {
    /// `parent_from_camera`, parent = world or the link named by `attached_to`.
    pub fn parent_from_camera(&self) -> Se3 {
        Se3::new(
            crate::spatial::quaternion_wxyz_to_matrix(self.quat_wxyz),
            self.pos_m,
        )
    }
}

/// A resolved point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Point {
    /// The gripper site (robosuite's `eef_pos`).
    Gripper,
    /// A body's origin.
    Body(BodyId),
    /// A site: a point fixed in a body.
    Site {
        body: BodyId,
        body_from_site_m: Vector3<f64>,
    },
    /// A fixed world point.
    World(Vector3<f64>),
}

/// A resolved predicate. Heights and boxes are absolute world values after loading.
#[derive(Debug, Clone, PartialEq)]
pub enum Predicate {
    All(Vec<Predicate>),
    Any(Vec<Predicate>),
    Not(Box<Predicate>),
    /// `z(body) > z_m`.
    HeightAbove {
        body: BodyId,
        z_m: f64,
    },
    /// `z(body) < z_m`.
    HeightBelow {
        body: BodyId,
        z_m: f64,
    },
    /// `min < p(body) < max` componentwise.
    InBox {
        body: BodyId,
        min_m: Vector3<f64>,
        max_m: Vector3<f64>,
    },
    InContact {
        a: BodyId,
        b: BodyId,
    },
    Grasped {
        body: BodyId,
    },
    /// `|gripper - point| > distance_m`.
    GripperFarFrom {
        point: Point,
        distance_m: f64,
    },
    /// `|gripper - point| < distance_m`.
    GripperNear {
        point: Point,
        distance_m: f64,
    },
    JointAbove {
        joint: JointId,
        angle_rad: f64,
    },
    JointBelow {
        joint: JointId,
        angle_rad: f64,
    },
}

/// The reward definition.
#[derive(Debug, Clone, PartialEq)]
pub struct Reward {
    pub success_reward: f64,
    pub normaliser: f64,
    pub combine: Combine,
    pub stages: Vec<Stage>,
}

/// The most stages a reward may have (stage values live in a fixed array).
pub const MAX_STAGES: usize = 16;

#[derive(Debug, Clone, PartialEq)]
pub struct Stage {
    pub name: String,
    pub terms: Vec<Term>,
}

/// `clip(weight * factor)` when `when` holds, else 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Term {
    pub weight: f64,
    pub when: Option<Predicate>,
    pub factor: Factor,
    pub clip: Option<[f64; 2]>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Factor {
    One,
    /// `1 - tanh(gain_per_m * d)`.
    TanhDistance {
        from: Point,
        to: Point,
        gain_per_m: f64,
        axes: Axes,
    },
    /// `1 - tanh(gain_per_m * max(target_z_m - z, 0))`.
    TanhHeightDeficit {
        body: BodyId,
        target_z_m: f64,
        gain_per_m: f64,
    },
    /// `|q| / full_scale_rad`.
    JointFraction {
        joint: JointId,
        full_scale_rad: f64,
    },
    /// The value of an earlier stage.
    Stage(usize),
}

/// The `object` observation layout.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectObservation {
    pub components: Vec<ObsComponent>,
    pub size: usize,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ObsComponent {
    Position(Point),
    QuatXyzw(BodyId),
    PointMinusEef(Point),
    EefMinusPoint(Point),
    Difference { from: Point, to: Point },
    PositionInEef(BodyId),
    QuatInEefXyzw(BodyId),
    JointPosition(JointId),
}

impl ObsComponent {
    /// Number of floats the component contributes.
    pub fn size(&self) -> usize {
        match self {
            ObsComponent::QuatXyzw(_) | ObsComponent::QuatInEefXyzw(_) => 4,
            ObsComponent::JointPosition(_) => 1,
            _ => 3,
        }
    }
}
