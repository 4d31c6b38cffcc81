//! The operator session: one task's `Env` driven by an operator's input (a master through
//! `teleop::Teleop`, or a comparison delta device), paced to a clock. Physics runs in 2 ms
//! substeps due at fixed times on that clock; at every substep the newest master target becomes
//! the controller's goal; every 25 substeps a control step closes and yields a
//! `ControlStepReport` (what a recorder stores). A machine that cannot keep up is reported (sim
//! time against clock time, substeps run late or given up), never silently slowed.
//!
//! ```no_run
//! # use ds4d::operate::{OperateConfig, OperatorInput, Session};
//! # fn demo(env: ds4d::env::Env, teleop: ds4d::teleop::Teleop) -> Result<(), ds4d::operate::OperateError> {
//! let mut session = Session::new(env, OperatorInput::Master(teleop), &OperateConfig::default())?;
//! loop {
//!     session.sleep_until_due(); // or call tick from any loop, as often as you like
//!     for report in session.tick(std::time::Instant::now())?.reports {
//!         // report.state_before, report.action_delta, report.info, ... -> the recorder
//!         # let _ = report;
//!     }
//! #   break;
//! }
//! # Ok(()) }
//! ```

mod stats;

use std::time::{Duration, Instant};

use serde::Serialize;

use crate::env::{Action, Env, EnvError, SUBSTEPS_PER_CONTROL_STEP, StepInfo};
use crate::record::{ObsValue, Observation};
use crate::spatial::{Se3, matrix_to_axis_angle};
use crate::tasks::TaskSpec;
use crate::teleop::delta::{DeltaAction, DeltaDevice};
use crate::teleop::{InputCounters, LinkStatus, Teleop, TeleopOutput, TeleopState};

pub use stats::{LatencyHistogram, Percentiles};

/// One physics substep (robosuite's timestep).
pub const SUBSTEP: Duration = Duration::from_millis(2);

/// A one-second window keeps up while at most 1 in this many of its substeps ran late.
const MAX_LATE_FRACTION_INVERSE: u64 = 20;

#[derive(Debug, thiserror::Error)]
pub enum OperateError {
    #[error("{0}")]
    Env(#[from] EnvError),
    #[error("task '{task}' has no camera '{camera}' (it has: {available})")]
    NoSuchCamera {
        task: String,
        camera: String,
        available: String,
    },
    #[error(
        "camera '{0}' rides on the robot ('{1}'); the monitor camera of the mapping must be fixed \
         in the world"
    )]
    MovingCamera(String, String),
    #[error("teleop: {0}")]
    Teleop(String),
    #[error("simulator node: {0}")]
    SimNode(String),
}

/// Which clock the session follows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pacing {
    /// Real use: `tick` gets `Instant::now()`; latencies and lateness are measured on the wall
    /// clock.
    #[default]
    Wall,
    /// Tests and simulated operators: `tick` gets instants of a virtual timeline (which may run
    /// faster than real time); the input device must stamp its samples on the same timeline.
    Virtual,
}

/// When a master's target becomes the controller's goal.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MasterGoal {
    /// The newest target at every 2 ms physics substep: the lowest latency (a person at the
    /// console). The recorded action is the step's delta toward its last goal, which the
    /// intermediate goals do not follow exactly: replayed from the actions, such a
    /// demonstration drifts by a millimetre or so a step.
    #[default]
    EverySubstep,
    /// robosuite's way: the newest target at each control step's start, as that step's delta
    /// action (clipped to one step's reach), held for its 25 substeps. Up to one control step
    /// (50 ms) more latency; the recorded action is the executed one, so the demonstration
    /// replays from its actions as a scripted one does (what robomimic's playback assumes).
    PerControlStep,
}

/// Session settings.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OperateConfig {
    /// The task camera the operator watches: the mapping's monitor camera `W_X_C`. It must be
    /// fixed in the world (agentview, frontview, birdview).
    pub camera: String,
    pub pacing: Pacing,
    /// At most this many overdue substeps run in one `tick`; when more are overdue the rest of
    /// that time is given up (counted in `RealTime::dropped_substeps`) so a stall does not turn
    /// into a burst of fast-forward motion.
    pub max_catch_up_substeps: usize,
    /// When a master's target becomes the goal (a delta device's action is always held for its
    /// control step).
    pub master_goal: MasterGoal,
}

impl Default for OperateConfig {
    fn default() -> Self {
        Self {
            camera: "agentview".into(),
            pacing: Pacing::Wall,
            max_catch_up_substeps: SUBSTEPS_PER_CONTROL_STEP,
            master_goal: MasterGoal::EverySubstep,
        }
    }
}

