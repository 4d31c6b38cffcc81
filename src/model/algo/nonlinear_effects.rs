//! Nonlinear effects C(q, v) v + g(q): Coriolis, centrifugal and gravity joint forces.

use nalgebra::DVector;

use super::check_len;
use crate::model::{Data, Model};
use crate::spatial::Motion;

/// C(q, v) v + g(q) into `data.nonlinear_effects` (nv): RNEA with a = 0.
pub fn nonlinear_effects<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    v: &[f64],
) -> &'d DVector<f64> {
    check_len(model, "q", q.len());
    check_len(model, "v", v.len());
    data.body_velocity[0] = Motion::ZERO;
    data.body_acceleration[0] = Motion {
        linear: -model.gravity,
        angular: nalgebra::Vector3::zeros(),
    };
    for i in 1..=model.nv {
        let joint = &model.joints[i - 1];
        let parent = model.parents[i];
        let parent_from_body = joint.parent_from_body(q[i - 1]);
        data.parent_from_body[i] = parent_from_body;
        let joint_velocity = joint.motion_subspace() * v[i - 1];
        let velocity =
            parent_from_body.act_inv_motion(&data.body_velocity[parent]) + joint_velocity;
        let acceleration = parent_from_body.act_inv_motion(&data.body_acceleration[parent])
            + velocity.cross_motion(&joint_velocity);
        let inertia = &model.inertias[i];
        let momentum = inertia.mul_motion(&velocity);
        data.body_force[i] = inertia.mul_motion(&acceleration) + velocity.cross_force(&momentum);
        data.body_velocity[i] = velocity;
        data.body_acceleration[i] = acceleration;
    }
    for i in (1..=model.nv).rev() {
        let force = data.body_force[i];
        data.nonlinear_effects[i - 1] = model.joints[i - 1].motion_subspace().dot_force(&force);
        let parent = model.parents[i];
        if parent > 0 {
            let in_parent = data.parent_from_body[i].act_force(&force);
            data.body_force[parent] += in_parent;
        }
    }
    &data.nonlinear_effects
}
