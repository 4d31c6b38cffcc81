//! The two Panda fingers are coupled like the real gripper's rack: whatever drives them, they
//! stay symmetric about the hand.

mod common;

use common::*;
use ds4d::model::Data;

/// Drives only the first finger toward `target_m` (PD at the gripper controller's 2000 N/m, force
/// clamped to 20 N, against the joints' own damping) while the arm swings
/// joints 1 and 7; returns the largest |q_left - q_right| seen and the last finger positions.
fn drive_one_finger(targets_m: &[(usize, f64)], steps: usize) -> (f64, f64, [f64; 2]) {
    let config = lift_config();
    let (model, mut world) = robot_world(&config);
    let mut data = Data::new(&model);
    let mut max_asymmetry_m: f64 = 0.0;
    let mut max_speed_mps: f64 = 0.0;
    let mut moving_q = START_Q;
    for k in 0..steps {
        let t = k as f64 * config.timestep_secs;
        moving_q[0] = 0.5 * (2.0 * t).sin();
        moving_q[6] = START_Q[6] + 0.8 * (3.0 * t).sin();
        let target = targets_m
            .iter()
            .rev()
            .find(|(from, _)| k >= *from)
            .map(|(_, x)| *x)
            .unwrap_or(0.04);
        let q = world.robot_q().to_vec();
        let qd = world.robot_qd().to_vec();
        let mut tau = hold_efforts(&model, &mut data, &q, &qd, &moving_q, 0.0);
        tau[7] = (2000.0 * (target - q[7]) - 20.0 * qd[7]).clamp(-20.0, 20.0);
        tau[8] = 0.0;
        world.set_joint_efforts(&tau).unwrap();
        world.step().unwrap();
        let (left, right) = (world.robot_q()[7], world.robot_q()[8]);
        max_asymmetry_m = max_asymmetry_m.max((left - right).abs());
        max_speed_mps = max_speed_mps.max(world.robot_qd()[7].abs());
    }
    let q = world.robot_q();
    (max_asymmetry_m, max_speed_mps, [q[7], q[8]])
}

#[test]
fn coupled_fingers_stay_symmetric_when_only_one_is_driven() {
    // within the finger range: close to 5 mm, open to 35 mm, then 20 mm
    let (asymmetry, speed, last) =
        drive_one_finger(&[(0, 0.005), (500, 0.035), (1000, 0.02)], 1500);
    println!(
        "inside the range: max |q_left - q_right| = {asymmetry:.3e} m at up to {speed:.2} m/s; \
         last {last:.5?}"
    );
    assert!(asymmetry < 1e-5, "{asymmetry}");
    assert!((last[0] - 0.02).abs() < 1e-3 && (last[1] - 0.02).abs() < 1e-3);
}

#[test]
fn coupled_fingers_resymmetrize_after_hitting_their_limits() {
    // slam shut against the lower limit, then open against the upper one
    let (asymmetry, speed, last) = drive_one_finger(&[(0, -0.05), (500, 0.09)], 1000);
    println!(
        "against the limits: max |q_left - q_right| = {asymmetry:.3e} m at up to {speed:.2} m/s; \
         last {last:.5?}"
    );
    // an impact at a limit opens a small gap for a step or two (0.06 mm at 1.3 m/s here)
    assert!(asymmetry < 2e-4, "{asymmetry}");
    assert!(
        (last[0] - last[1]).abs() < 1e-6 && last[0] > 0.0399,
        "{last:?}"
    );
}
