//! The env's robot against robosuite 1.5.2's compiled Panda (values read with `mujoco` from
//! `robosuite.make("Lift", robots="Panda")`: `m.site_pos`, `m.geom_friction`, `m.dof_armature`,
//! `m.dof_damping`, `m.dof_frictionloss`, the gripper's `init_qpos`, the OSC's
//! `initial_joint`): one test per setting, each in closed loop where the setting acts.

use ds4d::env::{
    Action, Env, EnvConfig, GripperAction, ROBOSUITE_ARM_ARMATURE, ROBOSUITE_ARM_DAMPING,
    ROBOSUITE_ARM_FRICTION_LOSS_NM, ROBOSUITE_GRIPPER_SPEED_PER_SUBSTEP, START_FINGER_Q_M,
};
use ds4d::model::algo::frames_forward_kinematics;
use ds4d::model::{Data, GRIP_SITE_FRAME, Model};
use ds4d::policy::{Plan, ScriptedExpert};
use ds4d::record::ObsValue;
use ds4d::tasks::load_builtin;
use nalgebra::Vector3;

fn lift(seed: u64) -> Env {
    Env::new(load_builtin("lift").unwrap(), EnvConfig::default(), seed).unwrap()
}

fn obs_vector(env: &Env, key: &str) -> Vec<f64> {
    match env.observations().to_map().remove(key) {
        Some(ObsValue::LowDim(v)) => v,
        other => panic!("{key}: {other:?}"),
    }
}

#[test]
fn the_observed_and_controlled_gripper_point_is_robosuites_grip_site() {
    // robosuite: gripper0_right_grip_site at (0, 0, 0.2035) in robot0_link7
    let mut env = lift(3);
    // move a little so the test does not only look at the start posture
    for _ in 0..10 {
        env.step(&Action::Delta([0.3, -0.2, 0.1, 0.0, 0.0, 0.2, -1.0]))
            .unwrap();
    }
    let model = Model::panda_full9();
    let mut data = Data::new(&model);
    frames_forward_kinematics(&model, &mut data, env.world().robot_q());
    let link7 = model.frame_index("panda_link7").unwrap();
    let world_from_link7 = env.spec().robot.world_from_base * data.world_from_frame[link7];
    let eef = obs_vector(&env, "robot0_eef_pos");
    let expected = world_from_link7.transform_point(&nalgebra::Vector3::new(0.0, 0.0, 0.2035));
    let err = (nalgebra::Vector3::new(eef[0], eef[1], eef[2]) - expected).norm();
    assert!(err < 1e-9, "robot0_eef_pos is {err} m from the grip site");
    // the env's gripper frame (the OSC's controlled point, the reward's, the cue's) is the same
    assert!((env.world_from_gripper().translation - expected).norm() < 1e-9);
    let grip = &model.frames[model.frame_index(GRIP_SITE_FRAME).unwrap()];
    let tcp = &model.frames[model.frame_index("panda_hand_tcp").unwrap()];
    let offset_m = (grip.body_from_frame.translation - tcp.body_from_frame.translation).norm();
    assert!(
        (offset_m - 0.0069).abs() < 1e-12,
        "6.9 mm inside the URDF TCP"
    );
}

#[test]
fn the_finger_pads_have_robosuites_friction_and_the_rest_of_the_robot_its_own() {
    // robosuite: finger1/2_pad_collision friction 2.0; finger1/2_collision 1.0
    let env = lift(0);
    let model = Model::panda_full9();
    for finger in ["panda_leftfinger", "panda_rightfinger"] {
        let body = model.body_names.iter().position(|n| n == finger).unwrap();
        let frictions = env.world().robot_body_frictions(body);
        assert_eq!(frictions.len(), 4, "{finger}: the URDF's four boxes");
        let pads = frictions
            .iter()
            .filter(|&&f| (f - 2.0).abs() < 1e-6)
            .count();
        let rest = frictions
            .iter()
            .filter(|&&f| (f - 1.0).abs() < 1e-6)
            .count();
        assert_eq!((pads, rest), (1, 3), "{finger}: {frictions:?}");
        // the pad is the "rubber tip", listed last in the URDF
        assert!((frictions[3] - 2.0).abs() < 1e-6, "{finger}: {frictions:?}");
    }
    let hand = model
        .body_names
        .iter()
        .position(|n| n == "panda_link7")
        .unwrap();
    assert!(
        env.world()
            .robot_body_frictions(hand)
            .iter()
            .all(|f| (f - 1.0).abs() < 1e-6)
    );
}

