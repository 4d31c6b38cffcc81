//! `ds4d headless`, `ds4d bench env` and `ds4d study simulate/report/plan`, run as a user would.

mod cli_common;

use cli_common::ds4d;
use std::path::PathBuf;
use std::process::Command;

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
        stderr.contains("no task `juggle`") && stderr.contains("lift"),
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
    // without robosuite beside it, the ratio is against a constant, and labelled so
    assert_eq!(report["robosuite_env_steps_per_sec"], 153.0);
    assert_eq!(report["robosuite_source"], "reference");
    assert!(
        report["robosuite_note"]
            .as_str()
            .unwrap()
            .contains("another machine")
    );
    assert!((report["speedup_vs_robosuite"].as_f64().unwrap() - rate / 153.0).abs() < 1e-9);
    let substep = report["substep_us"].as_f64().unwrap();
    assert!((substep - 1e6 / (rate * 25.0)).abs() < 1e-6);
    // by default robosuite's peer workload: uniform random delta actions
    assert_eq!(report["actions"], "random");
    let (code, stdout, _) = ds4d(&[
        "bench",
        "env",
        "--task",
        "lift",
        "--steps",
        "5",
        "--samples",
        "1",
        "--actions",
        "expert",
    ]);
    assert_eq!(code, 0);
    assert!(stdout.contains("(Expert actions)"), "{stdout}");
    assert!(
        stdout.contains("robosuite (constant from elsewhere)"),
        "{stdout}"
    );
}

#[test]
fn bench_env_with_an_interpreter_that_has_no_robosuite_fails_clearly() {
    // python3 without robosuite: the peer script's ImportError is reported, nothing is printed
    // as a ratio
    let bench_with = |python: &str| {
        ds4d(&[
            "bench",
            "env",
            "--task",
            "lift",
            "--steps",
            "5",
            "--samples",
            "1",
            "--robosuite-python",
            python,
        ])
    };
    let (code, stdout, stderr) = bench_with("/usr/bin/python3");
    assert_ne!(code, 0);
    assert!(stdout.is_empty(), "{stdout}");
    assert!(
        stderr.contains("robosuite's benchmark failed under /usr/bin/python3")
            && stderr.contains("No module named"),
        "{stderr}"
    );
    let (code, _, stderr) = bench_with("/nonexistent/python");
    assert_ne!(code, 0);
    assert!(
        stderr.contains("could not start /nonexistent/python"),
        "{stderr}"
    );
}

/// A small study: 2 simulated operators x 2 interfaces (master, keyboard) x lift x 2 trials.
const SMALL_STUDY: &str = r#"
[study]
name = "cli-small"
seed = 11
trials_per_cell = 2
give_up_after_secs = 40.0
[rest]
every_trials = 3
[[operators]]
id = "A"
[[operators]]
id = "B"
[operators.simulated]
reaction_time_s = 0.3
hand_workspace_radius_m = 0.08
[[interfaces]]
id = "mtm"
kind = "mtm"
[[interfaces]]
id = "keys"
kind = "keyboard"
[[tasks]]
name = "lift"
"#;

