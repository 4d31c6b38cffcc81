//! The teleoperation mapping against hand-computed cases: the seed paper's equations with
//! non-trivial frames, alignment at the rate limit, clutch re-anchoring, stale input, operator
//! presence, the gripper ramp, the workspace bound and relocations.

use std::time::{Duration, Instant};

use ds4d::spatial::{Matrix3, Se3, Vector3, rotation_about_axis};
use ds4d::teleop::config::PoseConfig;
use ds4d::teleop::input::{GripperSample, PoseSample};
use ds4d::teleop::{
    AlignMode, InputLimits, MappingConfig, MasterSnapshot, OperatorFramePreset, OperatorPresence,
    TeleopMapping, TeleopState,
};

const STEP: Duration = Duration::from_millis(2);

fn identity_config(scale: f64) -> MappingConfig {
    MappingConfig {
        scale,
        operator_frame: OperatorFramePreset::Identity,
        world_from_camera: PoseConfig {
            position_m: [0.0, 0.0, 0.0],
            quaternion_wxyz: [1.0, 0.0, 0.0, 0.0],
        },
        operator_presence: OperatorPresence::Always,
        workspace_min_m: [-10.0, -10.0, -10.0],
        workspace_max_m: [10.0, 10.0, 10.0],
        ..MappingConfig::default()
    }
}

struct Rig {
    mapping: TeleopMapping,
    now: Instant,
    master: MasterSnapshot,
    sequence: u64,
}

impl Rig {
    fn new(config: MappingConfig) -> Self {
        Self {
            mapping: TeleopMapping::new(config, &InputLimits::default()).unwrap(),
            now: Instant::now(),
            master: MasterSnapshot {
                operator_present: true,
                ..MasterSnapshot::default()
            },
            sequence: 0,
        }
    }

    /// A fresh master pose received now.
    fn master_at(&mut self, rotation: Matrix3<f64>, position: [f64; 3]) {
        self.sequence += 1;
        self.master.pose = Some(PoseSample {
            base_from_tip: Se3::new(rotation, Vector3::from(position)),
            stamp_secs: 1.0,
            received_at: self.now,
            sequence: self.sequence,
        });
    }

    fn gripper(&mut self, angle_rad: f64) {
        self.master.gripper = Some(GripperSample {
            angle_rad,
            received_at: self.now,
        });
    }

    /// Advances one physics step (the first call does not advance), then steps the mapping.
    fn step(&mut self, robot: &Se3) -> ds4d::teleop::TeleopOutput {
        self.mapping.step(self.now, &self.master, robot)
    }

    fn advance(&mut self) {
        self.now += STEP;
        if let Some(p) = self.master.pose.as_mut() {
            p.received_at = self.now;
        }
        if let Some(g) = self.master.gripper.as_mut() {
            g.received_at = self.now;
        }
    }
}

fn assert_vec(actual: &Vector3<f64>, expected: [f64; 3], tol: f64) {
    let e = Vector3::from(expected);
    assert!(
        (actual - e).norm() < tol,
        "got {actual:?}, expected {e:?} (|d| = {:e})",
        (actual - e).norm()
    );
}

