//! The `udp` backend against a real peer: a Python sawSocketStreamer stand-in on 127.0.0.1
//! streams the scripted trajectory at 1 kHz with bad datagrams mixed in, and the simulated Panda
//! (Lift, paced to the wall clock, the newest target at every 2 ms substep) follows it: every
//! good sample is received, every bad one rejected and counted, none lost, each goal is the
//! hand-computed map of its sample, and the gripper tracks the mapped trajectory.

mod support;

use std::process::{Command, Stdio};
use std::time::Duration;

use ds4d::operate::{OperateConfig, OperatorInput, Session};
use ds4d::teleop::{BackendKind, OperatorFramePreset, Teleop, TeleopConfig, TeleopState};

#[test]
fn udp_streamer_at_1khz_with_malformed_packets() {
    let port = support::free_port();
    let mut config = TeleopConfig::default();
    config.backend.kind = BackendKind::Udp;
    config.backend.udp.bind = format!("127.0.0.1:{port}");
    config.mapping.scale = 0.5;
    config.mapping.operator_frame = OperatorFramePreset::Hrsv;
    config.mapping.alignment_rate_rad_per_s = 20.0;
    let (env, config) = support::lift_env_and_config(config, "agentview");
    let teleop = Teleop::open(&config).unwrap();
    let mut session = Session::new(
        env,
        OperatorInput::Master(teleop),
        &OperateConfig::default(),
    )
    .unwrap();

    let mut streamer = Command::new("python3")
        .arg(support::peers_dir().join("udp_streamer.py"))
        .args([port.to_string(), "1000".into(), "4".into()])
        .stdout(Stdio::piped())
        .spawn()
        .expect("python3 runs tests/peers/udp_streamer.py");
    let stats = support::follow(&mut session, Duration::from_secs(20), |_, _| {
        matches!(streamer.try_wait(), Ok(Some(_)))
    });
    // let the last datagrams land
    std::thread::sleep(Duration::from_millis(100));
    let output = streamer.wait_with_output().unwrap();
    assert!(output.status.success());
    let sent: serde_json::Value =
        serde_json::from_slice(&output.stdout).expect("the streamer's JSON summary");
    support::report_follow("udp", &stats);
    let teleop = session.teleop_mut().unwrap();
    let counters = teleop.device().link().counters();
    println!("udp counters: {counters:?}; sent: {sent}");

    assert_eq!(counters.poses_accepted, sent["poses"].as_u64().unwrap());
    assert_eq!(
        counters.grippers_accepted,
        sent["grippers"].as_u64().unwrap()
    );
    assert_eq!(
        counters.rejected_malformed,
        sent["malformed"].as_u64().unwrap()
    );
    assert_eq!(
        counters.rejected_non_finite,
        sent["non_finite"].as_u64().unwrap()
    );
    assert_eq!(
        counters.rejected_not_orthonormal,
        sent["not_orthonormal"].as_u64().unwrap()
    );
    assert_eq!(counters.rejected_invalid, sent["invalid"].as_u64().unwrap());
    assert_eq!(counters.rejected_jump, sent["jump"].as_u64().unwrap());
    assert_eq!(counters.relocations, 0);
    assert_eq!(counters.lost_in_queue, 0);
    assert!(counters.pedal_events >= 2);
    support::assert_sim_followed("udp", &stats);
    let rate = stats.summary.message_rate_hz;
    // the sender paces itself at 1 kHz; a loaded machine may slow it, never speed it up
    assert!((500.0..1100.0).contains(&rate), "rate {rate} Hz");

    // the stream stopped: the robot holds and says why
    let out = support::drive(teleop, Duration::from_millis(300), |_, _| false)
        .last
        .unwrap();
    assert_eq!(out.state, TeleopState::InputStale);
    assert!(out.sample_age_secs.unwrap() > 0.1);
    assert_eq!(out.state.reason(), "holding: no recent master input");
    let status = teleop.status(std::time::Instant::now());
    assert!(status.last_message_age_secs.unwrap() > 0.1);
}
