//! Checks that need no reference values: the algorithms agree with each other and with finite
//! differences, on random states of both Panda models.

use ds4d::model::algo::{self, ReferenceFrame};
use ds4d::model::{Data, Model};
use ds4d::spatial::matrix_to_axis_angle;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

fn random_state(model: &Model, rng: &mut StdRng) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let q = model
        .joints
        .iter()
        .map(|j| rng.random_range(j.lower..=j.upper))
        .collect();
    let v = (0..model.nv).map(|_| rng.random_range(-2.0..2.0)).collect();
    let a = (0..model.nv).map(|_| rng.random_range(-5.0..5.0)).collect();
    (q, v, a)
}

fn models() -> [Model; 2] {
    [Model::panda_arm7(), Model::panda_full9()]
}

#[test]
fn crba_columns_equal_rnea_differences() {
    let mut rng = StdRng::seed_from_u64(1);
    for model in models() {
        let mut data = Data::new(&model);
        for _ in 0..20 {
            let (q, v, _) = random_state(&model, &mut rng);
            let mass = algo::crba(&model, &mut data, &q).clone();
            let bias = algo::rnea(&model, &mut data, &q, &v, &vec![0.0; model.nv]).clone();
            for k in 0..model.nv {
                let mut e = vec![0.0; model.nv];
                e[k] = 1.0;
                let column = algo::rnea(&model, &mut data, &q, &v, &e) - &bias;
                assert!(
                    (column - mass.column(k)).amax() < 1e-12,
                    "{}: column {k}",
                    model.name
                );
            }
            assert!((&mass - mass.transpose()).amax() < 1e-15);
        }
    }
}

#[test]
fn aba_inverts_rnea_and_nle_splits_into_gravity_and_velocity_terms() {
    let mut rng = StdRng::seed_from_u64(2);
    for model in models() {
        let mut data = Data::new(&model);
        for _ in 0..50 {
            let (q, v, a) = random_state(&model, &mut rng);
            let tau = algo::rnea(&model, &mut data, &q, &v, &a).clone();
            let ddq = algo::aba(&model, &mut data, &q, &v, tau.as_slice());
            let error = ddq
                .iter()
                .zip(&a)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            assert!(error < 1e-9, "{}: ABA(RNEA(a)) - a = {error}", model.name);
            let nle = algo::nonlinear_effects(&model, &mut data, &q, &v).clone();
            let rnea_no_accel = algo::rnea(&model, &mut data, &q, &v, &vec![0.0; model.nv]).clone();
            assert!((&nle - rnea_no_accel).amax() < 1e-12);
            let gravity = algo::compute_generalized_gravity(&model, &mut data, &q).clone();
            let rnea_static = algo::rnea(
                &model,
                &mut data,
                &q,
                &vec![0.0; model.nv],
                &vec![0.0; model.nv],
            )
            .clone();
            assert!((gravity - rnea_static).amax() < 1e-12);
        }
    }
}

#[test]
fn frame_jacobian_matches_finite_difference_kinematics() {
    let mut rng = StdRng::seed_from_u64(3);
    let step = 1e-6;
    for model in models() {
        let mut data = Data::new(&model);
        for frame_name in ["panda_hand_tcp", "panda_link5", "panda_leftfinger"] {
            let frame = model.frame_index(frame_name).unwrap();
            for _ in 0..10 {
                let (q, _, _) = random_state(&model, &mut rng);
                let world = algo::compute_frame_jacobian(
                    &model,
                    &mut data,
                    &q,
                    frame,
                    ReferenceFrame::LocalWorldAligned,
                )
                .clone();
                let local = algo::compute_frame_jacobian(
                    &model,
                    &mut data,
                    &q,
                    frame,
                    ReferenceFrame::Local,
                )
                .clone();
                algo::frames_forward_kinematics(&model, &mut data, &q);
                let base = data.world_from_frame[frame];
                for k in 0..model.nv {
                    let mut q_plus = q.clone();
                    q_plus[k] += step;
                    algo::frames_forward_kinematics(&model, &mut data, &q_plus);
                    let moved = data.world_from_frame[frame];
                    let linear = (moved.translation - base.translation) / step;
                    let angular =
                        matrix_to_axis_angle(&(moved.rotation * base.rotation.transpose())) / step;
                    for r in 0..3 {
                        assert!(
                            (world[(r, k)] - linear[r]).abs() < 1e-5,
                            "{frame_name} lin {r},{k}"
                        );
                        assert!(
                            (world[(r + 3, k)] - angular[r]).abs() < 1e-5,
                            "{frame_name} ang {r},{k}"
                        );
                    }
                    // local = rotation^T * world-aligned
                    let rt = base.rotation.transpose();
                    let lin_local = rt * world.fixed_view::<3, 1>(0, k);
                    let ang_local = rt * world.fixed_view::<3, 1>(3, k);
                    for r in 0..3 {
                        assert!((local[(r, k)] - lin_local[r]).abs() < 1e-12);
                        assert!((local[(r + 3, k)] - ang_local[r]).abs() < 1e-12);
                    }
                }
            }
        }
    }
}

#[test]
fn mass_matrix_is_positive_definite_and_kinetic_energy_matches_momentum() {
    let mut rng = StdRng::seed_from_u64(4);
    let model = Model::panda_full9();
    let mut data = Data::new(&model);
    for _ in 0..20 {
        let (q, v, _) = random_state(&model, &mut rng);
        let mass = algo::crba(&model, &mut data, &q).clone();
        let vv = nalgebra::DVector::from_column_slice(&v);
        let energy_joint = 0.5 * vv.dot(&(&mass * &vv));
        // sum over bodies of 1/2 v_i . (I_i v_i), with the twists from RNEA's forward pass
        algo::rnea(&model, &mut data, &q, &v, &vec![0.0; model.nv]);
        let energy_bodies: f64 = (1..=model.nv)
            .map(|i| {
                0.5 * data.body_velocity[i]
                    .dot_force(&model.inertias[i].mul_motion(&data.body_velocity[i]))
            })
            .sum();
        assert!((energy_joint - energy_bodies).abs() < 1e-12 * energy_joint.max(1.0));
        assert!(
            algo::cholesky::factor_lower_into(
                &mass,
                &mut data.mass_matrix_cholesky.clone(),
                model.nv
            )
            .is_ok()
        );
    }
}
