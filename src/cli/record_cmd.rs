//! `ds4d record` (headless scripted collection into a robomimic dataset) and `ds4d dataset
//! info | replay | render`.

use std::io::{IsTerminal, Write};
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, anyhow, bail};

use super::headless_cmd::task_spec;
use crate::demo::batch::{ActionNoise, BatchProgress, record_scripted};
use crate::demo::replay::replay_demo;
use crate::demo::{Recorder, RecorderConfig};
use crate::env::env_args;
use crate::env::env_args::gripper_action_of;
use crate::env::{Env, EnvConfig};
use crate::policy::{Plan, ScriptedExpert};
use crate::record::dataset::{WriterOptions, demo_names, read_demo, read_summary};
use crate::tasks::TaskSpec;

/// A progress line on stderr: redrawn in place on a terminal, one line per tenth otherwise.
#[derive(Debug)]
pub struct Progress {
    label: String,
    total: usize,
    terminal: bool,
    last_tenth: usize,
}

impl Progress {
    pub fn new(label: &str, total: usize) -> Self {
        Self {
            label: label.into(),
            total,
            terminal: std::io::stderr().is_terminal(),
            last_tenth: 0,
        }
    }

    pub fn update(&mut self, done: usize, detail: &str) {
        let total = self.total.max(1);
        let width = 30;
        let filled = (done * width) / total;
        let bar: String = "#".repeat(filled) + &"-".repeat(width - filled);
        let line = format!("{} [{bar}] {done}/{} {detail}", self.label, self.total);
        let mut stderr = std::io::stderr();
        if self.terminal {
            let _ = write!(stderr, "\r{line}\x1b[K");
            if done >= self.total {
                let _ = writeln!(stderr);
            }
        } else {
            let tenth = (done * 10) / total;
            if tenth > self.last_tenth || done == self.total || done == 1 {
                self.last_tenth = tenth;
                let _ = writeln!(stderr, "{line}");
            }
        }
        let _ = stderr.flush();
    }
}

/// "WxH" -> (width, height) of `--size`.
fn parse_size(size: &str) -> anyhow::Result<(u32, u32)> {
    super::parse_image_size("--size", size, 1024)
}

fn camera_list(cameras: &str) -> anyhow::Result<Vec<String>> {
    let list: Vec<String> = cameras
        .split(',')
        .map(|c| c.trim().to_string())
        .filter(|c| !c.is_empty())
        .collect();
    if list.is_empty() {
        bail!("--cameras: give at least one camera, e.g. agentview,robot0_eye_in_hand");
    }
    Ok(list)
}

/// What `ds4d record` was asked for.
#[derive(Debug)]
pub struct RecordRequest<'a> {
    pub task: &'a str,
    pub episodes: usize,
    pub out: &'a Path,
    pub images: bool,
    pub cameras: &'a str,
    pub size: &'a str,
    pub seed: u64,
    pub operator: &'a str,
    /// Gaussian noise on the expert's arm actions (0: none), `demo::batch::ActionNoise`.
    pub action_noise_std: f64,
    /// What the recorded actions' gripper value means.
    pub gripper_action: crate::env::GripperAction,
    /// Publish the recording as the SimulatorNode (ROS 1 on $ROS_MASTER_URI or localhost:11311,
    /// ROS 2 on $ROS_DOMAIN_ID or domain 0, loopback only).
    pub publish: Option<crate::simnode::PublishOptions>,
    /// Write a LeRobot v3.0 dataset at `out` instead of a robomimic file: cameras as video with
    /// these settings (None: PNG).
    pub lerobot: Option<Option<crate::record::video::H264Settings>>,
    pub json: bool,
}

/// A LeRobot dataset's task string for a task: its description, or its name without one.
fn lerobot_task_string(name: &str, description: Option<&str>) -> String {
    description
        .filter(|d| !d.is_empty())
        .unwrap_or(name)
        .to_string()
}