#[test]
fn following_applies_the_papers_equations_with_rotated_camera_and_hrsv_operator_frame() {
    // W_X_C: Rz(90 deg) at (1, 2, 3); R_R_B: HRSV preset; lambda 2
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let config = MappingConfig {
        scale: 2.0,
        operator_frame: OperatorFramePreset::Hrsv,
        world_from_camera: PoseConfig {
            position_m: [1.0, 2.0, 3.0],
            quaternion_wxyz: [h, 0.0, 0.0, h],
        },
        ..identity_config(2.0)
    };
    let mut rig = Rig::new(config);
    // robot gripper pointing down at (0.1, 0.2, 1.0)
    let world_r_gripper = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
    let robot = Se3::new(world_r_gripper, Vector3::new(0.1, 0.2, 1.0));
    // the master held so that its mapped orientation is the robot's: B_R_M0 = (W_R_C R_R_B)^T R_g
    let m = &rig.mapping;
    let base_r_tip0 =
        (m.world_from_camera().rotation * m.operator_from_base()).transpose() * world_r_gripper;
    rig.master_at(base_r_tip0, [0.30, -0.10, 0.05]);
    let out = rig.step(&robot);
    assert_eq!(out.state, TeleopState::Following, "aligned at start");
    assert_vec(
        &out.world_from_gripper_goal.translation,
        [0.1, 0.2, 1.0],
        1e-12,
    );

    // master moves by B (0.01, 0.02, -0.03) and turns 0.1 rad about its own x
    rig.advance();
    let turn = rotation_about_axis(&Vector3::x(), 0.1);
    rig.master_at(base_r_tip0 * turn, [0.31, -0.08, 0.02]);
    let out = rig.step(&robot);
    assert_eq!(out.state, TeleopState::Following);
    // by hand: R_R_B dp = (0.01, 0.866025*0.02 - 0.5*0.03, -0.5*0.02 - 0.866025*0.03)
    //                   = (0.01, 0.0023205081, -0.0359807621); x lambda 2 = (0.02, 0.0046410162,
    // -0.0719615242); W_R_C = Rz(90): (x, y, z) -> (-y, x, z) = (-0.0046410162, 0.02,
    // -0.0719615242); plus W_p_G0 (0.1, 0.2, 1.0)
    assert_vec(
        &out.world_from_gripper_goal.translation,
        [0.0953589838, 0.22, 0.9280384758],
        1e-9,
    );
    // W_R_G = W_R_C R_R_B B_R_M0 Rx(0.1) = diag(1,-1,-1) Rx(0.1)
    let (c, s) = (0.1f64.cos(), 0.1f64.sin());
    let expected = Matrix3::new(1.0, 0.0, 0.0, 0.0, -c, s, 0.0, -s, -c);
    assert!((out.world_from_gripper_goal.rotation - expected).norm() < 1e-12);
    // the camera's translation cancels: only the anchor and the displacement matter
    let direct = rig.mapping.mapped_world_p_gripper(
        &Vector3::new(0.1, 0.2, 1.0),
        &Vector3::new(0.30, -0.10, 0.05),
        &Vector3::new(0.31, -0.08, 0.02),
    );
    assert_vec(&direct, [0.0953589838, 0.22, 0.9280384758], 1e-9);
}

#[test]
fn clutch_holds_the_robot_and_release_re_anchors_without_a_jump() {
    let mut rig = Rig::new(identity_config(0.5));
    let robot0 = Se3::from_translation(Vector3::new(0.0, 0.0, 1.0));
    rig.master_at(Matrix3::identity(), [0.0, 0.0, 0.0]);
    assert_eq!(rig.step(&robot0).state, TeleopState::Following);

    rig.advance();
    rig.master_at(Matrix3::identity(), [0.1, 0.0, 0.0]);
    let out = rig.step(&robot0);
    assert_vec(
        &out.world_from_gripper_goal.translation,
        [0.05, 0.0, 1.0],
        1e-12,
    );
    let robot = out.world_from_gripper_goal;

    // clutch: the master travels back 0.2 m, the robot holds
    rig.master.clutch_pressed = true;
    for x in [0.05, 0.0, -0.05, -0.1] {
        rig.advance();
        rig.master_at(Matrix3::identity(), [x, 0.0, 0.0]);
        let out = rig.step(&robot);
        assert_eq!(out.state, TeleopState::Clutched);
        assert_vec(
            &out.world_from_gripper_goal.translation,
            [0.05, 0.0, 1.0],
            1e-12,
        );
    }
    // release: re-anchored where it is
    rig.master.clutch_pressed = false;
    rig.advance();
    let out = rig.step(&robot);
    assert_eq!(out.state, TeleopState::Following);
    assert_vec(
        &out.world_from_gripper_goal.translation,
        [0.05, 0.0, 1.0],
        1e-12,
    );
    // and follows the motion from there: +0.04 of master -> +0.02 of gripper
    rig.advance();
    rig.master_at(Matrix3::identity(), [-0.06, 0.0, 0.0]);
    let out = rig.step(&robot);
    assert_vec(
        &out.world_from_gripper_goal.translation,
        [0.07, 0.0, 1.0],
        1e-12,
    );
    assert_eq!(out.mapping.engagements, 2);
}

