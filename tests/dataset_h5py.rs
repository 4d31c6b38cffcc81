//! h5py (PyPI) reads our robomimic HDF5 files the way robomimic does, and appending continues
//! the numbering; `ds4d record` / `dataset info | replay | render` and `demo::Recorder` produce
//! what robomimic loads. (Crash and disk-full behaviour: tests/dataset_crash.rs, a separate binary, since
//! its child processes would inherit this process's open HDF5 file descriptors and locks.)

mod cli_common;

use cli_common::ds4d;
mod dataset_common;

use dataset_common::{env_args, episode, run_checker, scratch_dir};
use ds4d::record::Rejection;
use ds4d::record::dataset::{DatasetWriter, read_summary};

/// One test at a time: a child process (ds4d, python) spawned while another test holds an HDF5
/// file open inherits its descriptor and lock, and the holder then cannot reopen its own file.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

#[test]
fn h5py_reads_every_key_robomimic_needs_and_appending_continues_numbering() {
    let _serial = one_at_a_time();
    let dir = scratch_dir("h5py");
    let path = dir.join("lift.hdf5");
    let mut writer = DatasetWriter::open_or_create(&path, &env_args()).unwrap();
    for seed in 0..3 {
        assert_eq!(
            writer
                .write_demo(&episode(seed, 12 + seed as usize, true))
                .unwrap(),
            format!("demo_{seed}")
        );
    }
    let mut failed = episode(9, 5, true);
    failed.success = false;
    writer
        .write_rejected(
            &failed,
            &Rejection::Failed("timeout after 1000 steps".into()),
        )
        .unwrap();
    drop(writer);
    // a second session appends
    let mut writer = DatasetWriter::open_or_create(&path, &env_args()).unwrap();
    assert_eq!(writer.next_demo_name(), "demo_3");
    for seed in 3..12 {
        writer.write_demo(&episode(seed, 10, true)).unwrap();
    }
    let report = run_checker(&path, true);
    assert_eq!(report["env_name"], "Lift");
    assert_eq!(report["format_version"], "ds4d-robomimic-1");
    let demos: Vec<String> = serde_json::from_value(report["demos"].clone()).unwrap();
    // sorted by integer, as robomimic does: demo_10 after demo_9
    assert_eq!(
        demos,
        (0..12).map(|i| format!("demo_{i}")).collect::<Vec<_>>()
    );
    assert_eq!(report["total"], 12 + 13 + 14 + 9 * 10);
    assert_eq!(report["masks"]["valid"], serde_json::json!(["demo_9"]));
    assert_eq!(report["masks"]["train"].as_array().unwrap().len(), 11);
    assert_eq!(report["masks"]["20_percent"].as_array().unwrap().len(), 3);
    assert_eq!(report["rejected"]["attempt_0"], "timeout after 1000 steps");
    assert_eq!(
        report["first_action"],
        serde_json::json!([0.0, -0.5, 0.25, 0.0, 0.0, 0.0, -1.0])
    );
    assert_eq!(
        report["input_stream_columns"],
        serde_json::json!(["t_s", "x_m", "gripper_rad"])
    );
    let expected_checksum: i64 = (0..84 * 84 * 3 * 12)
        .map(|k| {
            let (step, pixel) = (k / (84 * 84 * 3), k % (84 * 84 * 3));
            ((pixel + step * 7) % 251) as i64
        })
        .sum();
    assert_eq!(report["first_image_checksum"], expected_checksum);
    let summary = read_summary(&path).unwrap();
    assert_eq!(summary.demos.len(), 12);
    assert_eq!(summary.rejected, 1);
    assert_eq!(summary.total, 129);
    assert_eq!(summary.masks["valid"], 1);
    std::fs::remove_dir_all(&dir).unwrap();
}

const ROBOMIMIC_LOW_DIM: &str = "robot0_eef_pos,robot0_eef_quat,robot0_gripper_qpos,object,robot0_joint_pos,robot0_joint_pos_cos,robot0_joint_pos_sin,robot0_joint_vel,robot0_eef_vel_lin,robot0_eef_vel_ang,robot0_gripper_qvel";