/// Where `record --format lerobot` records before the export: a hidden file beside the dataset.
fn lerobot_staging_file(out: &Path) -> std::path::PathBuf {
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let leaf = out.file_name().map_or_else(
        || "dataset".to_string(),
        |n| n.to_string_lossy().to_string(),
    );
    parent.join(format!(".{leaf}.recording-{}.hdf5", std::process::id()))
}

#[cfg(any(feature = "ros1", feature = "ros2"))]
type Publisher = Option<crate::simnode::FramePublisher>;
#[cfg(not(any(feature = "ros1", feature = "ros2")))]
type Publisher = ();

#[cfg(any(feature = "ros1", feature = "ros2"))]
fn open_publisher(options: Option<&crate::simnode::PublishOptions>) -> anyhow::Result<Publisher> {
    // ROS's own environment names the master and the domain (else localhost:11311, domain 0)
    let mut ros = crate::teleop::config::RosConfig::default();
    if let Ok(uri) = std::env::var("ROS_MASTER_URI") {
        ros.master_uri = uri;
    }
    if let Ok(domain) = std::env::var("ROS_DOMAIN_ID") {
        ros.domain_id = domain
            .parse()
            .with_context(|| format!("ROS_DOMAIN_ID '{domain}' is not a domain number"))?;
    }
    options
        .map(|options| {
            crate::simnode::FramePublisher::open(options, &ros).context("the SimulatorNode")
        })
        .transpose()
}

#[cfg(not(any(feature = "ros1", feature = "ros2")))]
fn open_publisher(options: Option<&crate::simnode::PublishOptions>) -> anyhow::Result<Publisher> {
    if options.is_some() {
        bail!("--publish-ros1 / --publish-ros2 need the ros1 / ros2 feature");
    }
    Ok(())
}

#[cfg(any(feature = "ros1", feature = "ros2"))]
fn publish_step(publisher: &mut Publisher, env: &mut Env, episode: usize) {
    if let Some(publisher) = publisher {
        publisher.offer_if_due(std::time::Instant::now(), env, episode as u64);
    }
}

#[cfg(not(any(feature = "ros1", feature = "ros2")))]
fn publish_step(_publisher: &mut Publisher, _env: &mut Env, _episode: usize) {}

#[cfg(any(feature = "ros1", feature = "ros2"))]
fn publisher_status(publisher: &Publisher) -> Option<crate::simnode::SimNodeStatus> {
    publisher.as_ref().map(|p| p.node().status())
}

#[cfg(not(any(feature = "ros1", feature = "ros2")))]
fn publisher_status(_publisher: &Publisher) -> Option<crate::simnode::SimNodeStatus> {
    None
}

#[cfg(feature = "gui")]
fn camera_source(
    env: &Env,
    cameras: &[String],
    size: (u32, u32),
) -> anyhow::Result<Box<dyn crate::demo::ObservationSource>> {
    let names: Vec<&str> = cameras.iter().map(String::as_str).collect();
    let cams = crate::demo::cameras::EnvCameras::new(env, &names, size.0, size.1)
        .context("camera observations need a GPU adapter or Mesa's lavapipe")?;
    Ok(Box::new(cams))
}

#[cfg(not(feature = "gui"))]
fn camera_source(
    _env: &Env,
    _cameras: &[String],
    _size: (u32, u32),
) -> anyhow::Result<Box<dyn crate::demo::ObservationSource>> {
    bail!("image observations need the renderer: this ds4d was built without the `gui` feature")
}

