//! ds4d as the seed paper's ROS SimulatorNode (ROS 1, feature `ros1`): the running simulation's
//! state published for other nodes (RViz, planners, an InterfaceNode of any language).
//!
//! The sim thread hands a [`SimFrame`] to the node at most `rate_hz` times a second
//! ([`SimulatorNode::due`] then [`SimulatorNode::offer`]: a copy into a `watch` slot, the newest
//! wins, nothing blocks); the node's own thread (`simnode-ros1`, a current-thread tokio runtime)
//! publishes it:
//!
//! | topic | type | |
//! |---|---|---|
//! | `<ns>/joint_states` | `sensor_msgs/JointState` | the Panda's 9 joints (7 arm, 2 fingers): position, velocity |
//! | `<ns>/gripper_pose` | `geometry_msgs/PoseStamped` | the controlled gripper point (robosuite's grip site), frame `world` |
//! | `/tf` | `tf2_msgs/TFMessage` | every robot link and task body, parent `world` |
//! | `<ns>/robot_description` | `std_msgs/String`, latched | the URDF |
//! | `<ns>/task_state` | `std_msgs/String`, latched | JSON: task, episode, step, success |
//!
//! Connecting waits for the ROS master (retrying every `retry_secs`); a master that goes away
//! makes the node reconnect. Nothing received over ROS reaches this module.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::watch;

use crate::spatial::{Se3, matrix_to_quaternion_wxyz};
use crate::teleop::ros1::msgs::{geometry_msgs, sensor_msgs, std_msgs, tf2_msgs};

/// Where and how often the node publishes.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimNodeConfig {
    pub master_uri: String,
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
            master_uri: "http://localhost:11311".into(),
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
struct Shared {
    connected: AtomicBool,
    published: AtomicU64,
    detail: Mutex<String>,
}