/// What drives the robot.
// one per session, moved only when the session is built or taken apart: the size is irrelevant
#[allow(clippy::large_enum_variant)]
pub enum OperatorInput {
    /// A master (MTM over udp / ros1 / ros2, or a replayed stream): its newest target becomes the
    /// goal at every physics substep, or at every control step's start
    /// (`OperateConfig::master_goal`).
    Master(Teleop),
    /// A comparison device (keyboard, SpaceMouse, gamepad, replay): one robosuite delta action
    /// per control step, the goal fixed for the step (as robosuite runs them).
    Delta(Box<dyn DeltaDevice + Send>),
}

impl std::fmt::Debug for OperatorInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            OperatorInput::Master(t) => write!(f, "Master({})", t.device().name()),
            OperatorInput::Delta(d) => write!(f, "Delta({})", d.name()),
        }
    }
}

/// How well the session keeps to its clock.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct RealTime {
    /// Simulated time since the first tick (substeps run x 2 ms).
    pub sim_time_secs: f64,
    /// Clock time since the first tick.
    pub clock_time_secs: f64,
    /// `clock_time - sim_time`: time the simulation has fallen behind (what was given up plus
    /// what is overdue now).
    pub lag_secs: f64,
    /// Substeps overdue at the end of the last tick (0 when keeping up).
    pub behind_substeps: u64,
    /// Substeps given up because more than `max_catch_up_substeps` were overdue.
    pub dropped_substeps: u64,
    /// Substeps that ran more than one substep (2 ms) after they were due (wall pacing only).
    pub late_substeps: u64,
    /// The latest a substep ran after it was due (s; wall pacing only).
    pub max_lateness_secs: f64,
    /// Sim time / clock time over the last full second (1.0: real time).
    pub realtime_factor: f64,
    /// In the last full second no substep was given up and at most 5 % of the substeps ran
    /// late (an occasional scheduler hiccup of a few ms is counted in `late_substeps` and
    /// `max_lateness_secs`, not called falling behind).
    pub keeping_up: bool,
}

impl RealTime {
    /// One line for a UI or log: "real time" or "behind real time by ...".
    pub fn describe(&self) -> String {
        if self.keeping_up {
            format!(
                "real time (x{:.2}, lag {:.1} ms)",
                self.realtime_factor,
                self.lag_secs * 1e3
            )
        } else {
            format!(
                "NOT keeping up: x{:.2} of real time, {:.3} s behind the clock, {} substeps \
                 given up, {} late (worst {:.1} ms)",
                self.realtime_factor,
                self.lag_secs,
                self.dropped_substeps,
                self.late_substeps,
                self.max_lateness_secs * 1e3
            )
        }
    }
}

/// One closed control step (20 Hz): everything a recorder stores for it.
#[derive(Clone, Debug)]
pub struct ControlStepReport {
    /// Control steps of this episode before this one (0 for the first).
    pub step_index: usize,
    /// Sim time at the end of the step (s since the session's first tick).
    pub sim_time_secs: f64,
    /// `Env::state()` at the start of the step.
    pub state_before: Vec<f64>,
    /// The observation at the start of the step (robomimic's low-dim keys).
    pub obs_before: Observation,
    /// The observation at the end of the step.
    pub obs_after: Observation,
    /// The step as robosuite's normalised delta action: for a master, the delta that commands
    /// the step's last goal from the pose at the step's start (`Env::delta_action_toward`,
    /// clipped to [-1, 1]); for a delta device, the action it gave.
    pub action_delta: [f64; 7],
    /// The step's last goal as an absolute action: position, axis-angle, gripper (-1 .. 1).
    pub action_abs: [f64; 7],
    /// The goal the controller tracked last in this step.
    pub world_from_gripper_goal: Se3,
    /// The gripper's measured pose at the end of the step.
    pub world_from_gripper_after: Se3,
    pub info: StepInfo,
    /// Physics substeps in this step (25 unless the simulation diverged).
    pub substeps: usize,
    /// Clock time between the ends of the previous control step and this one (s; nominal
    /// 0.05). None for the first step.
    pub wall_period_secs: Option<f64>,
    /// The mapping's output at the step's last substep (state and reason, sample used).
    pub teleop: Option<TeleopOutput>,
    /// A delta device asked for an episode reset during this step.
    pub reset_requested: bool,
    pub realtime: RealTime,
}

/// A demonstration step is a no-op when every arm component of its normalised delta is below
/// this (0.02: 1 mm and 0.01 rad per step, 2 cm/s), its gripper command repeats the last and
/// the fingers moved less than [`IDLE_FINGER_MOTION_M`] (a grasp closing is not idle).
pub const IDLE_DELTA: f64 = 0.02;
pub const IDLE_FINGER_MOTION_M: f64 = 0.0005;

