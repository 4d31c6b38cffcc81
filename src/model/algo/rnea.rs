//! Recursive Newton-Euler: inverse dynamics tau = M(q) a + C(q, v) v + g(q).

use nalgebra::DVector;

use super::check_len;
use crate::model::{Data, Model};
use crate::spatial::Motion;

/// Joint forces that produce accelerations `a` at configuration `q` and velocity `v`, into
/// `data.tau` (nv). Also fills body velocities, accelerations and forces.
pub fn rnea<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    v: &[f64],
    a: &[f64],
) -> &'d DVector<f64> {
    check_len(model, "q", q.len());
    check_len(model, "v", v.len());
    check_len(model, "a", a.len());
    // gravity enters as an upward acceleration of the universe
    data.body_velocity[0] = Motion::ZERO;
    data.body_acceleration[0] = Motion {
        linear: -model.gravity,
        angular: nalgebra::Vector3::zeros(),
    };
    // forward pass: twists, accelerations and the net force each body needs
    for i in 1..=model.nv {
        let joint = &model.joints[i - 1];
        let parent = model.parents[i];
        let parent_from_body = joint.parent_from_body(q[i - 1]);
        data.parent_from_body[i] = parent_from_body;
        let s = joint.motion_subspace();
        let joint_velocity = s * v[i - 1];
        let velocity =
            parent_from_body.act_inv_motion(&data.body_velocity[parent]) + joint_velocity;
        let acceleration = parent_from_body.act_inv_motion(&data.body_acceleration[parent])
            + s * a[i - 1]
            + velocity.cross_motion(&joint_velocity);
        let inertia = &model.inertias[i];
        let momentum = inertia.mul_motion(&velocity);
        data.body_force[i] = inertia.mul_motion(&acceleration) + velocity.cross_force(&momentum);
        data.body_velocity[i] = velocity;
        data.body_acceleration[i] = acceleration;
    }
    // backward pass: project onto each joint, hand the rest to the parent
    for i in (1..=model.nv).rev() {
        let force = data.body_force[i];
        data.tau[i - 1] = model.joints[i - 1].motion_subspace().dot_force(&force);
        let parent = model.parents[i];
        if parent > 0 {
            let in_parent = data.parent_from_body[i].act_force(&force);
            data.body_force[parent] += in_parent;
        }
    }
    &data.tau
}
