//! ds4d as the seed paper's ROS SimulatorNode (ROS 1 with feature `ros1`, ROS 2 with `ros2`):
//! the running simulation's state published for other nodes (RViz, planners, an InterfaceNode
//! of any language).
//!
//! The sim thread hands a [`SimFrame`] to the node at most `rate_hz` times a second
//! ([`SimulatorNode::due`] then [`SimulatorNode::offer`]: a copy into a `watch` slot, the newest
//! wins, nothing blocks); the node's own thread (`simnode-ros1` or `simnode-ros2`, a
//! current-thread tokio runtime) publishes it:
//!
//! | topic | type | |
//! |---|---|---|
//! | `<ns>/joint_states` | `sensor_msgs/JointState` | the Panda's 9 joints (7 arm, 2 fingers): position, velocity |
//! | `<ns>/gripper_pose` | `geometry_msgs/PoseStamped` | the controlled gripper point (robosuite's grip site), frame `world` |
//! | `/tf` | `tf2_msgs/TFMessage` | every robot link and task body, parent `world` |
//! | `<ns>/robot_description` | `std_msgs/String`, latched | the URDF |
//! | `<ns>/task_state` | `std_msgs/String`, latched | JSON: task, episode, step, success |
//!
//! ROS 1: connecting waits for the ROS master (retrying every `retry_secs`); a master that goes
//! away makes the node reconnect. ROS 2: a DDS participant on `domain_id` (loopback only unless
//! `loopback_only = false`), the same names and types. Nothing received over ROS reaches this
//! module.

#[cfg(feature = "ros1")]
mod ros1;
#[cfg(feature = "ros2")]
mod ros2;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::watch;

use crate::spatial::Se3;

/// Which ROS the node speaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SimNodeBackend {
    Ros1,
    Ros2,
}

/// Where and how often the node publishes.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimNodeConfig {
    pub backend: SimNodeBackend,
    /// ROS 1: the master.
    pub master_uri: String,
    /// ROS 2: the DDS domain, and whether discovery and data stay on 127.0.0.1.
    pub domain_id: u16,
    pub loopback_only: bool,
    pub node_name: String,
    /// Topic namespace (`/ds4d`: `/ds4d/joint_states`, ...); `/tf` is always global.
    pub namespace: String,
    /// Frames published per second at most (the physics runs at 500 Hz).
    pub rate_hz: f64,
    /// Seconds between attempts to reach the ROS master.
    pub retry_secs: f64,
}

impl Default for SimNodeConfig {
    fn default() -> Self {
        Self {
            backend: SimNodeBackend::Ros1,
            master_uri: "http://localhost:11311".into(),
            domain_id: 0,
            loopback_only: true,
            node_name: "/ds4d_simulator".into(),
            namespace: "/ds4d".into(),
            rate_hz: 100.0,
            retry_secs: 0.5,
        }
    }
}

/// Why the node could not start.
#[derive(Debug, thiserror::Error)]
pub enum SimNodeError {
    #[error("invalid simulator node setting: {0}")]
    Invalid(String),
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
    #[error("{0} is not built in (enable the cargo feature of the same name)")]
    NotBuilt(&'static str),
    #[error("ros2: {0}")]
    Ros2(String),
}

/// One moment of the simulation, as published.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SimFrame {
    /// Wall-clock seconds since the Unix epoch (the ROS stamp).
    pub stamp_secs: f64,
    pub joint_names: Vec<String>,
    pub joint_positions: Vec<f64>,
    pub joint_velocities: Vec<f64>,
    pub world_from_gripper: Se3,
    /// (child frame, `world_from_child`) for `/tf`.
    pub transforms: Vec<(String, Se3)>,
    pub task: String,
    pub episode: u64,
    pub step: u64,
    pub success: bool,
}

/// What the node has done, for the UI and tests.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct SimNodeStatus {
    pub connected: bool,
    pub frames_published: u64,
    pub detail: String,
}

/// The running node (see the module docs). Dropping it stops its thread.
pub struct SimulatorNode {
    frames: watch::Sender<Option<Arc<SimFrame>>>,
    stop: watch::Sender<bool>,
    period: Duration,
    next_due: Mutex<Option<Instant>>,
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl std::fmt::Debug for SimulatorNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimulatorNode")
            .field("period", &self.period)
            .finish()
    }
}

#[derive(Default)]
pub(crate) struct Shared {
    connected: AtomicBool,
    published: AtomicU64,
    detail: Mutex<String>,
}

impl Shared {
    pub(crate) fn set_detail(&self, detail: String) {
        *self.detail.lock().unwrap_or_else(|e| e.into_inner()) = detail;
    }
}

