//! `Recorder`: turns control steps of an `Env` into episodes with the operator's lifecycle
//! (start on a key/pedal/UI or on the first motion, automatic success after the task's check
//! held for its hold steps, discard, redo), keeps failed and discarded attempts apart with their
//! reason, and writes finished episodes on a named background thread so a 20 Hz loop never
//! waits for HDF5 or fsync. Each finished episode is durable before the next one starts:
//! `start`, `arm` and `redo` wait for the previous write.
//!
//! Driven one control step at a time, whatever produces the actions (scripted expert, MTM,
//! keyboard):
//! ```text
//! recorder.observe_before(&env)?;             // state + observation before the action
//! let info = env.step(&action)?;
//! let event = recorder.record_step(&env, action_delta, env.last_action_abs(), &info, now_s)?;
//! ```

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use crate::env::{Env, StepInfo};
use crate::record::dataset::{DatasetWriter, WriterOptions, preflight};
use crate::record::episode::EpisodeError;
use crate::record::{DatasetError, Episode, EpisodeMeta, EpisodeMonitor, Observation, Rejection};

/// Extra observation keys computed from the env's current state (e.g. camera images,
/// `demo::cameras::EnvCameras`). Called once per recorded observation.
pub trait ObservationSource {
    /// Adds this source's keys for `env`'s current state to `out`.
    fn observe(&mut self, env: &Env, out: &mut Observation) -> Result<(), String>;
    /// The keys it adds (for the summary and env_args).
    fn keys(&self) -> Vec<String>;
}

/// How an episode begins once `start`/`arm` was called.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StartMode {
    /// Recording begins with the next observed step (key, pedal or UI).
    Immediate,
    /// Recording begins with the first step whose action moves: a position or rotation
    /// component of the normalised delta above `threshold`, or the gripper commanded closed.
    FirstMotion { threshold: f64 },
    /// Recording begins with the first step the caller says the input moved in
    /// (`input_moved`): an absolute master, whose own samples show motion before the robot's
    /// goal does (the goal also turns while the gripper aligns).
    FirstInputMotion,
}

/// What a `Recorder` stamps on its episodes and how it decides they end.
#[derive(Clone, Debug, PartialEq)]
pub struct RecorderConfig {
    pub operator: String,
    /// Input interface: `mtm-udp`, `mtm-ros1`, `mtm-ros2`, `keyboard`, `spacemouse`, `gamepad`,
    /// `scripted`, ...
    pub interface: String,
    /// Teleoperation motion scale (the seed paper's lambda), when the interface has one.
    pub motion_scale: Option<f64>,
    /// The noise a scripted expert's executed actions carry (`EpisodeMeta::action_noise_std`).
    pub action_noise_std: Option<f64>,
    /// Names of the raw input stream's columns; the first is the receive time (seconds, on the
    /// clock of `record_step`'s `wall_time_s`).
    pub input_columns: Vec<String>,
    /// Consecutive successful steps that end a demonstration (robosuite/robomimic: 10).
    pub success_hold_steps: usize,
    /// Recorded steps after which an episode fails (the task's horizon).
    pub horizon_steps: usize,
    /// Nominal control rate; a step more than 1.5 periods after the previous one is late.
    pub control_rate_hz: f64,
}

impl RecorderConfig {
    /// The task's hold steps and horizon at the env's 20 Hz, no input stream columns but time.
    pub fn for_env(env: &Env, operator: &str, interface: &str) -> Self {
        Self {
            operator: operator.into(),
            interface: interface.into(),
            motion_scale: None,
            action_noise_std: None,
            input_columns: vec!["t_s".into()],
            success_hold_steps: env.spec().success_hold_steps.max(1) as usize,
            horizon_steps: env.spec().horizon_steps.max(1) as usize,
            control_rate_hz: crate::env::CONTROL_RATE_HZ,
        }
    }
}

/// Where the recorder stands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RecorderState {
    /// Not recording; steps are ignored.
    Idle,
    /// Waiting for the first motion (`StartMode::FirstMotion`).
    Armed,
    /// Recording an episode.
    Recording,
}