/// Tells the idle control steps of an episode's reports apart: those a master spends clutched
/// from start to end (the previous step ended clutched and this one did too: the robot holds
/// while the hand is brought back), and no-ops (see [`IDLE_DELTA`]). Such a step repeats the
/// previous state with a zero action; recorders leave them out of demonstrations unless asked
/// (`study.record_idle_steps`). One per episode: feed it every report in order.
#[derive(Clone, Debug)]
pub struct IdleSteps {
    previous_clutched: bool,
    previous_gripper: f64,
}

impl Default for IdleSteps {
    fn default() -> Self {
        Self {
            previous_clutched: false,
            previous_gripper: f64::NAN,
        }
    }
}

impl IdleSteps {
    /// Whether `report` (the episode's next) is idle.
    pub fn is_idle(&mut self, report: &ControlStepReport) -> bool {
        let clutched = report
            .teleop
            .as_ref()
            .is_some_and(|t| t.state == TeleopState::Clutched);
        let whole_step_clutched = clutched && self.previous_clutched;
        self.previous_clutched = clutched;
        let delta = &report.action_delta;
        let no_op = delta[..6].iter().all(|d| d.abs() < IDLE_DELTA)
            && (delta[6] - self.previous_gripper).abs() < 1e-6
            && fingers_moved_m(&report.obs_before, &report.obs_after) < IDLE_FINGER_MOTION_M;
        self.previous_gripper = delta[6];
        whole_step_clutched || no_op
    }
}

/// How far the fingers (`robot0_gripper_qpos`) moved between two observations, m (infinite
/// when either lacks them).
fn fingers_moved_m(before: &Observation, after: &Observation) -> f64 {
    match (
        before.get("robot0_gripper_qpos"),
        after.get("robot0_gripper_qpos"),
    ) {
        (Some(ObsValue::LowDim(a)), Some(ObsValue::LowDim(b))) if a.len() == b.len() => a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max),
        _ => f64::INFINITY,
    }
}

/// What one `tick` did.
#[derive(Debug, Default)]
pub struct Tick {
    pub substeps: usize,
    /// Overdue substeps given up in this tick.
    pub dropped_substeps: u64,
    /// Control steps closed in this tick (usually none or one).
    pub reports: Vec<ControlStepReport>,
}

/// Sample counts of a master session.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct SampleCounts {
    /// Poses the backend accepted (received and valid).
    pub received: u64,
    /// Distinct poses that were the newest at some physics substep (became a goal).
    pub applied: u64,
    /// Poses superseded by a newer one before the next substep (the newest wins: not lost).
    pub superseded: u64,
    /// Rejected samples (malformed, non-finite, not orthonormal, zero stamp, jump).
    pub rejected: u64,
    /// Samples a transport queue of ours dropped.
    pub lost_in_queue: u64,
    pub input: InputCounters,
}

/// Gripper against the mapped target, at the end of each control step spent following.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Tracking {
    pub following_steps: u64,
    pub position_error_m: Percentiles,
    pub rotation_error_rad: Percentiles,
}

/// Everything a session measured (the `ds4d teleop headless` summary).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SessionSummary {
    pub input: String,
    pub control_steps: u64,
    pub substeps: u64,
    /// Accepted poses per second (median of quarter-second readings of the link's rate).
    pub message_rate_hz: f64,
    /// Receive -> the physics substep that applied it, for the newest pose at each substep
    /// with a new pose (ms).
    pub newest_sample_latency_ms: Percentiles,
    /// The same for the oldest pose that arrived since the previous substep: the worst sample's
    /// latency, superseded samples included (ms).
    pub oldest_sample_latency_ms: Percentiles,
    /// The sender's stamp -> the substep that applied the sample, for senders that stamp with
    /// the Unix clock (ROS headers, the web page) on this machine's clock (ms; empty otherwise).
    pub sent_sample_latency_ms: Percentiles,
    pub samples: SampleCounts,
    pub tracking: Tracking,
    pub realtime: RealTime,
    pub state: Option<TeleopState>,
    pub reason: String,
    pub link: Option<LinkStatus>,
    /// What force feedback last sent (None when it is off).
    pub force_feedback: Option<crate::teleop::HapticStatus>,
}

/// Sample stamps after this (2001-09-09) are Unix-clock stamps; the dVRK's own are seconds
/// since its start.
const UNIX_STAMP_AFTER_SECS: f64 = 1e9;

struct StepStart {
    state: Vec<f64>,
    obs: Observation,
    reset_requested: bool,
    delta: Option<[f64; 7]>,
}

