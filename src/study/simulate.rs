//! `study simulate`: a whole study run headless by simulated operators (stand-ins, never human
//! data) on a virtual clock, as fast as the simulation steps.
//!
//! Each trial is an operator session (`operate::Session`, virtual pacing: the clock advances
//! 2 ms per substep, as fast as the machine steps) fed by the real input path of its interface:
//! - `mtm`: the operator model's pose / gripper / pedal events, in the `replay` record format,
//!   are pushed into a `teleop::InputLink` (validation, jump checks, counters) at their virtual
//!   receive times as the clock passes them; at every 2 ms substep the session maps the newest
//!   sample (`teleop::Teleop::update`: alignment, clutch re-anchoring, presence, workspace,
//!   gripper ramp) into the controller's goal.
//! - `spacemouse`: HID reports into `SpaceMouseState::apply_report`; the session takes its
//!   robosuite action at each control step.
//! - `keyboard`: key presses into `Keyboard::press`, likewise.
//!
//! Every trial's input stream is written next to the table (`inputs/*.jsonl`, the replay
//! format), and its episode into `demos_<task>.hdf5` (successes as `/data/demo_N`, give-ups
//! under `/rejected`) with the trial's row as metadata.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::config::{InterfaceEntry, InterfaceKind, PlannedTrial, Schedule, StudyConfig};
use super::metrics::TrialSeries;
use super::operators::{KeyboardOperator, MasterOperator, SpaceMouseOperator, TaskPlan, XrDevice};
use super::table::{OperatorKind, TrialRow};
use super::trial::{MASTER_STREAM_COLUMNS, MasterStream, SeriesRecorder, trial_row};
use crate::env::{CONTROL_RATE_HZ, Env, EnvConfig, SUBSTEPS_PER_CONTROL_STEP, env_args};
use crate::operate::{IdleSteps, OperateConfig, OperatorInput, Pacing, SUBSTEP, Session};
use crate::record::{DatasetWriter, Episode, EpisodeMeta, Rejection};
use crate::tasks::TaskSpec;
use crate::teleop::delta::keyboard::{Key, Keyboard};
use crate::teleop::delta::spacemouse::SpaceMouseState;
use crate::teleop::delta::{DeltaAction, DeltaDevice, Sensitivity};
use crate::teleop::input::RecordLine;
use crate::teleop::{InputLink, MasterDevice, RawInput, Teleop, TeleopConfig};

#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    #[error("{0}")]
    Config(String),
    #[error("trial {index} ({operator}, {interface}, {task}): {message}")]
    Trial {
        index: usize,
        operator: String,
        interface: String,
        task: String,
        message: String,
    },
    #[error("{path}: {message}")]
    Output { path: String, message: String },
}

/// A master whose link the study runner feeds directly (the virtual-clock counterpart of the
/// `replay` backend: the same events, delivered at their virtual times).
#[derive(Debug)]
struct VirtualMaster {
    link: Arc<InputLink>,
}

impl MasterDevice for VirtualMaster {
    fn name(&self) -> &'static str {
        "replay"
    }

    fn link(&self) -> &Arc<InputLink> {
        &self.link
    }
}

/// Resolves a task entry: a built-in name or a file relative to the study file.
pub fn load_task(name: &str, study_dir: &Path) -> Result<TaskSpec, String> {
    if crate::tasks::builtin_tasks().iter().any(|t| t.name == name) {
        return crate::tasks::load_builtin(name).map_err(|e| e.to_string());
    }
    let path = study_dir.join(name);
    if path.exists() {
        return crate::tasks::load_task(&path).map_err(|e| e.to_string());
    }
    Err(format!(
        "no task '{name}': not a built-in task and no file {}",
        path.display()
    ))
}

