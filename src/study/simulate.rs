//! `study simulate`: a whole study run headless by simulated operators (stand-ins, never human
//! data) on a virtual clock, as fast as the simulation steps.
//!
//! Each trial drives the real input path of its interface:
//! - `mtm`: the operator model's pose / gripper / pedal events, in the `replay` record format,
//!   are pushed into a `teleop::InputLink` (validation, jump checks, counters) with virtual
//!   receive times, and `teleop::Teleop::update` (the mapping: alignment, clutch re-anchoring,
//!   presence, workspace, gripper ramp) turns them into the gripper goal. The goal is applied
//!   once per 20 Hz control step as an absolute action (`env::Action::Absolute`); the operator
//!   session module that sets it every 2 ms substep is not on this branch yet.
//! - `spacemouse`: HID reports into `SpaceMouseState::apply_report`, its robosuite action.
//! - `keyboard`: key presses into `Keyboard::press`, its robosuite action.
//!
//! Every trial's input stream is written next to the table (`inputs/*.jsonl`, the replay
//! format), and its episode into `demos_<task>.hdf5` (successes as `/data/demo_N`, give-ups
//! under `/rejected`) with the trial's row as metadata.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::config::{InterfaceEntry, InterfaceKind, PlannedTrial, Schedule, StudyConfig};
use super::metrics::{InputRecord, TrialSeries};
use super::operators::{KeyboardOperator, MasterOperator, SpaceMouseOperator, TaskPlan};
use super::table::{OperatorKind, TrialRow};
use crate::env::{Action, CONTROL_RATE_HZ, Env, EnvConfig};
use crate::record::{DatasetWriter, Episode, EpisodeMeta, Rejection};
use crate::sim::BodyId as SimBody;
use crate::tasks::TaskSpec;
use crate::teleop::delta::keyboard::Keyboard;
use crate::teleop::delta::spacemouse::SpaceMouseState;
use crate::teleop::delta::{DeltaDevice, Sensitivity};
use crate::teleop::replay::RecordLine;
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
    Err(format!("no task '{name}': not a built-in task and no file {}", path.display()))
}

fn teleop_config(interface: &InterfaceEntry, study_dir: &Path) -> Result<TeleopConfig, String> {
    let mut config = match &interface.teleop_config {
        Some(file) => TeleopConfig::from_toml_file(&study_dir.join(file)).map_err(|e| e.to_string())?,
        None => TeleopConfig::default(),
    };
    if let Some(scale) = interface.scale {
        config.mapping.scale = scale;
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
        if interface.kind == InterfaceKind::Mtm {
            teleop_config(interface, study_dir)
                .map_err(|m| SimulateError::Config(format!("interfaces[{k}].teleop_config: {m}")))?;
        }
    }
    Ok(())
}

/// Whether a robot link (the fixed base excepted) touches any body not named in `targets`.
fn robot_touches_non_target(env: &Env, targets: &[String]) -> bool {
    let world = env.world();
    let bodies = world.model().body_names.len();
    (1..bodies).any(|i| {
        world.touching(SimBody::Robot(i)).is_ok_and(|touching| {
            touching.iter().any(|b| match b {
                SimBody::Object(h) => world
                    .object_name(*h)
                    .is_ok_and(|name| !targets.iter().any(|t| t == name)),
                SimBody::Robot(_) => false,
            })
        })
    })
}

