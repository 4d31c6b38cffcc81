//! Recording and replay: a raw input stream recorded through the link plays back at its own
//! timing and gives the same accepted/rejected counts and the same mapped goals; and the
//! `ds4d teleop` commands (config with its frame check, monitor over a replay, the headless
//! simulation following a replay) as a user runs them.

mod cli_common;

use cli_common::ds4d;
mod support;

use std::time::{Duration, Instant};

use ds4d::spatial::Se3;
use ds4d::teleop::replay::{ReplayMaster, read_recording};
use ds4d::teleop::{
    InputLimits, InputLink, OperatorFramePreset, OperatorPresence, Pedal, RawInput, Recorder,
    Teleop, TeleopConfig, TeleopState,
};

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ds4d-replay-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Records a 0.5 s stream at 1 kHz (with a NaN sample and a pedal event) to `path`.
fn record(path: &std::path::Path) -> ds4d::teleop::InputCounters {
    record_samples(path, 500)
}

/// Records `samples` poses at 1 kHz (with a NaN sample and a pedal event) to `path`.
fn record_samples(path: &std::path::Path, samples: u64) -> ds4d::teleop::InputCounters {
    let link = InputLink::new(InputLimits::default());
    let file = std::fs::File::create(path).unwrap();
    link.set_recorder(Some(Recorder::new(Box::new(std::io::BufWriter::new(file)))));
    let t0 = Instant::now();
    link.push(
        RawInput::Pedal {
            pedal: Pedal::OperatorPresent,
            pressed: true,
        },
        t0,
    )
    .unwrap();
    for k in 0..samples {
        let stamp = 10.0 + k as f64 * 1e-3;
        let pose = Se3::new(
            support::trajectory_rotation(stamp),
            support::trajectory_position_m(stamp),
        );
        let at = t0 + Duration::from_millis(k + 1);
        let _ = link.push(RawInput::pose(&pose, stamp), at);
        if k == 250 {
            let mut bad = RawInput::pose(&pose, stamp);
            if let RawInput::Pose { translation_m, .. } = &mut bad {
                translation_m[2] = f64::NAN;
            }
            let _ = link.push(bad, at);
        }
    }
    link.set_recorder(None);
    link.counters()
}

#[test]
fn a_recorded_stream_replays_at_its_own_timing_with_the_same_counts_and_goals() {
    let path = scratch("stream.jsonl");
    let recorded = record(&path);
    assert_eq!(recorded.poses_accepted, 500);
    assert_eq!(recorded.rejected_non_finite, 1);
    let records = read_recording(&path).unwrap();
    assert_eq!(records.len(), 502);
    assert!((records.last().unwrap().t_secs - 0.500).abs() < 1e-9);

    let mut config = TeleopConfig::default();
    config.mapping.operator_frame = OperatorFramePreset::Identity;
    config.mapping.operator_presence = OperatorPresence::Pedal;
    config.mapping.alignment_rate_rad_per_s = 50.0;
    let link = InputLink::new(config.limits.clone());
    link.enable_receipt_log(1000);
    let started = Instant::now();
    let replay = ReplayMaster::play(records, link.clone()).unwrap();
    let mut teleop = Teleop::with_device(Box::new(replay), &config).unwrap();
    let mut stats = support::drive(&mut teleop, Duration::from_secs(5), |_, out| {
        out.sample_sequence == 500
    });
    stats.attribute(&link.take_receipt_log());
    let counters = link.counters();
    assert_eq!(counters.poses_accepted, 500);
    assert_eq!(counters.rejected_non_finite, 1);
    assert_eq!(counters.pedal_events, 1);
    support::report("replay", &stats);
    // played at its own timing: the 500th pose came ~0.5 s after the start
    let receipts_span = stats.steps_log.last().unwrap().0.duration_since(started);
    assert!(
        receipts_span >= Duration::from_millis(495),
        "{receipts_span:?}"
    );
    assert!(stats.following_steps > 150, "{stats:?}");
    assert!(stats.max_position_error_m < 1e-12);
    assert_eq!(stats.applied_next_step, stats.logged_samples);
}

