//! Articulated-body algorithm: forward dynamics ddq = M(q)^-1 (tau - C(q, v) v - g(q)) in O(n).

use nalgebra::{DVector, Matrix3, Matrix6, Vector6};

use super::check_len;
use crate::model::{Data, Model};
use crate::spatial::{Force, Motion, Se3, skew};

/// `parent_from_body` applied to an articulated inertia: `X* IA X^-1`, computed blockwise
/// (rotate the three 3x3 blocks, then shift the moment reference point).
#[inline]
fn transform_articulated_inertia(parent_from_body: &Se3, ia: &Matrix6<f64>) -> Matrix6<f64> {
    let r = &parent_from_body.rotation;
    let rt = r.transpose();
    let a: Matrix3<f64> = r * ia.fixed_view::<3, 3>(0, 0) * rt;
    let b: Matrix3<f64> = r * ia.fixed_view::<3, 3>(0, 3) * rt;
    let c: Matrix3<f64> = r * ia.fixed_view::<3, 3>(3, 3) * rt;
    let p = skew(&parent_from_body.translation);
    let pa = p * a;
    let pb = p * b;
    // [[A, B], [B^T, C]] -> T [[A, B], [B^T, C]] T^T with T = [[I, 0], [P, I]], P^T = -P
    let b_new = b + pa.transpose();
    let c_new = c + pb + pb.transpose() - pa * p;
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&a);
    out.fixed_view_mut::<3, 3>(0, 3).copy_from(&b_new);
    out.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&b_new.transpose());
    out.fixed_view_mut::<3, 3>(3, 3).copy_from(&c_new);
    out
}

#[inline]
fn mat6_mul_motion(m: &Matrix6<f64>, v: &Motion) -> Force {
    Force::from_vector(&(m * v.to_vector()))
}

/// Joint accelerations for joint forces `tau` at (q, v), into `data.ddq` (nv).
/// Every body on a DoF's subtree needs positive inertia along that DoF.
pub fn aba<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    v: &[f64],
    tau: &[f64],
) -> &'d DVector<f64> {
    check_len(model, "q", q.len());
    check_len(model, "v", v.len());
    check_len(model, "tau", tau.len());
    let nv = model.nv;
    // pass 1, root to leaves: twists, velocity-product accelerations, rigid-body inertias
    data.body_velocity[0] = Motion::ZERO;
    for i in 1..=nv {
        let joint = &model.joints[i - 1];
        let parent_from_body = joint.parent_from_body(q[i - 1]);
        data.parent_from_body[i] = parent_from_body;
        let joint_velocity = joint.motion_subspace() * v[i - 1];
        let velocity =
            parent_from_body.act_inv_motion(&data.body_velocity[model.parents[i]]) + joint_velocity;
        data.body_velocity[i] = velocity;
        data.bias_acceleration[i] = velocity.cross_motion(&joint_velocity);
        let inertia = &model.inertias[i];
        data.articulated_inertia[i] = inertia.to_matrix();
        data.articulated_bias_force[i] = velocity.cross_force(&inertia.mul_motion(&velocity));
    }
    // pass 2, leaves to root: articulated inertias and bias forces
    for i in (1..=nv).rev() {
        let s = model.joints[i - 1].motion_subspace().to_vector();
        let ia = data.articulated_inertia[i];
        let u: Vector6<f64> = ia * s;
        let d_inv = 1.0 / s.dot(&u);
        let u_scalar = tau[i - 1] - s.dot(&data.articulated_bias_force[i].to_vector());
        data.aba_u[i] = u;
        data.aba_d_inv[i] = d_inv;
        data.aba_u_scalar[i] = u_scalar;
        let parent = model.parents[i];
        if parent > 0 {
            let ia_projected = ia - u * u.transpose() * d_inv;
            let pa = data.articulated_bias_force[i]
                + mat6_mul_motion(&ia_projected, &data.bias_acceleration[i])
                + Force::from_vector(&(u * (u_scalar * d_inv)));
            let parent_from_body = data.parent_from_body[i];
            let ia_in_parent = transform_articulated_inertia(&parent_from_body, &ia_projected);
            data.articulated_inertia[parent] += ia_in_parent;
            let pa_in_parent = parent_from_body.act_force(&pa);
            data.articulated_bias_force[parent] += pa_in_parent;
        }
    }
    // pass 3, root to leaves: accelerations (gravity as an upward base acceleration)
    data.body_acceleration[0] = Motion {
        linear: -model.gravity,
        angular: nalgebra::Vector3::zeros(),
    };
    for i in 1..=nv {
        let s = model.joints[i - 1].motion_subspace();
        let acceleration = data.parent_from_body[i]
            .act_inv_motion(&data.body_acceleration[model.parents[i]])
            + data.bias_acceleration[i];
        let qdd = (data.aba_u_scalar[i] - data.aba_u[i].dot(&acceleration.to_vector()))
            * data.aba_d_inv[i];
        data.ddq[i - 1] = qdd;
        data.body_acceleration[i] = acceleration + s * qdd;
    }
    &data.ddq
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::{Inertia, rpy_to_matrix};
    use nalgebra::Vector3;

    #[test]
    fn blockwise_transform_matches_full_congruence() {
        let x = Se3::new(rpy_to_matrix(0.3, -1.1, 0.7), Vector3::new(0.2, -0.1, 0.4));
        let r = rpy_to_matrix(0.5, 0.2, -0.4);
        let inertia = Inertia::new(
            2.0,
            Vector3::new(0.1, 0.05, -0.2),
            r * Matrix3::from_diagonal(&Vector3::new(0.1, 0.2, 0.3)) * r.transpose(),
        );
        // an articulated inertia is any symmetric PSD 6x6; perturb a rigid one
        let mut ia = inertia.to_matrix();
        ia[(0, 4)] += 0.3;
        ia[(4, 0)] += 0.3;
        ia[(2, 2)] += 0.5;
        let expected = inertia_congruence(&x, &ia);
        assert!((transform_articulated_inertia(&x, &ia) - expected).norm() < 1e-13);
    }

    fn inertia_congruence(parent_from_body: &Se3, ia: &Matrix6<f64>) -> Matrix6<f64> {
        // X* = force transform (parent_from_body), X^-1 = its transpose for motions
        let mut force_x = Matrix6::zeros();
        for k in 0..6 {
            let mut e = Vector6::zeros();
            e[k] = 1.0;
            force_x.set_column(
                k,
                &parent_from_body
                    .act_force(&Force::from_vector(&e))
                    .to_vector(),
            );
        }
        force_x * ia * force_x.transpose()
    }
}
