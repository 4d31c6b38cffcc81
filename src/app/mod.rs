//! The operator session behind the window: a live `Env` driven by the chosen input device,
//! stepped at 20 Hz against the wall clock, drawn every frame, with the demonstration
//! recorder, pedal gestures and the overlay's view. It implements `ui::OperatorApp`: the window
//! hands it wall time, key presses and the overlay's commands; nothing else changes the
//! simulation.
//!
//! ```text
//! window frame (dt) --Session::frame--> Pacer: control steps due on the wall clock
//!   each step: InputDevice::step (keyboard/SpaceMouse/gamepad delta, or MTM via Teleop)
//!     --> Env::step --> recorder, success, pedal gestures
//!   then Env --forward kinematics + task bodies--> SceneState --> the renderer
//! ```

pub mod input;
pub mod pedals;

use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::Instant;

use crate::env::{CONTROL_RATE_HZ, Env, EnvConfig};
use crate::model::{Data, Model, algo::frames_forward_kinematics};
use crate::render::{RenderError, SceneGeometry, SceneState};
use crate::tasks::{self, TaskSpec};
use crate::teleop::TeleopConfig;
use crate::teleop::delta::Sensitivity;
use crate::ui::{
    KeyPress, OperatorApp, OperatorView, RealTime, RecordingState, TeleopState, UiCommand,
};

pub use input::{InputDevice, InputKind, PedalState, StepInput};
pub use pedals::PedalGestures;

/// Seconds per control step.
pub const CONTROL_PERIOD_S: f64 = 1.0 / CONTROL_RATE_HZ;
/// At most this many control steps per frame; the rest of a longer frame is dropped (and
/// reported) rather than making the next frame longer still.
pub const MAX_STEPS_PER_FRAME: usize = 4;

/// Why a session could not start.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error("task: {0}")]
    Task(String),
    #[error("environment: {0}")]
    Env(#[from] crate::env::EnvError),
    #[error(transparent)]
    Render(#[from] RenderError),
    #[error("input: {0}")]
    Input(String),
}

/// How a session starts.
#[derive(Clone, Debug)]
pub struct SessionOptions {
    /// A built-in task name or a task file.
    pub task: String,
    pub input: InputKind,
    pub operator: String,
    /// Where demonstrations go.
    pub dataset: PathBuf,
    /// Layout seed of the first episode; each new episode takes the next.
    pub seed: u64,
    /// The MTM backends' settings (the backend kind is set from `input`; `mapping.scale` is
    /// lambda).
    pub teleop: TeleopConfig,
    /// The delta devices' sensitivities.
    pub sensitivity: Sensitivity,
}

/// A built-in task by name, or a task file by path.
pub fn load_task(task: &str) -> Result<TaskSpec, SessionError> {
    let result = if std::path::Path::new(task).is_file() {
        tasks::load_task(task)
    } else {
        tasks::load_builtin(task)
    };
    result.map_err(|e| SessionError::Task(e.to_string()))
}

/// Control steps due on the wall clock, and how well the simulation keeps up.
#[derive(Clone, Debug, Default)]
pub struct Pacer {
    /// Wall time not yet simulated, seconds.
    pending_s: f64,
    dropped_steps: u64,
    /// (wall seconds, simulated seconds) per frame over the last second.
    window: VecDeque<(f64, f64)>,
}

impl Pacer {
    /// `dt_s` of wall time passed: the number of control steps to run now.
    pub fn advance(&mut self, dt_s: f64) -> usize {
        let dt_s = if dt_s.is_finite() { dt_s.max(0.0) } else { 0.0 };
        self.pending_s += dt_s;
        let mut due = (self.pending_s / CONTROL_PERIOD_S).floor() as usize;
        if due > MAX_STEPS_PER_FRAME {
            let dropped = due - MAX_STEPS_PER_FRAME;
            self.dropped_steps += dropped as u64;
            self.pending_s -= dropped as f64 * CONTROL_PERIOD_S;
            due = MAX_STEPS_PER_FRAME;
        }
        self.pending_s -= due as f64 * CONTROL_PERIOD_S;
        self.window.push_back((dt_s, due as f64 * CONTROL_PERIOD_S));
        let mut wall: f64 = self.window.iter().map(|(w, _)| w).sum();
        while wall > 1.0 && self.window.len() > 1 {
            if let Some((w, _)) = self.window.pop_front() {
                wall -= w;
            }
        }
        due
    }

    pub fn realtime(&self) -> RealTime {
        let wall: f64 = self.window.iter().map(|(w, _)| w).sum();
        let sim: f64 = self.window.iter().map(|(_, s)| s).sum();
        RealTime {
            // until a second has passed, the pending remainder counts as kept up with
            ratio: if wall > 0.25 {
                (sim + self.pending_s.min(CONTROL_PERIOD_S)) / wall
            } else {
                1.0
            },
            behind_s: (self.pending_s - CONTROL_PERIOD_S).max(0.0),
            dropped_steps: self.dropped_steps,
        }
    }

    /// A new episode: the counts start again.
    pub fn restart(&mut self) {
        *self = Pacer::default();
    }
}

/// What a session did, for `ds4d gui --json` and the tests.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SessionSummary {
    pub task: String,
    pub input: String,
    pub control_steps: u64,
    pub episodes: u64,
    /// The gripper's position (world, m) when the current episode started and now.
    pub episode_start_gripper_m: [f64; 3],
    pub gripper_m: [f64; 3],
    pub keys: u64,
    pub dropped_steps: u64,
    pub realtime_ratio: f64,
    pub demos_written: u64,
    pub attempts_rejected: u64,
    pub dataset: String,
}

