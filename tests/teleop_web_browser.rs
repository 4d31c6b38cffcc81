//! The VR input end to end in a real browser: `ds4d teleop headless --input vr` serves its page
//! over HTTPS (its own self-signed certificate), Debian's Chromium (headless, driven over the
//! DevTools protocol by tests/peers/webxr_browser.py) loads it and clicks Start, and a scripted
//! XR device, put where the page's one WebXR interface is, moves the controller on a horizontal
//! circle at 90 Hz with the grip button held, then pulls the trigger. The simulated Panda
//! (Lift) follows the circle, mapped through the operator frame and the monitor camera, and
//! closes its fingers.

use std::io::{BufRead, BufReader, Read};
use std::process::{Command, Stdio};

use nalgebra::Vector3;

const RADIUS_M: f64 = 0.05;
const PERIOD_S: f64 = 6.0;
const SESSION_S: f64 = 12.0;

#[test]
fn a_browser_drives_the_robot_through_webxr() {
    let dir = std::env::temp_dir().join(format!("ds4d-web-browser-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let trace = dir.join("trace.jsonl");
    let mut ds4d = Command::new(env!("CARGO_BIN_EXE_ds4d"))
        .args([
            "teleop",
            "headless",
            "--input",
            "vr",
            "--task",
            "lift",
            "--bind",
            "127.0.0.1:0",
            "--duration-secs",
            "22",
            "--json",
            "--trace",
        ])
        .arg(&trace)
        .arg("--set")
        .arg(format!(
            "backend.web.cert_dir={}",
            dir.join("tls").display()
        ))
        .stdout(Stdio::piped())
        .spawn()
        .expect("ds4d runs");
    let mut stdout = BufReader::new(ds4d.stdout.take().unwrap());
    let mut first = String::new();
    stdout.read_line(&mut first).unwrap();
    let pairing: serde_json::Value = serde_json::from_str(&first).expect("the pairing line");
    let pairing = &pairing["pairing"];
    let url = pairing["url"].as_str().unwrap();
    assert!(url.starts_with("https://127.0.0.1:"), "{url}");
    assert_eq!(pairing["device"], "vr");

    let browser = Command::new("python3")
        .arg(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/webxr_browser.py"))
        .arg(url)
        .args(["--cert-spki-hash"])
        .arg(pairing["certificate_spki_sha256_base64"].as_str().unwrap())
        .args(["--seconds", &SESSION_S.to_string()])
        .args(["--radius", &RADIUS_M.to_string()])
        .args(["--period-s", &PERIOD_S.to_string()])
        .args(["--rate-hz", "90"])
        .output()
        .expect("python3 runs tests/peers/webxr_browser.py");
    let browser_log = String::from_utf8_lossy(&browser.stderr);
    assert!(
        browser.status.success(),
        "the browser run failed: {browser_log}"
    );
    let sent: serde_json::Value = serde_json::from_slice(&browser.stdout).expect("its summary");
    let mut rest = String::new();
    stdout.read_to_string(&mut rest).unwrap();
    assert!(ds4d.wait().unwrap().success());
    let summary: serde_json::Value = serde_json::from_str(&rest).expect("ds4d's summary");
    println!(
        "browser {}: {} frames, {} sent, clock {}; exceptions {}",
        sent["chromium_version"],
        sent["frames"].as_array().unwrap().len(),
        sent["sent"],
        sent["xr_clock"],
        sent["exceptions"]
    );
    println!(
        "ds4d: rate {:.1} Hz, sent -> substep {}, receive -> substep {}, samples {}",
        summary["message_rate_hz"].as_f64().unwrap(),
        summary["sent_sample_latency_ms"],
        summary["newest_sample_latency_ms"],
        summary["samples"]
    );
    assert_eq!(sent["exceptions"].as_array().unwrap().len(), 0);
    assert_eq!(sent["user_activation"], true);

    // every frame the page sent arrived and was accepted; nothing refused or rejected
    let frames: Vec<&serde_json::Value> = sent["frames"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| !f["p"].is_null())
        .collect();
    let accepted = summary["samples"]["input"]["poses_accepted"]
        .as_u64()
        .unwrap();
    assert_eq!(accepted, sent["sent"].as_u64().unwrap());
    assert_eq!(accepted as usize, frames.len());
    assert_eq!(summary["samples"]["rejected"], 0);
    assert_eq!(summary["samples"]["lost_in_queue"], 0);
    assert!(summary["link"]["refused"].as_object().unwrap().is_empty());
    let rate = summary["message_rate_hz"].as_f64().unwrap();
    assert!((70.0..=95.0).contains(&rate), "{rate} Hz");
    let latency_p99 = summary["sent_sample_latency_ms"]["p99"].as_f64().unwrap();
    assert!(
        summary["sent_sample_latency_ms"]["count"].as_u64().unwrap() > 500,
        "the page's stamps are the Unix clock"
    );
    assert!(latency_p99 < 50.0, "send -> substep p99 {latency_p99} ms");

    // the trace: the gripper against the circle, mapped (x right, y up, z toward the operator
    // -> the monitor camera's axes in the world, scale 1) and anchored where following began
    let rows: Vec<serde_json::Value> = std::fs::read_to_string(&trace)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let spec = ds4d::tasks::load_builtin("lift").unwrap();
    let world_r_camera = ds4d::operate::monitor_world_from_camera(&spec, "agentview")
        .unwrap()
        .rotation;
    let v3 = |v: &serde_json::Value| {
        Vector3::new(
            v[0].as_f64().unwrap(),
            v[1].as_f64().unwrap(),
            v[2].as_f64().unwrap(),
        )
    };
    // the newest frame sent before `wall_secs`
    let frame_at = |wall_secs: f64| {
        let k = frames.partition_point(|f| f["t_ms"].as_f64().unwrap() <= wall_secs * 1e3);
        (k > 0).then(|| frames[k - 1])
    };
    let following: Vec<&serde_json::Value> =
        rows.iter().filter(|r| r["state"] == "following").collect();
    let following_secs = following.len() as f64 / 20.0;
    assert!(
        following_secs > SESSION_S - 2.0,
        "followed {following_secs:.2} s of {SESSION_S} s"
    );
    let mut goal_offsets = Vec::new();
    let mut gripper_offsets = Vec::new();
    for row in &following {
        let Some(frame) = frame_at(row["wall_clock_secs"].as_f64().unwrap()) else {
            continue;
        };
        let mapped = world_r_camera * v3(&frame["p"]);
        goal_offsets.push(v3(&row["goal_position_m"]) - mapped);
        gripper_offsets.push(v3(&row["gripper_position_m"]) - mapped);
    }
    // the goal is the circle mapped, exactly up to the anchor (a constant): its spread is the
    // frame matching's (one frame at 5 cm/s is 0.6 mm)
    let spread = |offsets: &[Vector3<f64>]| {
        let mean = offsets.iter().sum::<Vector3<f64>>() / offsets.len() as f64;
        let mut d: Vec<f64> = offsets.iter().map(|o| (o - mean).norm()).collect();
        d.sort_by(f64::total_cmp);
        (d[d.len() / 2], d[d.len() * 99 / 100], d[d.len() - 1])
    };
    let (goal_median, goal_p99, _) = spread(&goal_offsets);
    let (gripper_median, gripper_p99, gripper_max) = spread(&gripper_offsets);
    println!(
        "goal vs mapped circle: median {:.2} mm, p99 {:.2} mm; gripper: median {:.2} mm, p99 {:.2} mm, max {:.2} mm ({} steps)",
        goal_median * 1e3,
        goal_p99 * 1e3,
        gripper_median * 1e3,
        gripper_p99 * 1e3,
        gripper_max * 1e3,
        gripper_offsets.len()
    );
    assert!(goal_p99 < 2e-3, "the goal is the mapped circle");
    // the robot: within 15 mm (median) and 30 mm (p99) of the circle at 5.2 cm/s (measured
    // 11 and 23 mm); the operational-space controller's lag at this speed is most of it
    assert!(gripper_median < 15e-3 && gripper_p99 < 30e-3);
    // it went round: the gripper's horizontal extent is the circle's diameter
    let ys: Vec<f64> = following
        .iter()
        .map(|r| r["gripper_position_m"][1].as_f64().unwrap())
        .collect();
    let extent =
        ys.iter().cloned().fold(f64::MIN, f64::max) - ys.iter().cloned().fold(f64::MAX, f64::min);
    assert!(
        (extent - 2.0 * RADIUS_M).abs() < 0.015,
        "world y extent {extent:.3} m"
    );

    // the trigger: open until half-way, then the fingers close (nothing between them)
    let opening_at = |fraction: f64| {
        let row = following[((following.len() as f64 - 1.0) * fraction) as usize];
        row["finger_opening_m"].as_f64().unwrap()
    };
    let (early, late) = (opening_at(0.2), opening_at(1.0));
    println!("finger opening {early:.4} m early, {late:.4} m at the end");
    assert!(early > 0.07, "open before the trigger: {early}");
    assert!(late < 0.005, "the trigger closed the fingers: {late}");
    let _ = std::fs::remove_dir_all(&dir);
}