#[test]
fn alignment_turns_at_the_rate_limit_then_waits_for_the_robot_within_tolerance() {
    // the wait below lasts 2 s: longer than the default alignment timeout
    let mut rig = Rig::new(MappingConfig {
        alignment_timeout_secs: 10.0,
        alignment_rate_rad_per_s: 0.5,
        ..identity_config(1.0)
    });
    let robot = Se3::from_translation(Vector3::new(0.3, -0.1, 1.1));
    let master_r = rotation_about_axis(&Vector3::z(), 1.0);
    rig.master_at(master_r, [0.0, 0.0, 0.0]);
    // step 1 (dt 0) holds; each later step turns 0.5 rad/s * 2 ms = 1 mrad
    let out = rig.step(&robot);
    assert_eq!(out.state, TeleopState::Aligning);
    for _ in 0..500 {
        rig.advance();
        rig.master_at(master_r, [0.0, 0.0, 0.0]);
        let out = rig.step(&robot);
        assert_eq!(out.state, TeleopState::Aligning);
    }
    let out = rig.step(&robot);
    let angle = ds4d::spatial::matrix_to_axis_angle(&out.world_from_gripper_goal.rotation);
    assert_vec(&angle, [0.0, 0.0, 0.5], 1e-9);
    assert_vec(
        &out.world_from_gripper_goal.translation,
        [0.3, -0.1, 1.1],
        1e-15,
    );
    assert!((out.orientation_error_rad.unwrap() - 1.0).abs() < 1e-9);
    // 500 more steps (one spare for rounding) reach the master's orientation; the robot has
    // not moved: wait
    let mut last = out;
    for _ in 0..501 {
        rig.advance();
        rig.master_at(master_r, [0.0, 0.0, 0.0]);
        last = rig.step(&robot);
    }
    assert_eq!(last.state, TeleopState::WaitingForAlignment);
    assert!((last.world_from_gripper_goal.rotation - master_r).norm() < 1e-9);
    // the robot gets within 4 deg (< 5 deg): following starts, at the held position
    let robot_close = Se3::new(
        rotation_about_axis(&Vector3::z(), 1.0 - 4f64.to_radians()),
        robot.translation,
    );
    rig.advance();
    rig.master_at(master_r, [0.0, 0.0, 0.0]);
    let out = rig.step(&robot_close);
    assert_eq!(out.state, TeleopState::Following);
    assert_vec(
        &out.world_from_gripper_goal.translation,
        [0.3, -0.1, 1.1],
        1e-15,
    );
    assert_eq!(out.mapping.engagements, 1);
}

#[test]
fn stale_input_and_an_absent_operator_hold_and_recovery_re_anchors() {
    let mut config = identity_config(1.0);
    config.operator_presence = OperatorPresence::Pedal;
    let mut rig = Rig::new(config);
    let robot = Se3::from_translation(Vector3::new(0.0, 0.0, 1.0));
    rig.master_at(Matrix3::identity(), [0.0, 0.0, 0.0]);
    assert_eq!(rig.step(&robot).state, TeleopState::Following);
    rig.advance();
    rig.master_at(Matrix3::identity(), [0.02, 0.0, 0.0]);
    let held = rig.step(&robot).world_from_gripper_goal;
    assert_vec(&held.translation, [0.02, 0.0, 1.0], 1e-12);

    // 150 ms with no new sample (timeout 100 ms): hold
    rig.now += Duration::from_millis(150);
    let out = rig.step(&robot);
    assert_eq!(out.state, TeleopState::InputStale);
    assert_eq!(out.world_from_gripper_goal, held);
    assert!((out.sample_age_secs.unwrap() - 0.150).abs() < 1e-9);
    // input returns with the master elsewhere: re-anchored, no jump
    rig.master_at(Matrix3::identity(), [0.3, 0.3, 0.3]);
    let out = rig.step(&robot);
    assert_eq!(out.state, TeleopState::Following);
    assert_vec(
        &out.world_from_gripper_goal.translation,
        [0.02, 0.0, 1.0],
        1e-12,
    );

    // the operator lifts off the pedal: hold, and the motion meanwhile is not applied
    rig.master.operator_present = false;
    rig.advance();
    rig.master_at(Matrix3::identity(), [0.4, 0.3, 0.3]);
    let out = rig.step(&robot);
    assert_eq!(out.state, TeleopState::OperatorAbsent);
    assert_vec(
        &out.world_from_gripper_goal.translation,
        [0.02, 0.0, 1.0],
        1e-12,
    );
    assert_eq!(
        out.state.reason(),
        "holding: operator not present (press coag)"
    );
}

