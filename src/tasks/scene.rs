//! `TaskScene`: what the task code needs to know about the simulated world, by id.
//!
//! The simulator resolves the names of `TaskSpec::bodies` and `TaskSpec::joints` to its own
//! handles once, when it builds the world (a `Vec` indexed by `BodyId.0` / `JointId.0`); every
//! query after that is an index and a pose read, cheap enough to run each control step.

use crate::spatial::Se3;

use super::spec::{BodyId, JointId};

/// The simulated world as the success check, the reward and the `object` observation see it.
///
/// Only movable bodies (objects and their links, `BodyKind::is_movable`) are asked for their
/// pose: the table and fixtures do not move, and their poses come from the task file.
pub trait TaskScene {
    /// `world_from_body` of an object's root body or of a link (MuJoCo's `body_xpos` /
    /// `body_xquat`).
    fn world_from_body(&self, body: BodyId) -> Se3;

    /// `world_from_gripper`: translation = the gripper site between the fingertips
    /// (robosuite's `eef_pos`); rotation = the frame robosuite reports as `eef_quat`.
    fn world_from_gripper(&self) -> Se3;

    /// Whether any collision shape of `a` touches any collision shape of `b` (either may be
    /// the table, a fixture, an object or a link).
    fn in_contact(&self, a: BodyId, b: BodyId) -> bool;

    /// robosuite's `_check_grasp`: both finger pads touch the body.
    fn is_grasped(&self, body: BodyId) -> bool;

    /// A hinge's angle, radians (MuJoCo's `qpos` of that joint).
    fn joint_position_rad(&self, joint: JointId) -> f64;
}
