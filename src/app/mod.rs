//! The operator session behind the window. A thread of its own (`operator-session`, see
//! `runner`) runs an `operate::Session` on the wall clock (the input's newest target at every
//! 2 ms physics substep; a delta device's action once per control step), the demonstration
//! recorder (`demo::Recorder`, ticked to each control-step boundary) and the pedal gestures,
//! and publishes what the window draws. The window side (`Session`, an `ui::OperatorApp`)
//! sends keys and commands and draws the newest published state, so a slow frame never slows
//! the simulation and the UI never touches it.
//!
//! ```text
//! window thread:  frame --> latest Published (robot q, task poses, view) --> SceneState
//!                 keys, UiCommands --channel--> session thread
//! session thread: requests --> operate::Session::tick(to the next step boundary or now)
//!                   --> ControlStepReport --> demo::Recorder (observe_before / record_step)
//!                   --> Published, every 8 ms
//! ```

pub mod input;
pub mod pedals;
mod runner;
pub mod study;

use std::path::PathBuf;
use std::sync::mpsc::{Sender, channel, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use crate::model::{Data, Model, algo::frames_forward_kinematics};
use crate::render::{RenderError, SceneGeometry, SceneState};
use crate::spatial::Se3;
use crate::tasks::{self, BodyId, Layout, TaskSpec};
use crate::teleop::TeleopConfig;
use crate::teleop::delta::Sensitivity;
use crate::ui::{KeyPress, OperatorApp, OperatorView, UiCommand};

pub use input::{InputKind, PedalState, SharedKeyboard};
pub use pedals::PedalGestures;
pub use study::{StudyOptions, StudySummary};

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
    #[error("the session thread: {0}")]
    Thread(String),
    #[error("study: {0}")]
    Study(String),
}

/// How a session starts.
#[derive(Clone, Debug)]
pub struct SessionOptions {
    /// A built-in task name or a task file.
    pub task: String,
    pub input: InputKind,
    pub operator: String,
    /// Where demonstrations go (opened at the first start).
    pub dataset: PathBuf,
    /// Record agentview and eye-in-hand images (84x84) with each step.
    pub images: bool,
    /// Layout seed of the first episode; each new episode takes the next.
    pub seed: u64,
    /// The fixed task camera the MTM mapping is aligned with (`W_X_C`).
    pub mapping_camera: String,
    /// The MTM backends' settings (the backend kind is set from `input`; `mapping.scale` is
    /// lambda).
    pub teleop: TeleopConfig,
    /// The delta devices' sensitivities.
    pub sensitivity: Sensitivity,
    /// Walk the operator through a study's trials (the task, input and dataset are then the
    /// study's).
    pub study: Option<StudyOptions>,
    /// Publish the simulation as the SimulatorNode (ROS 1 on `teleop.backend.ros.master_uri`
    /// or ROS 2 on its domain); None: off.
    pub publish: Option<crate::simnode::PublishOptions>,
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

/// What a session did, for `ds4d gui --json` and the tests.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SessionSummary {
    pub task: String,
    pub input: String,
    pub control_steps: u64,
    pub episodes: u64,
    /// The gripper's position (world, m) when the current episode started, and now.
    pub episode_start_gripper_m: [f64; 3],
    pub gripper_m: [f64; 3],
    /// Keys the window handed to the session.
    pub keys: u64,
    /// Physics substeps given up (the machine could not keep up) and run late (> 2 ms).
    pub dropped_substeps: u64,
    pub late_substeps: u64,
    /// Simulated seconds per wall second over the last full second.
    pub realtime_factor: f64,
    pub demos_written: u64,
    pub attempts_rejected: u64,
    pub dataset: String,
    /// The study walk-through, when one runs.
    pub study: Option<StudySummary>,
}

/// What the session thread hands the window.
#[derive(Debug)]
struct Published {
    /// Bumped with each new layout or task (the window rebuilds its scene).
    scene_version: u64,
    spec: TaskSpec,
    layout: Layout,
    robot_q: Vec<f64>,
    task_bodies: Vec<Se3>,
    view: OperatorView,
    summary: SessionSummary,
    /// How to pair the phone or headset of the input opened at the start (the web input).
    pairing: Option<crate::teleop::web::Pairing>,
    /// The thread ended (with its reason).
    stopped: Option<String>,
}

enum Request {
    Key(String),
    Command(UiCommand),
    Stop,
}

/// The window's side of the session.
pub struct Session {
    model: Model,
    data: Data,
    geometry: SceneGeometry,
    state: SceneState,
    scene_version: u64,
    new_scene: bool,
    shared: Arc<Mutex<Published>>,
    requests: Sender<Request>,
    thread: Option<JoinHandle<()>>,
    task_name: String,
    pairing: Option<crate::teleop::web::Pairing>,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("task", &self.task_name)
            .finish_non_exhaustive()
    }
}