#[test]
fn gripper_width_ramps_at_the_rate_limit_until_it_meets_the_master_then_tracks() {
    let mut rig = Rig::new(identity_config(1.0));
    let robot = Se3::from_translation(Vector3::new(0.0, 0.0, 1.0));
    rig.master_at(Matrix3::identity(), [0.0, 0.0, 0.0]);
    rig.gripper(0.0); // closed -> target 0 m; the robot starts open (0.08 m)
    let out = rig.step(&robot);
    assert_eq!(out.state, TeleopState::Following);
    assert_eq!(out.gripper_width_m, 0.08);
    // 0.048 m/s * 2 ms = 0.096 mm per step
    for _ in 0..100 {
        rig.advance();
        rig.step(&robot);
    }
    rig.advance();
    let out = rig.step(&robot);
    assert!((out.gripper_width_m - (0.08 - 101.0 * 0.000096)).abs() < 1e-12);
    assert!(!out.gripper_matched);
    // within 2/60 of the range (2.667 mm) after ceil((80 - 2.667) / 0.096) = 806 steps
    let mut steps = 101;
    while !rig.step(&robot).gripper_matched {
        rig.advance();
        steps += 1;
        assert!(steps < 2000);
    }
    assert_eq!(steps, 806);
    // matched: tracks the master directly (30 deg -> half open)
    rig.advance();
    rig.gripper(30f64.to_radians());
    let out = rig.step(&robot);
    assert!((out.gripper_width_m - 0.04).abs() < 1e-12);
    // clutch, then release: ramps again (no jump)
    rig.master.clutch_pressed = true;
    rig.advance();
    rig.gripper(60f64.to_radians());
    assert_eq!(rig.step(&robot).gripper_width_m, 0.04);
    rig.master.clutch_pressed = false;
    rig.advance();
    rig.step(&robot);
    rig.advance();
    let out = rig.step(&robot);
    assert!((out.gripper_width_m - (0.04 + 2.0 * 0.000096)).abs() < 1e-12);
}

#[test]
fn workspace_bound_clips_targets_and_rotation_lock_keeps_the_orientation() {
    let mut config = identity_config(1.0);
    config.workspace_min_m = [-0.5, -0.5, 0.8];
    config.workspace_max_m = [0.6, 0.5, 1.5];
    config.rotation_locked = true;
    let mut rig = Rig::new(config);
    let robot = Se3::new(
        rotation_about_axis(&Vector3::y(), 0.3),
        Vector3::new(0.0, 0.0, 1.0),
    );
    rig.master_at(rotation_about_axis(&Vector3::z(), 1.2), [0.0, 0.0, 0.0]);
    let out = rig.step(&robot);
    assert_eq!(
        out.state,
        TeleopState::Following,
        "no alignment when rotation is locked"
    );
    rig.advance();
    rig.master_at(rotation_about_axis(&Vector3::x(), 0.7), [1.0, 0.2, -0.5]);
    let out = rig.step(&robot);
    assert!(out.workspace_clamped);
    assert_vec(
        &out.world_from_gripper_goal.translation,
        [0.6, 0.2, 0.8],
        1e-12,
    );
    assert!((out.world_from_gripper_goal.rotation - robot.rotation).norm() < 1e-12);
    assert_eq!(out.mapping.workspace_clamped_steps, 1);
}

#[test]
fn a_confirmed_master_relocation_re_anchors_instead_of_jumping() {
    let mut rig = Rig::new(identity_config(1.0));
    let robot = Se3::from_translation(Vector3::new(0.0, 0.0, 1.0));
    rig.master_at(Matrix3::identity(), [0.0, 0.0, 0.0]);
    rig.step(&robot);
    rig.advance();
    rig.master_at(Matrix3::identity(), [0.01, 0.0, 0.0]);
    assert_vec(
        &rig.step(&robot).world_from_gripper_goal.translation,
        [0.01, 0.0, 1.0],
        1e-12,
    );
    // the link reports a relocation (new epoch) to 0.5 m away
    rig.master.pose_epoch += 1;
    rig.advance();
    rig.master_at(Matrix3::identity(), [0.51, 0.0, 0.0]);
    let out = rig.step(&robot);
    assert_eq!(out.state, TeleopState::Following);
    assert_vec(
        &out.world_from_gripper_goal.translation,
        [0.01, 0.0, 1.0],
        1e-12,
    );
    rig.advance();
    rig.master_at(Matrix3::identity(), [0.52, 0.0, 0.0]);
    assert_vec(
        &rig.step(&robot).world_from_gripper_goal.translation,
        [0.02, 0.0, 1.0],
        1e-12,
    );
}