pub fn record(request: &RecordRequest) -> anyhow::Result<ExitCode> {
    let spec = task_spec(request.task)?;
    let plan = Plan::for_task(&spec.name).with_context(|| {
        format!(
            "task '{}' has no scripted expert (there are experts for lift, stack, pick_place_can, nut_assembly_square, nut_assembly_round)",
            spec.name
        )
    })?;
    if request.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let noise =
        ActionNoise::new(request.action_noise_std).map_err(|e| anyhow!("--action-noise: {e}"))?;
    let size = parse_size(request.size)?;
    let cameras = if request.images {
        camera_list(request.cameras)?
    } else {
        Vec::new()
    };
    let config = EnvConfig {
        gripper_action: request.gripper_action,
        ..EnvConfig::default()
    };
    let mut env = Env::new(spec.clone(), config.clone(), request.seed)?;
    let source = if request.images {
        Some(camera_source(&env, &cameras, size)?)
    } else {
        None
    };
    let args = env_args(&spec, &config, &cameras, (size.1, size.0));
    let mut recorder_config = RecorderConfig::for_env(&env, request.operator, "scripted");
    recorder_config.action_noise_std = noise.as_ref().map(ActionNoise::std);
    // a LeRobot dataset: recorded as robomimic (durable episode by episode), exported at the end
    let staging = request
        .lerobot
        .as_ref()
        .map(|_| lerobot_staging_file(request.out));
    let hdf5_out = staging.as_deref().unwrap_or(request.out);
    let recorder = Recorder::new(
        hdf5_out,
        &args,
        WriterOptions::default(),
        recorder_config,
        source,
    )?;
    let first_demo = recorder.next_demo_name().to_string();
    let mut expert = ScriptedExpert::new(plan);
    let mut publisher = open_publisher(request.publish.as_ref())?;
    let mut bar = Progress::new(&format!("record {}", spec.name), request.episodes);
    let report = record_scripted(
        &mut env,
        &mut expert,
        noise,
        recorder,
        request.seed,
        request.episodes,
        |p: &BatchProgress| {
            bar.update(
                p.done,
                &format!(
                    "{} ok, {} steps, {:.0} steps/s",
                    p.successes,
                    p.steps,
                    p.steps as f64 / p.elapsed_s.max(1e-9)
                ),
            )
        },
        |env, episode| publish_step(&mut publisher, env, episode),
    )?;
    if let Some(status) = publisher_status(&publisher) {
        eprintln!(
            "SimulatorNode: {} frames and {} camera frames published ({}); cameras: {}{}",
            status.frames_published,
            status.images_published,
            status.detail,
            status.cameras,
            missed_camera_ticks(&status)
        );
    }
    let failed_writes: Vec<&str> = report
        .writes
        .iter()
        .filter_map(|w| w.error.as_deref())
        .collect();
    let exported = match (&staging, &request.lerobot) {
        (Some(file), Some(video)) => {
            use crate::record::lerobot::{ExportOptions, export};
            let options = ExportOptions {
                fps: crate::env::CONTROL_RATE_HZ as u32,
                task_description: lerobot_task_string(&spec.name, Some(&spec.description)),
                robot_type: "panda".into(),
                overwrite: false,
                append: request.out.exists(),
                video: video.clone(),
            };
            // the staging file is this run's: its demos are the ones just recorded
            let mut bar = Progress::new("export lerobot", report.demos.max(1));
            let exported = export(file, request.out, &options, |done, _| bar.update(done, ""))
                .with_context(|| {
                    format!(
                        "the LeRobot export failed; the demonstrations are kept in {} (ds4d \
                         dataset export retries it)",
                        file.display()
                    )
                })?;
            std::fs::remove_file(file)
                .with_context(|| format!("removing the recording {}", file.display()))?;
            Some(exported)
        }
        _ => None,
    };
    if request.json {
        let out = serde_json::json!({
            "task": spec.name, "out": request.out, "images": request.images,
            "cameras": cameras, "first_seed": request.seed, "first_demo": first_demo,
            "report": report, "lerobot": exported,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "{}: {} episodes from seed {} -> {} ({} demos from {first_demo}, {} rejected)",
            spec.name,
            report.episodes,
            request.seed,
            request.out.display(),
            report.demos,
            report.rejected
        );
        println!(
            "{} control steps in {:.2} s: {:.0} steps/s, {:.1}x real time{}",
            report.control_steps,
            report.wall_s,
            report.steps_per_s,
            report.real_time_factor,
            if request.images {
                format!(" with {} cameras at {}x{}", cameras.len(), size.0, size.1)
            } else {
                String::new()
            }
        );
        if let Some(e) = &exported {
            println!(
                "LeRobot v3.0 at {}: {} episodes, {} frames, {} video file(s), {:.1} MB",
                e.out.display(),
                e.episodes,
                e.frames,
                e.video_files,
                e.bytes as f64 / 1e6
            );
        }
        println!(
            "per step: env {:.0} us, expert {:.0} us, cameras {:.0} us, recording {:.1} us",
            report.env_step_us_per_step,
            report.policy_us_per_step,
            report.cameras_us_per_step,
            report.recording_us_per_step
        );
        println!(
            "episode writes (background thread): mean {:.1} ms, max {:.1} ms; starts waited {:.1} ms in all",
            1e3 * report.write_s_mean,
            1e3 * report.write_s_max,
            1e3 * report.durability_wait_s
        );
        for w in report.writes.iter().filter(|w| !w.demo) {
            if let Some((kind, reason)) = &w.rejection {
                println!("seed {}: {kind} ({reason}) -> rejected/{}", w.seed, w.name);
            }
        }
    }
    if !failed_writes.is_empty() {
        bail!(
            "{} episodes could not be written: {}",
            failed_writes.len(),
            failed_writes.join("; ")
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `ds4d dataset export --format lerobot`: `options` as given, with the task string
/// `task_description` or else the task's own description.
pub fn export_lerobot(
    path: &Path,
    out: &Path,
    task_description: Option<&str>,
    mut options: crate::record::lerobot::ExportOptions,
    json: bool,
) -> anyhow::Result<ExitCode> {
    use crate::record::lerobot::export;
    let names = crate::record::demo_names(path)?;
    let first = names
        .first()
        .with_context(|| format!("{} has no demonstrations", path.display()))?;
    let task = crate::record::read_demo(path, first)?.task;
    let description = match task_description {
        Some(text) => text.to_string(),
        None => {
            let builtin = crate::tasks::load_builtin(&task).ok();
            lerobot_task_string(
                &task,
                builtin.as_ref().map(|spec| spec.description.as_str()),
            )
        }
    };
    options.task_description = description;
    let mut bar = Progress::new("export lerobot", names.len());
    let report = export(path, out, &options, |done, _| bar.update(done, ""))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{} -> {} (LeRobot v3.0): {} episodes, {} frames in {} data file(s) and {} video \
             file(s), {:.1} MB, {:.2} s ({:.0} frames/s); task \"{}\"",
            path.display(),
            report.out.display(),
            report.episodes,
            report.frames,
            report.data_files,
            report.video_files,
            report.bytes as f64 / 1e6,
            report.wall_s,
            report.frames_per_s,
            options.task_description
        );
    }
    Ok(ExitCode::SUCCESS)
}

pub fn info(path: &Path, json: bool) -> anyhow::Result<ExitCode> {
    let summary = read_summary(path)?;
    let lengths: Vec<i64> = summary.demos.iter().map(|d| d.num_samples).collect();
    use crate::record::dataset::DemoSummary;
    let count = |f: &dyn Fn(&DemoSummary) -> String| {
        let mut m = std::collections::BTreeMap::<String, usize>::new();
        for d in &summary.demos {
            *m.entry(f(d)).or_default() += 1;
        }
        m
    };
    let operators = count(&|d: &DemoSummary| d.operator.clone());
    let interfaces = count(&|d: &DemoSummary| d.interface.clone());
    let tasks = count(&|d: &DemoSummary| d.task.clone());
    let successes = summary.demos.iter().filter(|d| d.success).count();
    let late: Vec<&str> = summary
        .demos
        .iter()
        .filter(|d| d.late_steps > 0)
        .map(|d| d.name.as_str())
        .collect();
    let (min, max) = (
        lengths.iter().copied().min().unwrap_or(0),
        lengths.iter().copied().max().unwrap_or(0),
    );
    let mean = lengths.iter().sum::<i64>() as f64 / lengths.len().max(1) as f64;
    if json {
        let out = serde_json::json!({
            "file": path, "format_version": summary.format_version,
            "env_name": summary.env_args["env_name"], "env_args": summary.env_args,
            "demos": summary.demos.len(), "samples": summary.total, "successes": successes,
            "operators": operators, "interfaces": interfaces, "tasks": tasks,
            "length_min": min, "length_mean": mean, "length_max": max,
            "late_demos": late, "rejected": summary.rejected_attempts,
            "masks": summary.masks, "demo_list": summary.demos,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "{}: {} ({}), env {}",
        path.display(),
        summary.format_version,
        if summary.format_version.is_empty() {
            "not written by ds4d"
        } else {
            "robomimic layout"
        },
        summary.env_args["env_name"].as_str().unwrap_or("?")
    );
    println!(
        "demos {} ({} successful), samples {}, lengths min {min} / mean {mean:.1} / max {max}",
        summary.demos.len(),
        successes,
        summary.total
    );
    let show = |m: &std::collections::BTreeMap<String, usize>| {
        m.iter()
            .map(|(k, v)| format!("{k} ({v})"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!("tasks: {}", show(&tasks));
    println!("operators: {}", show(&operators));
    println!("interfaces: {}", show(&interfaces));
    if late.is_empty() {
        println!("control rate: no late steps");
    } else {
        println!(
            "control rate: {} demos had late steps (the loop fell behind 20 Hz): {}",
            late.len(),
            late.join(", ")
        );
    }
    println!(
        "masks: {}",
        summary
            .masks
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!("rejected attempts: {}", summary.rejected);
    for r in &summary.rejected_attempts {
        println!(
            "  {}: {} after {} steps (seed {}, {}): {}",
            r.name, r.rejection, r.num_samples, r.seed, r.operator, r.reason
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The task a demo was recorded on: `--task` when given, else its built-in by name.
fn demo_task(name: &str, override_task: Option<&TaskSpec>) -> anyhow::Result<TaskSpec> {
    if let Some(spec) = override_task {
        return Ok(spec.clone());
    }
    task_spec(name).with_context(|| {
        format!("the dataset's task '{name}' is not built in: pass --task with its task file")
    })
}

/// Refuses a dataset recorded by another simulator version: its states and actions would
/// replay into silent drift (the env_version changes with the physics, the robot, the tasks'
/// geometry or the observations).
fn check_env_version(path: &Path) -> anyhow::Result<()> {
    let summary = read_summary(path)?;
    let current = crate::env::env_args::env_version();
    match summary.env_args["env_version"].as_str() {
        Some(version) if version == current => Ok(()),
        Some(version) => bail!(
            "{} was recorded with {version}; this ds4d simulates {current} (its physics, robot or \
             task geometry differ, so its states and actions would not replay): replay it with \
             the ds4d that recorded it, or record it again",
            path.display()
        ),
        None => bail!(
            "{} has no env_version in its env_args: it was not recorded by ds4d",
            path.display()
        ),
    }
}

pub fn replay(
    path: &Path,
    task: Option<&str>,
    verify: bool,
    json: bool,
) -> anyhow::Result<ExitCode> {
    let override_task = task.map(task_spec).transpose()?;
    check_env_version(path)?;
    let names = demo_names(path)?;
    let config = EnvConfig {
        gripper_action: gripper_action_of(&read_summary(path)?.env_args)
            .map_err(|e| anyhow!("{}: {e}", path.display()))?,
        ..EnvConfig::default()
    };
    let mut bar = Progress::new("replay", names.len());
    let started = Instant::now();
    let mut results = Vec::new();
    for (k, name) in names.iter().enumerate() {
        let demo = read_demo(path, name)?;
        let spec = demo_task(&demo.task, override_task.as_ref())?;
        results.push(replay_demo(&spec, &config, &demo)?);
        bar.update(k + 1, name);
    }
    let wall_s = started.elapsed().as_secs_f64();
    let state_mismatches = results.iter().filter(|r| !r.states.exact).count();
    let action_successes = results.iter().filter(|r| r.actions.success).count();
    let action_exact = results.iter().filter(|r| r.actions.exact).count();
    if json {
        let out = serde_json::json!({
            "file": path, "demos": results.len(), "state_replay_exact": state_mismatches == 0,
            "state_mismatched_demos": state_mismatches, "action_replay_successes": action_successes,
            "action_replay_exact": action_exact, "wall_s": wall_s, "results": results,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        for r in &results {
            println!(
                "{}: {} steps, states {} (max state error {:.3e}, obs {:.3e}); actions from {}: {}, max eef error {:.2} mm (final {:.2} mm), object {:.2} mm, {}",
                r.name,
                r.steps,
                if r.states.exact { "exact" } else { "MISMATCH" },
                r.states.max_state_error,
                r.states.max_obs_error,
                r.actions.start,
                if r.actions.exact {
                    "bit for bit"
                } else {
                    "diverged"
                },
                1e3 * r.actions.max_eef_error_m,
                1e3 * r.actions.final_eef_error_m,
                1e3 * r.actions.max_object_error_m,
                if r.actions.success {
                    "still succeeds"
                } else {
                    "no longer succeeds"
                },
            );
        }
        println!(
            "{} demos: state replay {}; action replay reproduced {}/{} bit for bit, {}/{} succeed; {:.1} s",
            results.len(),
            if state_mismatches == 0 {
                "exact for all".to_string()
            } else {
                format!("MISMATCHED in {state_mismatches}")
            },
            action_exact,
            results.len(),
            action_successes,
            results.len(),
            wall_s
        );
    }
    if verify && state_mismatches > 0 {
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(feature = "gui")]
pub fn render(
    path: &Path,
    cameras: &str,
    size: &str,
    task: Option<&str>,
    json: bool,
) -> anyhow::Result<ExitCode> {
    use crate::demo::cameras::add_images;
    let cameras = camera_list(cameras)?;
    let (width, height) = parse_size(size)?;
    let override_task = task.map(task_spec).transpose()?;
    let names = demo_names(path)?;
    let mut bar = Progress::new("render", names.len());
    let camera_refs: Vec<&str> = cameras.iter().map(String::as_str).collect();
    let report = add_images(
        path,
        &camera_refs,
        width,
        height,
        &EnvConfig::default(),
        |name: &str| demo_task(name, override_task.as_ref()),
        |done, name| bar.update(done, name),
    )?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{}: added {} to {} demos ({} steps) at {width}x{height} in {:.2} s ({:.0} steps/s; rendering {:.0} us/step, restoring states {:.0} us/step)",
            path.display(),
            report.keys.join(", "),
            report.demos,
            report.steps,
            report.wall_s,
            report.steps as f64 / report.wall_s.max(1e-9),
            report.render_us_per_step,
            report.restore_us_per_step
        );
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(not(feature = "gui"))]
pub fn render(
    _path: &Path,
    _cameras: &str,
    _size: &str,
    _task: Option<&str>,
    _json: bool,
) -> anyhow::Result<ExitCode> {
    bail!("dataset render needs the renderer: this ds4d was built without the `gui` feature")
}

/// `ds4d record` must run at this multiple of real time or more (issue 6: with two 84x84
/// cameras on the 2-core build machine).
pub const RECORD_TARGET_REAL_TIME_FACTOR: f64 = 10.0;

/// `ds4d bench record`: `samples` batches of `ds4d record` (into a scratch file each), medians of
/// steps/s, the real-time factor and its ratio to the 10x target, per-step recording and camera
/// costs, and episode write times.
pub fn bench_record(
    task: &str,
    images: bool,
    episodes: usize,
    samples: usize,
    json: bool,
) -> anyhow::Result<ExitCode> {
    let spec = task_spec(task)?;
    let plan = Plan::for_task(&spec.name)
        .with_context(|| format!("task '{}' has no scripted expert", spec.name))?;
    let cameras: Vec<String> = if images {
        vec!["agentview".into(), "robot0_eye_in_hand".into()]
    } else {
        Vec::new()
    };
    let config = EnvConfig::default();
    let dir = std::env::temp_dir().join(format!("ds4d-bench-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let mut env = Env::new(spec.clone(), config.clone(), 0)?;
    let mut reports = Vec::new();
    let mut bar = Progress::new("bench record", samples.max(1));
    for sample in 0..samples.max(1) {
        let path = dir.join(format!("sample_{sample}.hdf5"));
        let args = env_args(&spec, &config, &cameras, (84, 84));
        // opening the adapter is outside the timed batch
        let source = if images {
            Some(camera_source(&env, &cameras, (84, 84))?)
        } else {
            None
        };
        let recorder = Recorder::new(
            &path,
            &args,
            WriterOptions::default(),
            RecorderConfig::for_env(&env, "bench", "scripted"),
            source,
        )?;
        let mut expert = ScriptedExpert::new(plan);
        let report = record_scripted(
            &mut env,
            &mut expert,
            None,
            recorder,
            (sample * episodes) as u64,
            episodes,
            |_| {},
            |_, _| {},
        )?;
        reports.push(report);
        let _ = std::fs::remove_file(&path);
        bar.update(sample + 1, "");
    }
    let _ = std::fs::remove_dir_all(&dir);
    let pick = |f: &dyn Fn(&crate::demo::batch::BatchReport) -> f64| {
        crate::bench::median(&reports.iter().map(f).collect::<Vec<_>>())
    };
    let steps_per_s = pick(&|r| r.steps_per_s);
    let factor = pick(&|r| r.real_time_factor);
    let out = serde_json::json!({
        "task": spec.name, "images": images, "cameras": cameras, "episodes_per_sample": episodes,
        "samples": reports.len(),
        "steps_per_s_median": steps_per_s,
        "real_time_factor_median": factor,
        "target_real_time_factor": RECORD_TARGET_REAL_TIME_FACTOR,
        "ratio_to_target": factor / RECORD_TARGET_REAL_TIME_FACTOR,
        "target_met": factor >= RECORD_TARGET_REAL_TIME_FACTOR,
        "recording_us_per_step_median": pick(&|r| r.recording_us_per_step),
        "cameras_us_per_step_median": pick(&|r| r.cameras_us_per_step),
        "env_step_us_per_step_median": pick(&|r| r.env_step_us_per_step),
        "episode_write_ms_median": 1e3 * pick(&|r| r.write_s_mean),
        "episode_write_ms_max": 1e3 * reports.iter().map(|r| r.write_s_max).fold(0.0, f64::max),
        "durability_wait_ms_per_episode_median":
            1e3 * pick(&|r| r.durability_wait_s / r.episodes.max(1) as f64),
    });
    if json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "record {}{}: median {:.0} steps/s = {:.1}x real time (target {:.0}x: ratio {:.2}, {})",
            spec.name,
            if images {
                " with 2 cameras at 84x84"
            } else {
                ""
            },
            steps_per_s,
            factor,
            RECORD_TARGET_REAL_TIME_FACTOR,
            factor / RECORD_TARGET_REAL_TIME_FACTOR,
            if factor >= RECORD_TARGET_REAL_TIME_FACTOR {
                "met"
            } else {
                "NOT met"
            }
        );
        println!(
            "per step: recording {:.1} us, cameras {:.0} us, env {:.0} us; episode write {:.1} ms (max {:.1} ms, background), start waited {:.1} ms per episode",
            out["recording_us_per_step_median"]
                .as_f64()
                .unwrap_or(f64::NAN),
            out["cameras_us_per_step_median"]
                .as_f64()
                .unwrap_or(f64::NAN),
            out["env_step_us_per_step_median"]
                .as_f64()
                .unwrap_or(f64::NAN),
            out["episode_write_ms_median"].as_f64().unwrap_or(f64::NAN),
            out["episode_write_ms_max"].as_f64().unwrap_or(f64::NAN),
            out["durability_wait_ms_per_episode_median"]
                .as_f64()
                .unwrap_or(f64::NAN),
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// ", N camera periods missed (...)" when the cameras could not keep their rate, else "".
pub fn missed_camera_ticks(status: &crate::simnode::SimNodeStatus) -> String {
    if status.camera_ticks_missed == 0 {
        return String::new();
    }
    format!(
        "; {} camera periods missed (the machine could not draw at the camera rate)",
        status.camera_ticks_missed
    )
}
