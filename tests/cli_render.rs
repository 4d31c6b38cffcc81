//! `ds4d screenshot` and `ds4d bench render`, run as a user would.
#![cfg(feature = "gui")]

mod cli_common;

use std::path::PathBuf;

fn ds4d(args: &[&str], env: &[(&str, &str)]) -> (i32, String, String) {
    cli_common::output(cli_common::ds4d_command(args).envs(env.iter().copied()))
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ds4d-cli-render-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn screenshot_writes_a_png_of_the_requested_size() {
    let out = scratch("eye.png");
    let (code, stdout, stderr) = ds4d(
        &[
            "screenshot",
            "--task",
            "stack",
            "--camera",
            "robot0_eye_in_hand",
            "--size",
            "100x60",
            "--out",
            out.to_str().unwrap(),
        ],
        &[],
    );
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(
        stdout.contains("robot0_eye_in_hand") && stdout.contains("100x60"),
        "{stdout}"
    );
    let (w, h, rgb) = ds4d::render::read_png(&out).unwrap();
    assert_eq!((w, h), (100, 60));
    // not a blank image: the table, the cubes and the fingers give many distinct colours
    let mut colours: Vec<&[u8]> = rgb.chunks_exact(3).collect();
    colours.sort();
    colours.dedup();
    assert!(colours.len() > 50, "{} colours", colours.len());
}

#[test]
fn screenshot_refusals_exit_2_with_the_reason() {
    let out = scratch("never.png");
    let out = out.to_str().unwrap();
    let (code, _, stderr) = ds4d(
        &[
            "screenshot",
            "--task",
            "lift",
            "--camera",
            "leftview",
            "--out",
            out,
        ],
        &[],
    );
    assert_eq!(code, 2);
    assert!(
        stderr.contains("unknown camera `leftview`") && stderr.contains("agentview"),
        "{stderr}"
    );
    let (code, _, stderr) = ds4d(
        &[
            "screenshot",
            "--task",
            "lift",
            "--size",
            "84by84",
            "--out",
            out,
        ],
        &[],
    );
    assert_eq!(code, 2);
    assert!(stderr.contains("WIDTHxHEIGHT"), "{stderr}");
    let (code, _, stderr) = ds4d(&["screenshot", "--task", "juggle", "--out", out], &[]);
    assert_eq!(code, 2);
    assert!(stderr.contains("juggle"), "{stderr}");
    // no adapter: a backend this machine does not have
    let backend = if cfg!(target_os = "macos") {
        "dx12"
    } else {
        "metal"
    };
    let (code, _, stderr) = ds4d(
        &["screenshot", "--task", "lift", "--out", out],
        &[("WGPU_BACKEND", backend)],
    );
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("no GPU adapter"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!std::path::Path::new(out).exists());
}

#[test]
fn bench_render_reports_both_rates_as_json() {
    let (code, stdout, stderr) = ds4d(
        &[
            "bench",
            "render",
            "--samples",
            "1",
            "--frames",
            "2",
            "--json",
        ],
        &[],
    );
    assert_eq!(code, 0, "{stdout}{stderr}");
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(report["monitor_width"], 1280);
    assert_eq!(report["observation_height"], 84);
    let fps = report["monitor_fps"]["per_second_median"].as_f64().unwrap();
    let obs = report["observations_per_s"]["per_second_median"]
        .as_f64()
        .unwrap();
    assert!(fps > 0.0 && obs > 0.0, "{stdout}");
    let ratio = report["ratio_to_robosuite_high"].as_f64().unwrap();
    assert!((ratio - obs / 7.7).abs() < 1e-9);
    assert_eq!(
        report["observation_cameras"],
        serde_json::json!(["agentview", "robot0_eye_in_hand"])
    );
}
