//! Session tests on a virtual clock: a scripted master followed faster than real time, a delta
//! device giving exactly `Env::step`'s states, and a stalled clock reported, not hidden.

use std::sync::Arc;
use std::time::{Duration, Instant};

use super::*;
use crate::env::EnvConfig;
use crate::spatial::{Matrix3, Vector3, rotation_about_axis};
use crate::teleop::{
    InputLimits, InputLink, MasterDevice, OperatorPresence, RawInput, TeleopConfig,
};

struct ScriptedMaster {
    link: Arc<InputLink>,
}

impl MasterDevice for ScriptedMaster {
    fn name(&self) -> &'static str {
        "scripted"
    }
    fn link(&self) -> &Arc<InputLink> {
        &self.link
    }
}

fn lift_env() -> Env {
    Env::new(
        crate::tasks::load_builtin("lift").unwrap(),
        EnvConfig::default(),
        0,
    )
    .unwrap()
}

fn position_m(t: f64) -> Vector3<f64> {
    let tau = 2.0 * std::f64::consts::PI;
    Vector3::new(
        0.10 + 0.04 * (tau * 0.5 * t).sin(),
        -0.05 + 0.03 * (tau * 0.3 * t).sin(),
        0.20 + 0.02 * (tau * 0.4 * t).sin(),
    )
}

/// A virtual-clock session of `env` driven by a scripted master with `config`, its input link,
/// and the tip orientation (in the MTM base) that maps to the gripper's start orientation.
fn scripted_master_session(
    env: Env,
    config: &TeleopConfig,
) -> (Session, Arc<InputLink>, Matrix3<f64>) {
    let link = InputLink::new(InputLimits::default());
    let teleop =
        Teleop::with_device(Box::new(ScriptedMaster { link: link.clone() }), config).unwrap();
    let session = Session::new(env, OperatorInput::Master(teleop), &virtual_config()).unwrap();
    let mapping = session.teleop().unwrap().mapping();
    let world_r_operator = session.world_from_camera().rotation * mapping.operator_from_base();
    let start = session.env().world_from_gripper().rotation;
    (session, link, world_r_operator.transpose() * start)
}

fn virtual_config() -> OperateConfig {
    OperateConfig {
        pacing: Pacing::Virtual,
        ..OperateConfig::default()
    }
}

