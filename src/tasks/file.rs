//! The task file as written: serde types that mirror the TOML layout of docs/task-format.md.
//!
//! Nothing here is checked beyond types and field names (every table refuses unknown fields);
//! `compile` turns a `TaskFile` into a validated `TaskSpec`.

use serde::Deserialize;
use serde::de::{self, Deserializer, SeqAccess, Visitor};

fn zero3() -> [f64; 3] {
    [0.0; 3]
}

fn identity_wxyz() -> [f64; 4] {
    [1.0, 0.0, 0.0, 0.0]
}

fn default_friction() -> f64 {
    1.0
}

fn default_rgba() -> [f64; 4] {
    [0.5, 0.5, 0.5, 1.0]
}

fn default_fovy_deg() -> f64 {
    45.0
}

fn world() -> String {
    "world".to_string()
}

fn yes() -> bool {
    true
}

/// The whole file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskFile {
    pub task: TaskSection,
    pub arena: ArenaSection,
    pub robot: RobotSection,
    #[serde(default)]
    pub objects: Vec<ObjectDef>,
    #[serde(default)]
    pub cameras: Vec<CameraDef>,
    pub success: PredicateDef,
    pub reward: RewardDef,
    pub observation: ObservationDef,
}

/// `[task]`: name, description and episode limits.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSection {
    pub name: String,
    pub description: String,
    pub horizon_steps: u32,
    pub success_hold_steps: u32,
}

/// `[arena]`: the static world.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArenaSection {
    pub table: Option<TableDef>,
    #[serde(default)]
    pub fixtures: Vec<FixtureDef>,
}

/// `[arena.table]`: a box table whose top face is centred at `top_center_m` (robosuite's
/// `table_offset`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableDef {
    pub full_size_m: [f64; 3],
    pub top_center_m: [f64; 3],
    #[serde(default = "default_friction")]
    pub friction: f64,
    #[serde(default = "default_rgba")]
    pub rgba: [f64; 4],
}

/// `[[arena.fixtures]]`: a static body (bin, peg).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FixtureDef {
    pub name: String,
    pub pos_m: [f64; 3],
    #[serde(default = "identity_wxyz")]
    pub quat_wxyz: [f64; 4],
    #[serde(default = "default_friction")]
    pub friction: f64,
    #[serde(default = "default_rgba")]
    pub rgba: [f64; 4],
    pub geoms: Vec<GeomDef>,
    /// Half extents (x, y) of the surface objects may be placed on, centred at `pos_m`.
    pub support_half_extent_m: Option<[f64; 2]>,
    #[serde(default)]
    pub sites: Vec<SiteDef>,
}

/// Primitive kind of a geom.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GeomKind {
    Box,
    Cylinder,
}

/// One primitive of a body, placed by `pos_m` / `quat_wxyz` in the body frame.
/// A box needs `half_size_m`; a cylinder (axis = local z) needs `radius_m` and `half_height_m`.
/// The `*_max_*` fields turn a size into a uniform range sampled once per episode.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeomDef {
    pub kind: GeomKind,
    pub half_size_m: Option<[f64; 3]>,
    pub half_size_max_m: Option<[f64; 3]>,
    pub radius_m: Option<f64>,
    pub radius_max_m: Option<f64>,
    pub half_height_m: Option<f64>,
    pub half_height_max_m: Option<f64>,
    #[serde(default = "zero3")]
    pub pos_m: [f64; 3],
    #[serde(default = "identity_wxyz")]
    pub quat_wxyz: [f64; 4],
}

/// A named point fixed in a body (robosuite's sites).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteDef {
    pub name: String,
    pub pos_m: [f64; 3],
}

/// How an object's root body is held.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BaseKind {
    /// A free rigid body (six degrees of freedom).
    #[default]
    Free,
    /// Welded to the world where the placement puts it (the door frame).
    Fixed,
}

/// `[[objects]]`: a movable or placed body, optionally with hinged links.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectDef {
    pub name: String,
    #[serde(default)]
    pub base: BaseKind,
    pub density_kg_m3: Option<f64>,
    pub mass_kg: Option<f64>,
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// Viscous damping of a free body's translation (MuJoCo's free-joint `damping` on its
    /// three linear DoF), N s/m.
    #[serde(default)]
    pub linear_damping_n_s_per_m: f64,
    /// Viscous damping of its rotation (the same `damping` on the three angular DoF), N m s/rad.
    #[serde(default)]
    pub angular_damping_n_m_s_per_rad: f64,
    #[serde(default = "default_rgba")]
    pub rgba: [f64; 4],
    pub geoms: Vec<GeomDef>,
    #[serde(default)]
    pub sites: Vec<SiteDef>,
    #[serde(default)]
    pub links: Vec<LinkDef>,
    /// Height of the object's lowest point below its origin, as a negative z (robosuite's
    /// `bottom_offset`); derived from the geoms when absent.
    pub bottom_offset_m: Option<f64>,
    /// Height of its highest point above its origin; derived from the geoms when absent.
    pub top_offset_m: Option<f64>,
    /// Radius of the vertical cylinder about the origin that holds the object, used for
    /// overlap checks and `keep_inside`; derived from the geoms when absent.
    pub horizontal_radius_m: Option<f64>,
    pub placement: PlacementDef,
}