/// The operator session (see the module docs).
pub struct Session {
    env: Env,
    input: OperatorInput,
    config: OperateConfig,
    world_from_camera: Se3,
    /// Sim time 0 on the clock (moved forward by the time given up).
    origin: Option<Instant>,
    first_tick: Option<Instant>,
    substeps_total: u64,
    control_steps_total: u64,
    step_start: Option<StepStart>,
    goal: Se3,
    gripper_width_m: f64,
    last_teleop: Option<TeleopOutput>,
    last_sequence: u64,
    last_control_end: Option<Instant>,
    realtime: RealTime,
    window_start: Option<(Instant, u64)>,
    window_bad: bool,
    /// Substeps that ran late in the current one-second window.
    window_late_substeps: u64,
    samples_applied: u64,
    samples_superseded: u64,
    newest_latency: LatencyHistogram,
    oldest_latency: LatencyHistogram,
    sent_latency: LatencyHistogram,
    position_errors: Vec<f64>,
    rotation_errors: Vec<f64>,
    rates_hz: Vec<f64>,
    last_rate_reading: Option<Instant>,
    /// ds4d as a ROS SimulatorNode: frames offered at its rate from the physics substeps.
    #[cfg(any(feature = "ros1", feature = "ros2"))]
    sim_node: Option<crate::simnode::FramePublisher>,
    /// Episodes started since the first (`reset_episode` calls).
    episodes: u64,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("env", &self.env)
            .field("input", &self.input)
            .field("substeps", &self.substeps_total)
            .finish_non_exhaustive()
    }
}

/// Tracking samples kept for the summary (20 Hz: about 14 hours).
const MAX_TRACKING_SAMPLES: usize = 1 << 20;

/// `W_X_C` of a task camera fixed in the world.
pub fn monitor_world_from_camera(spec: &TaskSpec, camera: &str) -> Result<Se3, OperateError> {
    let c = spec
        .camera(camera)
        .ok_or_else(|| OperateError::NoSuchCamera {
            task: spec.name.clone(),
            camera: camera.into(),
            available: spec
                .cameras
                .iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        })?;
    if c.attached_to != "world" {
        return Err(OperateError::MovingCamera(
            c.name.clone(),
            c.attached_to.clone(),
        ));
    }
    Ok(c.parent_from_camera())
}

impl Session {
    /// A session over `env`. For a master input the mapping's monitor camera becomes the task
    /// camera `config.camera` (and the mapping starts over: alignment first).
    pub fn new(
        mut env: Env,
        mut input: OperatorInput,
        config: &OperateConfig,
    ) -> Result<Self, OperateError> {
        let world_from_camera = monitor_world_from_camera(env.spec(), &config.camera)?;
        if let OperatorInput::Master(teleop) = &mut input {
            teleop
                .mapping_mut()
                .set_world_from_camera(&world_from_camera)
                .map_err(|e| OperateError::Teleop(e.to_string()))?;
        }
        let goal = env.measured_world_from_gripper()?;
        let gripper_width_m = env.gripper_target_width_m();
        if let OperatorInput::Master(teleop) = &mut input {
            teleop.mapping_mut().set_gripper_width_m(gripper_width_m);
        }
        Ok(Self {
            env,
            input,
            config: config.clone(),
            world_from_camera,
            origin: None,
            first_tick: None,
            substeps_total: 0,
            control_steps_total: 0,
            step_start: None,
            goal,
            gripper_width_m,
            last_teleop: None,
            last_sequence: 0,
            last_control_end: None,
            realtime: RealTime {
                realtime_factor: 1.0,
                keeping_up: true,
                ..RealTime::default()
            },
            window_start: None,
            window_bad: false,
            window_late_substeps: 0,
            samples_applied: 0,
            samples_superseded: 0,
            newest_latency: LatencyHistogram::new(),
            oldest_latency: LatencyHistogram::new(),
            sent_latency: LatencyHistogram::new(),
            position_errors: Vec::new(),
            rotation_errors: Vec::new(),
            rates_hz: Vec::new(),
            last_rate_reading: None,
            #[cfg(any(feature = "ros1", feature = "ros2"))]
            sim_node: None,
            episodes: 0,
        })
    }

    /// Publishes the simulation over ROS 1 from now on (ds4d as the SimulatorNode): a frame at
    /// every physics substep the node's rate makes due, built on this thread, published on the
    /// node's.
    #[cfg(any(feature = "ros1", feature = "ros2"))]
    pub fn attach_sim_node(&mut self, node: crate::simnode::SimulatorNode) {
        self.sim_node = Some(crate::simnode::FramePublisher::new(node));
    }