impl Shared {
    fn set_detail(&self, detail: String) {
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
        let thread = std::thread::Builder::new()
            .name("simnode-ros1".into())
            .spawn({
                let (config, shared) = (config.clone(), shared.clone());
                move || runtime.block_on(run(config, robot_description, frames_rx, stop_rx, shared))
            })?;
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

struct Publishers {
    joint_states: roslibrust::ros1::Publisher<sensor_msgs::JointState>,
    gripper_pose: roslibrust::ros1::Publisher<geometry_msgs::PoseStamped>,
    tf: roslibrust::ros1::Publisher<tf2_msgs::TFMessage>,
    task_state: roslibrust::ros1::Publisher<std_msgs::String>,
    _robot_description: roslibrust::ros1::Publisher<std_msgs::String>,
    last_task_state: String,
}

async fn connect(
    config: &SimNodeConfig,
    robot_description: &str,
) -> Result<(roslibrust::ros1::NodeHandle, Publishers), String> {
    let node = tokio::time::timeout(
        Duration::from_secs(2),
        roslibrust::ros1::NodeHandle::new(&config.master_uri, &config.node_name),
    )
    .await
    .map_err(|_| "the master did not answer".to_string())?
    .map_err(|e| e.to_string())?;
    let ns = &config.namespace;
    let e = |e: roslibrust::ros1::NodeError| e.to_string();
    let robot_description_pub = node
        .advertise::<std_msgs::String>(&format!("{ns}/robot_description"), 1, true)
        .await
        .map_err(e)?;
    robot_description_pub
        .publish(&std_msgs::String {
            data: robot_description.to_string(),
        })
        .await
        .map_err(|e| e.to_string())?;
    let publishers = Publishers {
        joint_states: node
            .advertise(&format!("{ns}/joint_states"), 10, false)
            .await
            .map_err(e)?,
        gripper_pose: node
            .advertise(&format!("{ns}/gripper_pose"), 10, false)
            .await
            .map_err(e)?,
        tf: node.advertise("/tf", 10, false).await.map_err(e)?,
        task_state: node
            .advertise(&format!("{ns}/task_state"), 1, true)
            .await
            .map_err(e)?,
        _robot_description: robot_description_pub,
        last_task_state: String::new(),
    };
    Ok((node, publishers))
}

fn stamp(secs: f64) -> roslibrust::codegen::integral_types::Time {
    let secs = secs.max(0.0);
    roslibrust::codegen::integral_types::Time {
        secs: secs.floor() as i32,
        nsecs: ((secs - secs.floor()) * 1e9) as i32,
    }
}

fn header(secs: f64, frame_id: &str) -> std_msgs::Header {
    std_msgs::Header {
        seq: 0,
        stamp: stamp(secs),
        frame_id: frame_id.to_string(),
    }
}

fn ros_quaternion(pose: &Se3) -> geometry_msgs::Quaternion {
    let q = matrix_to_quaternion_wxyz(&pose.rotation);
    geometry_msgs::Quaternion {
        x: q[1],
        y: q[2],
        z: q[3],
        w: q[0],
    }
}

impl Publishers {
    async fn publish(&mut self, frame: &SimFrame) -> Result<(), String> {
        let t = frame.stamp_secs;
        self.joint_states
            .publish(&sensor_msgs::JointState {
                header: header(t, ""),
                name: frame.joint_names.clone(),
                position: frame.joint_positions.clone(),
                velocity: frame.joint_velocities.clone(),
                effort: Vec::new(),
            })
            .await
            .map_err(|e| e.to_string())?;
        let g = &frame.world_from_gripper;
        self.gripper_pose
            .publish(&geometry_msgs::PoseStamped {
                header: header(t, "world"),
                pose: geometry_msgs::Pose {
                    position: geometry_msgs::Point {
                        x: g.translation.x,
                        y: g.translation.y,
                        z: g.translation.z,
                    },
                    orientation: ros_quaternion(g),
                },
            })
            .await
            .map_err(|e| e.to_string())?;
        let transforms = frame
            .transforms
            .iter()
            .map(|(child, pose)| geometry_msgs::TransformStamped {
                header: header(t, "world"),
                child_frame_id: child.clone(),
                transform: geometry_msgs::Transform {
                    translation: geometry_msgs::Vector3 {
                        x: pose.translation.x,
                        y: pose.translation.y,
                        z: pose.translation.z,
                    },
                    rotation: ros_quaternion(pose),
                },
            })
            .collect();
        self.tf
            .publish(&tf2_msgs::TFMessage { transforms })
            .await
            .map_err(|e| e.to_string())?;
        let task_state = serde_json::json!({
            "task": frame.task,
            "episode": frame.episode,
            "step": frame.step,
            "success": frame.success,
        })
        .to_string();
        // latched and published on change, as a state topic
        if task_state != self.last_task_state {
            self.task_state
                .publish(&std_msgs::String {
                    data: task_state.clone(),
                })
                .await
                .map_err(|e| e.to_string())?;
            self.last_task_state = task_state;
        }
        Ok(())
    }
}

async fn run(
    config: SimNodeConfig,
    robot_description: String,
    mut frames: watch::Receiver<Option<Arc<SimFrame>>>,
    mut stop: watch::Receiver<bool>,
    shared: Arc<Shared>,
) {
    let retry = Duration::from_secs_f64(config.retry_secs);
    while !*stop.borrow() {
        shared.connected.store(false, Ordering::Relaxed);
        shared.set_detail(format!(
            "connecting to the ROS master at {}",
            config.master_uri
        ));
        let attempt = tokio::select! {
            _ = stop.changed() => return,
            attempt = connect(&config, &robot_description) => attempt,
        };
        let (node, mut publishers) = match attempt {
            Ok(connected) => connected,
            Err(why) => {
                shared.set_detail(format!(
                    "ROS master at {}: {why}; retrying",
                    config.master_uri
                ));
                tokio::select! {
                    _ = stop.changed() => return,
                    _ = tokio::time::sleep(retry) => continue,
                }
            }
        };
        shared.connected.store(true, Ordering::Relaxed);
        shared.set_detail(format!("publishing under {}", config.namespace));
        loop {
            tokio::select! {
                _ = stop.changed() => return,
                changed = frames.changed() => {
                    if changed.is_err() {
                        return;
                    }
                    let frame = frames.borrow_and_update().clone();
                    if let Some(frame) = frame {
                        if let Err(why) = publishers.publish(&frame).await {
                            shared.set_detail(format!("publishing failed: {why}; reconnecting"));
                            break;
                        }
                        shared.published.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            if !node.is_ok() {
                shared.set_detail("lost the ROS node; reconnecting".into());
                break;
            }
        }
        drop(publishers);
        drop(node);
        tokio::select! {
            _ = stop.changed() => return,
            _ = tokio::time::sleep(retry) => {}
        }
    }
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
