//! Generalized gravity g(q): the joint forces that hold the robot still against gravity.

use nalgebra::DVector;

use super::check_len;
use crate::model::{Data, Model};
use crate::spatial::Motion;

/// g(q) into `data.gravity_torque` (nv): RNEA with v = a = 0, without the velocity terms.
pub fn compute_generalized_gravity<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
) -> &'d DVector<f64> {
    check_len(model, "q", q.len());
    data.body_acceleration[0] = Motion {
        linear: -model.gravity,
        angular: nalgebra::Vector3::zeros(),
    };
    for i in 1..=model.nv {
        let parent_from_body = model.joints[i - 1].parent_from_body(q[i - 1]);
        data.parent_from_body[i] = parent_from_body;
        let acceleration =
            parent_from_body.act_inv_motion(&data.body_acceleration[model.parents[i]]);
        data.body_acceleration[i] = acceleration;
        data.body_force[i] = model.inertias[i].mul_motion(&acceleration);
    }
    for i in (1..=model.nv).rev() {
        let force = data.body_force[i];
        data.gravity_torque[i - 1] = model.joints[i - 1].motion_subspace().dot_force(&force);
        let parent = model.parents[i];
        if parent > 0 {
            let in_parent = data.parent_from_body[i].act_force(&force);
            data.body_force[parent] += in_parent;
        }
    }
    &data.gravity_torque
}