    /// Detaches the SimulatorNode (to attach it to the session that replaces this one).
    #[cfg(any(feature = "ros1", feature = "ros2"))]
    pub fn take_sim_node(&mut self) -> Option<crate::simnode::SimulatorNode> {
        self.sim_node
            .take()
            .map(crate::simnode::FramePublisher::into_node)
    }

    #[cfg(any(feature = "ros1", feature = "ros2"))]
    pub fn sim_node(&self) -> Option<&crate::simnode::SimulatorNode> {
        self.sim_node
            .as_ref()
            .map(crate::simnode::FramePublisher::node)
    }

    /// Starts the SimulatorNode that `options` ask for, on `ros`'s master or DDS domain, and
    /// attaches it ([`Session::attach_sim_node`]).
    pub fn publish(
        &mut self,
        options: &crate::simnode::PublishOptions,
        ros: &crate::teleop::config::RosConfig,
    ) -> Result<(), OperateError> {
        #[cfg(any(feature = "ros1", feature = "ros2"))]
        {
            let publisher = crate::simnode::FramePublisher::open(options, ros)
                .map_err(|e| OperateError::SimNode(e.to_string()))?;
            self.sim_node = Some(publisher);
            Ok(())
        }
        #[cfg(not(any(feature = "ros1", feature = "ros2")))]
        {
            let _ = (options, ros);
            Err(OperateError::SimNode(
                "publishing needs the ros1 or ros2 feature".into(),
            ))
        }
    }

    /// What the SimulatorNode has done (None: not publishing).
    pub fn sim_node_status(&self) -> Option<crate::simnode::SimNodeStatus> {
        #[cfg(any(feature = "ros1", feature = "ros2"))]
        return self.sim_node().map(|node| node.status());
        #[cfg(not(any(feature = "ros1", feature = "ros2")))]
        None
    }

    pub fn env(&self) -> &Env {
        &self.env
    }

    pub fn input(&self) -> &OperatorInput {
        &self.input
    }

    /// The master, when the input is one.
    pub fn teleop(&self) -> Option<&Teleop> {
        match &self.input {
            OperatorInput::Master(t) => Some(t),
            OperatorInput::Delta(_) => None,
        }
    }

    pub fn teleop_mut(&mut self) -> Option<&mut Teleop> {
        match &mut self.input {
            OperatorInput::Master(t) => Some(t),
            OperatorInput::Delta(_) => None,
        }
    }

    /// The env and the input back.
    pub fn into_parts(self) -> (Env, OperatorInput) {
        (self.env, self.input)
    }

    pub fn config(&self) -> &OperateConfig {
        &self.config
    }

    /// The monitor camera `W_X_C` in use.
    pub fn world_from_camera(&self) -> Se3 {
        self.world_from_camera
    }

    /// The goal the controller tracks now, and the finger opening target (m).
    pub fn goal(&self) -> (Se3, f64) {
        (self.goal, self.gripper_width_m)
    }

    /// The mapping's last output (state, reason, sample used).
    pub fn last_teleop_output(&self) -> Option<&TeleopOutput> {
        self.last_teleop.as_ref()
    }

    pub fn realtime(&self) -> RealTime {
        self.realtime
    }

    /// When the next physics substep is due (now, before the first tick).
    pub fn next_substep_due(&self) -> Instant {
        match self.origin {
            Some(origin) => origin + SUBSTEP * self.substeps_total as u32,
            None => Instant::now(),
        }
    }

    /// Wall pacing: sleeps until the next substep is due (the last 0.3 ms by yielding, for a
    /// punctual wake-up).
    pub fn sleep_until_due(&self) {
        let due = self.next_substep_due();
        let spin = Duration::from_micros(300);
        let now = Instant::now();
        if due > now + spin {
            std::thread::sleep(due - now - spin);
        }
        while Instant::now() < due {
            std::thread::yield_now();
        }
    }

    /// Starts a new episode (e.g. after a reset request or a finished demonstration): the
    /// robot at its start posture for `seed`, the mapping re-aligning from there.
    pub fn reset_episode(&mut self, seed: u64) -> Result<(), OperateError> {
        self.env.reset(seed)?;
        self.episodes += 1;
        self.step_start = None;
        self.goal = self.env.measured_world_from_gripper()?;
        self.gripper_width_m = self.env.gripper_target_width_m();
        if let OperatorInput::Master(teleop) = &mut self.input {
            teleop.mapping_mut().reset();
            teleop
                .mapping_mut()
                .set_gripper_width_m(self.gripper_width_m);
        }
        Ok(())
    }