/// An mtm interface's teleoperation settings: its `teleop_config` file (relative to the study
/// file) or the defaults, with its `scale`; a relative `backend.replay_file` is taken relative
/// to the study file too.
pub fn teleop_config(interface: &InterfaceEntry, study_dir: &Path) -> Result<TeleopConfig, String> {
    let file = interface.teleop_config.as_ref().map(|f| study_dir.join(f));
    let mut config =
        TeleopConfig::from_file_or_defaults(file.as_deref(), interface.kind.web_device())
            .map_err(|e| e.to_string())?;
    if let Some(scale) = interface.scale {
        config.mapping.scale = scale;
    }
    if !config.backend.replay_file.is_empty()
        && Path::new(&config.backend.replay_file).is_relative()
    {
        config.backend.replay_file = study_dir
            .join(&config.backend.replay_file)
            .display()
            .to_string();
    }
    config.validate().map_err(|e| e.to_string())?;
    Ok(config)
}

/// Checks everything a simulated run needs before the first trial (tasks load and have a plan,
/// teleop files parse).
pub fn check(config: &StudyConfig, study_dir: &Path) -> Result<(), SimulateError> {
    for (k, task) in config.tasks.iter().enumerate() {
        let spec = load_task(&task.name, study_dir)
            .map_err(|m| SimulateError::Config(format!("tasks[{k}].name: {m}")))?;
        if TaskPlan::for_task(&spec.name).is_none() {
            return Err(SimulateError::Config(format!(
                "tasks[{k}].name: the simulated operators have no plan for '{}' (they do {})",
                spec.name,
                TaskPlan::TASKS.join(", ")
            )));
        }
        for target in task.targets() {
            if spec.body_id(&target).is_none() {
                return Err(SimulateError::Config(format!(
                    "tasks[{k}].target_objects: task '{}' has no body '{target}'",
                    spec.name
                )));
            }
        }
    }
    for (k, interface) in config.interfaces.iter().enumerate() {
        if interface.kind.follows_poses() {
            teleop_config(interface, study_dir).map_err(|m| {
                SimulateError::Config(format!("interfaces[{k}].teleop_config: {m}"))
            })?;
        }
    }
    Ok(())
}

/// A delta device whose state the study runner feeds (the operator model's key presses or HID
/// reports land in it between control steps; the session takes its action at each step).
#[derive(Debug, Clone)]
enum SharedDelta {
    Keyboard(Arc<Mutex<Keyboard>>),
    SpaceMouse(Arc<Mutex<SpaceMouseState>>, Sensitivity),
}

impl DeltaDevice for SharedDelta {
    fn name(&self) -> &'static str {
        match self {
            SharedDelta::Keyboard(_) => "keyboard",
            SharedDelta::SpaceMouse(..) => "spacemouse",
        }
    }

    fn take_action(&mut self) -> DeltaAction {
        match self {
            SharedDelta::Keyboard(k) => k.lock().unwrap_or_else(|e| e.into_inner()).take_action(),
            SharedDelta::SpaceMouse(state, sensitivity) => state
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .action(*sensitivity),
        }
    }
}

/// The operator model of one trial and where its output goes.
enum Operator {
    Master {
        model: Box<MasterOperator>,
        /// A phone or VR controller in the hand instead of the MTM.
        xr: Option<XrDevice>,
        link: Arc<InputLink>,
        pending: Vec<(f64, RawInput)>,
    },
    SpaceMouse {
        model: SpaceMouseOperator,
        state: Arc<Mutex<SpaceMouseState>>,
        pending: Vec<(f64, Vec<u8>)>,
    },
    Keyboard {
        model: KeyboardOperator,
        keyboard: Arc<Mutex<Keyboard>>,
        pending: Vec<(f64, Key)>,
    },
}

/// What one trial produced.
#[derive(Debug)]
pub struct TrialRun {
    pub series: TrialSeries,
    pub episode: Episode,
    /// The input stream in the replay format (times from the trial start).
    pub input_lines: Vec<RecordLine>,
    pub regrasps: usize,
    /// The simulation diverged (the env reset the episode): the trial ended there, failed.
    pub diverged: bool,
    /// Idle control steps (clutched from start to end, or no-ops) left out of the
    /// demonstration (`study.record_idle_steps` off).
    pub idle_steps_left_out: usize,
}

const DELTA_COLUMNS: [&str; 8] = ["t_s", "dx", "dy", "dz", "drx", "dry", "drz", "gripper"];

