//! The `udp` backend against a real peer: a Python sawSocketStreamer stand-in on 127.0.0.1
//! streams the scripted trajectory at 1 kHz with bad datagrams mixed in; every good sample is
//! received, every bad one rejected and counted, and the mapping tracks the hand-computed map.

mod support;

use std::process::{Command, Stdio};
use std::time::Duration;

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
    let mut teleop = Teleop::open(&config).unwrap();
    teleop.device().link().enable_receipt_log(20_000);

    let mut streamer = Command::new("python3")
        .arg(support::peers_dir().join("udp_streamer.py"))
        .args([port.to_string(), "1000".into(), "3".into()])
        .stdout(Stdio::piped())
        .spawn()
        .expect("python3 runs tests/peers/udp_streamer.py");
    let mut stats = support::drive(&mut teleop, Duration::from_secs(15), |_, _| {
        matches!(streamer.try_wait(), Ok(Some(_)))
    });
    stats.attribute(&teleop.device().link().take_receipt_log());
    // let the last datagrams land
    std::thread::sleep(Duration::from_millis(100));
    let output = streamer.wait_with_output().unwrap();
    assert!(output.status.success());
    let sent: serde_json::Value =
        serde_json::from_slice(&output.stdout).expect("the streamer's JSON summary");
    support::report("udp", &stats);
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
    assert!(counters.pedal_events >= 2);

    assert!(stats.following_steps > 1000, "{stats:?}");
    assert!(
        stats.max_position_error_m < 1e-6,
        "{}",
        stats.max_position_error_m
    );
    assert!(stats.max_rotation_error_rad < 1e-6);
    let rate = support::percentile(&stats.rates_hz, 50.0);
    // the sender paces itself at 1 kHz; a loaded machine may slow it, never speed it up
    assert!((500.0..1100.0).contains(&rate), "rate {rate} Hz");
    // how many poses were applied by the first physics step after they arrived is printed
    // above, not asserted: it depends on how punctually this machine runs the 2 ms
    // loop (the 2 ms p99 target belongs in a benchmark). Asserted: every pose reached the mapping.
    assert_eq!(stats.logged_samples, counters.poses_accepted);

    // the stream stopped: the robot holds and says why
    let out = support::drive(&mut teleop, Duration::from_millis(300), |_, _| false)
        .last
        .unwrap();
    assert_eq!(out.state, TeleopState::InputStale);
    assert!(out.sample_age_secs.unwrap() > 0.1);
    assert_eq!(out.state.reason(), "holding: no recent master input");
    let status = teleop.status(std::time::Instant::now());
    assert!(status.last_message_age_secs.unwrap() > 0.1);
}