fn check_with(path: &std::path::Path, low_dim: &str, images: &str) -> serde_json::Value {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/python/check_robomimic_dataset.py");
    let out = std::process::Command::new(dataset_common::python())
        .arg(script)
        .arg(path)
        .arg(low_dim)
        .arg(images)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "h5py check failed: {stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    cli_common::json(&stdout)
}

/// `ds4d record` (scripted Lift) -> h5py sees robomimic's layout; a second run appends with
/// continued numbering; a too-short horizon sends the attempt to /rejected with its reason;
/// `dataset info` counts it all; `dataset replay --verify` reproduces every state exactly and the
/// actions bit for bit.
#[test]
fn record_cli_writes_what_robomimic_loads_and_replay_verifies_it() {
    let _serial = one_at_a_time();
    let dir = scratch_dir("record-cli");
    let path = dir.join("lift.hdf5");
    let p = path.to_str().unwrap();
    let (code, stdout, stderr) = ds4d(&[
        "record",
        "--task",
        "lift",
        "--policy",
        "scripted",
        "--episodes",
        "2",
        "--seed",
        "3",
        "--operator",
        "robot-a",
        "--out",
        p,
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    // the progress bar went to stderr, the report to stdout
    assert!(
        stderr.contains("record lift [") && stderr.contains("2/2"),
        "{stderr}"
    );
    let report = cli_common::json(&stdout);
    assert_eq!(report["report"]["demos"], 2);
    assert_eq!(report["first_demo"], "demo_0");
    assert!(report["report"]["steps_per_s"].as_f64().unwrap() > 20.0);
    // a second session appends, from another seed, as another operator
    let (code, _, stderr) = ds4d(&[
        "record",
        "--task",
        "lift",
        "--episodes",
        "1",
        "--seed",
        "7",
        "--operator",
        "robot-b",
        "--out",
        p,
    ]);
    assert_eq!(code, 0, "{stderr}");
    // a horizon too short for the expert: the attempt is kept apart, with its reason
    let short_task = dir.join("lift_short.toml");
    let lift = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tasks/lift.toml"),
    )
    .unwrap();
    std::fs::write(
        &short_task,
        lift.replace("horizon_steps = 1000", "horizon_steps = 15"),
    )
    .unwrap();
    let (code, stdout, stderr) = ds4d(&[
        "record",
        "--task",
        short_task.to_str().unwrap(),
        "--episodes",
        "1",
        "--out",
        p,
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains("0 demos from demo_3, 1 rejected"),
        "{stdout}"
    );

    let report = check_with(&path, ROBOMIMIC_LOW_DIM, "");
    assert_eq!(report["env_name"], "Lift");
    assert_eq!(report["env_type"], 1);
    let kwargs = &report["env_kwargs"];
    assert_eq!(kwargs["control_freq"], 20);
    assert_eq!(kwargs["controller_configs"]["type"], "OSC_POSE");
    assert_eq!(
        kwargs["controller_configs"]["output_max"],
        serde_json::json!([0.05, 0.05, 0.05, 0.5, 0.5, 0.5])
    );
    assert_eq!(kwargs["robots"], serde_json::json!(["Panda"]));
    assert_eq!(kwargs["use_camera_obs"], false);
    assert_eq!(
        report["demos"],
        serde_json::json!(["demo_0", "demo_1", "demo_2"])
    );
    assert_eq!(report["action_dim"], 7);
    assert_eq!(report["obs_shapes"]["object"], serde_json::json!([10]));
    assert_eq!(
        report["obs_shapes"]["robot0_eef_quat"],
        serde_json::json!([4])
    );
    assert_eq!(
        report["obs_shapes"]["robot0_joint_pos"],
        serde_json::json!([7])
    );
    let attrs = &report["first_demo_attrs"];
    assert_eq!(attrs["operator"], "robot-a");
    assert_eq!(attrs["interface"], "scripted");
    assert_eq!(attrs["task"], "lift");
    assert_eq!(attrs["seed"], 3.0);
    assert_eq!(attrs["control_rate_hz"], 20.0);
    assert_eq!(attrs["success"], 1.0);
    assert!(attrs["ds4d_version"].as_str().unwrap().starts_with("0."));
    assert!(attrs["ended_unix_s"].as_f64().unwrap() >= attrs["started_unix_s"].as_f64().unwrap());
    // a successful demo ends with done = 1 on its last step only
    let dones: Vec<i64> = serde_json::from_value(report["first_dones"].clone()).unwrap();
    let n = report["num_samples"]["demo_0"].as_i64().unwrap() as usize;
    assert_eq!(dones.len(), n);
    assert_eq!(dones.iter().sum::<i64>(), 1);
    assert_eq!(dones[n - 1], 1);
    assert_eq!(report["step_wall_s_len"], n);
    assert!(
        report["rejected"]["attempt_0"]
            .as_str()
            .unwrap()
            .contains("horizon of 15 steps")
    );
    assert_eq!(report["masks"]["train"].as_array().unwrap().len(), 2);
    assert_eq!(report["masks"]["valid"], serde_json::json!(["demo_2"]));

    let (code, stdout, stderr) = ds4d(&["dataset", "info", p, "--json"]);
    assert_eq!(code, 0, "{stderr}");
    let info = cli_common::json(&stdout);
    assert_eq!(info["demos"], 3);
    assert_eq!(info["successes"], 3);
    assert_eq!(
        info["operators"],
        serde_json::json!({"robot-a": 2, "robot-b": 1})
    );
    assert_eq!(info["interfaces"], serde_json::json!({"scripted": 3}));
    assert_eq!(info["rejected"][0]["rejection"], "failed");
    assert_eq!(info["rejected"][0]["num_samples"], 15);
    assert_eq!(info["samples"], report["total"]);
    let (code, stdout, _) = ds4d(&["dataset", "info", p]);
    assert_eq!(code, 0);
    assert!(
        stdout.contains("operators: robot-a (2), robot-b (1)"),
        "{stdout}"
    );

    let (code, stdout, stderr) = ds4d(&["dataset", "replay", p, "--verify", "--json"]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let replay = cli_common::json(&stdout);
    assert_eq!(replay["state_replay_exact"], true);
    assert_eq!(replay["action_replay_successes"], 3);
    for r in replay["results"].as_array().unwrap() {
        assert_eq!(r["actions"]["start"], "reset", "{r}");
        assert_eq!(r["actions"]["exact"], true, "{r}");
        assert_eq!(r["actions"]["max_eef_error_m"], 0.0, "{r}");
    }
    // a corrupted state is caught: --verify exits 1
    let corrupt = format!(
        "import h5py\nwith h5py.File('{p}', 'r+') as f:\n    f['data/demo_1/states'][5, 12] += 0.01\n"
    );
    run_python_snippet(&corrupt);
    let (code, stdout, _) = ds4d(&["dataset", "replay", p, "--verify"]);
    assert_eq!(code, 1, "{stdout}");
    assert!(
        stdout.contains("demo_1") && stdout.contains("MISMATCH"),
        "{stdout}"
    );
    // a dataset of another simulator version is refused, naming both versions, not replayed
    // into silent drift (exit 2, nothing written)
    let old = format!(
        "import h5py, json\nwith h5py.File('{p}', 'r+') as f:\n    a = json.loads(f['data'].attrs['env_args'])\n    a['env_version'] = 'ds4d-0.3.0'\n    f['data'].attrs['env_args'] = json.dumps(a)\n"
    );
    run_python_snippet(&old);
    let (code, stdout, stderr) = ds4d(&["dataset", "replay", p, "--verify"]);
    assert_eq!(code, 2, "{stdout}{stderr}");
    let current = ds4d::env::env_args::env_version();
    assert!(
        stderr.contains("recorded with ds4d-0.3.0") && stderr.contains(&current),
        "{stderr}"
    );
    assert!(stdout.is_empty(), "{stdout}");
    // bad input: a missing file is a clear error, exit 2
    let (code, _, stderr) = ds4d(&["dataset", "info", dir.join("none.hdf5").to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(stderr.contains("none.hdf5"), "{stderr}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The actions and the `action_noise_std` attribute of every demo in `path`.
fn demo_actions(path: &std::path::Path) -> Vec<(Vec<f64>, Option<f64>)> {
    let file = hdf5::File::open(path).unwrap();
    let data = file.group("data").unwrap();
    let mut names = data.member_names().unwrap();
    names.sort_by_key(|n| n[5..].parse::<usize>().unwrap());
    names
        .iter()
        .map(|name| {
            let demo = data.group(name).unwrap();
            let actions = demo.dataset("actions").unwrap().read_raw::<f64>().unwrap();
            let noise = demo
                .attr("action_noise_std")
                .ok()
                .map(|a| a.read_scalar::<f64>().unwrap());
            (actions, noise)
        })
        .collect()
}

/// `ds4d record --action-noise`: the executed (and recorded) arm actions carry the noise, drawn
/// from the episode's seed (the same seed gives the same demonstration), the gripper entry does
/// not, each demo says its noise, replay from the recorded actions is exact, and a bad value is
/// refused before anything is written.
#[test]
fn record_with_action_noise_stores_the_executed_actions_and_replays_them() {
    let _serial = one_at_a_time();
    let dir = scratch_dir("record-noise");
    let record = |name: &str, noise: &str| {
        let path = dir.join(name);
        let noise = format!("--action-noise={noise}");
        let (code, stdout, stderr) = ds4d(&[
            "record",
            "--task",
            "lift",
            "--episodes",
            "2",
            "--seed",
            "11",
            &noise,
            "--out",
            path.to_str().unwrap(),
        ]);
        (path, code, format!("{stdout}{stderr}"))
    };
    let (clean, code, out) = record("clean.hdf5", "0");
    assert_eq!(code, 0, "{out}");
    let (noisy, code, out) = record("noisy.hdf5", "0.1");
    assert_eq!(code, 0, "{out}");
    let (again, code, out) = record("again.hdf5", "0.1");
    assert_eq!(code, 0, "{out}");
    let clean = demo_actions(&clean);
    let noisy_demos = demo_actions(&noisy);
    assert_eq!(noisy_demos, demo_actions(&again), "same seed, same noise");
    assert!(clean.iter().all(|(_, noise)| noise.is_none()));
    assert!(noisy_demos.iter().all(|(_, noise)| *noise == Some(0.1)));
    // the first action is the expert's at the same start state, plus the noise
    let (clean_first, noisy_first) = (&clean[0].0[..7], &noisy_demos[0].0[..7]);
    let arm_noise: Vec<f64> = (0..6).map(|i| noisy_first[i] - clean_first[i]).collect();
    assert!(arm_noise.iter().any(|d| d.abs() > 1e-3), "{arm_noise:?}");
    assert!(arm_noise.iter().all(|d| d.abs() < 0.6), "{arm_noise:?}");
    assert_eq!(
        noisy_first[6], clean_first[6],
        "the gripper entry is not perturbed"
    );
    assert!(noisy_demos[0].0.iter().all(|a| (-1.0..=1.0).contains(a)));
    let (code, stdout, stderr) = ds4d(&[
        "dataset",
        "replay",
        noisy.to_str().unwrap(),
        "--verify",
        "--json",
    ]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let replay = cli_common::json(&stdout);
    assert_eq!(replay["state_replay_exact"], true);
    for r in replay["results"].as_array().unwrap() {
        assert_eq!(r["actions"]["exact"], true, "{r}");
    }
    for bad in ["-0.1", "NaN", "1.5"] {
        let (path, code, out) = record("bad.hdf5", bad);
        assert_eq!(code, 2, "{bad}: {out}");
        assert!(out.contains("--action-noise"), "{out}");
        assert!(!path.exists(), "{bad}: nothing is written");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `ds4d record --gripper-action robosuite`: the expert's gripper actions are robosuite's grasp
/// toggle (+1 / -1), the file's env_kwargs name the rule (EnvDS4D and `dataset replay`
/// read it back), and replaying the recorded actions under it is exact and succeeds; under the
/// opening target the same actions would not be the same episode.
#[test]
fn record_with_robosuites_gripper_rule_stores_sign_actions_and_replays_them_under_it() {
    let _serial = one_at_a_time();
    let dir = scratch_dir("record-gripper-rule");
    let path = dir.join("rs.hdf5");
    let (code, stdout, stderr) = ds4d(&[
        "record",
        "--task",
        "lift",
        "--episodes",
        "2",
        "--seed",
        "3",
        "--gripper-action",
        "robosuite",
        "--out",
        path.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let demos = demo_actions(&path);
    assert_eq!(demos.len(), 2);
    for (actions, _) in &demos {
        let gripper: Vec<f64> = actions.chunks(7).map(|a| a[6]).collect();
        assert!(
            gripper.iter().all(|g| [-1.0, 1.0].contains(g)),
            "{gripper:?}"
        );
        assert!(gripper.contains(&1.0), "the expert closes");
    }
    let file = hdf5::File::open(&path).unwrap();
    let env_args: String = file
        .group("data")
        .unwrap()
        .attr("env_args")
        .unwrap()
        .read_scalar::<hdf5::types::VarLenUnicode>()
        .unwrap()
        .to_string();
    drop(file);
    let env_args: serde_json::Value = serde_json::from_str(&env_args).unwrap();
    assert_eq!(env_args["env_kwargs"]["gripper_action"], "robosuite");
    let (code, stdout, stderr) = ds4d(&["dataset", "replay", path.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let replay = cli_common::json(&stdout);
    for r in replay["results"].as_array().unwrap() {
        assert_eq!(r["actions"]["exact"], true, "{r}");
        assert_eq!(r["actions"]["success"], true, "{r}");
    }
    let (code, _, stderr) = ds4d(&[
        "record",
        "--task",
        "lift",
        "--gripper-action",
        "sign",
        "--out",
        dir.join("x.hdf5").to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("--gripper-action"), "{stderr}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `ds4d record --images` writes both 84x84 cameras chunked + gzip; `ds4d dataset render` adds
/// the same images to a low-dim file from its states (robomimic's dataset_states_to_obs).
#[cfg(feature = "gui")]
#[test]
fn record_with_images_and_render_from_states_give_the_same_pixels() {
    let _serial = one_at_a_time();
    let dir = scratch_dir("record-images");
    let images = dir.join("images.hdf5");
    let low_dim = dir.join("low_dim.hdf5");
    for (path, extra) in [(&images, Some("--images")), (&low_dim, None)] {
        let mut args = vec![
            "record",
            "--task",
            "lift",
            "--episodes",
            "1",
            "--seed",
            "1",
            "--out",
            path.to_str().unwrap(),
        ];
        args.extend(extra);
        let (code, stdout, stderr) = ds4d(&args);
        assert_eq!(code, 0, "{stdout}{stderr}");
        assert!(stdout.contains("1 demos from demo_0"), "{stdout}");
    }
    let keys = "agentview_image,robot0_eye_in_hand_image";
    let report = check_with(&images, ROBOMIMIC_LOW_DIM, keys);
    assert_eq!(
        report["obs_shapes"]["agentview_image"],
        serde_json::json!([84, 84, 3])
    );
    assert_eq!(report["env_kwargs"]["use_camera_obs"], true);
    assert_eq!(
        report["env_kwargs"]["camera_names"],
        serde_json::json!(["agentview", "robot0_eye_in_hand"])
    );
    let (code, stdout, stderr) = ds4d(&[
        "dataset",
        "render",
        low_dim.to_str().unwrap(),
        "--cameras",
        "agentview,robot0_eye_in_hand",
        "--size",
        "84x84",
    ]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let rendered = check_with(&low_dim, ROBOMIMIC_LOW_DIM, keys);
    assert_eq!(rendered["env_kwargs"]["use_camera_obs"], true);
    // the same seed and expert give the same states, so the same pixels, for obs and next_obs
    let compare = format!(
        "import h5py, numpy as np\n\
         a = h5py.File('{}', 'r'); b = h5py.File('{}', 'r')\n\
         for g in ('obs', 'next_obs'):\n\
         \x20   for k in ('agentview_image', 'robot0_eye_in_hand_image'):\n\
         \x20       x = a[f'data/demo_0/{{g}}/{{k}}'][()]; y = b[f'data/demo_0/{{g}}/{{k}}'][()]\n\
         \x20       assert x.shape == y.shape, (g, k, x.shape, y.shape)\n\
         \x20       assert x.std() > 5, (g, k, x.std())\n\
         \x20       assert np.array_equal(x, y), (g, k, int((x != y).sum()))\n\
         \x20   assert np.array_equal(a['data/demo_0/' + g + '/agentview_image'][1:], a['data/demo_0/next_obs/agentview_image'][:-1]) if g == 'obs' else True\n\
         print('same')\n",
        images.display(),
        low_dim.display()
    );
    let out = std::process::Command::new(dataset_common::python())
        .args(["-c", &compare])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // unknown cameras are refused before anything is written
    let (code, _, stderr) = ds4d(&[
        "dataset",
        "render",
        low_dim.to_str().unwrap(),
        "--cameras",
        "agentview,wristcam",
    ]);
    assert_eq!(code, 2);
    assert!(stderr.contains("wristcam"), "{stderr}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A Lift env (seed 0) and a low-dimensional recorder of it into `path`, its config as
/// `RecorderConfig::for_env` makes it, then edited.
fn lift_recorder(
    path: &std::path::Path,
    operator: &str,
    interface: &str,
    edit: impl FnOnce(&mut ds4d::demo::RecorderConfig),
) -> (ds4d::env::Env, ds4d::demo::Recorder) {
    use ds4d::env::{Env, EnvConfig};
    let spec = ds4d::tasks::load_builtin("lift").unwrap();
    let config = EnvConfig::default();
    let env = Env::new(spec.clone(), config.clone(), 0).unwrap();
    let args = ds4d::env::env_args(&spec, &config, &[], (84, 84));
    let mut recorder_config = ds4d::demo::RecorderConfig::for_env(&env, operator, interface);
    edit(&mut recorder_config);
    let recorder = ds4d::demo::Recorder::new(
        path,
        &args,
        ds4d::record::WriterOptions::default(),
        recorder_config,
        None,
    )
    .unwrap();
    (env, recorder)
}

/// A master's recording starts when the caller says its samples moved, not when the robot's
/// action does (the goal turns while the gripper aligns to the master): moving actions alone
/// leave it armed; the step reported with `input_moved` is step 0.
#[test]
fn recorder_armed_on_input_motion_starts_at_the_step_the_caller_reports() {
    let _serial = one_at_a_time();
    use ds4d::demo::StepEvent;
    use ds4d::env::Action;

    let dir = scratch_dir("recorder-input-motion");
    let (mut env, mut recorder) =
        lift_recorder(&dir.join("master.hdf5"), "bob", "mtm-replay", |_| {});
    recorder.arm_on_input_motion().unwrap();
    let turning = [0.0, 0.0, 0.0, 0.0, 0.0, 0.3, -1.0];
    let mut events = Vec::new();
    for k in 0..6 {
        recorder.observe_before(&env).unwrap();
        let info = env.step(&Action::Delta(turning)).unwrap();
        if k >= 3 {
            recorder.input_moved();
        }
        events.push(
            recorder
                .record_step(&env, turning, env.last_action_abs(), &info, 0.05 * k as f64)
                .unwrap(),
        );
    }
    assert!(
        events[..3].iter().all(|e| *e == StepEvent::NotRecording),
        "{events:?}"
    );
    for (k, event) in events[3..].iter().enumerate() {
        match event {
            StepEvent::Recorded { step, .. } => assert_eq!(*step, k),
            other => panic!("step {k}: {other:?}"),
        }
    }
    recorder.discard("done").unwrap();
    let (reports, _) = recorder.finish().unwrap();
    assert_eq!(reports.len(), 1);
    assert_eq!(reports[0].steps, 3);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The operator lifecycle through `demo::Recorder`, driven one control step at a time as the
/// GUI and teleop session drive it: armed recording starts at the first motion, a late step
/// (the loop fell behind 20 Hz) is counted and flagged, discard and redo keep the attempts under
/// /rejected with their reasons, success held for 10 steps ends the demo by itself, the raw
/// input stream keeps every row, and h5py reads it all.
#[test]
fn recorder_lifecycle_start_on_motion_discard_redo_success_and_late_steps() {
    let _serial = one_at_a_time();
    use ds4d::demo::{EpisodeEnd, Recorder, RecorderConfig, RecorderError, StepEvent};
    use ds4d::env::{Action, Env, EnvConfig};
    use ds4d::policy::{Plan, ScriptedExpert};
    use ds4d::record::WriterOptions;

    let dir = scratch_dir("recorder");
    let path = dir.join("session.hdf5");
    let (mut env, mut recorder) = lift_recorder(&path, "alice", "mtm-udp", |config| {
        config.motion_scale = Some(0.4);
        config.input_columns = vec!["t_s".into(), "x_m".into()];
    });
    let mut expert = ScriptedExpert::new(Plan::for_task("lift").unwrap());
    let mut wall_s = 100.0;
    // one control step as a session runs it; the input device delivers 4 rows per step
    let step =
        |env: &mut Env, recorder: &mut Recorder, action: [f64; 7], wall_s: f64| -> StepEvent {
            for k in 0..4 {
                recorder
                    .push_input(&[wall_s - 0.05 + 0.0125 * k as f64, action[0]])
                    .unwrap();
            }
            recorder.observe_before(env).unwrap();
            let info = env.step(&Action::Delta(action)).unwrap();
            recorder
                .record_step(env, action, env.last_action_abs(), &info, wall_s)
                .unwrap()
        };
    let expert_action = |expert: &mut ScriptedExpert, env: &Env| match expert.act(env) {
        Action::Delta(a) => a.map(|x| x.clamp(-1.0, 1.0)),
        Action::Absolute {
            world_from_gripper_goal,
            gripper,
        } => env.delta_action_toward(&world_from_gripper_goal, gripper),
    };

    // armed: idle steps are not recorded, the first motion is step 0
    recorder.arm(0.01).unwrap();
    let still = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0];
    for _ in 0..3 {
        wall_s += 0.05;
        assert_eq!(
            step(&mut env, &mut recorder, still, wall_s),
            StepEvent::NotRecording
        );
    }
    for k in 0..12 {
        // one step arrives 0.2 s after the previous: the loop fell behind
        wall_s += if k == 6 { 0.2 } else { 0.05 };
        let action = expert_action(&mut expert, &env);
        let event = step(&mut env, &mut recorder, action, wall_s);
        match event {
            StepEvent::Recorded { step, late, .. } => {
                assert_eq!(step, k);
                assert_eq!(late, k == 6, "step {k}");
            }
            other => panic!("step {k}: {other:?}"),
        }
    }
    assert_eq!(recorder.late_steps(), 1);
    recorder.discard("operator slipped").unwrap();
    // a step without observe_before is refused, not mislabelled
    recorder.start().unwrap();
    let info = env.step(&Action::Delta(still)).unwrap();
    assert!(matches!(
        recorder.record_step(&env, still, env.last_action_abs(), &info, wall_s),
        Err(RecorderError::NotObserved)
    ));
    // redo: the attempt so far is kept as rejected, a new one starts on a fresh layout
    env.reset(1).unwrap();
    expert.reset();
    for _ in 0..5 {
        wall_s += 0.05;
        let action = expert_action(&mut expert, &env);
        step(&mut env, &mut recorder, action, wall_s);
    }
    recorder.redo("bad grasp").unwrap();
    env.reset(1).unwrap();
    expert.reset();
    let mut steps = 0;
    let end = loop {
        wall_s += 0.05;
        let action = expert_action(&mut expert, &env);
        let event = step(&mut env, &mut recorder, action, wall_s);
        steps += 1;
        if let StepEvent::Ended {
            end,
            steps,
            late_steps,
        } = event
        {
            assert_eq!(late_steps, 0);
            break (end, steps);
        }
        assert!(steps < 400, "the expert did not succeed");
    };
    assert_eq!(end.0, EpisodeEnd::Success);
    assert_eq!(end.1, steps);
    let (reports, stats) = recorder.finish().unwrap();
    let names: Vec<&str> = reports.iter().map(|r| r.name.as_str()).collect();
    assert_eq!(names, ["attempt_0", "attempt_1", "demo_0"]);
    assert!(reports.iter().all(|r| r.error.is_none() && r.write_s > 0.0));
    assert_eq!(stats.recorded_steps, 12 + 5 + steps);
    // each post-action observation served as the next pre-action one
    assert!(stats.reused_observations >= 12 + 5 + steps - 3, "{stats:?}");

    let summary = read_summary(&path).unwrap();
    assert_eq!(summary.demos.len(), 1);
    assert_eq!(summary.demos[0].seed, 1);
    assert_eq!(summary.demos[0].operator, "alice");
    assert_eq!(summary.rejected_attempts[0].rejection, "discarded");
    assert_eq!(summary.rejected_attempts[0].reason, "operator slipped");
    assert_eq!(summary.rejected_attempts[0].num_samples, 12);
    assert_eq!(summary.rejected_attempts[1].reason, "redo: bad grasp");
    assert_eq!(summary.rejected_attempts[1].num_samples, 5);
    let check = format!(
        "import h5py, json, numpy as np\n\
         f = h5py.File('{}', 'r')\n\
         a = f['rejected/attempt_0']; d = f['data/demo_0']\n\
         print(json.dumps(dict(late=int(a.attrs['late_steps']), flag=int(a.attrs['control_late']),\n\
         \x20   gap=float(a.attrs['max_step_gap_s']), rows=int(a['input_stream'].shape[0]),\n\
         \x20   t0=float(a['input_stream'][0, 0]), wall=a['step_wall_s'][()].tolist(),\n\
         \x20   demo_flag=int(d.attrs['control_late']), lam=float(d.attrs['lambda']),\n\
         \x20   interface=d.attrs['interface'], demo_rows=int(d['input_stream'].shape[0]))))\n",
        path.display()
    );
    let out = std::process::Command::new(dataset_common::python())
        .args(["-c", &check])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let h5: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(h5["late"], 1);
    assert_eq!(h5["flag"], 1);
    assert!((h5["gap"].as_f64().unwrap() - 0.2).abs() < 1e-9);
    // the rows of the step during which motion began, and of every recorded step
    assert_eq!(h5["rows"], 4 * 12);
    assert!((h5["t0"].as_f64().unwrap() + 0.05).abs() < 1e-9, "{h5}");
    let wall: Vec<f64> = serde_json::from_value(h5["wall"].clone()).unwrap();
    assert_eq!(wall.len(), 12);
    assert!((wall[6] - wall[5] - 0.2).abs() < 1e-9 && (wall[1] - wall[0] - 0.05).abs() < 1e-9);
    assert_eq!(h5["demo_flag"], 0);
    assert_eq!(h5["lam"], 0.4);
    assert_eq!(h5["interface"], "mtm-udp");
    assert_eq!(h5["demo_rows"], 4 * steps);
    // an unwritable place is refused before anyone starts
    let args = ds4d::env::env_args(env.spec(), &EnvConfig::default(), &[], (84, 84));
    let error = Recorder::new(
        std::path::Path::new("/nonexistent-ds4d/x.hdf5"),
        &args,
        WriterOptions::default(),
        RecorderConfig::for_env(&env, "alice", "keyboard"),
        None,
    )
    .unwrap_err();
    assert!(error.to_string().contains("does not exist"), "{error}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Runs a Python snippet with the project venv's interpreter (h5py); it must succeed.
fn run_python_snippet(code: &str) {
    let out = std::process::Command::new(dataset_common::python())
        .args(["-c", code])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