/// Runs one trial in an operator session on a virtual clock; returns the env for the next.
pub fn run_trial(
    config: &StudyConfig,
    planned: &PlannedTrial,
    mut env: Env,
    study_dir: &Path,
) -> Result<(TrialRun, Env), String> {
    let interface = config
        .interface(&planned.interface)
        .ok_or("unknown interface")?;
    let operator = config
        .operator(&planned.operator)
        .ok_or("unknown operator")?;
    let task_entry = config.task(&planned.task).ok_or("unknown task")?;
    let targets = task_entry.targets();
    env.reset(planned.layout_seed).map_err(|e| e.to_string())?;
    let mut plan = TaskPlan::for_task(&env.spec().name).ok_or("no simulated-operator plan")?;
    let seed = config.study.seed
        ^ (planned.index as u64 + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ planned.layout_seed;
    let sim = &operator.simulated;
    let session_config = OperateConfig {
        pacing: Pacing::Virtual,
        master_goal: config.study.master_goal,
        ..OperateConfig::default()
    };
    let task_name = env.spec().name.clone();
    let (mut session, mut operator) = match interface.kind {
        InterfaceKind::Mtm | InterfaceKind::Phone | InterfaceKind::Vr => {
            let teleop_config = teleop_config(interface, study_dir)?;
            let link = InputLink::new(teleop_config.limits.clone());
            link.set_connected(true);
            let teleop = Teleop::with_device(
                Box::new(VirtualMaster { link: link.clone() }),
                &teleop_config,
            )
            .map_err(|e| e.to_string())?;
            let session = Session::new(env, OperatorInput::Master(teleop), &session_config)
                .map_err(|e| e.to_string())?;
            // the mapping as the session set it up (its monitor camera is the task camera)
            let mapping = session.teleop().ok_or("no master")?.mapping();
            let model =
                MasterOperator::new(sim, mapping, interface.pose_rate_hz(), planned.trial, seed);
            let xr = interface.kind.web_device().map(|device| {
                let (noise_m, noise_rad) = interface.tracking_noise();
                XrDevice::new(device, mapping.config(), noise_m, noise_rad, seed)
            });
            let operator = Operator::Master {
                model: Box::new(model),
                xr,
                link,
                pending: Vec::new(),
            };
            (session, operator)
        }
        InterfaceKind::Spacemouse => {
            let state = Arc::new(Mutex::new(SpaceMouseState::default()));
            let sensitivity = Sensitivity {
                position: interface.position_sensitivity(),
                rotation: interface.rotation_sensitivity(),
            };
            let device = SharedDelta::SpaceMouse(state.clone(), sensitivity);
            let session =
                Session::new(env, OperatorInput::Delta(Box::new(device)), &session_config)
                    .map_err(|e| e.to_string())?;
            let operator = Operator::SpaceMouse {
                model: SpaceMouseOperator::new(sim, planned.trial, seed),
                state,
                pending: Vec::new(),
            };
            (session, operator)
        }
        InterfaceKind::Keyboard => {
            let keyboard = Arc::new(Mutex::new(Keyboard::new(Sensitivity {
                position: interface.position_sensitivity(),
                rotation: interface.rotation_sensitivity(),
            })));
            let device = SharedDelta::Keyboard(keyboard.clone());
            let session =
                Session::new(env, OperatorInput::Delta(Box::new(device)), &session_config)
                    .map_err(|e| e.to_string())?;
            let operator = Operator::Keyboard {
                model: KeyboardOperator::new(sim, planned.trial, seed),
                keyboard,
                pending: Vec::new(),
            };
            (session, operator)
        }
    };
    let columns: &[&str] = if interface.kind.follows_poses() {
        &MASTER_STREAM_COLUMNS
    } else {
        &DELTA_COLUMNS
    };
    let mut meta = EpisodeMeta::new(
        &task_name,
        planned.layout_seed,
        &planned.operator,
        &format!("simulated-{}", interface.kind.label()),
    );
    if interface.kind.follows_poses() {
        meta.motion_scale = Some(interface.scale.unwrap_or(1.0));
    }
    let mut episode = Episode::new(meta, columns);
    let period = 1.0 / CONTROL_RATE_HZ;
    let substep_s = SUBSTEP.as_secs_f64();
    let max_steps = (config.study.give_up_after_secs * CONTROL_RATE_HZ).ceil() as usize;
    let clock_origin = Instant::now();
    let at = |t: f64| clock_origin + Duration::from_secs_f64(t.max(0.0));
    let mut series = SeriesRecorder::new(session.env(), targets);
    // the simulated master starts open, pedals up
    let mut master_stream = MasterStream::new([0.0; 3], 1.0, false, false);
    let mut input_lines = Vec::new();
    // what the operator does over (t0, t0 + period], having seen the scene at t0
    let gather = |operator: &mut Operator, env: &Env, plan: &mut TaskPlan, t0: f64| match operator {
        Operator::Master {
            model, xr, pending, ..
        } => {
            let events = model.events(t0, t0 + period, plan, env);
            match xr {
                Some(device) => pending.extend(device.convert(events)),
                None => pending.extend(events),
            }
        }
        Operator::SpaceMouse { model, pending, .. } => {
            pending.extend(model.reports(t0, t0 + period, plan, env))
        }
        Operator::Keyboard { model, pending, .. } => {
            pending.extend(model.presses(t0, t0 + period, plan, env))
        }
    };
    gather(&mut operator, session.env(), &mut plan, 0.0);
    let mut step = 0usize;
    let mut diverged = false;
    let mut idle_steps = IdleSteps::default();
    let mut idle_steps_left_out = 0usize;
    loop {
        let t_step = step as f64 * period;
        let mut report = None;
        for substep in 0..SUBSTEPS_PER_CONTROL_STEP {
            let now = t_step + substep as f64 * substep_s;
            // the device delivers everything due by this substep, at its virtual time
            match &mut operator {
                Operator::Master { link, pending, .. } => {
                    let due = pending.partition_point(|(t, _)| *t <= now + 1e-9);
                    for (t, input) in pending.drain(..due) {
                        if let Some(row) = master_stream.note(t, &input) {
                            let _ = episode.input_stream.push(&row);
                        }
                        input_lines.push(RecordLine {
                            t_secs: t,
                            input: input.clone(),
                        });
                        let _ = link.push(input, at(t));
                    }
                }
                Operator::SpaceMouse { state, pending, .. } => {
                    let due = pending.partition_point(|(t, _)| *t <= now + 1e-9);
                    let mut state = state.lock().unwrap_or_else(|e| e.into_inner());
                    for (_, r) in pending.drain(..due) {
                        state.apply_report(&r);
                    }
                }
                Operator::Keyboard {
                    keyboard, pending, ..
                } => {
                    let due = pending.partition_point(|(t, _)| *t <= now + 1e-9);
                    let mut keyboard = keyboard.lock().unwrap_or_else(|e| e.into_inner());
                    for (_, key) in pending.drain(..due) {
                        keyboard.press(key);
                    }
                }
            }
            let tick = session.tick(at(now)).map_err(|e| e.to_string())?;
            if let Some(r) = tick.reports.into_iter().next_back() {
                report = Some(r);
            }
        }
        let report = report.ok_or("the session closed no control step in 25 substeps")?;
        if report.info.diverged {
            // the env has reset the episode: the trial ends here, a failure kept with its
            // reason, and the study goes on
            tracing::warn!(
                trial = planned.index,
                step,
                "simulated trial: the simulation diverged"
            );
            diverged = true;
            episode.success = false;
            break;
        }
        let delta = report.action_delta;
        if !interface.kind.follows_poses() {
            input_lines.push(RecordLine {
                t_secs: t_step,
                input: RawInput::Delta {
                    arm: [delta[0], delta[1], delta[2], delta[3], delta[4], delta[5]],
                    gripper: delta[6],
                    reset: false,
                },
            });
            let mut row = vec![t_step];
            row.extend_from_slice(&delta);
            let _ = episode.input_stream.push(&row);
        }
        let done = report.info.success_held || step + 1 >= max_steps;
        // an idle step (clutched from start to end, or a no-op) is left out of the
        // demonstration unless asked for
        let idle = idle_steps.is_idle(&report);
        if idle && !config.study.record_idle_steps && !done {
            idle_steps_left_out += 1;
        } else {
            episode
                .push_step(
                    &report.state_before,
                    &report.obs_before,
                    delta,
                    report.action_abs,
                    report.info.reward,
                    done,
                    &report.obs_after,
                )
                .map_err(|e| e.to_string())?;
        }
        let env = session.env();
        series.push(&report, env);
        if step.is_multiple_of(5) {
            let p = report.world_from_gripper_after.translation;
            tracing::trace!(
                trial = planned.index,
                t_s = t_step + period,
                phase = plan.phase(),
                x = p.x,
                y = p.y,
                z = p.z,
                action = ?delta,
                "simulated trial"
            );
        }
        step += 1;
        if done {
            episode.success = report.info.success_held;
            break;
        }
        let phase = plan.phase();
        gather(&mut operator, env, &mut plan, step as f64 * period);
        if plan.phase() != phase {
            tracing::debug!(
                trial = planned.index,
                t_s = step as f64 * period,
                phase = plan.phase(),
                "simulated operator: next goal"
            );
        }
    }
    let series = series.finish(
        interface
            .kind
            .follows_poses()
            .then(|| master_stream.take_record(0.0)),
    );
    let (env, _) = session.into_parts();
    Ok((
        TrialRun {
            series,
            episode,
            input_lines,
            regrasps: plan.regrasps,
            diverged,
            idle_steps_left_out,
        },
        env,
    ))
}

/// The result of a whole simulated study.
#[derive(Debug)]
pub struct StudyRun {
    pub rows: Vec<TrialRow>,
    pub schedule: Schedule,
    pub sim_seconds: f64,
    pub wall_seconds: f64,
    pub files: Vec<PathBuf>,
}

fn output_error(path: &Path, e: impl std::fmt::Display) -> SimulateError {
    SimulateError::Output {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// The env a study's trials run in: ds4d's defaults with the study's gripper rule.
pub fn study_env_config(config: &StudyConfig) -> EnvConfig {
    EnvConfig {
        gripper_action: config.study.gripper_action,
        ..EnvConfig::default()
    }
}

/// Runs every trial of the schedule; writes inputs, datasets and `trials.csv` into `out`.
/// `progress` sees each row as it is done.
pub fn simulate_study(
    config: &StudyConfig,
    study_dir: &Path,
    out: &Path,
    mut progress: impl FnMut(&TrialRow),
) -> Result<StudyRun, SimulateError> {
    check(config, study_dir)?;
    // a study's files belong together: never mix a new run into an old one
    if let Ok(entries) = std::fs::read_dir(out) {
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().to_string();
            if name == "trials.csv" || (name.starts_with("demos_") && name.ends_with(".hdf5")) {
                return Err(output_error(
                    out,
                    format!("already holds a study ({name}); choose another --out or remove it"),
                ));
            }
        }
    }
    let started = Instant::now();
    let schedule = Schedule::new(config);
    std::fs::create_dir_all(out.join("inputs")).map_err(|e| output_error(out, e))?;
    let mut envs: std::collections::BTreeMap<String, Env> = Default::default();
    let mut writers: std::collections::BTreeMap<String, DatasetWriter> = Default::default();
    let mut rows = Vec::new();
    let mut rejected_counts: std::collections::BTreeMap<String, usize> = Default::default();
    let mut files = Vec::new();
    let mut sim_seconds = 0.0;
    for planned in &schedule.trials {
        let trial_error = |message: String| SimulateError::Trial {
            index: planned.index,
            operator: planned.operator.clone(),
            interface: planned.interface.clone(),
            task: planned.task.clone(),
            message,
        };
        if !envs.contains_key(&planned.task) {
            let spec = load_task(&planned.task, study_dir).map_err(trial_error)?;
            let env = Env::new(spec, study_env_config(config), planned.layout_seed)
                .map_err(|e| trial_error(e.to_string()))?;
            envs.insert(planned.task.clone(), env);
        }
        let env = envs.remove(&planned.task).expect("inserted above");
        let (run, env) = run_trial(config, planned, env, study_dir).map_err(trial_error)?;
        let task_name = env.spec().name.clone();
        envs.insert(planned.task.clone(), env);
        let metrics = run.series.metrics();
        sim_seconds += run.series.steps() as f64 / CONTROL_RATE_HZ;
        let base = format!(
            "{:04}_{}_{}_{}_{}",
            planned.index, planned.operator, planned.interface, task_name, planned.trial
        );
        let input_path = out.join("inputs").join(format!("{base}.jsonl"));
        let mut text = String::new();
        for line in &run.input_lines {
            text.push_str(&serde_json::to_string(line).map_err(|e| output_error(&input_path, e))?);
            text.push('\n');
        }
        std::fs::write(&input_path, text).map_err(|e| output_error(&input_path, e))?;
        let mut row = trial_row(
            config,
            planned,
            OperatorKind::Simulated,
            &task_name,
            metrics,
            run.series.steps(),
        );
        let diverged = run.diverged;
        if diverged {
            row.outcome = "diverged".into();
        }
        // the demonstration, with the trial's row as metadata
        let file_name = format!("demos_{task_name}.hdf5");
        let dataset_path = out.join(&file_name);
        if !writers.contains_key(&task_name) {
            // the recorder's env_args (robosuite's env name and kwargs, the env_version), so
            // robomimic and ds4d.robomimic read a study's dataset as they read `ds4d record`'s
            let mut env_args = env_args(
                envs[&planned.task].spec(),
                &study_env_config(config),
                &[],
                (84, 84),
            );
            env_args["ds4d"] =
                serde_json::json!({ "study": config.study.name, "operators": "simulated" });
            let writer = DatasetWriter::open_or_create(&dataset_path, &env_args)
                .map_err(|e| output_error(&dataset_path, e))?;
            writers.insert(task_name.clone(), writer);
            files.push(dataset_path.clone());
        }
        let writer = writers.get_mut(&task_name).expect("inserted above");
        let mut episode = run.episode;
        let group = if row.metrics.success {
            format!("/data/{}", writer.next_demo_name())
        } else {
            String::new()
        };
        let rejected = rejected_counts.entry(task_name.clone()).or_insert(0usize);
        row.demonstration = if row.metrics.success {
            format!("{file_name}:{group}")
        } else {
            // the file is new (checked above): attempts are numbered from 0
            format!("{file_name}:/rejected/attempt_{rejected}")
        };
        let mut trial_json = serde_json::to_value(&row).unwrap_or_default();
        if let Some(fields) = trial_json.as_object_mut() {
            fields.insert("idle_steps_left_out".into(), run.idle_steps_left_out.into());
        }
        episode.meta.study_trial = Some(trial_json);
        if row.metrics.success {
            writer
                .write_demo(&episode)
                .map_err(|e| output_error(&dataset_path, e))?;
        } else {
            *rejected += 1;
            let reason = if diverged {
                format!(
                    "the simulation diverged after {} control steps",
                    episode.len()
                )
            } else {
                format!("gave up after {} s", config.study.give_up_after_secs)
            };
            let name = writer
                .write_rejected(&episode, &Rejection::Failed(reason))
                .map_err(|e| output_error(&dataset_path, e))?;
            row.demonstration = format!("{file_name}:/rejected/{name}");
        }
        progress(&row);
        rows.push(row);
    }
    let csv_path = out.join("trials.csv");
    std::fs::write(&csv_path, super::table::trials_csv(&rows))
        .map_err(|e| output_error(&csv_path, e))?;
    files.push(csv_path);
    let schedule_path = out.join("schedule.json");
    std::fs::write(
        &schedule_path,
        serde_json::to_string_pretty(&schedule).unwrap_or_default(),
    )
    .map_err(|e| output_error(&schedule_path, e))?;
    files.push(schedule_path);
    Ok(StudyRun {
        rows,
        schedule,
        sim_seconds,
        wall_seconds: started.elapsed().as_secs_f64(),
        files,
    })
}
