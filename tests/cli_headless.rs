//! `ds4d headless` and `ds4d bench env`, run as a user would.

use std::process::Command;

fn ds4d(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_ds4d"))
        .args(args)
        .output()
        .expect("ds4d runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn headless_runs_the_scripted_expert_and_reports_success() {
    let (code, stdout, stderr) = ds4d(&[
        "headless",
        "--task",
        "lift",
        "--policy",
        "scripted",
        "--episodes",
        "3",
        "--seed",
        "5",
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(report["task"], "lift");
    assert_eq!(report["episodes"], 3);
    assert_eq!(report["success_rate"], 1.0);
    let mean = report["mean_episode_steps"].as_f64().unwrap();
    assert!(mean > 20.0 && mean < 200.0, "{mean}");
    assert!(report["wall_secs"].as_f64().unwrap() > 0.0);
    let (code, stdout, _) = ds4d(&["headless", "--task", "stack", "--episodes", "1"]);
    assert_eq!(code, 0);
    assert!(stdout.contains("success rate 100.0% (1/1)"), "{stdout}");
}

#[test]
fn headless_refuses_unknown_tasks_and_tasks_without_an_expert() {
    let (code, _, stderr) = ds4d(&["headless", "--task", "juggle"]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("no task 'juggle'") && stderr.contains("lift"),
        "{stderr}"
    );
    // a user's task file (here Lift under another name) has no scripted expert
    let dir = std::env::temp_dir().join(format!("ds4d-headless-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let lift = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tasks/lift.toml"))
        .unwrap()
        .replacen("name = \"lift\"", "name = \"lift_copy\"", 1);
    let path = dir.join("lift_copy.toml");
    std::fs::write(&path, lift).unwrap();
    let (code, _, stderr) = ds4d(&[
        "headless",
        "--task",
        path.to_str().unwrap(),
        "--episodes",
        "1",
    ]);
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("has no scripted expert"), "{stderr}");
}

#[test]
fn bench_env_reports_rates_and_ratios() {
    let (code, stdout, stderr) = ds4d(&[
        "bench",
        "env",
        "--task",
        "lift",
        "--steps",
        "40",
        "--samples",
        "3",
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let rate = report["env_steps_per_sec"].as_f64().unwrap();
    assert!(rate > 0.0);
    assert_eq!(report["robosuite_env_steps_per_sec"], 153.0);
    assert!((report["speedup_vs_robosuite"].as_f64().unwrap() - rate / 153.0).abs() < 1e-9);
    let substep = report["substep_us"].as_f64().unwrap();
    assert!((substep - 1e6 / (rate * 25.0)).abs() < 1e-6);
}
