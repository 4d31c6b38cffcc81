//! `mapping.align = "master"` against a real peer: a Python MTM stand-in on 127.0.0.1
//! (tests/peers/udp_aligning_master.py) streams its tip at 1 kHz and turns its wrist toward each
//! `move_cp` goal at 2 rad/s until a `body/servo_cf` frees it. From start orientations up to
//! 90 deg away from the one that maps to the gripper pointing down, following begins aligned
//! (no orientation offset) within 1.5 s of the first sample, the robot's goal does not turn
//! while the master aligns (at engagement it moves by at most the 5 deg start tolerance), and the
//! wrist is freed once following begins.

mod support;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ds4d::spatial::{Matrix3, Se3, Vector3, axis_angle_to_matrix, matrix_to_axis_angle};
use ds4d::teleop::{AlignMode, BackendKind, Teleop, TeleopConfig, TeleopState};

fn angle(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    matrix_to_axis_angle(&(a.transpose() * b)).norm()
}

#[test]
fn the_master_is_driven_to_the_grippers_orientation_and_following_starts_aligned() {
    // the robot's gripper pointing down above the table, as at every task's start
    let robot = Se3::new(
        Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)),
        Vector3::new(-0.1, 0.0, 1.0),
    );
    let mut times = Vec::new();
    for (axis, degrees) in [
        (Vector3::x(), 0.0f64),
        (Vector3::x(), 45.0),
        (Vector3::y(), -60.0),
        (Vector3::z(), 90.0),
        (Vector3::new(1.0, 1.0, 0.0).normalize(), 90.0),
        (Vector3::new(0.0, 1.0, -1.0).normalize(), 75.0),
    ] {
        let port = support::free_port();
        let mut config = TeleopConfig::default();
        config.backend.kind = BackendKind::Udp;
        config.backend.udp.bind = format!("127.0.0.1:{port}");
        config.mapping.align = AlignMode::Master;
        let mut teleop = Teleop::open(&config).unwrap();
        let aligned = teleop.mapping().base_r_tip_for(&robot.rotation);
        let start = aligned * axis_angle_to_matrix(&(axis * degrees.to_radians()));
        let rows: Vec<String> = (0..3)
            .flat_map(|i| (0..3).map(move |j| (i, j)))
            .map(|(i, j)| format!("{:.15}", start[(i, j)]))
            .collect();
        let master = Command::new("python3")
            .arg(support::peers_dir().join("udp_aligning_master.py"))
            .args([port.to_string(), "2.5".to_string()])
            .args(&rows)
            .stdout(Stdio::piped())
            .spawn()
            .expect("python3 runs tests/peers/udp_aligning_master.py");
        let began = Instant::now();
        let mut first_sample: Option<Instant> = None;
        let mut followed_at = None;
        let mut offset = f64::NAN;
        let mut robot_turned = 0.0f64;
        let mut engage_jump = f64::NAN;
        let mut reasons = Vec::new();
        while began.elapsed() < Duration::from_secs(3) && followed_at.is_none() {
            let now = Instant::now();
            let out = teleop.update(now, &robot);
            if out.state != TeleopState::InputStale {
                first_sample.get_or_insert(now);
            }
            let turned = angle(&out.world_from_gripper_goal.rotation, &robot.rotation);
            if out.state == TeleopState::Following {
                // the master is within the start tolerance of the gripper: at most that jump
                engage_jump = turned;
            } else {
                robot_turned = robot_turned.max(turned);
            }
            if reasons.last() != Some(&out.reason()) {
                reasons.push(out.reason());
            }
            if out.state == TeleopState::Following {
                followed_at = Some(now);
                offset = out.orientation_offset_rad;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        // let the freeing wrench land, then read the stand-in's log
        let out = master.wait_with_output().unwrap();
        assert!(out.status.success());
        let log: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let first = first_sample.expect("samples arrived");
        let secs = followed_at
            .map(|t| t.saturating_duration_since(first).as_secs_f64())
            .unwrap_or(f64::INFINITY);
        println!(
            "start {degrees:.0} deg about {axis:?}: following after {secs:.3} s, offset {:.2} deg, \
             robot goal turned {:.2} deg while aligning, {:.2} deg at engagement; states \
             {reasons:?}; master {log}",
            offset.to_degrees(),
            robot_turned.to_degrees(),
            engage_jump.to_degrees()
        );
        assert!(secs <= 1.5, "{secs} s to follow");
        // aligned by the master, not by the timeout's relative fallback
        assert!(offset < 1e-9, "offset {offset}");
        assert!(robot_turned < 1e-9, "the robot turned {robot_turned} rad");
        assert!(engage_jump <= config.mapping.start_orientation_tolerance_rad + 1e-9);
        if degrees > 0.0 {
            assert_eq!(log["moves"], 1, "one move_cp per alignment");
            assert!(
                log["released_at"].is_number(),
                "the wrist was never freed: {log}"
            );
            assert!(
                reasons
                    .iter()
                    .any(|r| r.starts_with("aligning the master's wrist")),
                "{reasons:?}"
            );
        }
        assert_eq!(log["malformed"], 0);
        times.push(secs);
    }
    println!("align = master, time to follow: {times:?} s");
}

#[test]
fn a_master_that_cannot_be_moved_is_refused_for_align_master() {
    let mut config = TeleopConfig::default();
    config.backend.kind = BackendKind::Replay;
    config.backend.replay_file = support::peers_dir()
        .join("trajectory.py")
        .display()
        .to_string();
    config.mapping.align = AlignMode::Master;
    let error = Teleop::open(&config).unwrap_err().to_string();
    assert!(error.contains("cannot be moved"), "{error}");
}