/// `[[objects.links]]`: a body hinged to its parent (the door panel, the latch).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkDef {
    pub name: String,
    pub parent: String,
    /// `parent_from_link` at hinge angle zero.
    #[serde(default = "zero3")]
    pub pos_m: [f64; 3],
    #[serde(default = "identity_wxyz")]
    pub quat_wxyz: [f64; 4],
    pub mass_kg: f64,
    /// The link's mass distribution given outright; absent: the geoms at uniform density.
    #[serde(default)]
    pub inertia: Option<InertiaDef>,
    #[serde(default = "default_friction")]
    pub friction: f64,
    #[serde(default = "default_rgba")]
    pub rgba: [f64; 4],
    pub geoms: Vec<GeomDef>,
    #[serde(default)]
    pub sites: Vec<SiteDef>,
    pub hinge: HingeDef,
}

/// `inertia = { com_m, quat_wxyz, principal_kg_m2 }`: MuJoCo's `<inertial pos quat
/// diaginertia>` in the link frame (the principal axes are the columns of the rotation).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InertiaDef {
    pub com_m: [f64; 3],
    #[serde(default = "identity_wxyz")]
    pub quat_wxyz: [f64; 4],
    pub principal_kg_m2: [f64; 3],
}

/// A revolute joint between a link and its parent.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HingeDef {
    pub name: String,
    /// Rotation axis in the link frame (normalised on load).
    pub axis: [f64; 3],
    /// A point of the axis in the link frame.
    #[serde(default = "zero3")]
    pub anchor_m: [f64; 3],
    pub range_rad: [f64; 2],
    #[serde(default)]
    pub damping_n_m_s_per_rad: f64,
    #[serde(default)]
    pub friction_loss_n_m: f64,
    #[serde(default)]
    pub stiffness_n_m_per_rad: f64,
    #[serde(default)]
    pub spring_ref_rad: f64,
}

/// Where an object starts: uniform x/y about a reference point, a z rotation, its bottom at
/// the reference height plus `z_offset_m`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlacementDef {
    /// `"table"` (the table top centre) or a fixture with `support_half_extent_m`.
    pub reference: String,
    pub x_range_m: [f64; 2],
    pub y_range_m: [f64; 2],
    /// Uniform z rotation range; absent = [0, 2 pi).
    pub z_rotation_rad: Option<[f64; 2]>,
    #[serde(default)]
    pub z_offset_m: f64,
    /// Shrink the x/y ranges by the horizontal radius (robosuite's
    /// `ensure_object_boundary_in_range`).
    #[serde(default)]
    pub keep_inside: bool,
    /// Reject samples whose horizontal circle meets an earlier object's (robosuite's
    /// `ensure_valid_placement`).
    #[serde(default = "yes")]
    pub avoid_overlap: bool,
}

/// `[robot]`: where the arm's base (panda_link0) stands.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSection {
    pub base_pos_m: [f64; 3],
    #[serde(default = "identity_wxyz")]
    pub base_quat_wxyz: [f64; 4],
}

/// `[[cameras]]`: MuJoCo convention (looks along its -z, y up in the image), pose in the
/// frame of `attached_to` ("world" or a robot link such as "panda_hand").
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraDef {
    pub name: String,
    #[serde(default = "world")]
    pub attached_to: String,
    pub pos_m: [f64; 3],
    pub quat_wxyz: [f64; 4],
    #[serde(default = "default_fovy_deg")]
    pub fovy_deg: f64,
}

/// A point named in a predicate, term or observation: `"gripper"`, a body, a site, or a
/// fixed world point `[x, y, z]`.
#[derive(Debug, Clone, PartialEq)]
pub enum PointDef {
    Named(String),
    World([f64; 3]),
}

impl<'de> Deserialize<'de> for PointDef {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct PointVisitor;
        impl<'de> Visitor<'de> for PointVisitor {
            type Value = PointDef;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("\"gripper\", a body or site name, or a world point [x, y, z]")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<PointDef, E> {
                Ok(PointDef::Named(v.to_string()))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<PointDef, A::Error> {
                let mut p = [0.0; 3];
                for (i, c) in p.iter_mut().enumerate() {
                    *c = seq
                        .next_element()?
                        .ok_or_else(|| de::Error::invalid_length(i, &self))?;
                }
                if seq.next_element::<f64>()?.is_some() {
                    return Err(de::Error::invalid_length(4, &self));
                }
                Ok(PointDef::World(p))
            }
        }
        deserializer.deserialize_any(PointVisitor)
    }
}