    /// Runs every physics substep due by `now` (at most `max_catch_up_substeps`; more overdue
    /// are given up and counted), closing a control step every 25 substeps. The first call
    /// starts the clock and runs the first substep.
    pub fn tick(&mut self, now: Instant) -> Result<Tick, OperateError> {
        let origin = *self.origin.get_or_insert(now);
        let first = *self.first_tick.get_or_insert(now);
        let elapsed = now.saturating_duration_since(origin);
        let due_total = (elapsed.as_nanos() / SUBSTEP.as_nanos()) as u64 + 1;
        let mut overdue = due_total.saturating_sub(self.substeps_total);
        let mut tick = Tick::default();
        let max = self.config.max_catch_up_substeps.max(1) as u64;
        if overdue > max {
            let dropped = overdue - max;
            self.origin = Some(origin + SUBSTEP * dropped as u32);
            self.realtime.dropped_substeps += dropped;
            tick.dropped_substeps = dropped;
            self.window_bad = true;
            tracing::warn!(
                dropped,
                "the simulation cannot keep up with the clock: substeps given up"
            );
            overdue = max;
        }
        for _ in 0..overdue {
            let due = self.next_substep_due();
            if let Some(report) = self.substep(due)? {
                tick.reports.push(report);
            }
            tick.substeps += 1;
        }
        // real-time bookkeeping
        let origin = self.origin.unwrap_or(origin);
        let sim = SUBSTEP.as_secs_f64() * self.substeps_total as f64;
        let clock = now.saturating_duration_since(first).as_secs_f64();
        let due_now =
            (now.saturating_duration_since(origin).as_nanos() / SUBSTEP.as_nanos()) as u64 + 1;
        self.realtime.sim_time_secs = sim;
        self.realtime.clock_time_secs = clock;
        self.realtime.lag_secs = (clock - sim).max(0.0);
        self.realtime.behind_substeps = due_now.saturating_sub(self.substeps_total);
        let (window_at, window_substeps) = *self.window_start.get_or_insert((now, 0));
        let window = now.saturating_duration_since(window_at).as_secs_f64();
        if window >= 1.0 {
            let ran = self.substeps_total - window_substeps;
            self.realtime.realtime_factor = ran as f64 * SUBSTEP.as_secs_f64() / window;
            self.realtime.keeping_up =
                !self.window_bad && self.window_late_substeps * MAX_LATE_FRACTION_INVERSE <= ran;
            self.window_bad = false;
            self.window_late_substeps = 0;
            self.window_start = Some((now, self.substeps_total));
        }
        if let OperatorInput::Master(teleop) = &self.input
            && self
                .last_rate_reading
                .is_none_or(|t| now.saturating_duration_since(t) >= Duration::from_millis(250))
        {
            self.last_rate_reading = Some(now);
            let rate = teleop.status(now).message_rate_hz;
            if rate > 0.0 && self.rates_hz.len() < MAX_TRACKING_SAMPLES {
                self.rates_hz.push(rate);
            }
        }
        Ok(tick)
    }

    /// Wall pacing: ticks at every substep's due time until `duration` has passed (or `until`
    /// returns true for a report), calling `on_report` for each closed control step.
    pub fn run_for(
        &mut self,
        duration: Duration,
        mut on_report: impl FnMut(&Session, &ControlStepReport) -> bool,
    ) -> Result<(), OperateError> {
        let end = Instant::now() + duration;
        loop {
            self.sleep_until_due();
            let now = Instant::now();
            if now >= end {
                return Ok(());
            }
            let tick = self.tick(now)?;
            for report in &tick.reports {
                if on_report(self, report) {
                    return Ok(());
                }
            }
        }
    }

