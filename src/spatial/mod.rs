//! Spatial algebra (Featherstone, in Pinocchio's conventions): rigid transforms, motion and force
//! 6-vectors, and rigid-body inertias, all in f64 with fixed-size nalgebra types.
//!
//! Conventions:
//! - `a_from_b: Se3` maps coordinates in frame b to frame a, so products read right to left:
//!   `world_from_ee = world_from_base * base_from_ee`.
//! - Motion and force 6-vectors are stored linear part first, then angular (Pinocchio's order).
//! - SI units throughout: metres, radians, kilograms, newtons.

mod inertia;
mod motion;
mod rotation;
mod se3;

pub use inertia::{Inertia, MassMoments};
pub use motion::{Force, Motion};
pub use rotation::{
    axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_quaternion_wxyz, orientation_error,
    quaternion_wxyz_to_matrix, rotation_about_axis, rpy_to_matrix, skew,
};
pub use se3::Se3;

pub use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};