/// How an episode ended.
#[derive(Clone, Debug, PartialEq)]
pub enum EpisodeEnd {
    /// The task's check held for the hold steps: a training demonstration (`/data/demo_N`).
    Success,
    /// Kept under `/rejected` with the reason.
    Rejected(Rejection),
}

/// What `record_step` did with one step.
#[derive(Clone, Debug, PartialEq)]
pub enum StepEvent {
    /// Not recording (idle, or armed and the action did not move).
    NotRecording,
    /// Recorded as step `step` (0-based) of the episode; `late` when it came more than 1.5
    /// control periods after the previous step (the loop fell behind).
    Recorded {
        step: usize,
        success_streak: usize,
        late: bool,
    },
    /// The episode ended with this step (it is being written in the background).
    Ended {
        end: EpisodeEnd,
        steps: usize,
        late_steps: usize,
    },
}

/// Where a finished episode went.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct WriteReport {
    /// `demo_N` or `attempt_N` (empty when the write failed).
    pub name: String,
    /// A training demonstration (`/data`), or a rejected attempt (`/rejected`).
    pub demo: bool,
    pub seed: u64,
    pub steps: usize,
    /// `failed`/`discarded` and the reason, for rejected attempts.
    pub rejection: Option<(String, String)>,
    pub late_steps: usize,
    pub max_step_gap_s: f64,
    /// Seconds the background thread spent writing it (open, write, flush, close, fsync).
    pub write_s: f64,
    /// Why it could not be written (the episode is lost; the file is intact).
    pub error: Option<String>,
}

/// Measured costs, for `ds4d record` and the benches.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct RecorderStats {
    /// Steps recorded (in episodes) and steps observed.
    pub recorded_steps: usize,
    pub observed_steps: usize,
    /// Seconds inside `observe_before` + `record_step`, without the observation sources.
    pub bookkeeping_s: f64,
    /// Seconds inside observation sources (camera rendering).
    pub source_s: f64,
    /// Observations reused from the previous step's post-action observation.
    pub reused_observations: usize,
    /// Seconds `start`/`arm`/`redo`/`finish` waited for the previous episode to be durable.
    pub durability_wait_s: f64,
    /// Sum of the background writes' durations.
    pub write_s: f64,
    pub writes: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error("episode: {0}")]
    Episode(#[from] EpisodeError),
    #[error("observation source: {0}")]
    Source(String),
    #[error("record_step without observe_before for this step")]
    NotObserved,
    #[error("input row: {0}")]
    Input(String),
    #[error("the previous episode was not written: {0}")]
    WriteFailed(String),
    #[error("the dataset writer thread stopped")]
    WriterGone,
    #[error("cannot start the dataset writer thread: {0}")]
    Spawn(String),
}

enum Job {
    Demo(Box<Episode>),
    Rejected(Box<Episode>, Rejection),
}

/// The state and observation captured before an action.
struct Before {
    state: Vec<f64>,
    obs: Observation,
}

/// The post-action capture of the previous step, reusable as the next step's `Before` when the
/// env has not moved since (checked bit for bit on the state).
struct After {
    state: Vec<f64>,
    obs: Observation,
}

/// Records episodes of one env into one dataset file.
pub struct Recorder {
    config: RecorderConfig,
    path: PathBuf,
    source: Option<Box<dyn ObservationSource>>,
    state: RecorderState,
    mode: StartMode,
    episode: Option<Episode>,
    monitor: EpisodeMonitor,
    /// Wall time (caller's clock) of the episode's first step.
    start_wall_s: Option<f64>,
    before: Option<Before>,
    after: Option<After>,
    /// Input rows (absolute times) since the last step while armed or before the first step.
    pending_rows: Vec<f64>,
    /// `StartMode::FirstInputMotion`: the caller saw the input move in the step now ending.
    input_moved: bool,
    jobs: Option<SyncSender<Job>>,
    reports: Receiver<WriteReport>,
    thread: Option<JoinHandle<()>>,
    in_flight: usize,
    finished: Vec<WriteReport>,
    next_demo_hint: String,
    stats: RecorderStats,
    /// Hold ended episodes until `release_held` (their metadata is completed by the caller).
    hold_ended: bool,
    held: Option<Job>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("state", &self.state)
            .field("steps", &self.episode.as_ref().map_or(0, Episode::len))
            .finish_non_exhaustive()
    }
}