#[test]
fn the_sim_follows_a_scripted_master_on_a_virtual_clock() {
    let env = lift_env();
    let mut config = TeleopConfig::default();
    config.mapping.scale = 0.5;
    config.mapping.operator_presence = OperatorPresence::Always;
    config.mapping.alignment_rate_rad_per_s = 2.0;
    let (mut session, link, base_r_tip_start) = scripted_master_session(env, &config);
    // the master holds its tip so that the mapped gripper points the way the robot's does, a
    // little turned (alignment has work to do)
    let mapping = session.teleop().unwrap().mapping();
    let world_r_operator = session.world_from_camera().rotation * mapping.operator_from_base();
    let base_r_tip0: Matrix3<f64> = base_r_tip_start * rotation_about_axis(&Vector3::x(), 0.15);
    let t0 = Instant::now();
    let virtual_now = |t: f64| t0 + Duration::from_secs_f64(t);
    let wall = Instant::now();
    let mut reports = Vec::new();
    let mut expected = Vec::new();
    let mut anchor: Option<(Vector3<f64>, Vector3<f64>)> = None;
    // 6 s of master motion at 1 kHz, the session ticked every 1 ms of virtual time
    for k in 0..6000u64 {
        let t = k as f64 * 1e-3;
        let pose = Se3::new(base_r_tip0, position_m(t));
        link.push(RawInput::pose(&pose, 1.0 + t), virtual_now(t))
            .unwrap();
        link.push(
            RawInput::Gripper {
                angle_rad: 0.8,
                stamp_secs: 1.0 + t,
            },
            virtual_now(t),
        )
        .unwrap();
        for report in session.tick(virtual_now(t)).unwrap().reports {
            if let Some(out) = report.teleop.filter(|o| o.state == TeleopState::Following) {
                let stamp = out.sample_stamp_secs.unwrap() - 1.0;
                let (g0, p0) = *anchor
                    .get_or_insert((out.world_from_gripper_goal.translation, position_m(stamp)));
                let mapped = g0 + world_r_operator * (0.5 * (position_m(stamp) - p0));
                // the goal is the hand-computed map of the sample it used
                assert!((out.world_from_gripper_goal.translation - mapped).norm() < 1e-9);
                expected.push((report.world_from_gripper_after.translation - mapped).norm());
            }
            reports.push(report);
        }
    }
    let summary = session.summary();
    println!(
        "virtual 6 s in {:.2} s wall; tracking {:?}; latency {:?}",
        wall.elapsed().as_secs_f64(),
        summary.tracking,
        summary.newest_sample_latency_ms
    );
    assert_eq!(reports.len(), 120, "6 s at 20 Hz");
    assert_eq!(summary.substeps, 3000);
    assert!(reports.iter().all(|r| r.substeps == 25 && !r.info.diverged));
    assert!(
        expected.len() > 80,
        "following for most of the run: {}",
        expected.len()
    );
    let e = super::stats::percentiles(&expected);
    // the OSC lags a moving target: a critically damped kp 150 PD trails a ramp by
    // 2 v / sqrt(kp), 9.8 mm at 6 cm/s, and robosuite's uncoupled task inertia adds a little
    // (measured: median 10.7 mm, max 27 mm)
    assert!(e.median < 0.013 && e.max < 0.032, "tracking error {e:?}");
    // on a virtual clock every substep applies the newest sample, at most 1 ms old
    assert!(summary.newest_sample_latency_ms.max <= 1.0 + 1e-9);
    assert_eq!(summary.samples.received, 6000);
    // the last sample (t = 5.999 s) arrived after the last substep due (5.998 s)
    assert_eq!(summary.samples.applied + summary.samples.superseded, 5999);
    assert_eq!(summary.realtime.dropped_substeps, 0);
    assert!(summary.realtime.keeping_up);
    // each report is a recordable step: actions in range, states and observations present
    for r in &reports {
        assert!(r.action_delta.iter().all(|a| a.abs() <= 1.0));
        assert!(!r.state_before.is_empty());
        assert!(r.obs_before.contains_key("robot0_eef_pos"));
    }
    // the gripper width follows the master's angle (0.8 rad of 1.047 -> 61 mm)
    let (_, width) = session.goal();
    assert!(
        (width - 0.08 * 0.8 / 60f64.to_radians()).abs() < 1e-6,
        "{width}"
    );
    // the last report's absolute action is its goal
    let last = reports.last().unwrap();
    let p = last.world_from_gripper_goal.translation;
    assert_eq!(&last.action_abs[..3], &[p.x, p.y, p.z]);
}

#[test]
fn a_delta_device_session_gives_exactly_the_states_of_env_step() {
    struct Script(usize);
    impl DeltaDevice for Script {
        fn name(&self) -> &'static str {
            "script"
        }
        fn take_action(&mut self) -> DeltaAction {
            self.0 += 1;
            let s = (self.0 as f64 * 0.3).sin();
            DeltaAction {
                arm: [0.3 * s, -0.2, 0.1 * s, 0.0, 0.05, 0.0],
                gripper: if self.0 > 10 { 1.0 } else { -1.0 },
                reset: false,
            }
        }
    }
    let mut reference = lift_env();
    let mut device = Script(0);
    let mut reference_states = Vec::new();
    for _ in 0..20 {
        let a = device.take_action();
        let mut action = [0.0; 7];
        action[..6].copy_from_slice(&a.arm);
        action[6] = a.gripper;
        reference_states.push(reference.state());
        reference.step(&Action::Delta(action)).unwrap();
    }
    reference_states.push(reference.state());

    let mut session = Session::new(
        lift_env(),
        OperatorInput::Delta(Box::new(Script(0))),
        &virtual_config(),
    )
    .unwrap();
    let t0 = Instant::now();
    let mut states = Vec::new();
    // ticks of 7 ms: control steps close in the middle of ticks
    let mut t = 0u64;
    while states.len() < 20 {
        for r in session.tick(t0 + Duration::from_millis(t)).unwrap().reports {
            states.push(r.state_before);
        }
        t += 7;
    }
    states.truncate(20);
    states.push(session.env().state());
    // the session may have begun step 21: compare the 20 steps' start states exactly
    assert_eq!(&states[..20], &reference_states[..20]);
}

/// A control step's start state and its recorded delta action.
type RecordedStep = (Vec<f64>, [f64; 7]);

