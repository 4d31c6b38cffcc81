//! ds4d as the SimulatorNode over ROS 1, against real peers: Debian's roscore and a rospy
//! listener (tests/peers/ros1_sim_listener.py). The Lift session, driven by a delta stream and
//! paced to the wall clock, publishes at 100 Hz: the listener gets joint states at that rate with
//! the Panda's 9 joint names and the final joint positions, the gripper pose in `world`, `/tf`
//! for every URDF link and task body, the latched URDF and task state, and both cameras' images
//! at 10 Hz, each exactly the offscreen render of the state published with it; the simulation
//! keeps up with real time while publishing and drawing.

#![cfg(feature = "ros1")]

mod support;

use std::time::{Duration, Instant};

use ds4d::operate::{OperateConfig, OperatorInput, Session};
use ds4d::simnode::{SimNodeConfig, SimulatorNode};
use ds4d::teleop::delta::{DeltaAction, DeltaReplay};

#[test]
fn rospy_reads_joint_states_tf_and_the_urdf_at_the_configured_rate() {
    let ros_home = std::env::temp_dir().join(format!("ds4d-simnode-test-{}", std::process::id()));
    std::fs::create_dir_all(&ros_home).unwrap();
    let (_core, port) = support::start_roscore(&ros_home);

    let env = ds4d::env::Env::new(
        ds4d::tasks::load_builtin("lift").unwrap(),
        ds4d::env::EnvConfig::default(),
        0,
    )
    .unwrap();
    // 1 s moving +x, then still (so the last published state is the final one)
    let moving = DeltaAction {
        arm: [0.5, 0.0, 0.0, 0.0, 0.0, 0.0],
        gripper: -1.0,
        reset: false,
    };
    let actions = (0..20).map(|k| (k as f64 * 0.05, moving)).collect();
    let input = OperatorInput::Delta(Box::new(DeltaReplay::new(actions)));
    let mut session = Session::new(env, input, &OperateConfig::default()).unwrap();
    let node = open_node(port);
    let deadline = Instant::now() + Duration::from_secs(20);
    while !node.status().connected {
        assert!(
            Instant::now() < deadline,
            "never connected: {:?}",
            node.status()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    session.attach_sim_node(node);
    let image_dir = ros_home.join("images");
    std::fs::create_dir_all(&image_dir).unwrap();
    let listener = support::rospy_peer(
        "ros1_sim_listener.py",
        &["2.0", image_dir.to_str().unwrap()],
        port,
        &ros_home,
    );
    session
        .run_for(Duration::from_secs(5), |_, _| false)
        .unwrap();
    let realtime = session.realtime();
    let status = session.sim_node().unwrap().status();
    let final_q = session.env().world().robot_q().to_vec();
    let final_gripper = session.env().world_from_gripper();
    let heard = support::peer_summary(listener);
    println!(
        "SimulatorNode {status:?}, {}; listener {heard}",
        realtime.describe()
    );

    // joint states at the configured rate, the Panda's names, the final positions
    let in_window = heard["joint_states_in_window"].as_f64().unwrap();
    let rate = in_window / heard["window_s"].as_f64().unwrap();
    assert!(
        // 100 Hz of sim time; a catch-up after a stall (a busy machine) bunches a few stamps
        (90.0..=105.0).contains(&rate),
        "{rate} joint states per second"
    );
    let names: Vec<&str> = heard["names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert_eq!(names.len(), 9);
    assert_eq!(names[0], "panda_joint1");
    assert_eq!(names[8], "panda_finger_joint2");
    let last_q: Vec<f64> = heard["last_q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (got, want) in last_q.iter().zip(&final_q) {
        assert!((got - want).abs() < 1e-3, "{last_q:?} vs {final_q:?}");
    }
    // the gripper moved along +x and was published where it ended
    let pose = heard["last_pose"].as_array().unwrap();
    assert_eq!(pose[7], "world");
    assert!((pose[0].as_f64().unwrap() - final_gripper.translation.x).abs() < 2e-3);
    // /tf: every URDF link and every task body, in world
    let frames: Vec<&str> = heard["tf_frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    for frame in [
        "panda_link0",
        "panda_link7",
        "panda_hand",
        "panda_leftfinger",
        "cube",
        "table",
    ] {
        assert!(frames.contains(&frame), "{frame} not in {frames:?}");
    }
    let cube = heard["tf_cube"].as_array().unwrap();
    assert_eq!(cube[3], "world");
    assert!((cube[2].as_f64().unwrap() - 0.82).abs() < 0.01, "{cube:?}");
    assert_eq!(heard["description_is_panda"], true);
    assert_eq!(heard["task_state"]["task"], "lift");
    assert_eq!(heard["task_state"]["success"], false);
    assert!(status.frames_published >= 400, "{status:?}");
    // both cameras at 10 Hz, each image the render of the state published with it
    #[cfg(feature = "gui")]
    {
        let differences = support::check_published_images(
            &heard,
            &image_dir,
            session.env(),
            10.0,
            (256, 256),
            &status,
        );
        println!(
            "images: (camera, bytes differing from the render of the published state, mean abs \
             difference from the final state's dataset render) {differences:?}"
        );
    }
    let _ = std::fs::remove_dir_all(&ros_home);
    // publishing did not slow the simulation
    assert!(realtime.realtime_factor > 0.95, "{}", realtime.describe());
    assert_eq!(realtime.dropped_substeps, 0, "{}", realtime.describe());
}

#[test]
fn a_rospy_interface_node_drives_the_gripper_along_its_goals() {
    use ds4d::teleop::{BackendKind, Teleop, TeleopConfig};
    let ros_home = std::env::temp_dir().join(format!("ds4d-goal-test-{}", std::process::id()));
    std::fs::create_dir_all(&ros_home).unwrap();
    let (_core, port) = support::start_roscore(&ros_home);

    let env = ds4d::env::Env::new(
        ds4d::tasks::load_builtin("lift").unwrap(),
        ds4d::env::EnvConfig::default(),
        0,
    )
    .unwrap();
    let start = env.world_from_gripper().translation;
    let mut config = TeleopConfig::default();
    config.backend.kind = BackendKind::Ros1Goal;
    config.backend.ros.master_uri = format!("http://localhost:{port}");
    let teleop = Teleop::open(&config).unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while !teleop.status(Instant::now()).connected {
        assert!(Instant::now() < deadline, "never connected");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(teleop.device().name(), "ros1-goal");
    let mut session = Session::new(
        env,
        OperatorInput::Master(teleop),
        &OperateConfig::default(),
    )
    .unwrap();
    let centre: Vec<String> = start.iter().map(|v| format!("{v:.9}")).collect();
    let mut args = vec!["100", "4"];
    args.extend(centre.iter().map(String::as_str));
    let mut streamer = support::rospy_peer("ros1_goal_streamer.py", &args, port, &ros_home);
    let followed =
        support::follow_goal_stream(&mut session, &mut streamer, Duration::from_secs(30));
    let sent = support::peer_summary(streamer);
    support::check_goal_circle("ros1-goal", start, &followed, &sent, session);
}

#[test]
fn teleop_headless_publishes_state_and_images_from_the_command_line() {
    let ros_home = std::env::temp_dir().join(format!("ds4d-simnode-cli-{}", std::process::id()));
    std::fs::create_dir_all(&ros_home).unwrap();
    let (_core, port) = support::start_roscore(&ros_home);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ds4d"))
        .args([
            "teleop",
            "headless",
            "--input",
            "udp",
            "--task",
            "lift",
            "--duration-secs",
            "4",
            "--publish-ros1",
            "--master-uri",
            &format!("http://localhost:{port}"),
            "--publish-rate-hz",
            "50",
            "--publish-camera-rate-hz",
            "5",
            "--publish-image-size",
            "128x96",
            "--json",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let node = &summary["sim_node"];
    println!("teleop headless --publish-ros1: {node}");
    assert_eq!(node["connected"], true, "{node}");
    // 4 s at 50 Hz, less the connection's start (1-2 s on a loaded machine; the rate itself
    // is the rospy test's)
    let frames = node["frames_published"].as_u64().unwrap();
    assert!((80..=201).contains(&frames), "{node}");
    // 5 Hz, less the renderer's start
    let images = node["images_published"].as_u64().unwrap();
    assert!((4..=21).contains(&images), "{node}");
    assert!(
        node["cameras"].as_str().unwrap().contains("128x96, 5 Hz"),
        "{node}"
    );
    // a bad setting is refused before anything runs
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_ds4d"))
        .args([
            "teleop",
            "headless",
            "--input",
            "udp",
            "--task",
            "lift",
            "--publish-ros1",
            "--publish-camera-rate-hz",
            "NaN",
        ])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(
        stderr.contains("camera_rate_hz must be in [0, 100]"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&ros_home);
}

/// A "master" that accepts connections and never answers (a hung rosmaster: XML-RPC has no
/// deadline of its own) holds no attempt for ever: the status names the stall and the attempt,
/// and once a real roscore is on that port the node connects and publishes.
#[test]
fn a_master_that_never_answers_is_retried_and_a_real_one_then_connects() {
    let stalling = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = stalling.local_addr().unwrap().port();
    stalling.set_nonblocking(true).unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stopping = stop.clone();
    let stall = std::thread::spawn(move || {
        // accept and hold every connection open without a reply; the port is free again once
        // this returns (the listener and the connections dropped)
        let mut held = Vec::new();
        while !stopping.load(std::sync::atomic::Ordering::Relaxed) {
            match stalling.accept() {
                Ok((stream, _)) => held.push(stream),
                Err(_) => std::thread::sleep(Duration::from_millis(5)),
            }
        }
        held.len()
    });
    let node = open_node(port);
    let deadline = Instant::now() + Duration::from_secs(30);
    let stalled = loop {
        let status = node.status();
        assert!(!status.connected, "{status:?}");
        if status.detail.contains("attempt 2") {
            break status;
        }
        assert!(Instant::now() < deadline, "no second attempt: {status:?}");
        std::thread::sleep(Duration::from_millis(20));
    };
    println!("stalled master: {}", stalled.detail);
    assert!(
        stalled.detail.contains("did not answer") || stalled.detail.contains("took over"),
        "{stalled:?}"
    );

    // the stalled "master" goes, a real one takes the port
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let connections = stall.join().unwrap();
    assert!(
        connections >= 1,
        "{connections} connections reached the stalled port"
    );
    let ros_home =
        std::env::temp_dir().join(format!("ds4d-simnode-stall-test-{}", std::process::id()));
    std::fs::create_dir_all(&ros_home).unwrap();
    let started = Instant::now();
    let _core = support::roscore(port, &ros_home);
    let deadline = Instant::now() + Duration::from_secs(30);
    while !node.status().connected {
        assert!(
            Instant::now() < deadline,
            "never connected to the real master: {:?}",
            node.status()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    println!(
        "connected {:.1} s after roscore started: {}",
        started.elapsed().as_secs_f64(),
        node.status().detail
    );
    assert!(node.status().detail.starts_with("publishing under"));
}

/// A SimulatorNode at 100 Hz for the ROS master on localhost:`port`.
fn open_node(port: u16) -> SimulatorNode {
    SimulatorNode::open(
        &SimNodeConfig {
            master_uri: format!("http://localhost:{port}"),
            rate_hz: 100.0,
            ..SimNodeConfig::default()
        },
        ds4d::model::PANDA_URDF.to_string(),
    )
    .unwrap()
}