/// The input device of one trial, with its operator model.
enum Device {
    Master {
        operator: Box<MasterOperator>,
        teleop: Box<Teleop>,
        link: Arc<InputLink>,
        max_width_m: f64,
        pending: Vec<(f64, RawInput)>,
    },
    SpaceMouse {
        operator: SpaceMouseOperator,
        state: SpaceMouseState,
        sensitivity: Sensitivity,
        pending: Vec<(f64, Vec<u8>)>,
    },
    Keyboard {
        operator: KeyboardOperator,
        keyboard: Keyboard,
        pending: Vec<(f64, crate::teleop::delta::keyboard::Key)>,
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
}

const MASTER_COLUMNS: [&str; 7] = ["t_s", "x_m", "y_m", "z_m", "gripper_rad", "clutch", "present"];
const DELTA_COLUMNS: [&str; 8] = ["t_s", "dx", "dy", "dz", "drx", "dry", "drz", "gripper"];

/// Runs one trial on a virtual clock.
pub fn run_trial(
    config: &StudyConfig,
    planned: &PlannedTrial,
    env: &mut Env,
    study_dir: &Path,
) -> Result<TrialRun, String> {
    let interface = config
        .interface(&planned.interface)
        .ok_or("unknown interface")?;
    let operator = config.operator(&planned.operator).ok_or("unknown operator")?;
    let task_entry = config.task(&planned.task).ok_or("unknown task")?;
    let targets = task_entry.targets();
    env.reset(planned.layout_seed).map_err(|e| e.to_string())?;
    let mut plan = TaskPlan::for_task(&env.spec().name).ok_or("no simulated-operator plan")?;
    let seed = config.study.seed
        ^ (planned.index as u64 + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ planned.layout_seed;
    let sim = &operator.simulated;
    let mut device = match interface.kind {
        InterfaceKind::Mtm => {
            let teleop_config = teleop_config(interface, study_dir)?;
            let link = InputLink::new(teleop_config.limits.clone());
            link.set_connected(true);
            let teleop = Teleop::with_device(
                Box::new(VirtualMaster { link: link.clone() }),
                &teleop_config,
            )
            .map_err(|e| e.to_string())?;
            let operator = MasterOperator::new(
                sim,
                teleop.mapping(),
                interface.master_rate_hz,
                planned.trial,
                seed,
            );
            Device::Master {
                operator: Box::new(operator),
                teleop: Box::new(teleop),
                link,
                max_width_m: teleop_config.mapping.gripper_max_width_m,
                pending: Vec::new(),
            }
        }
        InterfaceKind::Spacemouse => Device::SpaceMouse {
            operator: SpaceMouseOperator::new(sim, planned.trial, seed),
            state: SpaceMouseState::default(),
            sensitivity: Sensitivity {
                position: interface.position_sensitivity(),
                rotation: interface.rotation_sensitivity(),
            },
            pending: Vec::new(),
        },
        InterfaceKind::Keyboard => Device::Keyboard {
            operator: KeyboardOperator::new(sim, planned.trial, seed),
            keyboard: Keyboard::new(Sensitivity {
                position: interface.position_sensitivity(),
                rotation: interface.rotation_sensitivity(),
            }),
            pending: Vec::new(),
        },
    };
    let columns: &[&str] = match interface.kind {
        InterfaceKind::Mtm => &MASTER_COLUMNS,
        _ => &DELTA_COLUMNS,
    };
    let mut meta = EpisodeMeta::new(
        &env.spec().name,
        planned.layout_seed,
        &planned.operator,
        &format!("simulated-{}", interface.kind.label()),
    );
    if interface.kind == InterfaceKind::Mtm {
        meta.motion_scale = Some(interface.scale.unwrap_or(1.0));
    }
    let mut episode = Episode::new(meta, columns);
    let period = 1.0 / CONTROL_RATE_HZ;
    let max_steps = (config.study.give_up_after_secs * CONTROL_RATE_HZ).ceil() as usize;
    let clock_origin = Instant::now();
    let at = |t: f64| clock_origin + Duration::from_secs_f64(t.max(0.0));
    let mut series = TrialSeries {
        control_period_s: period,
        gripper_position_m: vec![env.world_from_gripper().translation.into()],
        success_hold_steps: env.spec().success_hold_steps as usize,
        ..TrialSeries::default()
    };
    let mut master_t = Vec::new();
    let mut master_p = Vec::new();
    let mut master_g = Vec::new();
    let mut clutch_presses = Vec::new();
    let mut deltas = Vec::new();
    let mut input_lines = Vec::new();
    let (mut clutch, mut present, mut angle) = (false, false, 1.0);
    let mut last_tip = [0.0; 3];
    // the device's input for the first step, from the scene at t = 0
    let mut step = 0usize;
    let gather = |device: &mut Device, env: &Env, plan: &mut TaskPlan, t0: f64| match device {
        Device::Master {
            operator, pending, ..
        } => *pending = operator.events(t0, t0 + period, plan, env),
        Device::SpaceMouse {
            operator, pending, ..
        } => *pending = operator.reports(t0, t0 + period, plan, env),
        Device::Keyboard {
            operator, pending, ..
        } => *pending = operator.presses(t0, t0 + period, plan, env),
    };
    gather(&mut device, env, &mut plan, 0.0);
    loop {
        let t_next = (step + 1) as f64 * period;
        let state = env.state();
        let obs = env.observations().to_map();
        // deliver what the device produced up to the start of this step's action... then act
        let action = match &mut device {
            Device::Master {
                teleop,
                link,
                pending,
                max_width_m,
                ..
            } => {
                for (t, input) in pending.drain(..) {
                    match &input {
                        RawInput::Pose { translation_m, .. } => {
                            master_t.push(t);
                            master_p.push(*translation_m);
                            master_g.push(angle);
                            last_tip = *translation_m;
                        }
                        RawInput::Gripper { angle_rad, .. } => angle = *angle_rad,
                        RawInput::Pedal { pedal, pressed } => match pedal {
                            crate::teleop::Pedal::Clutch => {
                                if *pressed && !clutch {
                                    clutch_presses.push(t);
                                }
                                clutch = *pressed;
                            }
                            crate::teleop::Pedal::OperatorPresent => present = *pressed,
                        },
                        RawInput::Delta { .. } => {}
                    }
                    input_lines.push(RecordLine {
                        t_secs: t,
                        input: input.clone(),
                    });
                    let _ = link.push(input, at(t));
                    let row = [
                        t,
                        last_tip[0],
                        last_tip[1],
                        last_tip[2],
                        angle,
                        f64::from(u8::from(clutch)),
                        f64::from(u8::from(present)),
                    ];
                    let _ = episode.input_stream.push(&row);
                }
                // the mapping at the start of the step that the goal is applied over
                let now = at(t_next - period);
                let out = teleop.update(now, &env.world_from_gripper());
                let gripper = (1.0 - 2.0 * out.gripper_width_m / *max_width_m).clamp(-1.0, 1.0);
                Action::Absolute {
                    world_from_gripper_goal: out.world_from_gripper_goal,
                    gripper,
                }
            }
            Device::SpaceMouse {
                state,
                sensitivity,
                pending,
                ..
            } => {
                for (_, report) in pending.drain(..) {
                    state.apply_report(&report);
                }
                let a = state.action(*sensitivity);
                let action = [a.arm[0], a.arm[1], a.arm[2], a.arm[3], a.arm[4], a.arm[5], a.gripper];
                Action::Delta(action)
            }
            Device::Keyboard {
                keyboard, pending, ..
            } => {
                for (_, key) in pending.drain(..) {
                    keyboard.press(key);
                }
                let a = keyboard.take_action();
                Action::Delta([a.arm[0], a.arm[1], a.arm[2], a.arm[3], a.arm[4], a.arm[5], a.gripper])
            }
        };
        // the normalised delta column robomimic trains on
        let delta = match action {
            Action::Delta(a) => a,
            Action::Absolute {
                world_from_gripper_goal,
                gripper,
            } => env.delta_action_toward(&world_from_gripper_goal, gripper),
        };
        if let Action::Delta(a) = action {
            deltas.push(a);
            let t = t_next - period;
            input_lines.push(RecordLine {
                t_secs: t,
                input: RawInput::Delta {
                    arm: [a[0], a[1], a[2], a[3], a[4], a[5]],
                    gripper: a[6],
                    reset: false,
                },
            });
            let _ = episode
                .input_stream
                .push(&[t, a[0], a[1], a[2], a[3], a[4], a[5], a[6]]);
        }
        let info = env.step(&action).map_err(|e| e.to_string())?;
        if step % 5 == 0 {
            let p = env.world_from_gripper().translation;
            tracing::trace!(
                trial = planned.index,
                t_s = t_next,
                phase = plan.phase(),
                x = p.x,
                y = p.y,
                z = p.z,
                action = ?delta,
                "simulated trial"
            );
        }
        if info.diverged {
            return Err("the simulation diverged".into());
        }
        let done = info.success_held || step + 1 >= max_steps;
        let next_obs = env.observations().to_map();
        episode
            .push_step(
                &state,
                &obs,
                delta,
                env.last_action_abs(),
                info.reward,
                done,
                &next_obs,
            )
            .map_err(|e| e.to_string())?;
        series
            .gripper_position_m
            .push(env.world_from_gripper().translation.into());
        series.success.push(info.success);
        series
            .non_target_contact
            .push(robot_touches_non_target(env, &targets));
        step += 1;
        if done {
            episode.success = info.success_held;
            break;
        }
        let phase = plan.phase();
        gather(&mut device, env, &mut plan, t_next);
        if plan.phase() != phase {
            let p = env.world_from_gripper().translation;
            tracing::debug!(
                trial = planned.index,
                t_s = t_next,
                phase = plan.phase(),
                x = p.x,
                y = p.y,
                z = p.z,
                "simulated operator: next goal"
            );
        }
    }
    series.input = match interface.kind {
        InterfaceKind::Mtm => InputRecord::Master {
            t_s: master_t,
            tip_position_m: master_p,
            gripper_angle_rad: master_g,
            clutch_press_t_s: clutch_presses,
        },
        _ => InputRecord::Delta { actions: deltas },
    };
    Ok(TrialRun {
        series,
        episode,
        input_lines,
        regrasps: plan.regrasps,
    })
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

/// Runs every trial of the schedule; writes inputs, datasets and `trials.csv` into `out`.
/// `progress` sees each row as it is done.
pub fn simulate_study(
    config: &StudyConfig,
    study_dir: &Path,
    out: &Path,
    mut progress: impl FnMut(&TrialRow),
) -> Result<StudyRun, SimulateError> {
    check(config, study_dir)?;
    let started = Instant::now();
    let schedule = Schedule::new(config);
    std::fs::create_dir_all(out.join("inputs")).map_err(|e| output_error(out, e))?;
    let mut envs: std::collections::BTreeMap<String, Env> = Default::default();
    let mut writers: std::collections::BTreeMap<String, DatasetWriter> = Default::default();
    let mut rows = Vec::new();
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
            let env = Env::new(spec, EnvConfig::default(), planned.layout_seed)
                .map_err(|e| trial_error(e.to_string()))?;
            envs.insert(planned.task.clone(), env);
        }
        let env = envs.get_mut(&planned.task).expect("inserted above");
        let run = run_trial(config, planned, env, study_dir).map_err(trial_error)?;
        let metrics = run.series.metrics();
        sim_seconds += run.series.steps() as f64 / CONTROL_RATE_HZ;
        let interface = config.interface(&planned.interface).expect("scheduled");
        let task_name = env.spec().name.clone();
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
        let mut row = TrialRow {
            study: config.study.name.clone(),
            operator_kind: OperatorKind::Simulated,
            index: planned.index,
            operator: planned.operator.clone(),
            interface: planned.interface.clone(),
            interface_kind: interface.kind.label().into(),
            task: task_name.clone(),
            trial: planned.trial,
            operator_sequence: planned.operator_sequence,
            layout_seed: planned.layout_seed,
            outcome: if metrics.success { "success" } else { "give-up" }.into(),
            control_steps: run.series.steps(),
            demonstration: String::new(),
            metrics,
        };
        // the demonstration, with the trial's row as metadata
        let file_name = format!("demos_{task_name}.hdf5");
        let dataset_path = out.join(&file_name);
        if !writers.contains_key(&task_name) {
            let env_args = serde_json::json!({
                "env_name": task_name,
                "type": 1,
                "env_kwargs": { "control_freq": CONTROL_RATE_HZ, "controller": "OSC_POSE" },
                "ds4d": { "study": config.study.name, "operators": "simulated" },
            });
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
        row.demonstration = if row.metrics.success {
            format!("{file_name}:{group}")
        } else {
            format!("{file_name}:/rejected")
        };
        episode.meta.study_trial = Some(serde_json::to_value(&row).unwrap_or_default());
        if row.metrics.success {
            writer
                .write_demo(&episode)
                .map_err(|e| output_error(&dataset_path, e))?;
        } else {
            let name = writer
                .write_rejected(
                    &episode,
                    &Rejection::Failed(format!(
                        "gave up after {} s",
                        config.study.give_up_after_secs
                    )),
                )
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