/// A success condition or a reward gate. Written as a one-key table naming the predicate.
#[derive(Debug, Clone, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum PredicateDef {
    All(Vec<PredicateDef>),
    Any(Vec<PredicateDef>),
    Not(Box<PredicateDef>),
    ObjectHeightAbove(HeightDef),
    ObjectHeightBelow(HeightDef),
    ObjectInBox(BoxRegionDef),
    InContact(ContactDef),
    Grasped(ObjectRefDef),
    GripperFarFrom(DistanceDef),
    GripperNear(DistanceDef),
    JointAbove(JointThresholdDef),
    JointBelow(JointThresholdDef),
}

/// Height of a body's origin above a reference: `"table"` (its top), a fixture (its origin),
/// or, when `above` is absent, the world floor (z = 0).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeightDef {
    pub object: String,
    pub height_m: f64,
    pub above: Option<String>,
}

/// A world-axis-aligned box (strict bounds, +-inf allowed), optionally centred on a fixture's
/// origin.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxRegionDef {
    pub object: String,
    pub min_m: [f64; 3],
    pub max_m: [f64; 3],
    pub relative_to: Option<String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactDef {
    pub a: String,
    pub b: String,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectRefDef {
    pub object: String,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DistanceDef {
    pub point: PointDef,
    pub distance_m: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointThresholdDef {
    pub joint: String,
    pub angle_rad: f64,
}

/// How the stages of a shaped reward combine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Combine {
    Sum,
    Max,
}

/// `[reward]`: `success_reward` when the success check holds, else (shaped) the stages
/// combined; the result times the run's reward scale divided by `normaliser`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardDef {
    pub success_reward: f64,
    pub normaliser: f64,
    pub combine: Combine,
    #[serde(default)]
    pub stages: Vec<StageDef>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageDef {
    pub name: String,
    pub terms: Vec<TermDef>,
}

/// One summand of a stage: `weight * factor`, zero unless `when` holds, then clipped.
/// The factor is at most one of `tanh_distance`, `tanh_height_deficit`, `joint_fraction`,
/// `stage`; with none the term is the constant `weight`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TermDef {
    pub weight: f64,
    pub when: Option<PredicateDef>,
    pub tanh_distance: Option<TanhDistanceDef>,
    pub tanh_height_deficit: Option<TanhHeightDef>,
    pub joint_fraction: Option<JointFractionDef>,
    pub stage: Option<String>,
    pub clip: Option<[f64; 2]>,
}

/// Which coordinates a distance uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Axes {
    #[default]
    Xyz,
    Xy,
    Z,
}

/// `1 - tanh(gain_per_m * |to - from|)`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TanhDistanceDef {
    pub from: PointDef,
    pub to: PointDef,
    pub gain_per_m: f64,
    #[serde(default)]
    pub axes: Axes,
}

/// `1 - tanh(gain_per_m * max(target_z - z, 0))`, target as in `HeightDef`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TanhHeightDef {
    pub object: String,
    pub height_m: f64,
    pub above: Option<String>,
    pub gain_per_m: f64,
}

/// `|q| / full_scale_rad`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointFractionDef {
    pub joint: String,
    pub full_scale_rad: f64,
}

/// `[observation]`: the `object` vector's components, in order.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObservationDef {
    pub object: Vec<ObsComponentDef>,
    /// The total length, checked against the components when given.
    pub object_size: Option<usize>,
}

/// One block of the `object` observation (world frame unless said otherwise).
#[derive(Debug, Clone, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ObsComponentDef {
    /// Position (3).
    Position(PointDef),
    /// Body orientation, quaternion x, y, z, w (4).
    QuatXyzw(String),
    /// `point - eef_pos` (3): robosuite 1.5's `gripper_to_*`, Stack's and Door's `*_to_eef_pos`.
    PointMinusEef(PointDef),
    /// `eef_pos - point` (3): robosuite 1.4's Lift `gripper_to_cube_pos`.
    EefMinusPoint(PointDef),
    /// `to - from` (3).
    Difference { from: PointDef, to: PointDef },
    /// Body position in the gripper frame (3): PickPlace / NutAssembly `*_to_eef_pos`.
    PositionInEef(String),
    /// Body orientation in the gripper frame, x, y, z, w (4): `*_to_eef_quat`.
    QuatInEefXyzw(String),
    /// A hinge angle (1).
    JointPosition(String),
}