    fn substep(&mut self, due: Instant) -> Result<Option<ControlStepReport>, OperateError> {
        // the mapping runs at every substep (its clutch, presence and stale-sample timing),
        // whichever substeps its target becomes the goal at
        let master_out = match &mut self.input {
            OperatorInput::Master(teleop) => {
                let robot = self
                    .env
                    .measured_world_from_gripper()
                    .unwrap_or_else(|_| self.env.world_from_gripper());
                Some(teleop.update(due, &robot))
            }
            OperatorInput::Delta(_) => None,
        };
        if self.step_start.is_none() {
            self.begin_step(due, master_out.as_ref())?;
        }
        if let Some(out) = master_out {
            if self.config.master_goal == MasterGoal::EverySubstep
                && self
                    .env
                    .set_goal_now(&out.world_from_gripper_goal, out.gripper_width_m)
                    .is_ok()
            {
                self.goal = out.world_from_gripper_goal;
                self.gripper_width_m = self.env.gripper_target_width_m();
            }
            let applied_at = match self.config.pacing {
                Pacing::Wall => Instant::now(),
                Pacing::Virtual => due,
            };
            if self.config.pacing == Pacing::Wall {
                let late = applied_at.saturating_duration_since(due);
                let late_secs = late.as_secs_f64();
                if late > SUBSTEP {
                    self.realtime.late_substeps += 1;
                    self.window_late_substeps += 1;
                }
                if late_secs > self.realtime.max_lateness_secs {
                    self.realtime.max_lateness_secs = late_secs;
                }
            }
            if out.sample_sequence != self.last_sequence {
                let new_samples = out.sample_sequence.saturating_sub(self.last_sequence);
                self.last_sequence = out.sample_sequence;
                self.samples_applied += 1;
                self.samples_superseded += new_samples.saturating_sub(1);
                if let Some(received) = out.sample_received_at {
                    self.newest_latency
                        .record(applied_at.saturating_duration_since(received));
                }
                // a sender that stamps with the Unix clock (ROS headers, the web page): its
                // send -> this substep, meaningful where both clocks are one (loopback, or
                // synchronised); an implausible difference is a clock offset, left out
                if let Some(stamp) = out.sample_stamp_secs.filter(|s| *s > UNIX_STAMP_AFTER_SECS) {
                    let since_sent = crate::teleop::input::wall_clock_secs() - stamp;
                    if (0.0..10.0).contains(&since_sent) {
                        self.sent_latency
                            .record(Duration::from_secs_f64(since_sent));
                    }
                }
                if let Some(age) = out.oldest_unapplied_age_secs {
                    let extra = applied_at.saturating_duration_since(due).as_secs_f64();
                    self.oldest_latency
                        .record(Duration::from_secs_f64((age + extra).max(0.0)));
                }
            }
            self.last_teleop = Some(out);
        } else if self.config.pacing == Pacing::Wall {
            let late = Instant::now().saturating_duration_since(due);
            if late > SUBSTEP {
                self.realtime.late_substeps += 1;
                self.window_late_substeps += 1;
            }
            self.realtime.max_lateness_secs =
                self.realtime.max_lateness_secs.max(late.as_secs_f64());
        }
        let ran = self.env.physics_substep();
        self.substeps_total += 1;
        if let OperatorInput::Master(teleop) = &mut self.input
            && teleop.force_feedback_enabled()
        {
            teleop.feed_force(due, &self.env.gripper_feedback_force_world());
        }
        #[cfg(any(feature = "ros1", feature = "ros2"))]
        if let Some(publisher) = &mut self.sim_node {
            publisher.offer_if_due(due, &mut self.env, self.episodes);
        }
        if !ran || self.env.substeps_in_control_step() >= SUBSTEPS_PER_CONTROL_STEP {
            return self.end_step(due).map(Some);
        }
        Ok(None)
    }

    fn begin_step(
        &mut self,
        _due: Instant,
        master_out: Option<&TeleopOutput>,
    ) -> Result<(), OperateError> {
        let state = self.env.state();
        let obs = self.env.observations().to_map();
        match &mut self.input {
            OperatorInput::Master(_) if self.config.master_goal == MasterGoal::PerControlStep => {
                // the step's delta toward the newest target (the previous goal when there is
                // none, or it is not finite), executed and recorded as robosuite's action
                let (goal, gripper) = match master_out {
                    Some(out)
                        if out.gripper_width_m.is_finite()
                            && out.world_from_gripper_goal.is_finite() =>
                    {
                        (
                            out.world_from_gripper_goal,
                            self.env.gripper_action_for_width(out.gripper_width_m),
                        )
                    }
                    _ => (self.goal, self.env.last_action_abs()[6]),
                };
                let mut a = self.env.delta_action_toward(&goal, 0.0);
                a[6] = gripper;
                self.begin_delta_step(a, state, obs, false)?;
            }
            OperatorInput::Master(_) => {
                // the last gripper command (set with the goal at the previous substep)
                let gripper = self.env.last_action_abs()[6];
                self.env.begin_control_step(&Action::Absolute {
                    world_from_gripper_goal: self.goal,
                    gripper,
                })?;
                self.step_start = Some(StepStart {
                    state,
                    obs,
                    reset_requested: false,
                    delta: None,
                });
            }
            OperatorInput::Delta(device) => {
                let DeltaAction {
                    arm,
                    gripper,
                    reset,
                } = device.take_action();
                let a = [arm[0], arm[1], arm[2], arm[3], arm[4], arm[5], gripper];
                self.begin_delta_step(a, state, obs, reset)?;
            }
        }
        Ok(())
    }