#[test]
fn the_fingers_start_at_robosuites_opening_and_hold_it_until_the_first_action() {
    // robosuite: PandaGripper.init_qpos = [0.020833, -0.020833] (a 41.7 mm opening)
    assert_eq!(START_FINGER_Q_M, 0.020833);
    let mut env = lift(5);
    let qpos = obs_vector(&env, "robot0_gripper_qpos");
    assert!((qpos[0] - 0.020833).abs() < 1e-9 && (qpos[1] + 0.020833).abs() < 1e-9);
    assert!((env.gripper_target_width_m() - 0.041666).abs() < 1e-9);
    // the first action opens them fully; they get there
    for _ in 0..10 {
        env.step(&Action::Delta([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]))
            .unwrap();
    }
    let qpos = obs_vector(&env, "robot0_gripper_qpos");
    assert!(qpos[0] > 0.0395, "open after 0.5 s: {qpos:?}");
}

#[test]
fn the_arm_joints_have_robosuites_armature_damping_and_dry_friction() {
    let config = EnvConfig::default();
    let model = Model::panda_full9();
    let armature = config.sim.armature_for(&model);
    let damping = config.sim.damping_for(&model);
    let friction = config.sim.friction_loss_for(&model);
    // robosuite's compiled dof_armature: 5.0, 2.5, 1.667, 1.25, 1.0, 0.833, 0.714
    let measured = [
        5.0,
        2.5,
        1.6666666666666667,
        1.25,
        1.0,
        0.8333333333333334,
        0.7142857142857143,
    ];
    for k in 0..7 {
        assert!((armature[k] - measured[k]).abs() < 1e-12, "armature[{k}]");
        assert_eq!(armature[k], ROBOSUITE_ARM_ARMATURE[k]);
        assert_eq!(damping[k], ROBOSUITE_ARM_DAMPING[k]);
        assert_eq!(friction[k], ROBOSUITE_ARM_FRICTION_LOSS_NM);
    }
    assert_eq!(&damping[..7], &[0.1, 0.1, 0.1, 0.1, 0.1, 0.01, 0.01]);
    assert_eq!(ROBOSUITE_ARM_FRICTION_LOSS_NM, 0.1);
    // the OSC's mass matrix carries the same armature (robosuite's OSC reads MuJoCo's qM)
    assert_eq!(config.osc.joint_armature, armature[..7].to_vec());
    // the Franka torque limits stay the URDF's (robosuite's 80 N m on joint 5 is its own)
    assert_eq!(
        Model::panda_arm7().effort_limits(),
        vec![87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
    );
    // and the arm still holds a pose in closed loop with them: 2 s of zero deltas
    let mut env = lift(11);
    let start = env.world_from_gripper().translation;
    for _ in 0..40 {
        env.step(&Action::Delta([0.0; 7])).unwrap();
    }
    let drift_m = (env.world_from_gripper().translation - start).norm();
    assert!(drift_m < 0.002, "held pose drifted {drift_m} m");
}

#[test]
fn the_null_space_pulls_toward_the_episodes_own_noisy_start_posture() {
    // robosuite's OSC: the posture target is `initial_joint`, the joints it found at reset
    // (robosuite's start noise included), not the noise-free rest posture. Holding the pose,
    // the joints then stay where the episode started.
    for seed in [1_u64, 2, 3] {
        let mut env = lift(seed);
        let q_start: Vec<f64> = env.world().robot_q()[..7].to_vec();
        let noise = q_start
            .iter()
            .zip(ds4d::control::PANDA_REST_POSTURE)
            .map(|(q, r)| (q - r).abs())
            .fold(0.0, f64::max);
        assert!(
            noise > 0.01,
            "seed {seed}: the start posture is noisy ({noise} rad)"
        );
        for _ in 0..60 {
            env.step(&Action::Delta([0.0; 7])).unwrap();
        }
        let moved = env.world().robot_q()[..7]
            .iter()
            .zip(&q_start)
            .map(|(q, s)| (q - s).abs())
            .fold(0.0, f64::max);
        assert!(
            moved < 0.25 * noise,
            "seed {seed}: the joints moved {moved} rad in 3 s (start noise {noise} rad)"
        );
    }
}

#[test]
fn the_can_has_robosuites_size_mass_rest_height_and_damping() {
    // robosuite 1.5.2: Can_main 0.0160 kg, mesh radius 0.0251, z -0.0403 .. +0.0397 about the
    // origin, resting at z 0.860 after reset; free-joint damping 0.0005 on all six DoF
    let mut env = Env::new(
        load_builtin("pick_place_can").unwrap(),
        EnvConfig::default(),
        4,
    )
    .unwrap();
    let body = env.spec().body_id("can").unwrap();
    let handle = env.handles().bodies[body.0];
    let mass_kg = env.world().object_mass_kg(handle).unwrap();
    assert!((mass_kg - 0.016).abs() < 1e-6, "{mass_kg} kg");
    let (linear_per_s, angular_per_s) = env.world().object_damping_rates(handle).unwrap();
    assert!(
        (linear_per_s - 0.0005 / 0.016).abs() < 1e-4,
        "{linear_per_s}"
    );
    // a solid cylinder of that size: Ixx = Iyy = m (3 r^2 + h^2) / 12, Izz = m r^2 / 2
    let (r, h) = (0.0251_f64, 0.08_f64);
    let mean_inertia = (2.0 * 0.016 * (3.0 * r * r + h * h) / 12.0 + 0.016 * r * r / 2.0) / 3.0;
    assert!(
        (angular_per_s - 0.0005 / mean_inertia).abs() < 0.01 * angular_per_s,
        "{angular_per_s} 1/s"
    );
    for _ in 0..10 {
        env.step(&Action::Delta([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]))
            .unwrap();
    }
    let z = env.world().object_pose(handle).unwrap().translation.z;
    assert!(
        (z - 0.860).abs() < 0.001,
        "the can rests at z {z} (robosuite 0.860)"
    );
}

/// Inertia about an axis through `point` (link frame) of a link's given inertia, kg m^2.
fn about_axis(inertia: &ds4d::spatial::Inertia, point: Vector3<f64>, axis: Vector3<f64>) -> f64 {
    let r = inertia.com - point;
    let off_axis = r - axis * axis.dot(&r);
    axis.dot(&(inertia.inertia_about_com * axis)) + inertia.mass * off_axis.norm_squared()
}

#[test]
fn the_door_and_its_latch_have_robosuites_inertias_about_their_axes() {
    // robosuite 1.5.2, Door (use_latch): the joint-space inertia (mj_fullM) is 0.23576 kg m^2
    // on the hinge and 0.017621 on the latch
    let spec = load_builtin("door").unwrap();
    let door = spec.object("door").unwrap();
    let panel = &door.links[0];
    let latch = &door.links[1];
    let panel_inertia = panel.inertia.unwrap();
    let latch_inertia = latch.inertia.unwrap();
    assert_eq!((panel_inertia.mass, latch_inertia.mass), (2.43455, 0.1));
    let about_latch = about_axis(&latch_inertia, latch.hinge.anchor_m, latch.hinge.axis);
    assert!(
        (about_latch - 0.017621).abs() < 1e-5,
        "latch: {about_latch} kg m^2"
    );
    // the latch moves with the panel: at q = 0 its inertia in the panel frame
    let latch_in_panel = latch_inertia.transformed(&latch.parent_from_link);
    let hinge = |i: &ds4d::spatial::Inertia| about_axis(i, panel.hinge.anchor_m, panel.hinge.axis);
    let about_hinge = hinge(&panel_inertia) + hinge(&latch_in_panel);
    assert!(
        (about_hinge - 0.23576).abs() < 1e-4,
        "hinge: {about_hinge} kg m^2"
    );
    // the simulator carries them (tests/sim_objects.rs: a given inertia sets the latch's
    // spring period)
}

/// The delta action that drives the gripper toward `target_m` with its approach axis straight
/// down at yaw `yaw_rad` (the law of the robosuite probe behind the next test).
fn toward_downward(env: &Env, target_m: Vector3<f64>, yaw_rad: f64) -> [f64; 7] {
    let current = env.world_from_gripper();
    let desired = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_rad).into_inner()
        * nalgebra::Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
    let rotation_error =
        ds4d::spatial::matrix_to_axis_angle(&(desired * current.rotation.transpose()));
    let dp = (target_m - current.translation) / 0.05;
    let mut a = [0.0; 7];
    for k in 0..3 {
        a[k] = dp[k].clamp(-1.0, 1.0) * 0.5;
        a[k + 3] = (rotation_error[k] / 0.5).clamp(-1.0, 1.0);
    }
    a[6] = 1.0;
    a
}