fn unix_now_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Jobs in flight at most: `start` waits for the previous episode, so one is the norm.
const JOB_QUEUE: usize = 4;

impl Recorder {
    /// Opens (or creates, with `env_args`) the dataset at `path` — a full disk, an unwritable
    /// folder or a file that is not a dataset fail here, before anyone starts — and starts the
    /// `dataset-writer` thread. `source` adds observation keys (cameras) to every step.
    pub fn new(
        path: &Path,
        env_args: &serde_json::Value,
        options: WriterOptions,
        config: RecorderConfig,
        source: Option<Box<dyn ObservationSource>>,
    ) -> Result<Recorder, RecorderError> {
        let mut writer = DatasetWriter::open_or_create_with(path, env_args, options)?;
        let next_demo_hint = writer.next_demo_name();
        let (jobs, job_rx) = sync_channel::<Job>(JOB_QUEUE);
        let (report_tx, reports) = sync_channel::<WriteReport>(JOB_QUEUE);
        let thread = std::thread::Builder::new()
            .name("dataset-writer".into())
            .spawn(move || {
                while let Ok(job) = job_rx.recv() {
                    let started = Instant::now();
                    let (episode, result, rejection) = match job {
                        Job::Demo(e) => {
                            let r = writer.write_demo(&e);
                            (e, r, None)
                        }
                        Job::Rejected(e, why) => {
                            let r = writer.write_rejected(&e, &why);
                            (e, r, Some(why))
                        }
                    };
                    let (name, error) = match result {
                        Ok(name) => (name, None),
                        Err(e) => (String::new(), Some(e.to_string())),
                    };
                    let report = WriteReport {
                        name,
                        demo: rejection.is_none(),
                        seed: episode.meta.seed,
                        steps: episode.len(),
                        rejection: rejection.map(|r| (r.kind().to_string(), r.reason().into())),
                        late_steps: episode.meta.late_steps,
                        max_step_gap_s: episode.meta.max_step_gap_s,
                        write_s: started.elapsed().as_secs_f64(),
                        error,
                    };
                    if report_tx.send(report).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| RecorderError::Spawn(e.to_string()))?;
        let monitor = EpisodeMonitor::new(
            config.success_hold_steps,
            config.horizon_steps,
            config.control_rate_hz,
        );
        Ok(Recorder {
            config,
            path: path.to_path_buf(),
            source,
            state: RecorderState::Idle,
            mode: StartMode::Immediate,
            episode: None,
            monitor,
            start_wall_s: None,
            before: None,
            after: None,
            pending_rows: Vec::new(),
            input_moved: false,
            jobs: Some(jobs),
            reports,
            thread: Some(thread),
            in_flight: 0,
            finished: Vec::new(),
            next_demo_hint,
            stats: RecorderStats::default(),
            hold_ended: false,
            held: None,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn state(&self) -> RecorderState {
        self.state
    }

    pub fn config(&self) -> &RecorderConfig {
        &self.config
    }

    /// Steps in the episode being recorded (0 when none).
    pub fn steps(&self) -> usize {
        self.episode.as_ref().map_or(0, Episode::len)
    }

    /// Consecutive successful steps so far in the current episode.
    pub fn success_streak(&self) -> usize {
        self.monitor.success_streak()
    }

    /// Late steps so far in the current episode.
    pub fn late_steps(&self) -> usize {
        self.monitor.late_steps
    }

    /// Writes still in progress on the background thread.
    pub fn writes_in_flight(&self) -> usize {
        self.in_flight
    }

    /// The name the next demonstration will get, when known (`demo_N` from the file when it was
    /// opened, counted on from there).
    pub fn next_demo_name(&self) -> &str {
        &self.next_demo_hint
    }

    pub fn stats(&self) -> &RecorderStats {
        &self.stats
    }

    /// Begins an episode now: the next observed step is its first. Waits until the previous
    /// episode is durable on disk and checks the free space for one more; an error (e.g. the
    /// previous write failed, the disk is full) leaves the recorder idle.
    pub fn start(&mut self) -> Result<(), RecorderError> {
        self.begin(StartMode::Immediate)
    }

    /// Like `start`, but recording begins at the first step whose action moves.
    pub fn arm(&mut self, threshold: f64) -> Result<(), RecorderError> {
        self.begin(StartMode::FirstMotion { threshold })
    }

    /// Like `arm`, but recording begins at the first step the caller reports with
    /// `input_moved` (before that step's `record_step`).
    pub fn arm_on_input_motion(&mut self) -> Result<(), RecorderError> {
        self.begin(StartMode::FirstInputMotion)
    }

    /// The input moved during the step now ending (for `StartMode::FirstInputMotion`; the
    /// next `record_step` reads and clears it).
    pub fn input_moved(&mut self) {
        self.input_moved = true;
    }

    /// While on, an episode that ends (success, failure or discard) is held instead of being
    /// written, until `release_held` completes its metadata (e.g. a study trial's metrics,
    /// known only once the last step is in). A held episode is never lost: the next `start`,
    /// `arm` or `finish` writes it as it is.
    pub fn set_hold_ended(&mut self, hold: bool) {
        self.hold_ended = hold;
    }

    /// The held episode, if any: whether it is a demonstration, and the episode.
    pub fn held(&self) -> Option<(bool, &Episode)> {
        match self.held.as_ref()? {
            Job::Demo(e) => Some((true, e)),
            Job::Rejected(e, _) => Some((false, e)),
        }
    }

    /// Lets `edit` complete the held episode's metadata, then queues it for writing. Returns
    /// whether one was held.
    pub fn release_held(&mut self, edit: impl FnOnce(&mut Episode)) -> Result<bool, RecorderError> {
        let Some(mut job) = self.held.take() else {
            return Ok(false);
        };
        match &mut job {
            Job::Demo(e) | Job::Rejected(e, _) => edit(e),
        }
        self.send(job)?;
        Ok(true)
    }

    fn begin(&mut self, mode: StartMode) -> Result<(), RecorderError> {
        self.release_held(|_| {})?;
        if self.state != RecorderState::Idle {
            // an unfinished episode is not silently dropped: it becomes a rejected attempt
            self.discard("restarted before it ended")?;
        }
        self.wait_durable()?;
        let expected = self
            .finished
            .iter()
            .rev()
            .find(|r| r.demo)
            .map(|r| r.steps)
            .unwrap_or(0);
        preflight(&self.path, (expected as u64).saturating_mul(4096))?;
        self.mode = mode;
        self.state = match mode {
            StartMode::Immediate => RecorderState::Recording,
            StartMode::FirstMotion { .. } | StartMode::FirstInputMotion => RecorderState::Armed,
        };
        self.input_moved = false;
        self.episode = None;
        self.start_wall_s = None;
        self.before = None;
        self.pending_rows.clear();
        self.monitor = EpisodeMonitor::new(
            self.config.success_hold_steps,
            self.config.horizon_steps,
            self.config.control_rate_hz,
        );
        Ok(())
    }

    /// Throws the current episode away as a rejected attempt with `reason` (kept under
    /// `/rejected`, never trained on); an episode without steps leaves nothing. Idle afterwards.
    pub fn discard(&mut self, reason: &str) -> Result<(), RecorderError> {
        let episode = self.episode.take();
        self.state = RecorderState::Idle;
        self.before = None;
        self.pending_rows.clear();
        if let Some(mut episode) = episode
            && !episode.is_empty()
        {
            self.close_episode(&mut episode, 0.0);
            self.submit_rejected(episode, Rejection::Discarded(reason.into()))?;
        }
        Ok(())
    }

    /// Discards the current episode (reason `redo: <reason>`) and begins a new one in the same
    /// start mode, once the discarded one is durable. The caller resets the env (same or new
    /// seed) before the next `observe_before`.
    pub fn redo(&mut self, reason: &str) -> Result<(), RecorderError> {
        let mode = self.mode;
        self.discard(&format!("redo: {reason}"))?;
        self.begin(mode)
    }

    /// Appends one raw input sample (at the device's full rate). `row[0]` is its receive time on
    /// the clock of `record_step`'s `wall_time_s`; it is stored relative to the episode's first
    /// step. Rows arriving while armed are kept for the step during which motion begins.
    pub fn push_input(&mut self, row: &[f64]) -> Result<(), RecorderError> {
        if row.len() != self.config.input_columns.len() {
            return Err(RecorderError::Input(format!(
                "{} values, the stream has {} columns ({})",
                row.len(),
                self.config.input_columns.len(),
                self.config.input_columns.join(", ")
            )));
        }
        if row.iter().any(|x| !x.is_finite()) {
            return Err(RecorderError::Input("a value is not finite".into()));
        }
        match (self.state, self.episode.as_mut()) {
            (RecorderState::Idle, _) => {}
            (RecorderState::Recording, Some(e)) => e.input_stream.rows.extend_from_slice(row),
            _ => self.pending_rows.extend_from_slice(row),
        }
        Ok(())
    }

    /// Captures the env's state and observation before the action of this control step
    /// (nothing when idle). When the env has not changed since the previous `record_step`,
    /// its post-action observation is reused (no second render of the same state).
    pub fn observe_before(&mut self, env: &Env) -> Result<(), RecorderError> {
        if self.state == RecorderState::Idle {
            return Ok(());
        }
        let started = Instant::now();
        let state = env.state();
        self.stats.observed_steps += 1;
        if let Some(after) = self.after.take()
            && after.state == state
        {
            self.before = Some(Before {
                state,
                obs: after.obs,
            });
            self.stats.reused_observations += 1;
            self.stats.bookkeeping_s += started.elapsed().as_secs_f64();
            return Ok(());
        }
        let obs = self.observe(env)?;
        self.before = Some(Before { state, obs });
        let spent = started.elapsed().as_secs_f64();
        self.stats.bookkeeping_s += spent;
        Ok(())
    }

    fn observe(&mut self, env: &Env) -> Result<Observation, RecorderError> {
        let mut obs = env.observations().to_map();
        if let Some(source) = self.source.as_mut() {
            let started = Instant::now();
            source
                .observe(env, &mut obs)
                .map_err(RecorderError::Source)?;
            let spent = started.elapsed().as_secs_f64();
            self.stats.source_s += spent;
            // the caller adds the whole call to bookkeeping; keep the two apart
            self.stats.bookkeeping_s -= spent;
        }
        Ok(obs)
    }

    /// Records the step just taken: `action_delta` is the normalised delta action in [-1, 1]
    /// that was (or would have been) sent, `action_abs` the absolute goal pose and gripper
    /// command (`Env::last_action_abs`), `info` what `env.step` returned, `wall_time_s` when the
    /// step was taken (any monotonic clock, seconds; the same clock for every call). Ends the
    /// episode when success has held for the hold steps (a demonstration), at the horizon or
    /// when the simulation diverged (a rejected attempt).
    pub fn record_step(
        &mut self,
        env: &Env,
        action_delta: [f64; 7],
        action_abs: [f64; 7],
        info: &StepInfo,
        wall_time_s: f64,
    ) -> Result<StepEvent, RecorderError> {
        match self.state {
            RecorderState::Idle => return Ok(StepEvent::NotRecording),
            RecorderState::Armed => {
                let moves = match self.mode {
                    StartMode::FirstMotion { threshold } => {
                        action_delta[..6].iter().any(|a| a.abs() > threshold)
                            || action_delta[6] > 0.0
                    }
                    StartMode::FirstInputMotion => std::mem::take(&mut self.input_moved),
                    StartMode::Immediate => true,
                };
                if !moves || info.diverged {
                    self.before = None;
                    self.pending_rows.clear();
                    self.after = None;
                    return Ok(StepEvent::NotRecording);
                }
                self.state = RecorderState::Recording;
            }
            RecorderState::Recording => {}
        }
        let started = Instant::now();
        let before = self.before.take().ok_or(RecorderError::NotObserved)?;
        if self.episode.is_none() {
            let mut meta = EpisodeMeta::new(
                &env.spec().name,
                env.seed(),
                &self.config.operator,
                &self.config.interface,
            );
            meta.motion_scale = self.config.motion_scale;
            meta.action_noise_std = self.config.action_noise_std;
            meta.control_rate_hz = self.config.control_rate_hz;
            meta.started_unix_s = unix_now_s();
            let columns: Vec<&str> = self
                .config
                .input_columns
                .iter()
                .map(String::as_str)
                .collect();
            let mut episode = Episode::new(meta, &columns);
            episode.input_stream.rows = std::mem::take(&mut self.pending_rows);
            self.episode = Some(episode);
            self.start_wall_s = Some(wall_time_s);
        }
        if info.diverged {
            // the env has reset itself: this step's result is not the action's outcome
            let steps = self.steps();
            self.stats.bookkeeping_s += started.elapsed().as_secs_f64();
            return self.end(
                EpisodeEnd::Rejected(Rejection::Failed(format!(
                    "the simulation diverged at step {steps}"
                ))),
                wall_time_s,
            );
        }
        let late_before = self.monitor.late_steps;
        let outcome = self.monitor.step(wall_time_s, info.success);
        let late = self.monitor.late_steps > late_before;
        let next_state = env.state();
        let next_obs = self.observe(env)?;
        let ending = outcome != crate::record::EpisodeOutcome::Running;
        let episode = self.episode.as_mut().ok_or(RecorderError::NotObserved)?;
        episode.push_step(
            &before.state,
            &before.obs,
            action_delta,
            action_abs,
            info.reward,
            ending,
            &next_obs,
        )?;
        episode
            .step_wall_s
            .push(wall_time_s - self.start_wall_s.unwrap_or(wall_time_s));
        let step = episode.len() - 1;
        self.after = Some(After {
            state: next_state,
            obs: next_obs,
        });
        self.stats.recorded_steps += 1;
        self.stats.bookkeeping_s += started.elapsed().as_secs_f64();
        match outcome {
            crate::record::EpisodeOutcome::Running => Ok(StepEvent::Recorded {
                step,
                success_streak: self.monitor.success_streak(),
                late,
            }),
            crate::record::EpisodeOutcome::Succeeded => self.end(EpisodeEnd::Success, wall_time_s),
            crate::record::EpisodeOutcome::TimedOut => self.end(
                EpisodeEnd::Rejected(Rejection::Failed(format!(
                    "horizon of {} steps reached without success",
                    self.config.horizon_steps
                ))),
                wall_time_s,
            ),
        }
    }

    fn end(&mut self, end: EpisodeEnd, wall_time_s: f64) -> Result<StepEvent, RecorderError> {
        self.state = RecorderState::Idle;
        self.before = None;
        let Some(mut episode) = self.episode.take() else {
            return Ok(StepEvent::NotRecording);
        };
        self.close_episode(&mut episode, wall_time_s);
        let steps = episode.len();
        let late_steps = episode.meta.late_steps;
        if steps == 0 {
            return Ok(StepEvent::Ended {
                end,
                steps,
                late_steps,
            });
        }
        match &end {
            EpisodeEnd::Success => {
                episode.success = true;
                self.submit(Job::Demo(Box::new(episode)))?;
            }
            EpisodeEnd::Rejected(why) => self.submit_rejected(episode, why.clone())?,
        }
        Ok(StepEvent::Ended {
            end,
            steps,
            late_steps,
        })
    }

    /// Input times relative to the first step, end time, the control-rate figures, and the
    /// state after the last recorded action.
    fn close_episode(&self, episode: &mut Episode, fallback_start_s: f64) {
        if !episode.is_empty() {
            episode.final_state = self.after.as_ref().map(|a| a.state.clone());
        }
        let start = self.start_wall_s.unwrap_or(fallback_start_s);
        let width = episode.input_stream.columns.len().max(1);
        for row in episode.input_stream.rows.chunks_mut(width) {
            row[0] -= start;
        }
        episode.meta.ended_unix_s = unix_now_s();
        episode.meta.late_steps = self.monitor.late_steps;
        episode.meta.max_step_gap_s = self.monitor.max_step_gap_s;
    }

    fn submit_rejected(&mut self, episode: Episode, why: Rejection) -> Result<(), RecorderError> {
        self.submit(Job::Rejected(Box::new(episode), why))
    }

    fn submit(&mut self, job: Job) -> Result<(), RecorderError> {
        if self.hold_ended {
            // one held at a time: an earlier one is written as it is
            self.release_held(|_| {})?;
            self.held = Some(job);
            return Ok(());
        }
        self.send(job)
    }

    fn send(&mut self, job: Job) -> Result<(), RecorderError> {
        let jobs = self.jobs.as_ref().ok_or(RecorderError::WriterGone)?;
        jobs.send(job).map_err(|_| RecorderError::WriterGone)?;
        self.in_flight += 1;
        Ok(())
    }

    /// Finished writes since the last call (never blocks).
    pub fn poll_writes(&mut self) -> Vec<WriteReport> {
        let mut out = Vec::new();
        // empty or disconnected: nothing more now
        while let Ok(report) = self.reports.try_recv() {
            out.push(self.note(report));
        }
        out
    }

    fn note(&mut self, report: WriteReport) -> WriteReport {
        self.in_flight = self.in_flight.saturating_sub(1);
        self.stats.write_s += report.write_s;
        self.stats.writes += 1;
        if report.demo && report.error.is_none() {
            let next = report
                .name
                .strip_prefix("demo_")
                .and_then(|n| n.parse::<usize>().ok())
                .map_or(0, |n| n + 1);
            self.next_demo_hint = format!("demo_{next}");
        }
        self.finished.push(report.clone());
        report
    }

    /// Blocks until every submitted episode is on disk; the first failed write is an error.
    fn wait_durable(&mut self) -> Result<(), RecorderError> {
        let started = Instant::now();
        let mut failure = None;
        while self.in_flight > 0 {
            let report = self.reports.recv().map_err(|_| RecorderError::WriterGone)?;
            let report = self.note(report);
            if let Some(error) = report.error
                && failure.is_none()
            {
                failure = Some(error);
            }
        }
        // earlier non-blocking polls may have seen a failure the caller did not act on
        self.stats.durability_wait_s += started.elapsed().as_secs_f64();
        match failure {
            Some(error) => Err(RecorderError::WriteFailed(error)),
            None => Ok(()),
        }
    }

    /// Every write so far (this session), in order.
    pub fn reports(&self) -> &[WriteReport] {
        &self.finished
    }

    /// Ends the session: an episode still in progress is kept as a rejected attempt ("session
    /// ended before the episode did"), every write is waited for, the writer thread stops.
    /// Returns all write reports of the session.
    pub fn finish(mut self) -> Result<(Vec<WriteReport>, RecorderStats), RecorderError> {
        self.hold_ended = false;
        self.release_held(|_| {})?;
        if self.state == RecorderState::Recording && self.steps() > 0 {
            let episode = self.episode.take();
            self.state = RecorderState::Idle;
            if let Some(mut episode) = episode {
                self.close_episode(&mut episode, 0.0);
                self.submit_rejected(
                    episode,
                    Rejection::Failed("the session ended before the episode did".into()),
                )?;
            }
        }
        let result = self.wait_durable();
        self.jobs = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
        result?;
        Ok((std::mem::take(&mut self.finished), self.stats.clone()))
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        let _ = self.release_held(|_| {});
        // close the queue and let the writer finish what it has: a dropped recorder still
        // leaves every submitted episode on disk
        self.jobs = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}
