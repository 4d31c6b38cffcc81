//! `Data`: every buffer the algorithms read and write, allocated once by `Data::new`, so the
//! algorithms themselves never touch the heap.

use nalgebra::{DMatrix, DVector, Matrix6, Vector6};

use super::Model;
use crate::spatial::{Force, MassMoments, Motion, Se3};

/// Scratch and results for one `Model`. Each field says which algorithm fills it and its shape
/// (`nb` = nv + 1 bodies, universe included).
#[derive(Clone, Debug)]
pub struct Data {
    /// nb: placement of body i in its parent body (every algorithm that takes q).
    pub parent_from_body: Vec<Se3>,
    /// nb: placement of body i in the world (`forward_kinematics`, `compute_frame_jacobian`).
    pub world_from_body: Vec<Se3>,
    /// nframes: placement of every frame in the world (`update_frame_placements`,
    /// `frames_forward_kinematics`; `compute_frame_jacobian` fills the requested frame's entry).
    pub world_from_frame: Vec<Se3>,
    /// nb: body twist in the body frame (`forward_kinematics` with v, `rnea`, `aba`).
    pub body_velocity: Vec<Motion>,
    /// nb: body spatial acceleration in the body frame, gravity included as a base acceleration
    /// (`rnea`, `aba`).
    pub body_acceleration: Vec<Motion>,
    /// nb: force the parent transmits to body i across joint i, in the body frame (`rnea`).
    pub body_force: Vec<Force>,
    /// nv: joint forces from `rnea`.
    pub tau: DVector<f64>,
    /// nv: generalized gravity g(q) (`compute_generalized_gravity`).
    pub gravity_torque: DVector<f64>,
    /// nv: C(q, v) v + g(q) (`nonlinear_effects`).
    pub nonlinear_effects: DVector<f64>,
    /// nv x nv: joint-space inertia M(q), both triangles (`crba`).
    pub mass_matrix: DMatrix<f64>,
    /// nv x nv: lower Cholesky factor L of M, L L^T = M (`cholesky::decompose`).
    pub mass_matrix_cholesky: DMatrix<f64>,
    /// nv: joint accelerations from `aba`.
    pub ddq: DVector<f64>,
    /// 6 x nv: frame Jacobian, linear rows then angular (`compute_frame_jacobian`).
    pub jacobian: DMatrix<f64>,
    /// nb: composite rigid-body inertia of the subtree at body i, body frame (`crba`).
    pub composite_inertia: Vec<MassMoments>,
    /// nb: articulated-body inertia, body frame (`aba`).
    pub articulated_inertia: Vec<Matrix6<f64>>,
    /// nb: articulated bias force, body frame (`aba`).
    pub articulated_bias_force: Vec<Force>,
    /// nb: velocity-product acceleration v x (S qdot) (`aba`).
    pub bias_acceleration: Vec<Motion>,
    /// nb: U = IA S (`aba`).
    pub aba_u: Vec<Vector6<f64>>,
    /// nb: 1 / (S^T IA S) (`aba`).
    pub aba_d_inv: Vec<f64>,
    /// nb: tau - S^T pA (`aba`).
    pub aba_u_scalar: Vec<f64>,
}

impl Data {
    pub fn new(model: &Model) -> Data {
        let nb = model.nv + 1;
        let nv = model.nv;
        Data {
            parent_from_body: vec![Se3::identity(); nb],
            world_from_body: vec![Se3::identity(); nb],
            world_from_frame: vec![Se3::identity(); model.frames.len()],
            body_velocity: vec![Motion::ZERO; nb],
            body_acceleration: vec![Motion::ZERO; nb],
            body_force: vec![Force::ZERO; nb],
            tau: DVector::zeros(nv),
            gravity_torque: DVector::zeros(nv),
            nonlinear_effects: DVector::zeros(nv),
            mass_matrix: DMatrix::zeros(nv, nv),
            mass_matrix_cholesky: DMatrix::zeros(nv, nv),
            ddq: DVector::zeros(nv),
            jacobian: DMatrix::zeros(6, nv),
            composite_inertia: vec![MassMoments::zero(); nb],
            articulated_inertia: vec![Matrix6::zeros(); nb],
            articulated_bias_force: vec![Force::ZERO; nb],
            bias_acceleration: vec![Motion::ZERO; nb],
            aba_u: vec![Vector6::zeros(); nb],
            aba_d_inv: vec![0.0; nb],
            aba_u_scalar: vec![0.0; nb],
        }
    }
}
