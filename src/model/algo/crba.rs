//! Composite rigid-body algorithm: the joint-space inertia matrix M(q).

use nalgebra::DMatrix;

use super::check_len;
use crate::model::{Data, Model};

/// M(q) into `data.mass_matrix` (nv x nv, both triangles filled).
pub fn crba<'d>(model: &Model, data: &'d mut Data, q: &[f64]) -> &'d DMatrix<f64> {
    check_len(model, "q", q.len());
    for i in 1..=model.nv {
        data.parent_from_body[i] = model.joints[i - 1].parent_from_body(q[i - 1]);
        data.composite_inertia[i] = model.mass_moments[i];
    }
    // leaves to root: each subtree's composite inertia, and its force per unit joint acceleration
    for i in (1..=model.nv).rev() {
        let joint = &model.joints[i - 1];
        let s = joint.motion_subspace();
        let mut force = data.composite_inertia[i].mul_motion(&s);
        data.mass_matrix[(i - 1, i - 1)] = s.dot_force(&force);
        // the same force seen by every ancestor joint gives the off-diagonal entries
        let mut body = i;
        while model.parents[body] > 0 {
            force = data.parent_from_body[body].act_force(&force);
            body = model.parents[body];
            let entry = model.joints[body - 1].motion_subspace().dot_force(&force);
            data.mass_matrix[(i - 1, body - 1)] = entry;
            data.mass_matrix[(body - 1, i - 1)] = entry;
        }
        let parent = model.parents[i];
        if parent > 0 {
            let in_parent = data.composite_inertia[i].transformed(&data.parent_from_body[i]);
            data.composite_inertia[parent] += in_parent;
        }
    }
    &data.mass_matrix
}