/// A master session of `master_goal` on a virtual clock: 3 s of a moving master whose pinch
/// closes at 1.5 s; each control step's start state and recorded delta action.
fn master_session_steps(master_goal: MasterGoal) -> Vec<RecordedStep> {
    let mut config = TeleopConfig::default();
    config.mapping.scale = 0.5;
    config.mapping.operator_presence = OperatorPresence::Always;
    config.mapping.alignment_rate_rad_per_s = 2.0;
    let link = InputLink::new(InputLimits::default());
    let teleop =
        Teleop::with_device(Box::new(ScriptedMaster { link: link.clone() }), &config).unwrap();
    let operate = OperateConfig {
        master_goal,
        ..virtual_config()
    };
    let mut session = Session::new(lift_env(), OperatorInput::Master(teleop), &operate).unwrap();
    let mapping = session.teleop().unwrap().mapping();
    let world_r_operator = session.world_from_camera().rotation * mapping.operator_from_base();
    let base_r_tip = world_r_operator.transpose() * session.env().world_from_gripper().rotation;
    let t0 = Instant::now();
    let mut steps = Vec::new();
    for k in 0..3000u64 {
        let t = k as f64 * 1e-3;
        let now = t0 + Duration::from_secs_f64(t);
        link.push(
            RawInput::pose(&Se3::new(base_r_tip, position_m(t)), 1.0 + t),
            now,
        )
        .unwrap();
        let angle_rad = if t < 1.5 { 0.8 } else { 0.05 };
        link.push(
            RawInput::Gripper {
                angle_rad,
                stamp_secs: 1.0 + t,
            },
            now,
        )
        .unwrap();
        for report in session.tick(now).unwrap().reports {
            assert!(!report.info.diverged);
            steps.push((report.state_before, report.action_delta));
        }
    }
    steps
}

/// Re-executes recorded delta actions from a fresh reset (the session's start): the largest
/// state difference to the recorded start states.
fn replay_error(steps: &[RecordedStep]) -> f64 {
    let mut env = lift_env();
    assert_eq!(
        env.state(),
        steps[0].0,
        "the session starts at the env's reset"
    );
    let mut worst = 0.0f64;
    for pair in steps.windows(2) {
        env.step(&Action::Delta(pair[0].1)).unwrap();
        for (a, b) in env.state().iter().zip(&pair[1].0) {
            worst = worst.max((a - b).abs());
        }
    }
    worst
}

#[test]
fn per_control_step_master_goals_replay_from_their_recorded_actions_bit_for_bit() {
    let held = master_session_steps(MasterGoal::PerControlStep);
    assert_eq!(held.len(), 60, "3 s at 20 Hz");
    // the master moved the arm and closed the fingers: there is something to replay
    let first = &held[0].1;
    let moved = held
        .iter()
        .any(|(_, a)| a[..3].iter().any(|x| x.abs() > 0.1));
    assert!(moved, "the arm was commanded to move: {first:?}");
    assert!(held.iter().any(|(_, a)| a[6] > 0.5) && held.iter().any(|(_, a)| a[6] < -0.5));
    assert_eq!(replay_error(&held), 0.0, "every state bit for bit");

    // the lowest-latency path: its goals change within a step, which no one delta reproduces
    let every = master_session_steps(MasterGoal::EverySubstep);
    assert_eq!(every.len(), 60);
    let drift = replay_error(&every);
    println!("replayed from the recorded actions: per control step 0, every substep {drift:.2e}");
    assert!(drift > 1e-6, "{drift}");
}

#[test]
fn a_stalled_clock_is_reported_and_bounded_not_hidden() {
    let mut session = Session::new(
        lift_env(),
        OperatorInput::Delta(Box::new(crate::teleop::delta::DeltaReplay::new(Vec::new()))),
        &virtual_config(),
    )
    .unwrap();
    let t0 = Instant::now();
    session.tick(t0).unwrap();
    // 1 s of clock time passes at once: at most max_catch_up_substeps run, the rest is given up
    let tick = session.tick(t0 + Duration::from_secs(1)).unwrap();
    assert_eq!(tick.substeps, 25);
    assert_eq!(tick.dropped_substeps, 501 - 1 - 25);
    let rt = session.realtime();
    assert_eq!(rt.dropped_substeps, 475);
    assert_eq!(rt.behind_substeps, 0);
    assert!((rt.lag_secs - 0.948).abs() < 1e-9, "{rt:?}");
    assert!((rt.sim_time_secs - 0.052).abs() < 1e-9);
    // the next full second's window says it is not keeping up
    session.tick(t0 + Duration::from_millis(2000)).unwrap();
    let rt = session.realtime();
    assert!(!rt.keeping_up, "{rt:?}");
    assert!(
        rt.describe().starts_with("NOT keeping up"),
        "{}",
        rt.describe()
    );
}

