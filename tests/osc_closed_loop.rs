//! Closed loop: the operational-space controller drives the 7-DoF Panda, integrated by our own
//! ABA at 500 Hz (semi-implicit Euler), to random pose goals near robosuite's start posture.

use ds4d::control::{OperationalSpaceController, OscConfig, PANDA_REST_POSTURE, TaskInertia};
use ds4d::model::algo::aba;
use ds4d::model::{Data, Model};
use ds4d::spatial::{Se3, Vector3, axis_angle_to_matrix, matrix_to_axis_angle};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const DT_S: f64 = 0.002;

thread_local! {
    static PEAK_SPEED: std::cell::Cell<f64> = const { std::cell::Cell::new(0.0) };
}

fn random_unit(rng: &mut StdRng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        if v.norm() > 0.1 && v.norm() <= 1.0 {
            return v.normalize();
        }
    }
}

/// Runs the loop for `duration_s`; returns (position error m, orientation error rad, limit crossed).
fn track(
    controller: &mut OperationalSpaceController,
    model: &Model,
    goal: Se3,
    duration_s: f64,
) -> (f64, f64, bool) {
    let mut data = Data::new(model);
    let mut q = PANDA_REST_POSTURE.to_vec();
    let mut v = vec![0.0; 7];
    controller.set_goal(goal).unwrap();
    let mut crossed = false;
    for _ in 0..(duration_s / DT_S).round() as usize {
        let tau = *controller.compute_torques(&q, &v).unwrap();
        let ddq = aba(model, &mut data, &q, &v, &tau);
        for i in 0..7 {
            v[i] += ddq[i] * DT_S;
            q[i] += v[i] * DT_S;
            let joint = &model.joints[i];
            PEAK_SPEED.with(|p| p.set(p.get().max(v[i].abs() / joint.velocity_limit)));
            if q[i] < joint.lower || q[i] > joint.upper {
                if !crossed {
                    eprintln!(
                        "joint {} at {:.4} outside [{}, {}]",
                        i + 1,
                        q[i],
                        joint.lower,
                        joint.upper
                    );
                }
                crossed = true;
            }
        }
    }
    let reached = controller.ee_pose(&q).unwrap();
    let position_error = (goal.translation - reached.translation).norm();
    let orientation_error =
        matrix_to_axis_angle(&(goal.rotation * reached.rotation.transpose())).norm();
    (position_error, orientation_error, crossed)
}

/// Ten random goals from the rest posture, each tracked for `duration_s` with `task_inertia`:
/// every one ends within the given position and orientation errors, no joint limit crossed.
fn ten_random_goals(
    task_inertia: TaskInertia,
    duration_s: f64,
    max_position_m: f64,
    max_orientation_rad: f64,
) {
    let model = Model::panda_arm7();
    let config = OscConfig {
        task_inertia,
        ..OscConfig::default()
    };
    let mut controller = OperationalSpaceController::new(model.clone(), config).unwrap();
    let start = controller.ee_pose(&PANDA_REST_POSTURE).unwrap();
    let mut rng = StdRng::seed_from_u64(2026);
    let mut worst = (0.0f64, 0.0f64);
    for trial in 0..10 {
        let offset_m = random_unit(&mut rng) * rng.random_range(0.02..0.15);
        let rotation_rad = random_unit(&mut rng) * rng.random_range(0.05..0.5);
        let goal = Se3::new(
            axis_angle_to_matrix(&rotation_rad) * start.rotation,
            start.translation + offset_m,
        );
        let (position_error, orientation_error, crossed) =
            track(&mut controller, &model, goal, duration_s);
        let peak = PEAK_SPEED.with(|p| p.replace(0.0));
        eprintln!("peak joint speed / limit {peak:.2}");
        eprintln!(
            "goal {trial}: offset {:.3} m, rotation {:.3} rad -> error {:.2e} m, {:.2e} rad",
            offset_m.norm(),
            rotation_rad.norm(),
            position_error,
            orientation_error
        );
        assert!(
            position_error < max_position_m,
            "goal {trial}: position error {position_error} m"
        );
        assert!(
            orientation_error < max_orientation_rad,
            "goal {trial}: orientation error {orientation_error} rad"
        );
        assert!(!crossed, "goal {trial}: a joint limit was crossed");
        worst = (worst.0.max(position_error), worst.1.max(orientation_error));
    }
    eprintln!("worst: {:.2e} m, {:.2e} rad", worst.0, worst.1);
}

#[test]
fn full_task_inertia_reaches_ten_random_goals_within_2mm_and_0_01_rad_in_2s() {
    ten_random_goals(TaskInertia::Full, 2.0, 0.002, 0.01);
}

#[test]
fn block_diagonal_task_inertia_reaches_ten_random_goals_within_2mm_and_0_01_rad_in_4s() {
    assert_eq!(
        OscConfig::default().task_inertia,
        TaskInertia::BlockDiagonal
    );
    ten_random_goals(TaskInertia::BlockDiagonal, 4.0, 0.002, 0.01);
}