/// The live session: env, input, scene and recorder.
pub struct Session {
    options: SessionOptions,
    env_config: EnvConfig,
    env: Env,
    model: Model,
    data: Data,
    geometry: SceneGeometry,
    state: SceneState,
    new_scene: bool,
    input: Option<InputDevice>,
    pacer: Pacer,
    pedals: PedalGestures,
    status: String,
    control_steps: u64,
    episodes: u64,
    keys: u64,
    success: bool,
    success_streak: u32,
    episode_start_gripper_m: [f64; 3],
    demos_written: u64,
    attempts_rejected: u64,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("task", &self.env.spec().name)
            .field("input", &self.input)
            .finish_non_exhaustive()
    }
}

fn position(se3: &crate::spatial::Se3) -> [f64; 3] {
    se3.translation.into()
}

impl Session {
    /// Builds the env and its scene and opens the input device. A device that cannot be
    /// opened is an error here (at start the operator asked for it); later switches keep the
    /// old device and say why.
    pub fn new(options: SessionOptions) -> Result<Session, SessionError> {
        let spec = load_task(&options.task)?;
        let env_config = EnvConfig::default();
        let env = Env::new(spec, env_config.clone(), options.seed)?;
        let model = Model::panda_full9();
        let data = Data::new(&model);
        let geometry = SceneGeometry::new(&model, env.spec(), env.layout())?;
        let state = SceneState::new(
            &geometry,
            &vec![crate::spatial::Se3::identity(); geometry.robot_body_count],
        )?;
        let input = InputDevice::open(options.input, &options.teleop, options.sensitivity)
            .map_err(SessionError::Input)?;
        let mut session = Session {
            options,
            env_config,
            env,
            model,
            data,
            geometry,
            state,
            new_scene: false,
            input: Some(input),
            pacer: Pacer::default(),
            pedals: PedalGestures::default(),
            status: String::new(),
            control_steps: 0,
            episodes: 1,
            keys: 0,
            success: false,
            success_streak: 0,
            episode_start_gripper_m: [0.0; 3],
            demos_written: 0,
            attempts_rejected: 0,
        };
        session.episode_start_gripper_m = position(&session.env.world_from_gripper());
        session.update_scene_state()?;
        Ok(session)
    }

    pub fn env(&self) -> &Env {
        &self.env
    }

    pub fn summary(&self) -> SessionSummary {
        SessionSummary {
            task: self.env.spec().name.clone(),
            input: self
                .input
                .as_ref()
                .map_or("none".into(), |i| i.kind().name().into()),
            control_steps: self.control_steps,
            episodes: self.episodes,
            episode_start_gripper_m: self.episode_start_gripper_m,
            gripper_m: position(&self.env.world_from_gripper()),
            keys: self.keys,
            dropped_steps: self.pacer.realtime().dropped_steps,
            realtime_ratio: self.pacer.realtime().ratio,
            demos_written: self.demos_written,
            attempts_rejected: self.attempts_rejected,
            dataset: self.options.dataset.display().to_string(),
        }
    }

    /// The robot's and the task bodies' poses from the env.
    fn update_scene_state(&mut self) -> Result<(), RenderError> {
        frames_forward_kinematics(&self.model, &mut self.data, self.env.world().robot_q());
        self.state
            .set_robot(&self.geometry, &self.data.world_from_body)?;
        self.state
            .set_task_bodies_from(self.env.spec(), &self.env.scene())
    }

    /// A new layout (or task): the scene is rebuilt and the window told.
    fn rebuild_scene(&mut self) -> Result<(), SessionError> {
        self.geometry = SceneGeometry::new(&self.model, self.env.spec(), self.env.layout())?;
        self.state = SceneState::new(
            &self.geometry,
            &vec![crate::spatial::Se3::identity(); self.geometry.robot_body_count],
        )?;
        self.update_scene_state()?;
        self.new_scene = true;
        Ok(())
    }

    fn begin_episode(&mut self) {
        self.pacer.restart();
        self.success = false;
        self.success_streak = 0;
        self.episodes += 1;
        self.episode_start_gripper_m = position(&self.env.world_from_gripper());
    }

    /// A new episode with the next seed.
    fn reset(&mut self) -> Result<(), SessionError> {
        let seed = self.env.seed() + 1;
        self.env.reset(seed)?;
        self.rebuild_scene()?;
        self.begin_episode();
        self.status = format!("new episode (layout seed {seed})");
        Ok(())
    }

