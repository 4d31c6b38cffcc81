//! ds4d as the SimulatorNode over ROS 2, against a real DDS peer: a Cyclone DDS participant
//! (tests/peers/ros2_sim_listener.py) with ROS 2's type names, inside a private network namespace
//! (`unshare -n`, loopback only). The Lift session, driven by a delta stream, publishes at 100 Hz:
//! the listener gets the joint states at that rate with the final positions, the gripper pose,
//! `/tf` for every link and task body, the transient-local URDF and task state, and both
//! cameras' images at 10 Hz, each exactly the render of the state published with it. And a
//! Cyclone DDS InterfaceNode drives the gripper through `--input ros2-goal`.

#![cfg(feature = "ros2")]

mod support;

use std::process::{Command, Stdio};
use std::time::Duration;

use ds4d::operate::{OperateConfig, OperatorInput, Session};
use ds4d::simnode::{SimNodeBackend, SimNodeConfig, SimulatorNode};
use ds4d::teleop::delta::{DeltaAction, DeltaReplay};
use support::GroupChild;

const TEST_NAME: &str = "cyclonedds_reads_the_simulator_node_in_a_private_network_namespace";

#[test]
fn cyclonedds_reads_the_simulator_node_in_a_private_network_namespace() {
    if support::rerun_in_private_namespace(TEST_NAME) {
        return;
    }
    let python = support::dds_python();

    let env = ds4d::env::Env::new(
        ds4d::tasks::load_builtin("lift").unwrap(),
        ds4d::env::EnvConfig::default(),
        0,
    )
    .unwrap();
    let moving = DeltaAction {
        arm: [0.0, 0.5, 0.0, 0.0, 0.0, 0.0],
        gripper: -1.0,
        reset: false,
    };
    let actions = (0..20).map(|k| (k as f64 * 0.05, moving)).collect();
    let input = OperatorInput::Delta(Box::new(DeltaReplay::new(actions)));
    let mut session = Session::new(env, input, &OperateConfig::default()).unwrap();
    let node = SimulatorNode::open(
        &SimNodeConfig {
            backend: SimNodeBackend::Ros2,
            rate_hz: 100.0,
            ..SimNodeConfig::default()
        },
        ds4d::model::PANDA_URDF.to_string(),
    )
    .unwrap();
    session.attach_sim_node(node);
    let image_dir = std::env::temp_dir().join(format!("ds4d-simnode2-{}", std::process::id()));
    std::fs::create_dir_all(&image_dir).unwrap();
    let listener = GroupChild::spawn(
        "ros2_sim_listener.py",
        Command::new(python)
            .arg(support::peers_dir().join("ros2_sim_listener.py"))
            .arg("2.0")
            .arg(&image_dir)
            .env("CYCLONEDDS_URI", support::CYCLONE_CONFIG)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit()),
    );
    session
        .run_for(Duration::from_secs(6), |_, _| false)
        .unwrap();
    let realtime = session.realtime();
    let status = session.sim_node().unwrap().status();
    let final_q = session.env().world().robot_q().to_vec();
    let heard = support::peer_summary(listener);
    println!(
        "SimulatorNode (ROS 2) {status:?}, {}; listener {heard}",
        realtime.describe()
    );

    let rate =
        heard["joint_states_in_window"].as_f64().unwrap() / heard["window_s"].as_f64().unwrap();
    assert!(
        // 100 Hz of sim time; a catch-up after a stall (a busy machine) bunches a few stamps
        (90.0..=105.0).contains(&rate),
        "{rate} joint states per second"
    );
    let names = heard["names"].as_array().unwrap();
    assert_eq!(names.len(), 9);
    assert_eq!(names[6], "panda_joint7");
    let last_q: Vec<f64> = heard["last_q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (got, want) in last_q.iter().zip(&final_q) {
        assert!((got - want).abs() < 1e-3, "{last_q:?} vs {final_q:?}");
    }
    assert_eq!(heard["last_pose"][3], "world");
    let frames: Vec<&str> = heard["tf_frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    for frame in [
        "panda_link0",
        "panda_link7",
        "panda_rightfinger",
        "cube",
        "table",
    ] {
        assert!(frames.contains(&frame), "{frame} not in {frames:?}");
    }
    assert!((heard["tf_cube"][2].as_f64().unwrap() - 0.82).abs() < 0.01);
    assert_eq!(heard["description_is_panda"], true);
    assert_eq!(heard["task_state"]["task"], "lift");
    // both cameras at 10 Hz over DDS (196 kB a message), each the render of its state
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
    let _ = std::fs::remove_dir_all(&image_dir);
    assert!(realtime.realtime_factor > 0.95, "{}", realtime.describe());
    assert_eq!(realtime.dropped_substeps, 0, "{}", realtime.describe());
}

#[test]
fn a_cyclonedds_interface_node_drives_the_gripper_along_its_goals() {
    use ds4d::teleop::{BackendKind, Teleop, TeleopConfig};
    if support::rerun_in_private_namespace(
        "a_cyclonedds_interface_node_drives_the_gripper_along_its_goals",
    ) {
        return;
    }
    let env = ds4d::env::Env::new(
        ds4d::tasks::load_builtin("lift").unwrap(),
        ds4d::env::EnvConfig::default(),
        0,
    )
    .unwrap();
    let start = env.world_from_gripper().translation;
    let mut config = TeleopConfig::default();
    config.backend.kind = BackendKind::Ros2Goal;
    config.backend.ros.loopback_only = true;
    let teleop = Teleop::open(&config).unwrap();
    assert_eq!(teleop.device().name(), "ros2-goal");
    let mut session = Session::new(
        env,
        OperatorInput::Master(teleop),
        &OperateConfig::default(),
    )
    .unwrap();
    let mut streamer = GroupChild::spawn(
        "ros2_goal_streamer.py",
        Command::new(support::dds_python())
            .arg(support::peers_dir().join("ros2_goal_streamer.py"))
            .args(["100", "4"])
            .args(start.iter().map(|v| format!("{v:.9}")))
            .env("CYCLONEDDS_URI", support::CYCLONE_CONFIG)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit()),
    );
    let followed =
        support::follow_goal_stream(&mut session, &mut streamer, Duration::from_secs(40));
    let sent = support::peer_summary(streamer);
    support::check_goal_circle("ros2-goal", start, &followed, &sent, session);
}
