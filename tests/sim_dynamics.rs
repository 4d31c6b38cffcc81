//! The simulator's joint-space dynamics are our model's: holding torques from ds4d's own RNEA keep
//! the arm still, and a joint torque vector gives the accelerations ds4d's ABA / CRBA predict.

mod common;

use common::*;
use ds4d::model::{Data, Model, algo};
use ds4d::sim::{SimConfig, World};
use nalgebra::{DMatrix, DVector};

#[test]
fn gravity_holding_torques_keep_the_arm_still() {
    let config = lift_config();
    let (model, mut world) = robot_world(&config);
    let mut data = Data::new(&model);
    let tcp_start = tcp_position(&model, &world);
    let mut max_drift_m: f64 = 0.0;
    // 2 s at 2 ms, torques recomputed from the measured q every step (closed loop, no feedback
    // gains: any mismatch between Rapier's dynamics and ours shows up as drift)
    for _ in 0..1000 {
        let q = world.robot_q().to_vec();
        world
            .set_joint_efforts(&gravity_torques(&model, &mut data, &q))
            .unwrap();
        world.step().unwrap();
        max_drift_m = max_drift_m.max((tcp_position(&model, &world) - tcp_start).norm());
    }
    println!("TCP drift over 2 s: max {:.3e} m", max_drift_m);
    assert!(max_drift_m < 1e-3, "drift {max_drift_m} m");
    // the fingers stay open at their upper limit
    assert!((world.robot_q()[7] - 0.04).abs() < 1e-4);
}

/// A posture away from the singular-looking start, and torques that excite every joint.
const TEST_Q: [f64; 9] = [0.3, -0.4, 0.2, -2.0, 0.4, 1.8, -0.5, 0.02, 0.02];
const TEST_TAU: [f64; 9] = [5.0, -8.0, 3.0, 6.0, -1.0, 0.8, 0.3, 1.0, 0.6];

/// Joint accelerations Rapier produces over one step from rest: (qd after one step) / dt.
fn rapier_accelerations(model: &Model, config: &SimConfig, tau: &[f64]) -> Vec<f64> {
    let mut world = World::new(model, config).unwrap();
    world.set_robot_state(&TEST_Q, &[0.0; 9]).unwrap();
    world.set_joint_efforts(tau).unwrap();
    world.step().unwrap();
    world
        .robot_qd()
        .iter()
        .map(|v| v / config.timestep_secs)
        .collect()
}

fn max_error(a: &[f64], b: &[f64]) -> (f64, f64) {
    let error = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    let scale = b.iter().map(|x| x.abs()).fold(0.0, f64::max);
    (error, scale)
}

#[test]
fn joint_torques_give_the_accelerations_of_our_aba() {
    let model = Model::panda_full9();
    // rigid bodies only: no armature, no damping, fingers independent
    let config = SimConfig {
        joint_armature: vec![0.0; 9],
        joint_damping: vec![0.0; 9],
        couple_mimic_joints: false,
        ..lift_config()
    };
    let mut data = Data::new(&model);
    let expected = algo::aba(&model, &mut data, &TEST_Q, &[0.0; 9], &TEST_TAU)
        .as_slice()
        .to_vec();
    let got = rapier_accelerations(&model, &config, &TEST_TAU);
    let (error, scale) = max_error(&got, &expected);
    println!("ABA vs Rapier: max |dqdd| {error:.3e} (max |qdd| {scale:.3e})");
    println!("  ours   {expected:.4?}\n  rapier {got:.4?}");
    assert!(error < 5e-4 * scale, "{error} vs {scale}");
}

#[test]
fn armature_damping_and_finger_coupling_match_our_constrained_dynamics() {
    let model = Model::panda_full9();
    let config = lift_config();
    let armature = config.armature_for(&model);
    let damping = config.damping_for(&model);
    // Rapier splits the step into `solver_iterations` substeps of length h, each implicit in the
    // damping: (M + A + h D) v' = (M + A) v + h (tau - g) + G^T lambda, with the finger coupling
    // G v' = 0, G = e_right - e_left
    let substeps = config.solver_iterations;
    let h = config.timestep_secs / substeps as f64;
    let mut data = Data::new(&model);
    let mut m = algo::crba(&model, &mut data, &TEST_Q).clone();
    for j in 0..9 {
        m[(j, j)] += armature[j];
    }
    let g = algo::compute_generalized_gravity(&model, &mut data, &TEST_Q).clone();
    let mut kkt = DMatrix::zeros(10, 10);
    kkt.view_mut((0, 0), (9, 9)).copy_from(&m);
    for j in 0..9 {
        kkt[(j, j)] += h * damping[j];
    }
    kkt[(9, 8)] = 1.0;
    kkt[(9, 7)] = -1.0;
    kkt[(8, 9)] = 1.0;
    kkt[(7, 9)] = -1.0;
    let kkt = kkt.lu();
    let mut v = DVector::zeros(9);
    for _ in 0..substeps {
        let mut rhs = DVector::zeros(10);
        rhs.rows_mut(0, 9)
            .copy_from(&(&m * &v + (DVector::from_column_slice(&TEST_TAU) - &g) * h));
        v = kkt.solve(&rhs).unwrap().rows(0, 9).into_owned();
    }
    let expected: Vec<f64> = v.iter().map(|x| x / config.timestep_secs).collect();
    let got = rapier_accelerations(&model, &config, &TEST_TAU);
    let (error, scale) = max_error(&got, &expected);
    println!("constrained CRBA vs Rapier: max |dqdd| {error:.3e} (max |qdd| {scale:.3e})");
    println!("  ours   {expected:.4?}\n  rapier {got:.4?}");
    assert!(error < 1e-4 * scale, "{error} vs {scale}");
    assert!((got[7] - got[8]).abs() < 1e-4 * scale);
}