#[test]
fn at_the_edge_of_its_reach_the_arm_settles_where_robosuites_does_without_saturating() {
    // The can's target compartment at carry height with the gripper straight down is out of
    // the Panda's reach. robosuite 1.5.2 (OSC_POSE, uncouple_pos_ori), driven by this law for
    // 300 steps from reset, seeds 0 and 1 (tests/peers/robosuite/reach_edge.py): it stops at
    // (0.167, 0.381, 0.983), approach axis (0.073, 0.055, -0.996), inside its torque limits
    // (joint 2, holding ~50 N m of gravity, peaks at 63-80 N m after step 150). ds4d's full 6x6
    // task inertia, asked the same, swung between the torque limits and flung a held can out
    // of the bin.
    let target = Vector3::new(0.1975, 0.4025, 1.02);
    for seed in [0, 1] {
        let mut env = Env::new(
            load_builtin("pick_place_can").unwrap(),
            EnvConfig::default(),
            seed,
        )
        .unwrap();
        let start = env.world_from_gripper().rotation;
        let yaw = start[(1, 0)].atan2(start[(0, 0)]);
        let mut peak_torque_over_limit: f64 = 0.0;
        for step in 0..300 {
            let action = toward_downward(&env, target, yaw);
            env.step(&Action::Delta(action)).unwrap();
            if step >= 150 {
                let efforts = env.world().joint_efforts();
                for (k, limit) in [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
                    .iter()
                    .enumerate()
                {
                    peak_torque_over_limit = peak_torque_over_limit.max(efforts[k].abs() / limit);
                }
            }
        }
        let reached = env.world_from_gripper();
        let robosuite = Vector3::new(0.167, 0.381, 0.983);
        let off_m = (reached.translation - robosuite).norm();
        eprintln!(
            "seed {seed}: settled at {:.3?}, {off_m:.4} m from robosuite's, axis {:.3?}, peak torque {:.2} of its limit",
            reached.translation.as_slice(),
            reached.rotation.column(2).as_slice(),
            peak_torque_over_limit
        );
        assert!(
            off_m < 0.012,
            "seed {seed}: {off_m} m from where robosuite settles"
        );
        assert!(
            peak_torque_over_limit < 0.9,
            "seed {seed}: a joint torque reached {peak_torque_over_limit} of its limit while holding"
        );
        assert_eq!(env.divergences, 0);
    }
}

#[test]
fn what_falls_off_the_table_lands_on_robosuites_floor_at_z_0() {
    // every robosuite arena has a floor plane at z = 0; push the cube off the table's far edge
    let mut env = lift(0);
    let cube = env.spec().body_id("cube").unwrap();
    let handle = env.handles().bodies[cube.0];
    let world_from_cube = env.world().object_pose(handle).unwrap();
    let mut state = env.state();
    // the cube is the only free object: its pose is the last 13 entries (position first)
    let n = state.len();
    state[n - 13] = world_from_cube.translation.x + 0.6;
    env.set_state(&state).unwrap();
    for _ in 0..60 {
        env.step(&Action::Delta([0.0; 7])).unwrap();
    }
    let rest = env.world().object_pose(handle).unwrap().translation;
    let speed = env
        .world()
        .object_velocity(handle)
        .unwrap()
        .linear_world_mps
        .norm();
    eprintln!("the cube came to rest at {rest:.4?}, speed {speed:.4} m/s");
    assert!(
        rest.z > 0.015 && rest.z < 0.03,
        "cube half size 0.02 on the floor: z {}",
        rest.z
    );
    assert!(speed < 0.01);
    assert_eq!(env.divergences, 0);
}

/// The door's hinge angle after the latch is brought to `latch_rad` (and held there by a stiff
/// PD on its joint) and the hinge pushed open with 2 N m for 1.5 s.
fn door_angle_with_latch_held_at(latch_rad: f64) -> f64 {
    let mut env = Env::new(load_builtin("door").unwrap(), EnvConfig::default(), 0).unwrap();
    let hinge = env.spec().joint_id("door_hinge").unwrap();
    let latch = env.spec().joint_id("door_latch_joint").unwrap();
    let (latch_object, latch_index) = env.handles().joints[latch.0];
    let (hinge_object, hinge_index) = env.handles().joints[hinge.0];
    for step in 0..40 {
        if step == 10 {
            env.set_joint_effort(hinge, 2.0).unwrap();
        }
        env.begin_control_step(&Action::Delta([0.0; 7])).unwrap();
        for _ in 0..25 {
            let (q, qd) = env
                .world()
                .articulated_joint(latch_object, latch_index)
                .unwrap();
            let target = latch_rad * ((step + 1) as f64 / 5.0).min(1.0);
            // stiff PD plus the latch spring's 1 N m/rad
            env.set_joint_effort(latch, 50.0 * (target - q) - 1.5 * qd + q)
                .unwrap();
            assert!(env.physics_substep());
        }
        env.end_control_step().unwrap();
    }
    let (latch_q, _) = env
        .world()
        .articulated_joint(latch_object, latch_index)
        .unwrap();
    assert!((latch_q - latch_rad).abs() < 0.01, "latch at {latch_q}");
    env.world()
        .articulated_joint(hinge_object, hinge_index)
        .unwrap()
        .0
}

#[test]
fn the_latch_frees_the_door_once_the_handle_turns_robosuites_1_23_rad() {
    // robosuite 1.5.2 (Door, use_latch), the same protocol in MuJoCo (qfrc_applied 2 N m on the
    // hinge, the latch's qpos held; tests/peers/robosuite/latch.py): the door stays within 0.128 rad up to 1.22 rad of latch
    // either way (0.032 at 1.0, the tip resting on the post) and swings to its 0.4 limit from
    // 1.24 on
    for sign in [1.0, -1.0] {
        let at_1_0 = door_angle_with_latch_held_at(sign * 1.0);
        let at_1_22 = door_angle_with_latch_held_at(sign * 1.22);
        let at_1_24 = door_angle_with_latch_held_at(sign * 1.24);
        eprintln!(
            "latch {sign:+}: door {at_1_0:.4} at 1.0, {at_1_22:.4} at 1.22, {at_1_24:.4} at 1.24 rad"
        );
        assert!((at_1_0 - 0.032).abs() < 0.005, "at 1.0 rad: {at_1_0}");
        assert!(
            at_1_22 < 0.15,
            "the latch must still hold at 1.22 rad: {at_1_22}"
        );
        assert!(
            at_1_24 > 0.39,
            "the latch must be free at 1.24 rad: {at_1_24}"
        );
    }
}

fn lift_with(gripper_action: GripperAction, seed: u64) -> Env {
    let config = EnvConfig {
        gripper_action,
        ..EnvConfig::default()
    };
    Env::new(load_builtin("lift").unwrap(), config, seed).unwrap()
}

fn gripper_only(value: f64) -> Action {
    Action::Delta([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, value])
}

#[test]
fn robosuites_gripper_action_moves_the_command_by_its_sign_a_hundredth_per_substep() {
    // robosuite 1.5 PandaGripper.format_action: current_action += [-1, 1] * 0.01 * sign(a),
    // clipped to [-1, 1], at every one of the 25 substeps of a control step; the fingers'
    // targets are ctrlrange's middle +- half its span times current_action (0 .. 0.04 m each)
    assert_eq!(ROBOSUITE_GRIPPER_SPEED_PER_SUBSTEP, 0.01);
    let width_of = |closed: f64| 0.08 * 0.5 * (1.0 - closed);
    let mut env = lift_with(GripperAction::Robosuite, 5);
    let start = 1.0 - 2.0 * (2.0 * START_FINGER_Q_M) / 0.08;
    assert!((env.gripper_target_width_m() - width_of(start)).abs() < 1e-12);
    // +0.1: a quarter of the range toward closed per control step, whatever the magnitude
    env.step(&gripper_only(0.1)).unwrap();
    let after_one = start + 0.25;
    assert!((env.gripper_target_width_m() - width_of(after_one)).abs() < 1e-9);
    // zero holds
    env.step(&gripper_only(0.0)).unwrap();
    assert!((env.gripper_target_width_m() - width_of(after_one)).abs() < 1e-9);
    // fully closed after 4 more steps (0.208 + 4 x 0.25 >= 1), and it stays at the limit
    for _ in 0..4 {
        env.step(&gripper_only(0.3)).unwrap();
    }
    assert_eq!(env.gripper_target_width_m(), 0.0);
    env.step(&gripper_only(1.0)).unwrap();
    assert_eq!(env.gripper_target_width_m(), 0.0);
    // one step of -0.05 opens the target by a quarter of the range only: 10 mm
    env.step(&gripper_only(-0.05)).unwrap();
    assert!((env.gripper_target_width_m() - width_of(0.75)).abs() < 1e-9);
    // ds4d's default: the value is the opening target itself
    let mut target = lift(5);
    target.step(&gripper_only(0.1)).unwrap();
    assert!((target.gripper_target_width_m() - width_of(0.1)).abs() < 1e-12);
    assert_eq!(GripperAction::default(), GripperAction::OpeningTarget);
    assert_eq!(
        GripperAction::from_name("robosuite"),
        Some(GripperAction::Robosuite)
    );
    assert_eq!(
        GripperAction::from_name("target"),
        Some(GripperAction::OpeningTarget)
    );
    assert_eq!(GripperAction::from_name("sign"), None);
}

/// The cube's height above its start after the scripted expert lifted it 5 cm, `steps` control
/// steps asked the gripper for `glitch` (a learned policy's stray output) and ten more asked it
/// to close.
fn cube_height_after_a_gripper_glitch(mode: GripperAction, glitch: f64, steps: usize) -> f64 {
    let mut env = lift_with(mode, 11);
    let mut expert = ScriptedExpert::new(Plan::Lift);
    let start_z = obs_vector(&env, "object")[2];
    let mut lifted = false;
    for _ in 0..200 {
        let action = expert.act(&env);
        env.step(&action).unwrap();
        if obs_vector(&env, "object")[2] > start_z + 0.05 {
            lifted = true;
            break;
        }
    }
    assert!(lifted, "the expert lifts the cube 5 cm");
    for _ in 0..steps {
        env.step(&gripper_only(glitch)).unwrap();
    }
    for _ in 0..10 {
        env.step(&gripper_only(1.0)).unwrap();
    }
    obs_vector(&env, "object")[2] - start_z
}

#[test]
fn a_stray_open_command_drops_a_held_cube_with_the_opening_target_not_with_robosuites_gripper() {
    // Seen in rollouts of BC-RNN policies trained on scripted Can data: at every 10th step
    // (the RNN's state reset) the gripper output strays (-0.43 once, while closing on the
    // can). robosuite's gripper moves its target a quarter of the range per such step and
    // the fingers, short of it on the object, keep squeezing; ds4d's opening target opens.
    // Measured (6 seeds each, Lift and Can): robosuite's gripper held through 1 or 2 steps
    // of -0.2, -0.43 or -1; the opening target dropped the cube after one step of -1 and
    // cube and can after two of -0.43, and let them slip 8-20 mm after one of -0.43.
    for (glitch, steps) in [(-1.0, 1), (-0.43, 2)] {
        let kept = cube_height_after_a_gripper_glitch(GripperAction::Robosuite, glitch, steps);
        assert!(
            kept > 0.05,
            "robosuite's gripper, {steps} x {glitch}: {kept:.3} m"
        );
        let dropped =
            cube_height_after_a_gripper_glitch(GripperAction::OpeningTarget, glitch, steps);
        assert!(
            dropped < 0.0,
            "opening target, {steps} x {glitch}: {dropped:.3} m"
        );
    }
    // a stray value of the right sign (0.2 while holding) lets go in neither
    for mode in [GripperAction::Robosuite, GripperAction::OpeningTarget] {
        let height = cube_height_after_a_gripper_glitch(mode, 0.2, 2);
        assert!(height > 0.04, "{mode:?}: {height:.3} m");
    }
}

#[test]
fn the_scripted_experts_act_with_robosuites_sign_actions_under_its_gripper_rule_and_succeed() {
    // robosuite's human datasets hold +1 / -1 gripper actions (its devices toggle the grasp);
    // under GripperAction::Robosuite the experts' opening targets become that toggle
    // (Env::gripper_action_toward): a partial opening (lift's 7 cm, stack's 6.5) opens fully
    let env = lift_with(GripperAction::Robosuite, 0);
    assert_eq!(env.gripper_action_toward(1.0), 1.0);
    assert_eq!(env.gripper_action_toward(0.2), 1.0);
    assert_eq!(env.gripper_action_toward(-1.0), -1.0);
    assert_eq!(env.gripper_action_toward(-0.75), -1.0);
    assert_eq!(env.gripper_action_toward(0.0), 0.0);
    assert_eq!(env.gripper_action_toward(f64::NAN), 0.0);
    assert_eq!(lift(0).gripper_action_toward(0.3), 0.3);
    for (task, plan) in [
        ("lift", Plan::Lift),
        ("stack", Plan::Stack),
        ("pick_place_can", Plan::PickPlace),
    ] {
        let config = EnvConfig {
            gripper_action: GripperAction::Robosuite,
            ..EnvConfig::default()
        };
        for seed in 0..3 {
            let mut env = Env::new(load_builtin(task).unwrap(), config.clone(), seed).unwrap();
            let mut expert = ScriptedExpert::new(plan);
            let mut values = std::collections::BTreeSet::new();
            let mut succeeded = false;
            for _ in 0..500 {
                let action = expert.act(&env);
                let Action::Delta(a) = action else {
                    panic!("the experts act through delta actions")
                };
                values.insert((a[6] * 10.0) as i64);
                let info = env.step(&action).unwrap();
                assert!(!info.diverged, "{task} seed {seed} diverged");
                if info.success_held {
                    succeeded = true;
                    break;
                }
            }
            assert!(succeeded, "{task} seed {seed}: no success in 500 steps");
            assert!(
                values.iter().all(|v| [-10, 10].contains(v)),
                "{task} seed {seed}: gripper actions {values:?} (tenths)"
            );
            assert!(values.contains(&10), "{task} seed {seed} never closed");
        }
    }
}