    /// Begins a control step with one robosuite delta action (a delta device's, or a master's
    /// target taken once a control step), each value clamped to [-1, 1] and a value that is not
    /// finite holding its axis (0); the goal is the one the action set, held for the step.
    fn begin_delta_step(
        &mut self,
        mut a: [f64; 7],
        state: Vec<f64>,
        obs: Observation,
        reset_requested: bool,
    ) -> Result<(), OperateError> {
        for x in &mut a {
            *x = if x.is_finite() {
                x.clamp(-1.0, 1.0)
            } else {
                0.0
            };
        }
        self.env.begin_control_step(&Action::Delta(a))?;
        self.goal = crate::env::pose_from_absolute_action(&self.env.last_action_abs());
        self.gripper_width_m = self.env.gripper_target_width_m();
        self.step_start = Some(StepStart {
            state,
            obs,
            reset_requested,
            delta: Some(a),
        });
        Ok(())
    }

    fn end_step(&mut self, due: Instant) -> Result<ControlStepReport, OperateError> {
        let start = self
            .step_start
            .take()
            .ok_or_else(|| OperateError::Teleop("a control step ended that never began".into()))?;
        let substeps = self.env.substeps_in_control_step();
        let step_index = self.env.steps();
        let action_abs = self.env.last_action_abs();
        let action_delta = match start.delta {
            Some(a) => a,
            // the observation is still the one from the step's start
            None => self.env.delta_action_toward(&self.goal, action_abs[6]),
        };
        let info = self.env.end_control_step()?;
        self.control_steps_total += 1;
        let after = self.env.world_from_gripper();
        let clock_now = match self.config.pacing {
            Pacing::Wall => Instant::now(),
            Pacing::Virtual => due + SUBSTEP,
        };
        let wall_period_secs = self
            .last_control_end
            .map(|t| clock_now.saturating_duration_since(t).as_secs_f64());
        self.last_control_end = Some(clock_now);
        if info.diverged {
            // the episode restarted at its start posture: hold there and re-align
            self.goal = self.env.measured_world_from_gripper()?;
            if let OperatorInput::Master(teleop) = &mut self.input {
                teleop.mapping_mut().reset();
            }
        } else if self
            .last_teleop
            .is_some_and(|o| o.state == TeleopState::Following)
            && self.position_errors.len() < MAX_TRACKING_SAMPLES
        {
            self.position_errors
                .push((after.translation - self.goal.translation).norm());
            self.rotation_errors.push(
                matrix_to_axis_angle(&(self.goal.rotation.transpose() * after.rotation)).norm(),
            );
        }
        let mut realtime = self.realtime;
        realtime.sim_time_secs = SUBSTEP.as_secs_f64() * self.substeps_total as f64;
        Ok(ControlStepReport {
            step_index,
            sim_time_secs: realtime.sim_time_secs,
            state_before: start.state,
            obs_before: start.obs,
            obs_after: self.env.observations().to_map(),
            action_delta,
            action_abs,
            world_from_gripper_goal: self.goal,
            world_from_gripper_after: after,
            info,
            substeps,
            wall_period_secs,
            teleop: match &self.input {
                OperatorInput::Master(_) => self.last_teleop,
                OperatorInput::Delta(_) => None,
            },
            reset_requested: start.reset_requested,
            realtime,
        })
    }

    /// What the session measured so far.
    pub fn summary(&self) -> SessionSummary {
        let now = Instant::now();
        let (input, link, counters) = match &self.input {
            OperatorInput::Master(t) => {
                let status = t.status(now);
                let counters = status.counters;
                (t.device().name().to_string(), Some(status), counters)
            }
            OperatorInput::Delta(d) => (d.name().to_string(), None, InputCounters::default()),
        };
        let state = self.last_teleop.map(|o| o.state);
        SessionSummary {
            input,
            control_steps: self.control_steps_total,
            substeps: self.substeps_total,
            message_rate_hz: stats::percentiles(&self.rates_hz).median,
            newest_sample_latency_ms: self.newest_latency.percentiles_ms(),
            oldest_sample_latency_ms: self.oldest_latency.percentiles_ms(),
            sent_sample_latency_ms: self.sent_latency.percentiles_ms(),
            samples: SampleCounts {
                received: counters.poses_accepted,
                applied: self.samples_applied,
                superseded: self.samples_superseded,
                rejected: counters.rejected_total(),
                lost_in_queue: counters.lost_in_queue,
                input: counters,
            },
            tracking: Tracking {
                following_steps: self.position_errors.len() as u64,
                position_error_m: stats::percentiles(&self.position_errors),
                rotation_error_rad: stats::percentiles(&self.rotation_errors),
            },
            realtime: self.realtime,
            state,
            reason: self.last_teleop.map_or(String::new(), |o| o.reason()),
            link,
            force_feedback: match &self.input {
                OperatorInput::Master(t) if t.force_feedback_enabled() => Some(t.haptic_status()),
                _ => None,
            },
        }
    }
}

#[cfg(test)]
mod tests;
