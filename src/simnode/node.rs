//! The node itself (features `ros1` / `ros2`): its settings, the frames, the threads.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::watch;

use super::{PublishOptions, SimNodeBackend, SimNodeStatus};
use crate::spatial::Se3;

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
    /// Task cameras published as images (`agentview`, `robot0_eye_in_hand`, ...).
    pub cameras: Vec<String>,
    /// Images per second of each camera at most; 0 publishes none.
    pub camera_rate_hz: f64,
    /// Image size in pixels.
    pub camera_width: u32,
    pub camera_height: u32,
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
            cameras: vec!["agentview".into(), "robot0_eye_in_hand".into()],
            camera_rate_hz: 10.0,
            camera_width: 256,
            camera_height: 256,
        }
    }
}

impl SimNodeConfig {
    /// The node for `options` on the ROS master / DDS domain of `ros`.
    pub fn for_ros(options: &PublishOptions, ros: &crate::teleop::config::RosConfig) -> Self {
        Self {
            backend: options.backend,
            master_uri: ros.master_uri.clone(),
            domain_id: ros.domain_id,
            loopback_only: ros.loopback_only,
            rate_hz: options.rate_hz,
            camera_rate_hz: options.camera_rate_hz,
            camera_width: options.camera_width,
            camera_height: options.camera_height,
            ..Self::default()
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

/// The scene a frame's images are drawn from: the task and this episode's layout (shared by
/// every frame of an episode).
#[derive(Debug)]
pub struct FrameScene {
    pub spec: crate::tasks::TaskSpec,
    pub layout: crate::tasks::Layout,
    pub seed: u64,
}

/// One moment of the simulation, as published.
#[derive(Clone, Debug, Default)]
pub struct SimFrame {
    /// Wall-clock seconds since the Unix epoch (the ROS stamp).
    pub stamp_secs: f64,
    pub joint_names: Vec<String>,
    pub joint_positions: Vec<f64>,
    pub joint_velocities: Vec<f64>,
    pub world_from_gripper: Se3,
    /// (child frame, `world_from_child`) for `/tf`.
    pub transforms: Vec<(String, Se3)>,
    /// Every task body (`TaskSpec::bodies` order), world frame.
    pub world_from_task_body: Vec<Se3>,
    /// What the cameras draw (None: no images for this frame).
    pub scene: Option<Arc<FrameScene>>,
    pub task: String,
    pub episode: u64,
    pub step: u64,
    pub success: bool,
}

/// The camera thread's images and handle (both None: no images).
type CamerasStarted = (
    Option<watch::Receiver<Option<Arc<CameraFrame>>>>,
    Option<std::thread::JoinHandle<()>>,
);

/// The running node (see the module docs). Dropping it stops its thread.
pub struct SimulatorNode {
    frames: watch::Sender<Option<Arc<SimFrame>>>,
    stop: watch::Sender<bool>,
    period: Duration,
    next_due: Mutex<Option<Instant>>,
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<()>>,
    cameras_thread: Option<std::thread::JoinHandle<()>>,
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
    pub(crate) connected: AtomicBool,
    pub(crate) published: AtomicU64,
    images_published: AtomicU64,
    camera_ticks_missed: AtomicU64,
    detail: Mutex<String>,
    cameras: Mutex<String>,
}

impl Shared {
    pub(crate) fn set_detail(&self, detail: String) {
        *self.detail.lock().unwrap_or_else(|e| e.into_inner()) = detail;
    }

    pub(crate) fn count_images(&self) {
        self.images_published.fetch_add(1, Ordering::Relaxed);
    }

    pub(crate) fn count_missed_camera_ticks(&self, ticks: u64) {
        self.camera_ticks_missed.fetch_add(ticks, Ordering::Relaxed);
    }

    pub(crate) fn set_cameras(&self, detail: String) {
        *self.cameras.lock().unwrap_or_else(|e| e.into_inner()) = detail;
    }
}

/// Rendered images of every camera for one frame (what the backends publish).
#[derive(Clone, Debug, Default)]
pub struct CameraFrame {
    pub stamp_secs: f64,
    pub width: u32,
    pub height: u32,
    /// Camera k's image at `k * width * height * 3`: RGB8, rows top to bottom.
    pub pixels: Vec<u8>,
    pub cameras: Vec<CameraPose>,
}

/// One camera of a [`CameraFrame`].
#[derive(Clone, Debug)]
pub struct CameraPose {
    pub name: String,
    /// The optical frame (x right, y down, z forward: ROS's camera convention), world frame.
    pub world_from_optical: Se3,
    pub fovy_deg: f64,
}

impl CameraFrame {
    pub fn image(&self, k: usize) -> &[u8] {
        let bytes = self.width as usize * self.height as usize * 3;
        &self.pixels[k * bytes..(k + 1) * bytes]
    }

    /// The pinhole intrinsics `[fx, fy, cx, cy]` in pixels (square pixels; the principal
    /// point at the image centre with pixel centres at integer coordinates, as OpenCV's).
    pub fn intrinsics(&self, k: usize) -> [f64; 4] {
        let (w, h) = (self.width as f64, self.height as f64);
        let f = 0.5 * h / (0.5 * self.cameras[k].fovy_deg.to_radians()).tan();
        [f, f, 0.5 * (w - 1.0), 0.5 * (h - 1.0)]
    }

    /// CameraInfo's `K`, `R` and `P` (row-major) for camera k: an ideal pinhole, no distortion.
    pub fn camera_matrices(&self, k: usize) -> ([f64; 9], [f64; 9], [f64; 12]) {
        let [fx, fy, cx, cy] = self.intrinsics(k);
        (
            [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        )
    }

    /// The optical frame's name of camera k (`<camera>_optical_frame`).
    pub fn optical_frame(&self, k: usize) -> String {
        format!("{}_optical_frame", self.cameras[k].name)
    }
}

/// The images' topics: `<ns>/<camera>/image_raw` and `<ns>/<camera>/camera_info`.
pub(crate) fn camera_topics(namespace: &str, camera: &str) -> (String, String) {
    (
        format!("{namespace}/{camera}/image_raw"),
        format!("{namespace}/{camera}/camera_info"),
    )
}

/// Waits for a new value of an optional channel (never, when there is none or it closed).
pub(crate) async fn changed_or_pending<T>(rx: &mut Option<watch::Receiver<T>>) -> Option<T>
where
    T: Clone,
{
    let Some(receiver) = rx.as_mut() else {
        return std::future::pending().await;
    };
    match receiver.changed().await {
        Ok(()) => Some(receiver.borrow_and_update().clone()),
        Err(_) => {
            *rx = None;
            std::future::pending().await
        }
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
        if !(config.camera_rate_hz.is_finite() && (0.0..=100.0).contains(&config.camera_rate_hz)) {
            return Err(SimNodeError::Invalid(
                "camera_rate_hz must be in [0, 100] (0: no images)".into(),
            ));
        }
        let images_wanted = config.camera_rate_hz > 0.0 && !config.cameras.is_empty();
        if images_wanted {
            if !(1..=4096).contains(&config.camera_width)
                || !(1..=4096).contains(&config.camera_height)
            {
                return Err(SimNodeError::Invalid(format!(
                    "camera size {}x{} must be 1..=4096 pixels a side",
                    config.camera_width, config.camera_height
                )));
            }
            for camera in &config.cameras {
                // a topic name part: letters, digits, underscores
                if camera.is_empty()
                    || !camera
                        .chars()
                        .all(|c| c.is_ascii_alphanumeric() || c == '_')
                {
                    return Err(SimNodeError::Invalid(format!(
                        "camera name '{camera}' is not a ROS name"
                    )));
                }
            }
        }
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?;
        let (frames, frames_rx) = watch::channel(None);
        let (stop, stop_rx) = watch::channel(false);
        let shared = Arc::new(Shared::default());
        let (images_rx, cameras_thread) = if images_wanted {
            Self::start_cameras(config, &frames_rx, &stop_rx, &shared)?
        } else {
            shared.set_cameras("off".into());
            (None, None)
        };
        let thread = match config.backend {
            #[cfg(feature = "ros1")]
            SimNodeBackend::Ros1 => std::thread::Builder::new()
                .name("simnode-ros1".into())
                .spawn({
                    let (config, shared) = (config.clone(), shared.clone());
                    move || {
                        runtime.block_on(super::ros1::run(
                            config,
                            robot_description,
                            frames_rx,
                            images_rx,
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
                let node =
                    super::ros2::Ros2Node::open(config, &robot_description, images_rx.is_some())?;
                std::thread::Builder::new()
                    .name("simnode-ros2".into())
                    .spawn({
                        let shared = shared.clone();
                        move || runtime.block_on(node.run(frames_rx, images_rx, stop_rx, shared))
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
            cameras_thread,
        })
    }

    #[cfg(feature = "gui")]
    fn start_cameras(
        config: &SimNodeConfig,
        frames: &watch::Receiver<Option<Arc<SimFrame>>>,
        stop: &watch::Receiver<bool>,
        shared: &Arc<Shared>,
    ) -> Result<CamerasStarted, SimNodeError> {
        let (images, images_rx) = watch::channel(None);
        let thread = super::cameras::spawn(
            config.clone(),
            frames.clone(),
            stop.clone(),
            images,
            shared.clone(),
        )?;
        Ok((Some(images_rx), Some(thread)))
    }

    #[cfg(not(feature = "gui"))]
    fn start_cameras(
        _config: &SimNodeConfig,
        _frames: &watch::Receiver<Option<Arc<SimFrame>>>,
        _stop: &watch::Receiver<bool>,
        shared: &Arc<Shared>,
    ) -> Result<CamerasStarted, SimNodeError> {
        shared.set_cameras("off: images need the gui feature (the offscreen renderer)".into());
        Ok((None, None))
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
            images_published: self.shared.images_published.load(Ordering::Relaxed),
            camera_ticks_missed: self.shared.camera_ticks_missed.load(Ordering::Relaxed),
            cameras: self
                .shared
                .cameras
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .clone(),
        }
    }
}

impl Drop for SimulatorNode {
    fn drop(&mut self) {
        let _ = self.stop.send(true);
        for thread in [self.thread.take(), self.cameras_thread.take()]
            .into_iter()
            .flatten()
        {
            let _ = thread.join();
        }
    }
}

/// A node with its frame builder: what a control loop offers frames through.
#[derive(Debug)]
pub struct FramePublisher {
    node: SimulatorNode,
    builder: FrameBuilder,
}

impl FramePublisher {
    pub fn new(node: SimulatorNode) -> Self {
        Self {
            node,
            builder: FrameBuilder::default(),
        }
    }

    /// The node for `options` on `ros`'s master or DDS domain (the URDF: the Panda's).
    pub fn open(
        options: &PublishOptions,
        ros: &crate::teleop::config::RosConfig,
    ) -> Result<Self, SimNodeError> {
        Ok(Self::new(SimulatorNode::open(
            &SimNodeConfig::for_ros(options, ros),
            crate::model::PANDA_URDF.to_string(),
        )?))
    }

    /// Builds and offers a frame of `env` if one is due at `now` (episode: the session's count).
    pub fn offer_if_due(&mut self, now: Instant, env: &mut crate::env::Env, episode: u64) {
        if self.node.due(now) {
            self.node.offer(self.builder.frame(env, episode));
        }
    }

    pub fn node(&self) -> &SimulatorNode {
        &self.node
    }

    pub fn into_node(self) -> SimulatorNode {
        self.node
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
    /// This episode's scene (rebuilt when the task or the seed changes).
    scene: Option<Arc<FrameScene>>,
}

impl Default for FrameBuilder {
    fn default() -> Self {
        Self {
            model: crate::model::Model::panda_full9(),
            scene: None,
        }
    }
}

impl FrameBuilder {
    /// The frame now; `episode` counts the session's episodes from 0.
    pub fn frame(&mut self, env: &mut crate::env::Env, episode: u64) -> SimFrame {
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
        let world_from_task_body: Vec<Se3> = (0..env.spec().bodies.len())
            .map(|i| scene.world_from_body(crate::tasks::BodyId(i)))
            .collect();
        for (body, pose) in env.spec().bodies.iter().zip(&world_from_task_body) {
            transforms.push((body.name.clone(), *pose));
        }
        let current = self.scene.as_ref().is_some_and(|s| {
            s.seed == env.seed() && s.spec.name == env.spec().name && s.layout == *env.layout()
        });
        if !current {
            self.scene = Some(Arc::new(FrameScene {
                spec: env.spec().clone(),
                layout: env.layout().clone(),
                seed: env.seed(),
            }));
        }
        SimFrame {
            stamp_secs: crate::teleop::input::wall_clock_secs(),
            joint_names: self.model.joints.iter().map(|j| j.name.clone()).collect(),
            joint_positions: world.robot_q().to_vec(),
            joint_velocities: world.robot_qd().to_vec(),
            world_from_gripper,
            transforms,
            world_from_task_body,
            scene: self.scene.clone(),
            task: env.spec().name.clone(),
            episode,
            step: env.steps() as u64,
            success: env.is_success(),
        }
    }
}