/// Writes `study` to `study.toml` in a fresh temporary folder (`ds4d-study-<tag>-<pid>`), runs
/// `ds4d study simulate --config <it> --out <folder>/run <extra>`, which must succeed, and
/// returns the folder, the run's output folder and the command's stdout.
fn simulate_study(tag: &str, study: &str, extra: &[&str]) -> (PathBuf, PathBuf, String) {
    let dir = std::env::temp_dir().join(format!("ds4d-study-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("study.toml");
    std::fs::write(&config, study).unwrap();
    let out = dir.join("run");
    let mut args = vec![
        "study",
        "simulate",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let (code, stdout, stderr) = ds4d(&args);
    assert_eq!(code, 0, "{stderr}");
    (dir, out, stdout)
}

fn decode_png(path: &std::path::Path) -> (u32, u32, Vec<u8>) {
    let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut reader = png::Decoder::new(file).read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    assert_eq!(info.color_type, png::ColorType::Rgb);
    (info.width, info.height, buf)
}

/// Simulated MTM operators at motion scale 1 with a small comfortable reach: every reach to
/// the cube is longer than the hand's workspace, so they clutch and reach again (a reach
/// right after a clutch sweeps across the workspace instead of clutching once more).
#[test]
fn study_simulate_master_operators_clutch_through_long_reaches() {
    let study = SMALL_STUDY
        .replace("[[interfaces]]\nid = \"keys\"\nkind = \"keyboard\"\n", "")
        .replace("kind = \"mtm\"\n", "kind = \"mtm\"\nscale = 1.0\n");
    assert!(!study.contains("keyboard") && study.contains("scale = 1.0"));
    let (dir, out, _) = simulate_study("reach", &study, &[]);
    let config = dir.join("study.toml");
    let rows = ds4d::study::read_trials_csv(&out.join("trials.csv")).unwrap();
    assert_eq!(rows.len(), 4);
    for r in &rows {
        assert!(r.metrics.success, "{r:?}");
        let t = r.metrics.completion_time_s.unwrap();
        assert!(t < 20.0, "{t}");
        // a clutch or two per reach, not one every reaction time
        assert!(
            r.metrics.clutch_count >= 1 && r.metrics.clutch_count < 15,
            "{r:?}"
        );
    }
    // the demonstrations leave out the idle steps, clutched from start to end or no-ops (the
    // robot held its pose: a policy would learn to wait there), and keep them when asked to
    let demo_steps =
        |out: &std::path::Path, rows: &[ds4d::study::TrialRow]| -> Vec<(usize, usize)> {
            rows.iter()
                .map(|r| {
                    let (file, group) = r.demonstration.split_once(':').unwrap();
                    let name = group.trim_start_matches("/data/");
                    let demo = ds4d::record::dataset::read_demo(&out.join(file), name).unwrap();
                    (demo.actions.len(), r.control_steps)
                })
                .collect()
        };
    let trimmed = demo_steps(&out, &rows);
    for (steps, control_steps) in &trimmed {
        assert!(
            steps < control_steps && *steps * 3 > *control_steps,
            "{trimmed:?}"
        );
    }
    let kept_config = dir.join("study-kept.toml");
    std::fs::write(
        &kept_config,
        std::fs::read_to_string(&config)
            .unwrap()
            .replace("[study]\n", "[study]\nrecord_idle_steps = true\n"),
    )
    .unwrap();
    let kept_out = dir.join("run-kept");
    let (code, _, stderr) = ds4d(&[
        "study",
        "simulate",
        "--config",
        kept_config.to_str().unwrap(),
        "--out",
        kept_out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    let kept_rows = ds4d::study::read_trials_csv(&kept_out.join("trials.csv")).unwrap();
    assert_eq!(kept_rows, {
        // the same trials, metrics and all: only the demonstrations differ
        let mut rows = rows.clone();
        for (row, kept) in rows.iter_mut().zip(&kept_rows) {
            row.demonstration = kept.demonstration.clone();
        }
        rows
    });
    for (steps, control_steps) in demo_steps(&kept_out, &kept_rows) {
        assert_eq!(steps, control_steps);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `[study] gripper_action = "robosuite"`: the simulated MTM operators' pinch becomes
/// robosuite's grasp toggle, the demonstrations hold +1 / -1 gripper actions and say the rule
/// in their env_args (what rollouts of a policy trained on them read back), and the operators
/// still finish.
#[test]
fn study_simulate_records_the_pinch_as_robosuites_grasp_toggle_when_the_study_asks() {
    let study = SMALL_STUDY
        .replace("[[interfaces]]\nid = \"keys\"\nkind = \"keyboard\"\n", "")
        .replace("[study]\n", "[study]\ngripper_action = \"robosuite\"\n");
    assert!(study.contains("gripper_action") && !study.contains("keyboard"));
    let (dir, out, _) = simulate_study("toggle", &study, &[]);
    let rows = ds4d::study::read_trials_csv(&out.join("trials.csv")).unwrap();
    assert_eq!(rows.len(), 4);
    let file = out.join("demos_lift.hdf5");
    let summary = ds4d::record::dataset::read_summary(&file).unwrap();
    assert_eq!(
        summary.env_args["env_kwargs"]["gripper_action"], "robosuite",
        "{}",
        summary.env_args
    );
    for r in &rows {
        assert!(r.metrics.success, "{r:?}");
        let (_, group) = r.demonstration.split_once(':').unwrap();
        let demo =
            ds4d::record::dataset::read_demo(&file, group.trim_start_matches("/data/")).unwrap();
        let gripper: Vec<f64> = demo.actions.iter().map(|a| a[6]).collect();
        assert!(
            gripper.iter().all(|g| *g == 1.0 || *g == -1.0),
            "{gripper:?}"
        );
        assert!(
            gripper.contains(&1.0) && gripper.contains(&-1.0),
            "{gripper:?}"
        );
    }
    // a rule that does not exist is refused, naming the field
    simulate_study_is_refused_naming(
        "toggle-bad",
        &SMALL_STUDY.replace("[study]\n", "[study]\ngripper_action = \"sign\"\n"),
        "gripper_action",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `ds4d study simulate` on `study` (written to a fresh temporary folder) exits 2 with an error
/// that names `field`.
fn simulate_study_is_refused_naming(tag: &str, study: &str, field: &str) {
    let dir = std::env::temp_dir().join(format!("ds4d-study-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("study.toml");
    std::fs::write(&config, study).unwrap();
    let (code, _, stderr) = ds4d(&[
        "study",
        "simulate",
        "--config",
        config.to_str().unwrap(),
        "--out",
        dir.join("bad").to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains(field), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `[study] master_goal = "per-control-step"` (robosuite's way: the master's target as one delta
/// action a control step) with the idle steps kept: every demonstration replays from its
/// recorded actions bit for bit (`ds4d dataset replay`), where the lowest-latency default
/// (the newest target at every substep) replays none exactly; a value that does not exist is
/// refused, naming the field.
#[test]
fn study_simulate_per_control_step_master_goals_record_demos_that_replay_from_their_actions() {
    let base = SMALL_STUDY
        .replace("[[interfaces]]\nid = \"keys\"\nkind = \"keyboard\"\n", "")
        .replace(
            "[study]\n",
            "[study]\ngripper_action = \"robosuite\"\nrecord_idle_steps = true\n",
        );
    assert!(!base.contains("keyboard"));
    let replay = |tag: &str, study: &str| -> serde_json::Value {
        let (dir, out, _) = simulate_study(tag, study, &[]);
        let rows = ds4d::study::read_trials_csv(&out.join("trials.csv")).unwrap();
        assert_eq!(rows.len(), 4);
        assert!(rows.iter().all(|r| r.metrics.success), "{rows:?}");
        let file = out.join("demos_lift.hdf5");
        let (code, stdout, stderr) = ds4d(&["dataset", "replay", "--json", file.to_str().unwrap()]);
        assert_eq!(code, 0, "{stderr}");
        let _ = std::fs::remove_dir_all(&dir);
        serde_json::from_str(&stdout).unwrap()
    };
    let held = replay(
        "goal-held",
        &base.replace("[study]\n", "[study]\nmaster_goal = \"per-control-step\"\n"),
    );
    assert_eq!(held["demos"], 4, "{held}");
    assert_eq!(held["action_replay_exact"], 4, "{held}");
    let every = replay("goal-every", &base);
    assert_eq!(every["action_replay_exact"], 0, "{every}");
    let drift: Vec<f64> = every["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["actions"]["max_eef_error_m"].as_f64().unwrap())
        .collect();
    println!("every-substep goals replayed from their actions: eef drift (m) {drift:?}");

    simulate_study_is_refused_naming(
        "goal-bad",
        &base.replace("[study]\n", "[study]\nmaster_goal = \"sometimes\"\n"),
        "master_goal",
    );
}

/// The simulated MTM operators pick the can up from bin1 and drop it into its compartment of
/// bin2 (clutching through the long reach at motion scale 1), under robosuite's gripper rule as
/// the Table 2 experiment's `can-operators` dataset records them: every trial succeeds and is a
/// demonstration that ends in success.
#[test]
fn study_simulate_master_operators_pick_and_place_the_can() {
    master_operators_succeed_at("can", "pick_place_can", "", 3.0, 60);
}

/// The simulated MTM operators put the square nut on its peg: a grasp of the handle in two
/// reaches (over it, then just above it), the nut turned square to the peg and carried over it,
/// lowered to just above the peg's top and then down it, let go. With the master's target once
/// a control step and robosuite's gripper rule, as the Table 2 experiment's `square-operators`
/// dataset records them, every trial succeeds and is a demonstration that ends in success.
#[test]
fn study_simulate_master_operators_put_the_square_nut_on_its_peg() {
    master_operators_succeed_at(
        "square",
        "nut_assembly_square",
        "master_goal = \"per-control-step\"\n",
        5.0,
        100,
    );
}

/// SMALL_STUDY on the MTM alone (motion scale 1, 60 s to give up, robosuite's gripper rule and
/// `extra_study` in `[study]`) for `task`: every one of its 4 trials succeeds, takes more than
/// `min_seconds` (and under 60), and is a demonstration of more than `min_actions` steps that
/// ends in success.
fn master_operators_succeed_at(
    tag: &str,
    task: &str,
    extra_study: &str,
    min_seconds: f64,
    min_actions: usize,
) {
    let study = SMALL_STUDY
        .replace("[[interfaces]]\nid = \"keys\"\nkind = \"keyboard\"\n", "")
        .replace("kind = \"mtm\"\n", "kind = \"mtm\"\nscale = 1.0\n")
        .replace("give_up_after_secs = 40.0", "give_up_after_secs = 60.0")
        .replace(
            "[study]\n",
            &format!("[study]\ngripper_action = \"robosuite\"\n{extra_study}"),
        )
        .replace("name = \"lift\"", &format!("name = \"{task}\""));
    assert!(study.contains(task) && !study.contains("keyboard"));
    let (dir, out, _) = simulate_study(tag, &study, &[]);
    let rows = ds4d::study::read_trials_csv(&out.join("trials.csv")).unwrap();
    assert_eq!(rows.len(), 4);
    let file = out.join(format!("demos_{task}.hdf5"));
    for r in &rows {
        assert!(r.metrics.success, "{r:?}");
        let seconds = r.metrics.completion_time_s.unwrap();
        assert!(seconds > min_seconds && seconds < 60.0, "{r:?}");
        let (_, group) = r.demonstration.split_once(':').unwrap();
        let demo =
            ds4d::record::dataset::read_demo(&file, group.trim_start_matches("/data/")).unwrap();
        assert!(demo.actions.len() > min_actions, "{}", demo.actions.len());
        assert!(demo.success, "{group}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn study_simulate_writes_the_table_figures_and_demonstrations() {
    let (dir, out, stdout) = simulate_study("cli", SMALL_STUDY, &["--json"]);
    let config = dir.join("study.toml");
    let summary: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(summary["trials"], 8);
    assert!(
        summary["operators"]
            .as_str()
            .unwrap()
            .starts_with("SIMULATED"),
        "{summary}"
    );
    // the tidy table: one row per trial, every row a simulated stand-in
    let rows = ds4d::study::read_trials_csv(&out.join("trials.csv")).unwrap();
    assert_eq!(rows.len(), 8);
    assert!(
        rows.iter()
            .all(|r| r.operator_kind == ds4d::study::OperatorKind::Simulated)
    );
    for interface in ["mtm", "keys"] {
        let cell: Vec<_> = rows.iter().filter(|r| r.interface == interface).collect();
        assert_eq!(cell.len(), 4);
        // the simulated operators finish lift with both interfaces, in a plausible time
        for r in &cell {
            assert!(r.metrics.success, "{r:?}");
            let t = r.metrics.completion_time_s.unwrap();
            assert!(t > 1.0 && t < 30.0, "{interface}: {t}");
            assert!(r.metrics.gripper_path_m > 0.1 && r.metrics.gripper_path_m < 2.0);
            assert!(r.metrics.gripper_ldlj.unwrap() < -5.3);
        }
    }
    for r in rows.iter().filter(|r| r.interface == "mtm") {
        assert!(r.metrics.master_path_m.unwrap() > 0.1, "{r:?}");
    }
    // operator B's small comfortable reach makes it clutch on the master
    assert!(
        rows.iter()
            .filter(|r| r.interface == "mtm" && r.operator == "B")
            .all(|r| r.metrics.clutch_count >= 1)
    );
    for r in rows.iter().filter(|r| r.interface == "keys") {
        assert_eq!((r.metrics.clutch_count, r.metrics.master_path_m), (0, None));
    }
    // Table 1 and the summary CSV carry n and say who the operators were
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("## Table 1: completion time (s)"), "{md}");
    assert!(md.contains("SIMULATED operators (model stand-ins, not human data)"));
    assert!(md.contains("(n = 4)"), "{md}");
    let table1 = std::fs::read_to_string(out.join("table1.csv")).unwrap();
    let lines: Vec<&str> = table1.lines().collect();
    assert_eq!(
        lines[0],
        "operators,interface,task,metric,mean,sd,n,trials,successes"
    );
    let completion: Vec<Vec<&str>> = lines
        .iter()
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[3] == "completion_time_s")
        .collect();
    assert_eq!(completion.len(), 2);
    for f in &completion {
        assert_eq!(f[0], "simulated");
        assert_eq!(f[6], "4");
        let mean: f64 = f[4].parse().unwrap();
        let sd: f64 = f[5].parse().unwrap();
        assert!(mean > 1.0 && sd >= 0.0);
    }
    // figures: PNGs decode and are not blank; SVGs have their titles as text
    for name in ["completion_time_by_operator", "learning_curve", "metrics"] {
        let (w, h, rgb) = decode_png(&out.join(format!("{name}.png")));
        assert!(w >= 800 && h >= 400);
        let inked = rgb.chunks(3).filter(|p| p.iter().any(|&c| c < 200)).count();
        let fraction = inked as f64 / (w * h) as f64;
        assert!(fraction > 0.01 && fraction < 0.6, "{name}: {fraction}");
        // coloured series, not only black text and grey grid
        assert!(
            rgb.chunks(3)
                .any(|p| (p[0] as i32 - p[2] as i32).abs() > 100),
            "{name}"
        );
        let svg = std::fs::read_to_string(out.join(format!("{name}.svg"))).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.contains("SIMULATED operators"),
            "{name}"
        );
    }
    // the input streams in the replay format, one file per trial
    let inputs = std::fs::read_dir(out.join("inputs")).unwrap().count();
    assert_eq!(inputs, 8);
    // a second run into the same folder is refused (it would mix two studies)
    let (code, _, stderr) = ds4d(&[
        "study",
        "simulate",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2);
    assert!(stderr.contains("already holds a study"), "{stderr}");
    // `study report` rebuilds the same report from the table alone
    let again = dir.join("again");
    let (code, _, stderr) = ds4d(&[
        "study",
        "report",
        out.to_str().unwrap(),
        "--out",
        again.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(
        std::fs::read_to_string(again.join("report.md")).unwrap(),
        md
    );
    assert!(again.join("metrics.svg").exists());
    // h5py: every trial's demonstration carries its metrics
    let python = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    let script = r#"
import h5py, json, sys
f = h5py.File(sys.argv[1], "r")
out = {"demos": len(f["data"]), "rejected": len(f.get("rejected", {}))}
g = f["data/demo_0"]
out["row"] = json.loads(g.attrs["study_trial_json"])
out["completion"] = float(g.attrs["study_completion_time_s"])
out["steps"] = int(g.attrs["num_samples"])
out["idle_left_out"] = int(g.attrs["study_idle_steps_left_out"])
out["env_args"] = json.loads(f["data"].attrs["env_args"])
print(json.dumps(out))
"#;
    let result = Command::new(&python)
        .arg("-c")
        .arg(script)
        .arg(out.join("demos_lift.hdf5"))
        .output()
        .expect("the project venv's python (scripts/install-deps.sh)");
    assert!(
        result.status.success(),
        "{}",
        String::from_utf8_lossy(&result.stderr)
    );
    let h5: serde_json::Value = serde_json::from_slice(&result.stdout).unwrap();
    assert_eq!(h5["demos"], 8);
    assert_eq!(h5["row"]["operator_kind"], "simulated");
    let first = rows
        .iter()
        .find(|r| r.demonstration.ends_with("/data/demo_0"))
        .unwrap();
    assert!(
        (h5["completion"].as_f64().unwrap() - first.metrics.completion_time_s.unwrap()).abs()
            < 1e-9
    );
    // every control step is either in the demonstration or counted as an idle one left out
    let recorded = h5["steps"].as_u64().unwrap() as usize;
    let left_out = h5["idle_left_out"].as_u64().unwrap() as usize;
    assert_eq!(recorded + left_out, first.control_steps, "{h5}");
    assert!(left_out > 0 && recorded > 0, "{h5}");
    // the recorder's env_args (robomimic recreates the env from them), with the study's name
    let args = &h5["env_args"];
    assert_eq!(args["env_name"], "Lift");
    assert_eq!(args["env_version"], ds4d::env::env_version());
    assert_eq!(args["env_kwargs"]["controller_configs"]["type"], "OSC_POSE");
    assert_eq!(args["ds4d"]["operators"], "simulated");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn study_plan_lists_the_seeded_order_and_bad_files_name_the_field() {
    let dir = std::env::temp_dir().join(format!("ds4d-study-plan-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("study.toml");
    std::fs::write(&config, SMALL_STUDY).unwrap();
    let (code, stdout, stderr) = ds4d(&["study", "plan", "--config", config.to_str().unwrap()]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("8 trials"), "{stdout}");
    assert!(stdout.contains("-- rest 60 s --"), "{stdout}");
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        SMALL_STUDY.replace("kind = \"keyboard\"", "kind = \"joystick\""),
    )
    .unwrap();
    let (code, _, stderr) = ds4d(&["study", "simulate", "--config", bad.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("interfaces[1].kind") && stderr.contains("joystick"),
        "{stderr}"
    );
    let door = dir.join("door.toml");
    std::fs::write(
        &door,
        SMALL_STUDY.replace("name = \"lift\"", "name = \"door\""),
    )
    .unwrap();
    let (code, _, stderr) = ds4d(&["study", "simulate", "--config", door.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("tasks[0].name") && stderr.contains("no plan"),
        "{stderr}"
    );
    let (code, _, stderr) = ds4d(&["study", "report", dir.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(stderr.contains("trials.csv"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// All five of Table 1's interfaces in one simulated study: the MTM, the SpaceMouse, the
/// keyboard, and a VR controller and a phone (through the web input's own conversion of XR
/// samples: hold-to-move as the clutch, a trigger or slider as the gripper, each device's
/// tracking jitter). Every trial is recorded like the master's and Table 1 has the five rows.
#[test]
fn study_simulate_runs_table_1s_five_interfaces_with_phone_and_vr() {
    let study = SMALL_STUDY
        .replace("trials_per_cell = 2", "trials_per_cell = 1")
        .replace(
            "[[tasks]]",
            "[[interfaces]]\nid = \"3d-mouse\"\nkind = \"spacemouse\"\n\
             [[interfaces]]\nid = \"vr\"\nkind = \"vr\"\n\
             [[interfaces]]\nid = \"phone\"\nkind = \"phone\"\n[[tasks]]",
        );
    let (dir, out, _) = simulate_study("five", &study, &[]);
    let rows = ds4d::study::read_trials_csv(&out.join("trials.csv")).unwrap();
    assert_eq!(rows.len(), 10);
    for r in &rows {
        assert!(r.metrics.success, "{r:?}");
        let t = r.metrics.completion_time_s.unwrap();
        assert!(t > 1.0 && t < 30.0, "{}: {t}", r.interface);
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for interface in ["mtm", "keys", "3d-mouse", "vr", "phone"] {
        assert!(
            md.contains(&format!("| {interface} |")),
            "{interface}: {md}"
        );
    }
    assert!(md.contains("SIMULATED operators"));
    // the XR devices' streams: poses at their frame rates with their jitter (white noise:
    // second differences have sqrt(6) times its RMS), the grip / hold button as the clutch,
    // the trigger or slider from open to closed
    let stream = |interface: &str| -> (f64, f64, usize, (f64, f64)) {
        let row = rows
            .iter()
            .find(|r| r.interface == interface && r.operator == "A")
            .unwrap();
        let name = format!("{:04}_A_{interface}_lift_1.jsonl", row.index);
        let text = std::fs::read_to_string(out.join("inputs").join(name)).unwrap();
        let mut poses: Vec<(f64, [f64; 3])> = Vec::new();
        let (mut clutch_events, mut angles) = (0usize, Vec::new());
        for line in text.lines() {
            let v: serde_json::Value = serde_json::from_str(line).unwrap();
            let input = &v["input"];
            match input["kind"].as_str().unwrap() {
                "pose" => {
                    let p = &input["translation_m"];
                    poses.push((
                        v["t_secs"].as_f64().unwrap(),
                        [0, 1, 2].map(|k| p[k].as_f64().unwrap()),
                    ));
                }
                "pedal" if input["pedal"] == "clutch" => clutch_events += 1,
                "gripper" => angles.push(input["angle_rad"].as_f64().unwrap()),
                _ => {}
            }
        }
        let span = poses.last().unwrap().0 - poses[0].0;
        let rate = (poses.len() - 1) as f64 / span;
        let d2: Vec<f64> = poses
            .windows(3)
            .flat_map(|w| (0..3).map(move |k| w[2].1[k] - 2.0 * w[1].1[k] + w[0].1[k]))
            .collect();
        let rms = (d2.iter().map(|x| x * x).sum::<f64>() / d2.len() as f64).sqrt() / 6f64.sqrt();
        let open = angles.iter().cloned().fold(f64::MIN, f64::max);
        let closed = angles.iter().cloned().fold(f64::MAX, f64::min);
        (rate, rms, clutch_events, (open, closed))
    };
    let (vr_rate, vr_jitter, vr_clutch, (vr_open, vr_closed)) = stream("vr");
    let (phone_rate, phone_jitter, phone_clutch, (phone_open, phone_closed)) = stream("phone");
    println!(
        "vr: {vr_rate:.1} Hz, jitter {:.2} mm, {vr_clutch} clutch events; phone: {phone_rate:.1} Hz, jitter {:.2} mm, {phone_clutch} clutch events",
        vr_jitter * 1e3,
        phone_jitter * 1e3
    );
    assert!((vr_rate - 90.0).abs() < 1.0 && (phone_rate - 60.0).abs() < 1.0);
    assert!((0.3e-3..0.8e-3).contains(&vr_jitter), "{vr_jitter}");
    assert!((1.6e-3..2.6e-3).contains(&phone_jitter), "{phone_jitter}");
    assert!(vr_clutch >= 1 && phone_clutch >= 1);
    for (open, closed) in [(vr_open, vr_closed), (phone_open, phone_closed)] {
        assert!((open - 60f64.to_radians()).abs() < 1e-9 && closed.abs() < 1e-9);
    }
    for r in rows
        .iter()
        .filter(|r| r.interface == "vr" || r.interface == "phone")
    {
        assert!(r.metrics.master_path_m.unwrap() > 0.1, "{r:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
