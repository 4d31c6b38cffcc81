//! The `ros1` backend against real ROS 1 peers: Debian's `roscore` and a `rospy` MTM stand-in
//! (system python3) on 127.0.0.1 stream the scripted trajectory at 1 kHz, and the simulated
//! Panda (Lift, paced to the wall clock) follows it. The backend receives every sample (none
//! lost to our queues), each goal is the hand-computed map, the gripper tracks the mapped
//! trajectory, the Python side receives the gravity-compensation request and the force
//! feedback, and after roscore is stopped and started again the backend reconnects by itself.

#![cfg(feature = "ros1")]

mod support;

use std::time::{Duration, Instant};

use ds4d::operate::{OperateConfig, OperatorInput, Session};
use ds4d::teleop::{BackendKind, OperatorPresence, Teleop, TeleopConfig, TeleopState};
use support::GroupChild;

fn roscore(port: u16, ros_home: &std::path::Path) -> GroupChild {
    support::roscore(port, ros_home)
}

fn mtm_stand_in(port: u16, ros_home: &std::path::Path, seconds: &str) -> GroupChild {
    support::rospy_peer("ros1_mtm.py", &["1000", seconds], port, ros_home)
}

fn wait_for(what: &str, limit: Duration, mut ok: impl FnMut() -> bool) {
    let start = Instant::now();
    while !ok() {
        assert!(start.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn rospy_mtm_at_1khz_gravity_request_and_reconnect_after_roscore_restart() {
    // SAFETY: the only test in this binary; set before any thread of ours reads the environment.
    unsafe { std::env::set_var("ROS_HOSTNAME", "localhost") };
    let port = support::free_port();
    let ros_home = std::env::temp_dir().join(format!("ds4d-ros1-test-{}", std::process::id()));
    std::fs::create_dir_all(&ros_home).unwrap();
    let mut core = roscore(port, &ros_home);

    let mut config = TeleopConfig::default();
    config.backend.kind = BackendKind::Ros1;
    config.backend.ros.master_uri = format!("http://localhost:{port}");
    config.backend.ros.master_check_period_secs = 0.2;
    config.mapping.scale = 0.5;
    config.mapping.alignment_rate_rad_per_s = 20.0;
    config.mapping.operator_presence = OperatorPresence::Pedal;
    let (env, config) = support::lift_env_and_config(config, "agentview");
    let teleop = Teleop::open(&config).unwrap();
    wait_for("the backend to connect", Duration::from_secs(20), || {
        teleop.status(Instant::now()).connected
    });
    let mut session = Session::new(
        env,
        OperatorInput::Master(teleop),
        &OperateConfig::default(),
    )
    .unwrap();

    let mut peer = mtm_stand_in(port, &ros_home, "4");
    let mut wrenches_sent = 0u64;
    let mut moves_sent = 0u64;
    let move_goal = ds4d::spatial::Se3::new(
        ds4d::spatial::rotation_about_axis(&ds4d::spatial::Vector3::z(), 0.5),
        ds4d::spatial::Vector3::new(0.01, -0.02, 0.03),
    );
    let stats = support::follow(&mut session, Duration::from_secs(30), |session, report| {
        // force feedback: a 2 N world-frame contact force, every 5th control step while following
        if report
            .teleop
            .is_some_and(|o| o.state == TeleopState::Following)
            && report.step_index % 5 == 0
            && session
                .teleop()
                .unwrap()
                .send_world_force(ds4d::spatial::Vector3::new(0.0, 0.0, 2.0), 1.0)
                .is_ok()
        {
            wrenches_sent += 1;
        }
        // move_cp (mapping.align = "master" drives the wrist with it): a known pose
        if report.step_index % 7 == 0
            && session
                .teleop()
                .unwrap()
                .device()
                .move_tip(&move_goal)
                .is_ok()
        {
            moves_sent += 1;
        }
        matches!(peer.child.try_wait(), Ok(Some(_)))
    });
    let sent = support::peer_summary(peer);
    support::report_follow("ros1", &stats);
    let mut teleop = session.into_parts().1;
    let teleop = match &mut teleop {
        OperatorInput::Master(t) => t,
        OperatorInput::Delta(_) => unreachable!("a master session"),
    };
    let counters = teleop.device().link().counters();
    println!("ros1 counters: {counters:?}; peer: {sent}");
    let sent_poses = sent["poses"].as_u64().unwrap();
    assert_eq!(sent_poses, 4000);
    assert_eq!(counters.poses_accepted, sent_poses, "every sample received");
    assert_eq!(counters.lost_in_queue, 0);
    assert_eq!(counters.rejected_total(), 0);
    assert!(sent["gravity_requests"].as_u64().unwrap() >= 1);
    assert_eq!(sent["gravity_value"], serde_json::Value::Bool(true));
    // body/servo_cf reached the Python side, as a 2 N force in the tip frame
    assert!(wrenches_sent >= 5, "{wrenches_sent}");
    assert!(sent["wrenches"].as_u64().unwrap() >= 1, "{sent}");
    let norm = sent["last_force_norm_n"].as_f64().unwrap();
    assert!((norm - 2.0).abs() < 1e-9, "{norm}");
    // move_cp reached it as that pose (quaternion x, y, z, w)
    assert!(moves_sent >= 5, "{moves_sent}");
    assert!(sent["moves"].as_u64().unwrap() >= 1, "{sent}");
    let last: Vec<f64> = sent["last_move"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let expected = [0.01, -0.02, 0.03, 0.0, 0.0, 0.25f64.sin(), 0.25f64.cos()];
    for (got, want) in last.iter().zip(expected) {
        assert!((got - want).abs() < 1e-9, "{last:?}");
    }
    support::assert_sim_followed("ros1", &stats);
    let rate = stats.summary.message_rate_hz;
    // the sender paces itself at 1 kHz; a loaded machine may slow it, never speed it up
    assert!((500.0..1100.0).contains(&rate), "rate {rate} Hz");
    let status = teleop.status(Instant::now());
    let latency = status
        .transport_latency_secs
        .expect("stamped messages give a latency");
    println!(
        "ros1 publish->receive latency (mean of the last second) {:.3} ms",
        latency * 1e3
    );
    // a sanity bound on the stamps (loopback delivery takes ~0.05 ms; scheduling may add more)
    assert!(latency < 0.1, "latency {latency} s");

    // the master goes away: the backend notices and the robot holds
    core.stop(Duration::from_secs(10));
    wait_for(
        "the backend to notice the master is gone",
        Duration::from_secs(10),
        || !teleop.status(Instant::now()).connected,
    );
    let out = support::drive(teleop, Duration::from_millis(200), |_, _| false)
        .last
        .unwrap();
    assert_eq!(out.state, TeleopState::InputStale);

    // and comes back: reconnect without a restart, and the new stream arrives
    let _core = roscore(port, &ros_home);
    wait_for("the backend to reconnect", Duration::from_secs(30), || {
        teleop.status(Instant::now()).connected
    });
    teleop.device().link().enable_receipt_log(20_000);
    let mut peer = mtm_stand_in(port, &ros_home, "1");
    let mut stats = support::drive(teleop, Duration::from_secs(30), |_, _| {
        matches!(peer.child.try_wait(), Ok(Some(_)))
    });
    stats.attribute(&teleop.device().link().take_receipt_log());
    let sent_again = support::peer_summary(peer);
    support::report("ros1 after restart", &stats);
    let counters = teleop.device().link().counters();
    println!("ros1 counters after restart: {counters:?}");
    assert_eq!(counters.connects, 2);
    assert_eq!(
        counters.poses_accepted,
        sent_poses + sent_again["poses"].as_u64().unwrap()
    );
    assert_eq!(counters.lost_in_queue, 0);
    assert!(stats.following_steps > 300);
    assert!(stats.max_position_error_m < 1e-6);
    let _ = std::fs::remove_dir_all(&ros_home);
}