#[test]
fn non_finite_robot_pose_never_panics_and_holds() {
    let mut rig = Rig::new(identity_config(1.0));
    let good = Se3::from_translation(Vector3::new(0.0, 0.0, 1.0));
    rig.master_at(Matrix3::identity(), [0.0, 0.0, 0.0]);
    rig.step(&good);
    let bad = Se3::from_translation(Vector3::new(f64::NAN, 0.0, 1.0));
    rig.advance();
    rig.master_at(Matrix3::identity(), [0.01, 0.0, 0.0]);
    let out = rig.step(&bad);
    assert!(out.world_from_gripper_goal.is_finite());
    assert_vec(
        &out.world_from_gripper_goal.translation,
        [0.01, 0.0, 1.0],
        1e-12,
    );
}

#[test]
fn world_contact_force_maps_to_the_master_tip_frame() {
    // identity camera and operator frames; the master tip turned 90 deg about z
    let rig = Rig::new(identity_config(1.0));
    let base_r_tip = rotation_about_axis(&Vector3::z(), std::f64::consts::FRAC_PI_2);
    // F_M = Rz(90)^T (2, 0, 0) * 0.5 = (0, -1, 0)
    let f = rig
        .mapping
        .tip_force_from_world_force(&base_r_tip, &Vector3::new(2.0, 0.0, 0.0), 0.5);
    assert_vec(&f, [0.0, -1.0, 0.0], 1e-12);
}

#[test]
fn alignment_that_runs_out_of_time_follows_with_the_offset_kept_and_a_clutch_resumes_at_once() {
    // the robot's gripper cannot turn (it stays put): after the 1.2 s timeout following begins,
    // keeping the offset the commanded orientation reached, without a jump
    let mut rig = Rig::new(MappingConfig {
        alignment_rate_rad_per_s: 0.5,
        ..identity_config(1.0)
    });
    let robot = Se3::from_translation(Vector3::new(0.3, -0.1, 1.1));
    let master_r = rotation_about_axis(&Vector3::x(), 1.0);
    rig.master_at(master_r, [0.0, 0.0, 0.0]);
    let mut out = rig.step(&robot);
    let mut steps = 0;
    while out.state != TeleopState::Following {
        rig.advance();
        rig.master_at(master_r, [0.0, 0.0, 0.0]);
        out = rig.step(&robot);
        steps += 1;
        assert!(steps < 1000, "never followed: {:?}", out.state);
    }
    let secs = steps as f64 * STEP.as_secs_f64();
    assert!((secs - 1.2).abs() < 0.003, "followed after {secs} s");
    // the commanded orientation had turned 0.5 rad/s * 1.2 s = 0.6 rad of the 1.0: 0.4 is kept
    assert!(
        (out.orientation_offset_rad - 0.4).abs() < 0.01,
        "{}",
        out.orientation_offset_rad
    );
    assert!(
        out.reason().contains("23 deg orientation offset"),
        "{}",
        out.reason()
    );
    let engaged_r = out.world_from_gripper_goal.rotation;
    // the master turns 0.2 rad more about world x: so does the gripper's goal, from where it was
    let turn = rotation_about_axis(&Vector3::x(), 0.2);
    rig.advance();
    rig.master_at(turn * master_r, [0.01, 0.0, 0.0]);
    let out = rig.step(&robot);
    assert_eq!(out.state, TeleopState::Following);
    assert!((out.world_from_gripper_goal.rotation - turn * engaged_r).norm() < 1e-9);
    assert_vec(
        &out.world_from_gripper_goal.translation,
        [0.31, -0.1, 1.1],
        1e-12,
    );
    // a clutch: released with the master turned back, following resumes on the next step with a
    // new offset and no jump
    rig.master.clutch_pressed = true;
    rig.advance();
    rig.master_at(master_r, [0.01, 0.0, 0.0]);
    let held = rig.step(&robot);
    assert_eq!(held.state, TeleopState::Clutched);
    rig.master.clutch_pressed = false;
    rig.advance();
    rig.master_at(master_r, [0.01, 0.0, 0.0]);
    let resumed = rig.step(&robot);
    assert_eq!(resumed.state, TeleopState::Following);
    assert!(
        (resumed.world_from_gripper_goal.rotation - held.world_from_gripper_goal.rotation).norm()
            < 1e-9
    );
}