impl Session {
    /// Starts the session thread (env, input device, mapping) and builds the scene. A device
    /// that cannot be opened is an error here; later switches keep the old one and say why.
    pub fn new(options: SessionOptions) -> Result<Session, SessionError> {
        let (started, startup) = sync_channel::<Result<Arc<Mutex<Published>>, SessionError>>(1);
        let (requests, receiver) = channel::<Request>();
        let thread = std::thread::Builder::new()
            .name("operator-session".into())
            .spawn(move || {
                let mut runner = match runner::Runner::new(options) {
                    Ok(runner) => runner,
                    Err(error) => {
                        let _ = started.send(Err(error));
                        return;
                    }
                };
                let shared = Arc::new(Mutex::new(runner.initial()));
                let _ = started.send(Ok(Arc::clone(&shared)));
                runner.run(receiver, shared);
            })
            .map_err(|e| SessionError::Thread(e.to_string()))?;
        let shared = startup
            .recv()
            .map_err(|_| SessionError::Thread("ended before it started".into()))??;
        let initial = shared.lock().unwrap_or_else(|e| e.into_inner());
        let model = Model::panda_full9();
        let data = Data::new(&model);
        let geometry = SceneGeometry::new(&model, &initial.spec, &initial.layout)?;
        let state = SceneState::new(&geometry, &vec![Se3::identity(); geometry.robot_body_count])?;
        let task_name = initial.spec.name.clone();
        let scene_version = initial.scene_version;
        let pairing = initial.pairing.clone();
        drop(initial);
        let mut session = Session {
            model,
            data,
            geometry,
            state,
            scene_version,
            new_scene: false,
            shared,
            requests,
            thread: Some(thread),
            task_name,
            pairing,
        };
        let shared = Arc::clone(&session.shared);
        let published = shared.lock().unwrap_or_else(|e| e.into_inner());
        session.update_state(&published)?;
        drop(published);
        Ok(session)
    }

    pub fn task_name(&self) -> &str {
        &self.task_name
    }

    /// How to pair the phone or VR headset of the input opened at the start (the web input).
    pub fn pairing(&self) -> Option<&crate::teleop::web::Pairing> {
        self.pairing.as_ref()
    }

    /// Stops the session thread (a demonstration in progress is kept as rejected) and returns
    /// what it did.
    pub fn stop(&mut self) -> SessionSummary {
        let _ = self.requests.send(Request::Stop);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
        self.shared
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .summary
            .clone()
    }

    fn update_state(&mut self, published: &Published) -> Result<(), RenderError> {
        if published.robot_q.len() == self.model.nv {
            frames_forward_kinematics(&self.model, &mut self.data, &published.robot_q);
            self.state
                .set_robot(&self.geometry, &self.data.world_from_body)?;
        }
        if published.task_bodies.len() == published.spec.bodies.len() {
            for (index, (body, pose)) in published
                .spec
                .bodies
                .iter()
                .zip(&published.task_bodies)
                .enumerate()
            {
                if body.kind.is_movable() {
                    self.state.set_task_body(BodyId(index), *pose)?;
                }
            }
        }
        Ok(())
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        let _ = self.requests.send(Request::Stop);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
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

    fn frame(&mut self, _dt_s: f64) -> (&SceneState, OperatorView) {
        let shared = Arc::clone(&self.shared);
        let published = shared.lock().unwrap_or_else(|e| e.into_inner());
        let mut view = published.view.clone();
        let mut problem = None;
        if published.scene_version != self.scene_version {
            match SceneGeometry::new(&self.model, &published.spec, &published.layout).and_then(
                |geometry| {
                    let state = SceneState::new(
                        &geometry,
                        &vec![Se3::identity(); geometry.robot_body_count],
                    )?;
                    Ok((geometry, state))
                },
            ) {
                Ok((geometry, state)) => {
                    self.geometry = geometry;
                    self.state = state;
                    self.scene_version = published.scene_version;
                    self.task_name = published.spec.name.clone();
                    self.new_scene = true;
                }
                Err(error) => problem = Some(format!("scene: {error}")),
            }
        }
        if let Err(error) = self.update_state(&published) {
            problem = Some(format!("scene state: {error}"));
        }
        if let Some(reason) = &published.stopped {
            problem = Some(format!("the session stopped: {reason}"));
        }
        drop(published);
        if let Some(problem) = problem {
            view.status = problem;
        }
        (&self.state, view)
    }

    fn apply(&mut self, command: UiCommand) {
        let _ = self.requests.send(Request::Command(command));
    }

    fn key(&mut self, key: &KeyPress) {
        let _ = self.requests.send(Request::Key(key.name.clone()));
    }
}
