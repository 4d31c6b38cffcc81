//! Shared by the dataset tests: synthetic episodes and the h5py (PyPI) robomimic-style checker.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use ds4d::record::{Episode, EpisodeMeta, ObsValue, Observation};

pub fn python() -> PathBuf {
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    assert!(
        venv.exists(),
        "{} missing: run scripts/install-deps.sh",
        venv.display()
    );
    venv
}

pub fn scratch_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ds4d-dataset-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

pub fn env_args() -> serde_json::Value {
    serde_json::json!({"env_name": "Lift", "env_version": "ds4d-test", "type": 1, "env_kwargs": {"control_freq": 20}})
}

pub fn observation(step: usize, seed: u64, images: bool) -> Observation {
    let x = step as f64 * 0.01 + seed as f64;
    let mut obs = BTreeMap::from([
        (
            "robot0_eef_pos".to_string(),
            ObsValue::LowDim(vec![x, 0.0, 1.0]),
        ),
        (
            "robot0_eef_quat".to_string(),
            ObsValue::LowDim(vec![0.0, 1.0, 0.0, 0.0]),
        ),
        (
            "robot0_gripper_qpos".to_string(),
            ObsValue::LowDim(vec![0.04, -0.04]),
        ),
        ("object".to_string(), ObsValue::LowDim(vec![x; 10])),
    ]);
    if images {
        let pixels: Vec<u8> = (0..84 * 84 * 3)
            .map(|k| ((k + step * 7 + seed as usize) % 251) as u8)
            .collect();
        obs.insert(
            "agentview_image".to_string(),
            ObsValue::Image {
                height: 84,
                width: 84,
                channels: 3,
                pixels,
            },
        );
    }
    obs
}

pub fn episode(seed: u64, steps: usize, images: bool) -> Episode {
    let mut e = Episode::new(
        EpisodeMeta::new("lift", seed, "tester", "scripted"),
        &["t_s", "x_m", "gripper_rad"],
    );
    for k in 0..steps {
        let a = [
            0.1 * (k % 10) as f64,
            -0.5,
            0.25,
            0.0,
            0.0,
            0.0,
            if k > steps / 2 { 1.0 } else { -1.0 },
        ];
        e.push_step(
            &vec![k as f64; 32],
            &observation(k, seed, images),
            a,
            [0.5; 7],
            0.0,
            k + 1 == steps,
            &observation(k + 1, seed, images),
        )
        .unwrap();
        e.input_stream.push(&[k as f64 * 0.05, 0.1, 0.5]).unwrap();
    }
    e.success = true;
    e
}

pub fn run_checker(path: &Path, images: bool) -> serde_json::Value {
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/check_robomimic_dataset.py");
    let image_keys = if images { "agentview_image" } else { "" };
    let out = Command::new(python())
        .arg(script)
        .arg(path)
        .arg("robot0_eef_pos,robot0_eef_quat,robot0_gripper_qpos,object")
        .arg(image_keys)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "h5py check failed: {stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&stdout).unwrap()
}