#[test]
fn each_engagement_takes_the_half_turn_about_the_approach_axis_nearer_the_robot() {
    // the master asks for the robot's orientation turned 170 deg about the gripper's z: the
    // mapping aligns to the equivalent 10 deg away instead of winding the wrist 170 deg
    let mut rig = Rig::new(identity_config(1.0));
    let robot_r = rotation_about_axis(&Vector3::y(), 3.0);
    let robot = Se3::new(robot_r, Vector3::new(0.3, -0.1, 1.1));
    let master_r = robot_r * rotation_about_axis(&Vector3::z(), 170f64.to_radians());
    rig.master_at(master_r, [0.0, 0.0, 0.0]);
    let out = rig.step(&robot);
    let error = out.orientation_error_rad.unwrap();
    assert!((error - 10f64.to_radians()).abs() < 1e-9, "{error}");
    // and the robot gets there: following, aligned (no offset)
    let robot_there = Se3::new(
        master_r * rotation_about_axis(&Vector3::z(), std::f64::consts::PI),
        robot.translation,
    );
    let mut out = out;
    for _ in 0..400 {
        rig.advance();
        rig.master_at(master_r, [0.0, 0.0, 0.0]);
        out = rig.step(&robot_there);
        if out.state == TeleopState::Following {
            break;
        }
    }
    assert_eq!(out.state, TeleopState::Following);
    assert!(out.orientation_offset_rad < 1e-9);
    assert_eq!(out.reason(), "following");
}

#[test]
fn align_master_holds_the_robot_asks_the_master_to_turn_and_falls_back_to_relative_in_time() {
    // mapping.align = "master": the robot holds, the output names the master pose whose mapped
    // orientation is the gripper's (position: the master's where the alignment began)
    let mut rig = Rig::new(MappingConfig {
        align: AlignMode::Master,
        ..identity_config(1.0)
    });
    let robot = Se3::new(
        rotation_about_axis(&Vector3::y(), 0.7),
        Vector3::new(0.3, -0.1, 1.1),
    );
    let master_r = rotation_about_axis(&Vector3::x(), 1.0);
    rig.master_at(master_r, [0.02, 0.0, 0.0]);
    let out = rig.step(&robot);
    assert_eq!(out.state, TeleopState::Aligning);
    assert!(out.reason().starts_with("aligning the master's wrist"));
    let goal = out.master_goal.expect("a master goal while aligning");
    let mapped = rig.mapping.desired_world_r_gripper(&goal.rotation);
    assert!((mapped - robot.rotation).norm() < 1e-12, "{mapped}");
    assert_vec(&goal.translation, [0.02, 0.0, 0.0], 1e-12);
    assert!((out.world_from_gripper_goal.rotation - robot.rotation).norm() < 1e-12);
    // the operator holds the wrist where it is: after the 1.2 s timeout following begins with
    // the offset kept (the robot never turned), and the goal is no longer sent
    let mut steps = 1;
    let mut out = out;
    while out.state != TeleopState::Following {
        rig.advance();
        rig.master_at(master_r, [0.02, 0.0, 0.0]);
        out = rig.step(&robot);
        assert!((out.world_from_gripper_goal.rotation - robot.rotation).norm() < 1e-12);
        steps += 1;
        assert!(steps < 1000, "never followed: {:?}", out.state);
    }
    let secs = (steps - 1) as f64 * STEP.as_secs_f64();
    assert!((secs - 1.2).abs() < 0.003, "followed after {secs} s");
    assert!(out.master_goal.is_none());
    assert!(
        out.orientation_offset_rad > 0.5,
        "{}",
        out.orientation_offset_rad
    );
    // a second engagement where the master meets the goal: following at once, no offset
    let mut rig = Rig::new(MappingConfig {
        align: AlignMode::Master,
        ..identity_config(1.0)
    });
    rig.master_at(master_r, [0.0, 0.0, 0.0]);
    let goal = rig.step(&robot).master_goal.unwrap();
    rig.advance();
    rig.master_at(goal.rotation, [0.0, 0.0, 0.0]);
    let out = rig.step(&robot);
    assert_eq!(out.state, TeleopState::Following);
    assert!(out.orientation_offset_rad < 1e-9);
}