#[test]
fn teleop_config_shows_the_frames_and_the_direction_check_and_rejects_bad_overrides() {
    let config = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/teleop.toml");
    let (code, stdout, stderr) = ds4d(&[
        "teleop",
        "config",
        "--config",
        config.to_str().unwrap(),
        "--set",
        "mapping.scale=0.5",
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let value: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(value["config"]["mapping"]["scale"], 0.5);
    // with the HRSV preset and the front camera, master +x (operator's right) -> world +y
    let x = &value["master_axis_to_world"]["+x"];
    assert!((x[1].as_f64().unwrap() - 1.0).abs() < 1e-12, "{x}");
    assert_eq!(value["topics"]["measured_cp"], "/MTML/measured_cp");

    let (code, _, stderr) = ds4d(&["teleop", "config", "--set", "mapping.scale=-2"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("mapping.scale"), "{stderr}");
}

#[test]
fn teleop_monitor_over_a_replay_reports_state_rate_and_counts() {
    let path = scratch("monitor.jsonl");
    record(&path);
    let (code, stdout, stderr) = ds4d(&[
        "teleop",
        "monitor",
        "--set",
        "backend.kind=replay",
        "--set",
        &format!("backend.replay_file=\"{}\"", path.display()),
        "--set",
        "mapping.operator_frame=identity",
        "--duration-secs",
        "1.2",
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(lines.len() >= 2, "{stdout}");
    let last = lines.last().unwrap();
    assert_eq!(last["status"]["counters"]["poses_accepted"], 500);
    assert_eq!(last["status"]["counters"]["rejected_non_finite"], 1);
    // the stream ended: the robot holds and the monitor says why
    assert_eq!(last["state"], "input-stale");
    assert_eq!(last["reason"], TeleopState::InputStale.reason());
}

#[test]
fn teleop_delta_replays_a_recorded_comparison_device_stream() {
    let path = scratch("delta.jsonl");
    std::fs::write(
        &path,
        concat!(
            r#"{"t_secs":0.0,"input":{"kind":"delta","arm":[0.5,0,0,0,0,0],"gripper":-1.0,"reset":false}}"#,
            "\n",
            r#"{"t_secs":0.1,"input":{"kind":"delta","arm":[0,0,-0.25,0,0,0.1],"gripper":1.0,"reset":false}}"#,
            "\n",
        ),
    )
    .unwrap();
    let (code, stdout, stderr) = ds4d(&[
        "teleop",
        "delta",
        "--device",
        "replay",
        "--replay-file",
        path.to_str().unwrap(),
        "--duration-secs",
        "0.3",
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains("arm [+0.500, +0.000, +0.000, +0.000, +0.000, +0.000] gripper -1"),
        "{stdout}"
    );
    assert!(
        stdout.contains("arm [+0.000, +0.000, -0.250, +0.000, +0.000, +0.100] gripper +1"),
        "{stdout}"
    );
}

#[test]
fn teleop_headless_follows_a_replayed_stream_and_reports_latency_tracking_and_real_time() {
    let path = scratch("headless.jsonl");
    record_samples(&path, 2000);
    // M_R_G such that the stream's orientation commands a gripper pointing down
    let mut config = TeleopConfig::default();
    config.mapping.operator_frame = OperatorFramePreset::Identity;
    let (_, config) = support::lift_env_and_config(config, "agentview");
    let [r, p, y] = config.mapping.tip_from_gripper_rpy_rad;
    let (code, stdout, stderr) = ds4d(&[
        "teleop",
        "headless",
        "--task",
        "lift",
        "--input",
        "replay",
        "--replay-file",
        path.to_str().unwrap(),
        "--set",
        "mapping.operator_frame=identity",
        "--set",
        "mapping.alignment_rate_rad_per_s=20",
        "--set",
        &format!("mapping.tip_from_gripper_rpy_rad=[{r:e}, {p:e}, {y:e}]"),
        "--set",
        "mapping.scale=0.5",
        "--duration-secs",
        "2.6",
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let s: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    println!("{s}");
    let f = |path: &str| {
        s.pointer(path)
            .and_then(|v| v.as_f64())
            .unwrap_or_else(|| panic!("{path} in {s}"))
    };
    assert_eq!(s["input"], "replay");
    assert_eq!(f("/samples/received"), 2000.0);
    assert_eq!(f("/samples/rejected"), 1.0);
    assert_eq!(f("/samples/lost_in_queue"), 0.0);
    assert_eq!(f("/samples/applied") + f("/samples/superseded"), 2000.0);
    // 2.6 s at 20 Hz, of which the stream's 2 s mostly following
    assert!(f("/control_steps") >= 50.0);
    assert!(f("/tracking/following_steps") >= 25.0, "{s}");
    // the OSC trails a moving target by about 0.16 s (see tests/support: assert_sim_followed)
    assert!(f("/tracking/position_error_m/median") < 0.015, "{s}");
    assert!(f("/tracking/position_error_m/max") < 0.030, "{s}");
    // substeps that applied a new sample (on a punctual machine about 1000 of the 1000 due
    // while streaming; a loaded one runs late substeps back to back, with nothing new between)
    assert!(f("/newest_sample_latency_ms/count") > 100.0, "{s}");
    // a generous bound (a loaded CI machine); the figure is printed above
    assert!(f("/newest_sample_latency_ms/p99") < 20.0, "{s}");
    assert!((500.0..1100.0).contains(&f("/message_rate_hz")), "{s}");
    assert!(f("/realtime/sim_time_secs") > 2.0);
    // the stream ended: the robot holds and the summary says why
    assert_eq!(s["state"], "input-stale");
}