impl SimulatorNode {
    /// Starts the node's thread; `robot_description` is the URDF it latches.
    pub fn open(config: &SimNodeConfig, robot_description: String) -> Result<Self, SimNodeError> {
        if !(config.rate_hz.is_finite() && config.rate_hz > 0.0 && config.rate_hz <= 1000.0) {
            return Err(SimNodeError::Invalid("rate_hz must be in (0, 1000]".into()));
        }
        if !(config.retry_secs.is_finite() && config.retry_secs > 0.0) {
            return Err(SimNodeError::Invalid("retry_secs must be > 0".into()));
        }
        if !config.namespace.starts_with('/') || config.namespace.ends_with('/') {
            return Err(SimNodeError::Invalid(format!(
                "namespace '{}' must start with '/' and not end with one",
                config.namespace
            )));
        }
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?;
        let (frames, frames_rx) = watch::channel(None);
        let (stop, stop_rx) = watch::channel(false);
        let shared = Arc::new(Shared::default());
        let thread = match config.backend {
            #[cfg(feature = "ros1")]
            SimNodeBackend::Ros1 => std::thread::Builder::new()
                .name("simnode-ros1".into())
                .spawn({
                    let (config, shared) = (config.clone(), shared.clone());
                    move || {
                        runtime.block_on(ros1::run(
                            config,
                            robot_description,
                            frames_rx,
                            stop_rx,
                            shared,
                        ))
                    }
                })?,
            #[cfg(not(feature = "ros1"))]
            SimNodeBackend::Ros1 => return Err(SimNodeError::NotBuilt("ros1")),
            #[cfg(feature = "ros2")]
            SimNodeBackend::Ros2 => {
                // the participant is made here, so a bad setting fails the call
                let node = ros2::Ros2Node::open(config, &robot_description)?;
                std::thread::Builder::new()
                    .name("simnode-ros2".into())
                    .spawn({
                        let shared = shared.clone();
                        move || runtime.block_on(node.run(frames_rx, stop_rx, shared))
                    })?
            }
            #[cfg(not(feature = "ros2"))]
            SimNodeBackend::Ros2 => return Err(SimNodeError::NotBuilt("ros2")),
        };
        Ok(Self {
            frames,
            stop,
            period: Duration::from_secs_f64(1.0 / config.rate_hz),
            next_due: Mutex::new(None),
            shared,
            thread: Some(thread),
        })
    }

    /// Whether a frame is due at `now` (the sim thread builds one only then).
    pub fn due(&self, now: Instant) -> bool {
        let mut next = self.next_due.lock().unwrap_or_else(|e| e.into_inner());
        match *next {
            Some(t) if now < t => false,
            _ => {
                // late frames do not pile up: the next is a period from now
                *next = Some(next.map_or(now, |t| t.max(now - self.period)) + self.period);
                true
            }
        }
    }

    /// Hands the newest frame to the node (never blocks; an unpublished older one is replaced).
    pub fn offer(&self, frame: SimFrame) {
        self.frames.send_replace(Some(Arc::new(frame)));
    }

    pub fn status(&self) -> SimNodeStatus {
        SimNodeStatus {
            connected: self.shared.connected.load(Ordering::Relaxed),
            frames_published: self.shared.published.load(Ordering::Relaxed),
            detail: self
                .shared
                .detail
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .clone(),
        }
    }
}

impl Drop for SimulatorNode {
    fn drop(&mut self) {
        let _ = self.stop.send(true);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The task state as published (`<ns>/task_state`).
pub(crate) fn task_state_json(frame: &SimFrame) -> String {
    serde_json::json!({
        "task": frame.task,
        "episode": frame.episode,
        "step": frame.step,
        "success": frame.success,
    })
    .to_string()
}

/// Builds [`SimFrame`]s from an `Env`: the robot's joints and every URDF link, the task bodies.
#[derive(Clone, Debug)]
pub struct FrameBuilder {
    model: crate::model::Model,
}

impl Default for FrameBuilder {
    fn default() -> Self {
        Self {
            model: crate::model::Model::panda_full9(),
        }
    }
}

impl FrameBuilder {
    /// The frame now; `episode` counts the session's episodes from 0.
    pub fn frame(&self, env: &mut crate::env::Env, episode: u64) -> SimFrame {
        use crate::tasks::TaskScene;
        // the gripper point now (the observation's is the control step's start)
        let world_from_gripper = env
            .measured_world_from_gripper()
            .unwrap_or_else(|_| env.world_from_gripper());
        let world = env.world();
        let mut transforms = Vec::with_capacity(self.model.frames.len() + env.spec().bodies.len());
        for frame in &self.model.frames {
            if let Ok(world_from_body) = world.robot_body_pose(frame.body) {
                transforms.push((frame.name.clone(), world_from_body * frame.body_from_frame));
            }
        }
        let scene = env.scene();
        for (i, body) in env.spec().bodies.iter().enumerate() {
            transforms.push((
                body.name.clone(),
                scene.world_from_body(crate::tasks::BodyId(i)),
            ));
        }
        SimFrame {
            stamp_secs: crate::teleop::input::wall_clock_secs(),
            joint_names: self.model.joints.iter().map(|j| j.name.clone()).collect(),
            joint_positions: world.robot_q().to_vec(),
            joint_velocities: world.robot_qd().to_vec(),
            world_from_gripper,
            transforms,
            task: env.spec().name.clone(),
            episode,
            step: env.steps() as u64,
            success: env.is_success(),
        }
    }
}