#[test]
fn delta_actions_move_the_goal_by_robosuite_scaling() {
    let model = Model::panda_arm7();
    let mut controller =
        OperationalSpaceController::new(model.clone(), OscConfig::default()).unwrap();
    let q = PANDA_REST_POSTURE;
    let start = controller.ee_pose(&q).unwrap();
    // full-scale x, half-scale z, a yaw of 0.2 -> 0.05 m, 0.025 m, 0.1 rad; 3.0 clips to 1.0
    let goal = controller
        .set_goal_from_delta_action(&q, &[1.0, 0.0, 0.5, 0.0, 0.0, 0.2])
        .unwrap();
    assert!((goal.translation - start.translation - Vector3::new(0.05, 0.0, 0.025)).norm() < 1e-12);
    let rotation = matrix_to_axis_angle(&(goal.rotation * start.rotation.transpose()));
    assert!((rotation - Vector3::new(0.0, 0.0, 0.1)).norm() < 1e-12);
    let clipped = controller
        .goal_from_delta_action(&q, &[3.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        .unwrap();
    assert!((clipped.translation.x - start.translation.x - 0.05).abs() < 1e-12);
    // the goal is reached in closed loop
    let (position_error, orientation_error, _) = track(&mut controller, &model, goal, 2.0);
    assert!(position_error < 0.002 && orientation_error < 0.01);
}

#[test]
fn bad_inputs_give_errors_not_torques() {
    let mut controller =
        OperationalSpaceController::new(Model::panda_arm7(), OscConfig::default()).unwrap();
    let q = PANDA_REST_POSTURE;
    assert!(controller.compute_torques(&q, &[0.0; 6]).is_err());
    let mut nan_q = q;
    nan_q[3] = f64::NAN;
    assert!(controller.compute_torques(&nan_q, &[0.0; 7]).is_err());
    assert!(
        controller
            .set_goal_from_delta_action(&q, &[f64::INFINITY, 0.0, 0.0, 0.0, 0.0, 0.0])
            .is_err()
    );
    let mut goal = controller.ee_pose(&q).unwrap();
    goal.translation.x = f64::NAN;
    assert!(controller.set_goal(goal).is_err());
    let config = OscConfig {
        ee_frame: "no_such_frame".into(),
        ..OscConfig::default()
    };
    assert!(OperationalSpaceController::new(Model::panda_arm7(), config).is_err());
    // at rest with the goal at the current pose, the torque is exactly gravity compensation
    let tau = *controller.compute_torques(&q, &[0.0; 7]).unwrap();
    let mut data = Data::new(controller.model());
    let g = ds4d::model::algo::compute_generalized_gravity(controller.model(), &mut data, &q);
    for i in 0..7 {
        assert!(
            (tau[i] - g[i]).abs() < 1e-9,
            "joint {i}: {} vs {}",
            tau[i],
            g[i]
        );
    }
}

/// Regression: the null-space projector was once applied transposed ((I - Jbar J) tau0 instead of
/// (I - J^T Jbar^T) tau0), so the posture torque pushed the gripper and the arm whirled at up to
/// 6.9x its joint speed limits. The posture torque must produce no task-space acceleration.
#[test]
fn issue_null_space_projector_posture_torque_does_not_move_the_gripper() {
    use ds4d::model::algo::{self, ReferenceFrame};
    let model = Model::panda_arm7();
    let mut controller =
        OperationalSpaceController::new(model.clone(), OscConfig::default()).unwrap();
    // away from the rest posture, at rest, goal = current pose: only gravity + posture torque remain
    let q = [0.3, 0.1, -0.4, -2.2, 0.2, 2.5, 0.3];
    let goal = controller.ee_pose(&q).unwrap();
    controller.set_goal(goal).unwrap();
    let tau = *controller.compute_torques(&q, &[0.0; 7]).unwrap();
    let mut data = Data::new(&model);
    let g = algo::compute_generalized_gravity(&model, &mut data, &q).clone();
    let posture: Vec<f64> = (0..7).map(|i| tau[i] - g[i]).collect();
    assert!(
        posture.iter().map(|x| x * x).sum::<f64>().sqrt() > 0.1,
        "the posture torque is not trivially zero"
    );
    // ee acceleration from that torque at v = 0: J M^-1 tau_null
    let ddq = algo::aba(&model, &mut data, &q, &[0.0; 7], &tau).clone();
    let frame = model.frame_index(ds4d::model::GRIP_SITE_FRAME).unwrap();
    let jacobian = algo::compute_frame_jacobian(
        &model,
        &mut data,
        &q,
        frame,
        ReferenceFrame::LocalWorldAligned,
    );
    let ee_acceleration = jacobian * ddq;
    assert!(
        ee_acceleration.norm() < 1e-9,
        "posture torque accelerates the gripper: {ee_acceleration}"
    );
}

#[test]
fn goals_are_in_the_world_frame_when_the_base_is_placed() {
    use ds4d::spatial::rpy_to_matrix;
    let model = Model::panda_arm7();
    let mut controller =
        OperationalSpaceController::new(model.clone(), OscConfig::default()).unwrap();
    let base_from_ee = controller.ee_pose(&PANDA_REST_POSTURE).unwrap();
    // robosuite's table tasks put the base at x = -0.56, on a table top at z = 0.8; turn it too
    let world_from_base = Se3::new(
        rpy_to_matrix(0.0, 0.0, 0.3),
        Vector3::new(-0.56, 0.0, 0.912),
    );
    controller.set_world_from_base(world_from_base).unwrap();
    let world_from_ee = controller.ee_pose(&PANDA_REST_POSTURE).unwrap();
    assert!(
        (world_from_ee.translation - (world_from_base * base_from_ee).translation).norm() < 1e-12
    );
    // a world-frame goal 5 cm up is reached, and the delta action's axes are the world's
    let goal = controller
        .set_goal_from_delta_action(&PANDA_REST_POSTURE, &[0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
        .unwrap();
    assert!(
        (goal.translation - world_from_ee.translation - Vector3::new(0.0, 0.0, 0.05)).norm()
            < 1e-12
    );
    let (position_error, orientation_error, crossed) = track(&mut controller, &model, goal, 2.0);
    assert!(
        position_error < 0.002 && orientation_error < 0.01 && !crossed,
        "{position_error} {orientation_error}"
    );
    let state = controller.last_state().unwrap();
    assert!((state.world_from_ee_goal.translation - goal.translation).norm() < 1e-12);
    assert!(state.position_error.norm() < 0.002);
}
