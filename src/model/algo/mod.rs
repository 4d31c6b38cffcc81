//! Rigid-body algorithms, one file each, with Pinocchio's signatures: `algo(model, data, q, ...)`
//! reads the constant `Model`, writes its results into named `Data` fields and returns them.
//! None of them allocates.

pub mod aba;
pub mod cholesky;
pub mod crba;
pub mod gravity;
pub mod jacobian;
pub mod kinematics;
pub mod nonlinear_effects;
pub mod rnea;

pub use aba::aba;
pub use crba::crba;
pub use gravity::compute_generalized_gravity;
pub use jacobian::{ReferenceFrame, compute_frame_jacobian, frame_jacobian};
pub use kinematics::{forward_kinematics, frames_forward_kinematics, update_frame_placements};
pub use nonlinear_effects::nonlinear_effects;
pub use rnea::rnea;

use super::Model;

/// Panics with a clear message when a vector does not have one entry per DoF: a programming
/// error in the caller, never reachable from user input (callers validate sizes at the boundary).
#[inline]
pub(crate) fn check_len(model: &Model, what: &str, len: usize) {
    assert!(
        len == model.nv,
        "{what} has {len} entries, model '{}' has nv = {}",
        model.name,
        model.nv
    );
}