    fn select_task(&mut self, task: &str) -> Result<(), SessionError> {
        let spec = load_task(task)?;
        let env = Env::new(spec, self.env_config.clone(), self.options.seed)?;
        self.env = env;
        self.options.task = task.to_string();
        self.rebuild_scene()?;
        self.begin_episode();
        self.status = format!("task {}", self.env.spec().name);
        Ok(())
    }

    fn select_input(&mut self, name: &str) {
        let Some(kind) = InputKind::from_name(name) else {
            self.status = format!("unknown input `{name}`");
            return;
        };
        // the old device goes first: a backend may hold a port the new one needs
        let old = self.input.take();
        let old_kind = old.as_ref().map(InputDevice::kind);
        drop(old);
        match InputDevice::open(kind, &self.options.teleop, self.options.sensitivity) {
            Ok(device) => {
                self.input = Some(device);
                self.options.input = kind;
                self.status = format!("input: {}", kind.name());
            }
            Err(error) => {
                self.status = format!("cannot open {}: {error}", kind.name());
                if let Some(old_kind) = old_kind {
                    self.input =
                        InputDevice::open(old_kind, &self.options.teleop, self.options.sensitivity)
                            .ok();
                }
            }
        }
    }

    /// One control step from the input device.
    fn control_step(&mut self, now: Instant) -> Result<(), SessionError> {
        let Some(input) = self.input.as_mut() else {
            return Ok(());
        };
        let step = input.step(now, &self.env, self.env_config.gripper.max_width_m);
        let pedals = input.pedals();
        if step.reset {
            return self.reset();
        }
        let info = self.env.step(&step.action)?;
        self.control_steps += 1;
        self.success = info.success;
        self.success_streak = if info.success {
            self.success_streak + 1
        } else {
            0
        };
        if info.diverged {
            self.status = "the simulation diverged: the episode restarted".into();
        }
        if let Some(pedals) = pedals
            && let Some(command) = self.pedals.update(now, pedals, false)
        {
            self.apply(command);
        }
        Ok(())
    }

    fn view(&mut self, now: Instant) -> OperatorView {
        let spec = self.env.spec();
        let (teleop, teleop_reason) = self
            .input
            .as_ref()
            .map_or((TeleopState::NoInput, String::new()), |i| i.state(now));
        let scale = self
            .input
            .as_ref()
            .and_then(InputDevice::scale)
            .unwrap_or(self.options.teleop.mapping.scale);
        OperatorView {
            task: spec.name.clone(),
            goal: spec.description.clone(),
            tasks: tasks::builtin_tasks()
                .iter()
                .map(|t| t.name.to_string())
                .collect(),
            teleop,
            teleop_reason,
            input_kind: self.options.input.name().into(),
            inputs: InputKind::ALL
                .iter()
                .map(|k| k.name().to_string())
                .collect(),
            input: self.input.as_mut().map(|i| i.health(now)),
            operator: self.options.operator.clone(),
            scale,
            episode_time_s: self.env.steps() as f64 * CONTROL_PERIOD_S,
            success: self.success,
            success_hold: (self.success_streak, spec.success_hold_steps),
            recording: RecordingState::Off,
            demos: self.demos_written,
            dataset: self.options.dataset.display().to_string(),
            realtime: self.pacer.realtime(),
            status: self.status.clone(),
            ..OperatorView::new(&spec.name)
        }
    }

    fn report(&mut self, result: Result<(), SessionError>) {
        if let Err(error) = result {
            self.status = format!("{error}");
        }
    }
}

impl OperatorApp for Session {
    fn scene(&self) -> &SceneGeometry {
        &self.geometry
    }

    fn take_new_scene(&mut self) -> bool {
        std::mem::take(&mut self.new_scene)
    }

    fn frame(&mut self, dt_s: f64) -> (&SceneState, OperatorView) {
        let due = self.pacer.advance(dt_s);
        for _ in 0..due {
            let now = Instant::now();
            if let Err(error) = self.control_step(now) {
                self.status = format!("{error}");
                break;
            }
        }
        let result = self.update_scene_state().map_err(SessionError::from);
        self.report(result);
        let view = self.view(Instant::now());
        (&self.state, view)
    }

    fn apply(&mut self, command: UiCommand) {
        let result = match command {
            UiCommand::ResetEpisode => self.reset(),
            UiCommand::SelectTask(task) => self.select_task(&task),
            UiCommand::SelectInput(name) => {
                self.select_input(&name);
                Ok(())
            }
            UiCommand::SetDataset(path) => {
                self.status = format!("demonstrations go to {}", path.display());
                self.options.dataset = path;
                Ok(())
            }
            UiCommand::StartRecording | UiCommand::StopRecording | UiCommand::DiscardEpisode => {
                Ok(())
            }
            UiCommand::SelectCamera(_)
            | UiCommand::SetPointingCue(_)
            | UiCommand::ChooseDataset
            | UiCommand::Quit => Ok(()),
        };
        self.report(result);
    }

    fn key(&mut self, key: &KeyPress) {
        self.keys += 1;
        if let Some(input) = self.input.as_mut() {
            input.key(&key.name, Instant::now());
        }
    }
}
