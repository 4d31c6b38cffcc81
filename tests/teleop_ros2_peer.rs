//! The `ros2` backend against a real DDS peer: a Cyclone DDS (PyPI) MTM stand-in with ROS 2's
//! type names streams the scripted trajectory at 1 kHz with a reliable writer (our reader is
//! best-effort, which must still match), inside a private network namespace (`unshare -n`,
//! loopback only) so no discovery traffic leaves the machine. The simulated Panda (Lift, paced
//! to the wall clock) follows the stream: the backend receives every sample (none lost), each
//! goal is the hand-computed map, the gripper tracks the mapped trajectory, the peer gets the
//! gravity-compensation request, and a peer that goes away and comes back is picked up again
//! without a restart.

#![cfg(feature = "ros2")]

mod support;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ds4d::operate::{OperateConfig, OperatorInput, Session};
use ds4d::teleop::{BackendKind, OperatorPresence, Teleop, TeleopConfig, TeleopState};
use support::GroupChild;

const TEST_NAME: &str = "cyclonedds_mtm_at_1khz_in_a_private_network_namespace";

fn mtm_stand_in(seconds: &str) -> GroupChild {
    GroupChild::spawn(
        "ros2_mtm.py",
        Command::new(support::dds_python())
            .arg(support::peers_dir().join("ros2_mtm.py"))
            .args(["1000", seconds])
            .env("CYCLONEDDS_URI", support::CYCLONE_CONFIG)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit()),
    )
}

#[test]
fn cyclonedds_mtm_at_1khz_in_a_private_network_namespace() {
    if support::rerun_in_private_namespace(TEST_NAME) {
        return;
    }

    let mut config = TeleopConfig::default();
    config.backend.kind = BackendKind::Ros2;
    config.backend.ros.loopback_only = true;
    config.mapping.scale = 0.5;
    config.mapping.alignment_rate_rad_per_s = 20.0;
    config.mapping.operator_presence = OperatorPresence::Pedal;
    let (env, config) = support::lift_env_and_config(config, "agentview");
    let teleop = Teleop::open(&config).unwrap();
    let mut session = Session::new(
        env,
        OperatorInput::Master(teleop),
        &OperateConfig::default(),
    )
    .unwrap();

    let mut peer = mtm_stand_in("4");
    // move_cp and body/servo_cf (align = "master", force feedback) as the peer must read them
    let move_goal = ds4d::spatial::Se3::new(
        ds4d::spatial::rotation_about_axis(&ds4d::spatial::Vector3::z(), 0.5),
        ds4d::spatial::Vector3::new(0.01, -0.02, 0.03),
    );
    let (mut moves_sent, mut wrenches_sent) = (0u64, 0u64);
    let stats = support::follow(&mut session, Duration::from_secs(60), |session, report| {
        if report.step_index % 7 == 0 {
            let teleop = session.teleop().unwrap();
            moves_sent += u64::from(teleop.device().move_tip(&move_goal).is_ok());
            let force = ds4d::spatial::Vector3::new(0.0, 1.5, 0.0);
            wrenches_sent += u64::from(teleop.send_body_wrench(force, force * 0.0).is_ok());
        }
        matches!(peer.child.try_wait(), Ok(Some(_)))
    });
    let sent = support::peer_summary(peer);
    support::report_follow("ros2", &stats);
    let teleop = session.teleop_mut().unwrap();
    let counters = teleop.device().link().counters();
    println!("ros2 counters: {counters:?}; peer: {sent}");
    let sent_poses = sent["poses"].as_u64().unwrap();
    assert_eq!(sent_poses, 4000);
    assert_eq!(counters.poses_accepted, sent_poses, "every sample received");
    assert_eq!(counters.lost_in_queue, 0);
    assert_eq!(counters.rejected_total(), 0);
    assert!(counters.pedal_events >= 2, "latched pedals arrive");
    assert!(sent["gravity_requests"].as_u64().unwrap() >= 1);
    assert_eq!(sent["gravity_value"], serde_json::Value::Bool(true));
    assert!(
        moves_sent >= 5 && wrenches_sent >= 5,
        "{moves_sent} {wrenches_sent}"
    );
    assert!(sent["moves"].as_u64().unwrap() >= 1, "{sent}");
    assert!(sent["wrenches"].as_u64().unwrap() >= 1, "{sent}");
    let numbers = |key: &str| -> Vec<f64> {
        sent[key]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    let expected = [0.01, -0.02, 0.03, 0.0, 0.0, 0.25f64.sin(), 0.25f64.cos()];
    for (got, want) in numbers("last_move").iter().zip(expected) {
        assert!((got - want).abs() < 1e-9, "{sent}");
    }
    assert_eq!(numbers("last_force"), vec![0.0, 1.5, 0.0]);
    support::assert_sim_followed("ros2", &stats);
    let rate = stats.summary.message_rate_hz;
    // the sender paces itself at 1 kHz; a loaded machine may slow it, never speed it up
    assert!((500.0..1100.0).contains(&rate), "rate {rate} Hz");

    // the peer is gone: the robot holds; a new peer is matched without restarting anything
    let out = support::drive(teleop, Duration::from_millis(300), |_, _| false)
        .last
        .unwrap();
    assert_eq!(out.state, TeleopState::InputStale);
    teleop.device().link().enable_receipt_log(20_000);
    let mut peer = mtm_stand_in("1");
    let mut stats = support::drive(teleop, Duration::from_secs(60), |_, _| {
        matches!(peer.child.try_wait(), Ok(Some(_)))
    });
    stats.attribute(&teleop.device().link().take_receipt_log());
    let sent_again = support::peer_summary(peer);
    support::report("ros2 after the peer came back", &stats);
    let counters = teleop.device().link().counters();
    assert_eq!(
        counters.poses_accepted,
        sent_poses + sent_again["poses"].as_u64().unwrap()
    );
    assert_eq!(counters.lost_in_queue, 0);
    assert!(stats.following_steps > 300);
    assert!(teleop.status(Instant::now()).counters.connects >= 1);
}