#[test]
fn a_camera_on_the_robot_cannot_be_the_monitor_camera() {
    let env = lift_env();
    let err = monitor_world_from_camera(env.spec(), "robot0_eye_in_hand").unwrap_err();
    assert!(err.to_string().contains("fixed in the world"), "{err}");
    let err = monitor_world_from_camera(env.spec(), "nope").unwrap_err();
    assert!(err.to_string().contains("agentview"), "{err}");
}

/// Seconds from the master's first sample to following, for a master tip held still at
/// `base_r_tip` (default settings but operator presence), at most `limit_secs` of virtual time.
fn secs_to_following(tip_from_start: Matrix3<f64>, limit_secs: f64) -> Option<(f64, f64)> {
    secs_to_following_from(
        |base_r_tip_start| base_r_tip_start * tip_from_start,
        limit_secs,
    )
}

/// As `secs_to_following`, with the tip's orientation in the MTM base given from the one that
/// maps to the gripper's start.
fn secs_to_following_from(
    base_r_tip_from: impl Fn(Matrix3<f64>) -> Matrix3<f64>,
    limit_secs: f64,
) -> Option<(f64, f64)> {
    let mut config = TeleopConfig::default();
    config.mapping.operator_presence = OperatorPresence::Always;
    let (mut session, link, base_r_tip_start) = scripted_master_session(lift_env(), &config);
    let base_r_tip = base_r_tip_from(base_r_tip_start);
    let t0 = Instant::now();
    let position = Vector3::new(0.1, 0.0, 0.2);
    for k in 0..(limit_secs * 1000.0) as u64 {
        let t = k as f64 * 1e-3;
        let now = t0 + Duration::from_secs_f64(t);
        link.push(
            RawInput::pose(&Se3::new(base_r_tip, position), 1.0 + t),
            now,
        )
        .unwrap();
        for report in session.tick(now).unwrap().reports {
            if let Some(out) = report.teleop.filter(|o| o.state == TeleopState::Following) {
                return Some((t, out.orientation_offset_rad));
            }
        }
    }
    None
}

#[test]
fn following_begins_within_1_5_s_from_any_master_orientation_within_90_deg_of_pointing_down() {
    // a grid of tip orientations: about each tip axis and two diagonals, 0 to 90 deg
    let axes = [
        Vector3::x(),
        Vector3::y(),
        Vector3::z(),
        Vector3::new(1.0, 1.0, 0.0).normalize(),
        Vector3::new(1.0, -1.0, 1.0).normalize(),
    ];
    let mut worst: f64 = 0.0;
    let mut aligned = 0;
    let mut total = 0;
    for axis in axes {
        for sign in [1.0, -1.0] {
            for deg in [30.0, 60.0, 90.0f64] {
                let turn = rotation_about_axis(&axis, sign * deg.to_radians());
                let (secs, offset_rad) = secs_to_following(turn, 3.0)
                    .unwrap_or_else(|| panic!("{deg} deg about {axis:?}: never followed"));
                println!(
                    "{:+.0} deg about {:.2?}: following after {secs:.3} s, offset {:.1} deg",
                    sign * deg,
                    axis.as_slice(),
                    offset_rad.to_degrees()
                );
                worst = worst.max(secs);
                total += 1;
                if offset_rad < 5f64.to_radians() {
                    aligned += 1;
                }
            }
        }
    }
    println!("worst {worst:.3} s; {aligned} of {total} began aligned (within 5 deg)");
    assert!(worst <= 1.5, "worst time to following {worst} s");
    // measured: all 30 within 5 deg (the half-turn choice keeps every turn under 90 deg)
    assert!(aligned >= total - 2, "{aligned} of {total} aligned");
    let (secs, offset) = secs_to_following(Matrix3::identity(), 3.0).unwrap();
    assert!(
        secs < 0.1 && offset < 1e-9,
        "already aligned: {secs} s, {offset} rad"
    );
    // the report that started this: the tip held at the identity in the MTM base (the mapped
    // gripper points away from the table) waited forever; now it follows, with the offset shown
    let (secs, offset) = secs_to_following_from(|_| Matrix3::identity(), 3.0).unwrap();
    println!(
        "tip at the identity: following after {secs:.3} s, offset {:.0} deg",
        offset.to_degrees()
    );
    assert!(secs <= 1.5, "{secs} s");
}
