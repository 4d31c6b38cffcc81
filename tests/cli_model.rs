//! The `ds4d model` and `ds4d bench` commands, run as a user would.

mod cli_common;

use cli_common::ds4d;
use std::path::PathBuf;

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/panda_pinocchio.json")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ds4d-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn model_check_passes_on_the_pinocchio_fixture() {
    let (code, stdout, stderr) = ds4d(&["model", "check", fixture().to_str().unwrap()]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    for quantity in [
        "mass_matrix",
        "aba_qdd",
        "rnea_tau",
        "gravity_tau",
        "nonlinear_effects",
        "frame rotation",
        "jacobian_hand_tcp_local_world_aligned",
    ] {
        assert!(stdout.contains(quantity), "{quantity} missing:\n{stdout}");
    }
    assert!(stdout.contains("all values match"));
    let (code, stdout, _) = ds4d(&["model", "check", "--json", fixture().to_str().unwrap()]);
    assert_eq!(code, 0);
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(report["ok"], true);
    for variant in report["variants"].as_array().unwrap() {
        for q in variant["quantities"].as_array().unwrap() {
            assert!(q["max_abs_error"].as_f64().unwrap() < 1e-9, "{q}");
        }
    }
}

#[test]
fn model_check_fails_on_a_wrong_value_and_names_it() {
    let mut file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture()).unwrap()).unwrap();
    // perturb one mass-matrix entry by 1e-6: above the 1e-8 tolerance
    let entry = &mut file["arm7"]["cases"][4]["mass_matrix"][2][3];
    *entry = serde_json::json!(entry.as_f64().unwrap() + 1e-6);
    let path = scratch("perturbed.json");
    std::fs::write(&path, serde_json::to_string(&file).unwrap()).unwrap();
    let (code, stdout, _) = ds4d(&["model", "check", path.to_str().unwrap()]);
    assert_eq!(code, 1, "{stdout}");
    let line = stdout
        .lines()
        .find(|l| l.contains("mass_matrix") && l.contains("FAIL"))
        .expect("mass_matrix flagged");
    assert!(line.contains("1.000e-6"), "{line}");
    assert!(stdout.contains("FAILED"));
}

#[test]
fn model_check_refuses_malformed_files_with_the_field_named() {
    let cases = [
        ("not json at all", "not valid JSON"),
        (r#"{"about": "x"}"#, "no model variant"),
        (r#"{"arm": {"cases": []}}"#, "arm: missing 'joint_names'"),
        (
            r#"{"arm": {"joint_names": ["panda_joint1"], "cases": [{"q": [0.1, 0.2], "v": [0], "a": [0], "tau_in": [0]}]}}"#,
            "arm.cases[0].q: expected 1 numbers, found 2",
        ),
        (
            r#"{"arm": {"joint_names": ["panda_joint1"], "cases": [{"q": ["x"], "v": [0], "a": [0], "tau_in": [0]}]}}"#,
            "arm.cases[0].q[0]: expected a finite number",
        ),
        (
            r#"{"arm": {"joint_names": ["elbow"], "cases": [{"q": [0], "v": [0], "a": [0], "tau_in": [0]}]}}"#,
            "joint 'elbow' is not a movable joint",
        ),
    ];
    for (k, (content, expected)) in cases.iter().enumerate() {
        let path = scratch(&format!("bad{k}.json"));
        std::fs::write(&path, content).unwrap();
        let (code, stdout, stderr) = ds4d(&["model", "check", path.to_str().unwrap()]);
        assert_eq!(code, 2, "case {k}: {stdout}{stderr}");
        assert!(
            stderr.contains(expected),
            "case {k}: expected '{expected}' in: {stderr}"
        );
    }
    let (code, _, stderr) = ds4d(&["model", "check", "/nonexistent/file.json"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("/nonexistent/file.json"), "{stderr}");
}

#[test]
fn model_info_lists_joints_masses_and_frames() {
    let (code, stdout, stderr) = ds4d(&["model", "info"]);
    assert_eq!(code, 0, "{stderr}");
    for needle in [
        "panda_joint4",
        "-3.0718",
        "-0.0698",
        "panda_finger_joint2",
        "mimics panda_finger_joint1",
        "panda_hand_tcp",
        "17.4519 kg total",
        "0 unresolved",
    ] {
        assert!(stdout.contains(needle), "'{needle}' missing:\n{stdout}");
    }
    let (code, stdout, _) = ds4d(&[
        "model",
        "info",
        "--json",
        "--lock",
        "panda_finger_joint1=0",
        "--lock",
        "panda_finger_joint2=0",
    ]);
    assert_eq!(code, 0);
    let info: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(info["nv"], 7);
    assert!((info["total_mass_kg"].as_f64().unwrap() - 17.4519).abs() < 1e-3);
    let (code, _, stderr) = ds4d(&["model", "info", "--lock", "panda_joint1"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("expected NAME=VALUE"), "{stderr}");
}

#[test]
fn bench_dynamics_reports_every_kernel_with_its_pinocchio_ratio() {
    let (code, stdout, stderr) = ds4d(&[
        "bench",
        "dynamics",
        "--json",
        "--samples",
        "5",
        "--calls",
        "50",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let names: Vec<_> = report["kernels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|k| k["name"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(
        names,
        ["fk", "frame_jacobian", "rnea", "crba", "aba", "osc"]
    );
    for kernel in report["kernels"].as_array().unwrap() {
        let median = kernel["median_ns"].as_f64().unwrap();
        let ratio = kernel["ratio_to_pinocchio"].as_f64().unwrap();
        assert!(median > 0.0 && ratio > 0.0, "{kernel}");
        assert!((ratio - median / kernel["pinocchio_ns"].as_f64().unwrap()).abs() < 1e-12);
    }
}
