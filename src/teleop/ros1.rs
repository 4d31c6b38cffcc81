//! The `ros1` backend: native TCPROS through roslibrust (no ROS install), message types generated
//! at build time from the .msg files in `msg/ros1/`. Subscribes to the CRTK topics, asks the
//! console for gravity compensation, publishes `body/servo_cf`, and reconnects by itself when the
//! ROS master goes away and comes back (or restarts and forgets us).

use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use roslibrust::ros1::{MasterClient, NodeHandle, Publisher};
use tokio::sync::{mpsc, watch};

use super::config::{RosConfig, RosTopics};
use super::device::{DeviceError, MasterDevice};
use super::haptics::WrenchSink;
use super::input::{InputLink, Pedal, RawInput, gripper_from_joint_state, pedal_from_joy_buttons};

/// ROS 1 message types (std_msgs, geometry_msgs, sensor_msgs subsets), generated from msg/ros1.
#[allow(clippy::all, missing_debug_implementations, dead_code)]
pub mod msgs {
    roslibrust::generate_ros_types!("msg/ros1");
}

use msgs::{geometry_msgs, sensor_msgs, std_msgs};

fn stamp_secs(stamp: &roslibrust::codegen::integral_types::Time) -> f64 {
    f64::from(stamp.secs) + f64::from(stamp.nsecs) * 1e-9
}

/// Decodes a `measured_cp` message: PoseStamped (dVRK 2.1+) or TransformStamped (dVRK 2.0),
/// told apart by length. `bytes` include TCPROS's 4-byte length prefix.
pub fn decode_pose(bytes: &[u8]) -> Option<RawInput> {
    if let Ok(m) = roslibrust_serde_rosmsg::from_slice::<geometry_msgs::PoseStamped>(bytes) {
        // prefix 4 + seq 4 + stamp 8 + frame_id (4 + n) + 7 f64
        let expected = 4 + 4 + 8 + 4 + m.header.frame_id.len() + 56;
        if expected == bytes.len() {
            let p = &m.pose.position;
            let q = &m.pose.orientation;
            return Some(RawInput::pose_from_quaternion_xyzw(
                [p.x, p.y, p.z],
                [q.x, q.y, q.z, q.w],
                stamp_secs(&m.header.stamp),
            ));
        }
    }
    let m = roslibrust_serde_rosmsg::from_slice::<geometry_msgs::TransformStamped>(bytes).ok()?;
    let expected = 4 + 4 + 8 + 4 + m.header.frame_id.len() + 4 + m.child_frame_id.len() + 56;
    if expected != bytes.len() {
        return None;
    }
    let t = &m.transform.translation;
    let q = &m.transform.rotation;
    Some(RawInput::pose_from_quaternion_xyzw(
        [t.x, t.y, t.z],
        [q.x, q.y, q.z, q.w],
        stamp_secs(&m.header.stamp),
    ))
}

/// The gripper angle from a JointState (the joint named `gripper`, or the only one).
pub fn decode_gripper(m: &sensor_msgs::JointState) -> Option<RawInput> {
    gripper_from_joint_state(&m.name, &m.position, stamp_secs(&m.header.stamp))
}

/// A pedal Joy: buttons[0] 1 pressed, 0 released (2, a quick tap, changes nothing).
pub fn decode_pedal(pedal: Pedal, m: &sensor_msgs::Joy) -> Option<RawInput> {
    pedal_from_joy_buttons(pedal, &m.buttons)
}

/// Counts a subscriber error: "N messages were skipped" (our queue overflowed: lost) or a message
/// that did not deserialize (malformed). roslibrust_ros1 0.26 keeps its error type private, so
/// the overflow is recognised by its message.
fn note_subscriber_error(link: &InputLink, error: &impl std::fmt::Display) {
    match lagged_count(&error.to_string()) {
        Some(n) => link.note_lost(n),
        None => link.reject_malformed(),
    }
}

/// N from "you are too slow, N messages were skipped".
pub fn lagged_count(text: &str) -> Option<u64> {
    let rest = text.strip_prefix("you are too slow, ")?;
    rest.strip_suffix(" messages were skipped")?.parse().ok()
}

type WrenchCommand = (Vector3<f64>, Vector3<f64>);

/// What the device hands to the connection task to publish.
enum Command {
    Wrench(WrenchCommand),
    /// `move_cp`: the master's tip to this `B_X_M`.
    Move(crate::spatial::Se3),
}

/// A ROS 1 master connection, supervised on a thread named `teleop-ros1`.
/// What the backend subscribes to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Mode {
    /// A dVRK MTM: measured_cp, gripper, pedals; commands back (gravity, wrench, move_cp).
    Master,
    /// An external node's world-frame goals and gripper widths.
    Goal,
}

pub struct Ros1Master {
    mode: Mode,
    link: Arc<InputLink>,
    stop: watch::Sender<bool>,
    wrench: Arc<Ros1WrenchSink>,
    commands: mpsc::Sender<Command>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl std::fmt::Debug for Ros1Master {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros1Master").finish()
    }
}

impl Ros1Master {
    /// Starts connecting (in the background; `status` says how it goes).
    pub fn open(config: &RosConfig, link: Arc<InputLink>) -> Result<Self, DeviceError> {
        Self::start(config, link, Mode::Master)
    }

    /// An external InterfaceNode instead of an MTM: world-frame goal poses
    /// (`geometry_msgs/PoseStamped` on `backend.ros.goal_pose_topic`) and gripper widths
    /// (`std_msgs/Float64`, m, on `backend.ros.goal_gripper_width_topic`), validated like master
    /// samples; the mapping passes them through (`MasterDevice::world_goals`).
    pub fn open_goal(config: &RosConfig, link: Arc<InputLink>) -> Result<Self, DeviceError> {
        Self::start(config, link, Mode::Goal)
    }

    fn start(config: &RosConfig, link: Arc<InputLink>, mode: Mode) -> Result<Self, DeviceError> {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?;
        let (stop, stop_rx) = watch::channel(false);
        // room for ~64 ms of 1 kHz feedback: a full queue drops a wrench and counts it
        let (wrench, wrench_rx) = mpsc::channel(64);
        let thread = std::thread::Builder::new()
            .name("teleop-ros1".into())
            .spawn({
                let (config, link) = (config.clone(), link.clone());
                move || runtime.block_on(supervise(config, link, stop_rx, wrench_rx, mode))
            })?;
        Ok(Self {
            mode,
            link,
            stop,
            wrench: Arc::new(Ros1WrenchSink(wrench.clone())),
            commands: wrench,
            thread: Some(thread),
        })
    }
}

impl MasterDevice for Ros1Master {
    fn name(&self) -> &'static str {
        match self.mode {
            Mode::Master => "ros1",
            Mode::Goal => "ros1-goal",
        }
    }

    fn world_goals(&self) -> bool {
        self.mode == Mode::Goal
    }

    fn link(&self) -> &Arc<InputLink> {
        &self.link
    }

    fn wrench_sink(&self) -> Option<Arc<dyn WrenchSink>> {
        (self.mode == Mode::Master).then(|| self.wrench.clone() as Arc<dyn WrenchSink>)
    }

    fn move_tip(&self, base_from_tip: &crate::spatial::Se3) -> Result<(), DeviceError> {
        if !base_from_tip.is_finite() {
            return Err(DeviceError::Backend("non-finite master goal".into()));
        }
        self.commands
            .try_send(Command::Move(*base_from_tip))
            .map_err(|e| DeviceError::Backend(format!("move_cp not sent: {e}")))
    }

    fn can_move(&self) -> bool {
        self.mode == Mode::Master
    }
}

/// Hands wrenches to the connection task, which publishes them on `body/servo_cf`.
struct Ros1WrenchSink(mpsc::Sender<Command>);

impl WrenchSink for Ros1WrenchSink {
    fn send(&self, force_n: Vector3<f64>, torque_nm: Vector3<f64>) -> Result<(), String> {
        super::device::check_wrench_finite(&force_n, &torque_nm).map_err(|e| e.to_string())?;
        self.0
            .try_send(Command::Wrench((force_n, torque_nm)))
            .map_err(|e| format!("wrench not sent: {e}"))
    }
}

impl Drop for Ros1Master {
    fn drop(&mut self) {
        let _ = self.stop.send(true);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// dVRK 2.x takes a WrenchStamped on `body/servo_cf`, 1.x a Wrench on `set_wrench_body`.
enum WrenchPublisher {
    Stamped(Publisher<geometry_msgs::WrenchStamped>),
    Plain(Publisher<geometry_msgs::Wrench>),
}

/// dVRK 2.x takes a PoseStamped on `move_cp`, 1.x a Pose on `set_position_goal_cartesian`.
enum MovePublisher {
    Stamped(Publisher<geometry_msgs::PoseStamped>),
    Plain(Publisher<geometry_msgs::Pose>),
}

/// One live connection: the node, its subscriber tasks and publishers.
struct Session {
    node: NodeHandle,
    node_name: String,
    master: MasterClient,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    _gravity: Option<Publisher<std_msgs::Bool>>,
    wrench: Option<WrenchPublisher>,
    move_cp: Option<MovePublisher>,
    pose_topic: String,
}

impl Drop for Session {
    fn drop(&mut self) {
        for task in &self.tasks {
            task.abort();
        }
    }
}

impl Session {
    async fn still_registered(&self) -> bool {
        if !self.node.is_ok() {
            return false;
        }
        // a master that accepts and never answers counts as gone (the check has no deadline
        // of its own and would hold the wrench commands behind it)
        match tokio::time::timeout(CONNECT_TIMEOUT, self.master.get_system_state()).await {
            Ok(Ok(state)) => state.is_subscribed(&self.pose_topic, &self.node_name),
            Ok(Err(_)) | Err(_) => false,
        }
    }

    async fn publish(&self, command: Command) {
        match command {
            Command::Wrench(wrench) => self.publish_wrench(wrench).await,
            Command::Move(goal) => self.publish_move(&goal).await,
        }
    }

    async fn publish_move(&self, base_from_tip: &crate::spatial::Se3) {
        let q = crate::spatial::matrix_to_quaternion_wxyz(&base_from_tip.rotation);
        let t = &base_from_tip.translation;
        let pose = geometry_msgs::Pose {
            position: geometry_msgs::Point {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            orientation: geometry_msgs::Quaternion {
                x: q[1],
                y: q[2],
                z: q[3],
                w: q[0],
            },
        };
        let sent = match &self.move_cp {
            None => return,
            Some(MovePublisher::Stamped(publisher)) => {
                let stamp = roslibrust::codegen::integral_types::Time::try_from(
                    std::time::SystemTime::now(),
                )
                .unwrap_or_default();
                let message = geometry_msgs::PoseStamped {
                    header: std_msgs::Header {
                        seq: 0,
                        stamp,
                        frame_id: String::new(),
                    },
                    pose,
                };
                publisher.publish(&message).await
            }
            Some(MovePublisher::Plain(publisher)) => publisher.publish(&pose).await,
        };
        if let Err(e) = sent {
            tracing::debug!("move_cp: {e}");
        }
    }

    async fn publish_wrench(&self, (force, torque): WrenchCommand) {
        let v = |v: Vector3<f64>| geometry_msgs::Vector3 {
            x: v.x,
            y: v.y,
            z: v.z,
        };
        let wrench = geometry_msgs::Wrench {
            force: v(force),
            torque: v(torque),
        };
        let sent = match &self.wrench {
            None => return,
            Some(WrenchPublisher::Stamped(publisher)) => {
                let stamp = roslibrust::codegen::integral_types::Time::try_from(
                    std::time::SystemTime::now(),
                )
                .unwrap_or_default();
                let message = geometry_msgs::WrenchStamped {
                    header: std_msgs::Header {
                        seq: 0,
                        stamp,
                        frame_id: String::new(),
                    },
                    wrench,
                };
                publisher.publish(&message).await
            }
            Some(WrenchPublisher::Plain(publisher)) => publisher.publish(&wrench).await,
        };
        if let Err(e) = sent {
            tracing::debug!("body/servo_cf: {e}");
        }
    }
}

fn io_error(e: impl std::fmt::Display) -> String {
    e.to_string()
}

async fn connect(
    config: &RosConfig,
    topics: &RosTopics,
    link: &Arc<InputLink>,
    mode: Mode,
) -> Result<Session, String> {
    let timeout = Duration::from_secs(2);
    let node = tokio::time::timeout(
        timeout,
        NodeHandle::new(&config.master_uri, &config.node_name),
    )
    .await
    .map_err(|_| "the master did not answer".to_string())?
    .map_err(io_error)?;
    let node_name = if config.node_name.starts_with('/') {
        config.node_name.clone()
    } else {
        format!("/{}", config.node_name)
    };
    let client_uri = node.get_client_uri().await.map_err(io_error)?;
    let master = MasterClient::new(&config.master_uri, client_uri, node_name.clone())
        .await
        .map_err(io_error)?;
    let depth = config.queue_depth;
    let mut tasks = Vec::new();

    let pose_topic = match mode {
        Mode::Master => topics.measured_cp.clone(),
        Mode::Goal => config.goal_pose_topic.clone(),
    };
    // pose: either message type, decoded here
    let mut pose = node
        .subscribe_any(&pose_topic, depth)
        .await
        .map_err(io_error)?;
    tasks.push(tokio::spawn({
        let link = link.clone();
        async move {
            while let Some(message) = pose.next().await {
                let received_at = Instant::now();
                match message {
                    Ok(bytes) => match decode_pose(&bytes) {
                        Some(input) => {
                            let _ = link.push(input, received_at);
                        }
                        None => link.reject_malformed(),
                    },
                    Err(e) => note_subscriber_error(&link, &e),
                }
            }
        }
    }));
    if mode == Mode::Goal {
        let mut width = node
            .subscribe::<std_msgs::Float64>(&config.goal_gripper_width_topic, depth)
            .await
            .map_err(io_error)?;
        tasks.push(tokio::spawn({
            let link = link.clone();
            async move {
                while let Some(message) = width.next().await {
                    let received_at = Instant::now();
                    match message {
                        // the width (m) rides in the gripper sample; the link refuses a NaN
                        Ok(m) => {
                            let _ = link.push(
                                RawInput::Gripper {
                                    angle_rad: m.data,
                                    stamp_secs: crate::teleop::input::wall_clock_secs(),
                                },
                                received_at,
                            );
                        }
                        Err(e) => note_subscriber_error(&link, &e),
                    }
                }
            }
        }));
        return Ok(Session {
            node,
            node_name,
            master,
            tasks,
            _gravity: None,
            wrench: None,
            move_cp: None,
            pose_topic,
        });
    }
    let mut gripper = node
        .subscribe::<sensor_msgs::JointState>(&topics.gripper_measured_js, depth)
        .await
        .map_err(io_error)?;
    tasks.push(tokio::spawn({
        let link = link.clone();
        async move {
            while let Some(message) = gripper.next().await {
                let received_at = Instant::now();
                match message {
                    Ok(m) => match decode_gripper(&m) {
                        Some(input) => {
                            let _ = link.push(input, received_at);
                        }
                        None => link.reject_malformed(),
                    },
                    Err(e) => note_subscriber_error(&link, &e),
                }
            }
        }
    }));
    for (pedal, topic) in [
        (Pedal::Clutch, &topics.clutch),
        (Pedal::OperatorPresent, &topics.operator_present),
    ] {
        let mut joy = node
            .subscribe::<sensor_msgs::Joy>(topic, 16)
            .await
            .map_err(io_error)?;
        tasks.push(tokio::spawn({
            let link = link.clone();
            async move {
                while let Some(message) = joy.next().await {
                    let received_at = Instant::now();
                    match message {
                        Ok(m) => {
                            if let Some(input) = decode_pedal(pedal, &m) {
                                let _ = link.push(input, received_at);
                            }
                        }
                        Err(e) => note_subscriber_error(&link, &e),
                    }
                }
            }
        }));
    }
    // latched, so the console gets it whenever it connects
    let gravity = if config.request_gravity_compensation {
        let publisher = node
            .advertise::<std_msgs::Bool>(&topics.use_gravity_compensation, 1, true)
            .await
            .map_err(io_error)?;
        publisher
            .publish(&std_msgs::Bool { data: true })
            .await
            .map_err(io_error)?;
        Some(publisher)
    } else {
        None
    };
    let wrench = if topics.body_servo_cf_stamped {
        WrenchPublisher::Stamped(
            node.advertise(&topics.body_servo_cf, 1, false)
                .await
                .map_err(io_error)?,
        )
    } else {
        WrenchPublisher::Plain(
            node.advertise(&topics.body_servo_cf, 1, false)
                .await
                .map_err(io_error)?,
        )
    };
    let move_cp = if topics.move_cp_stamped {
        MovePublisher::Stamped(
            node.advertise(&topics.move_cp, 1, false)
                .await
                .map_err(io_error)?,
        )
    } else {
        MovePublisher::Plain(
            node.advertise(&topics.move_cp, 1, false)
                .await
                .map_err(io_error)?,
        )
    };
    Ok(Session {
        node,
        node_name,
        master,
        tasks,
        _gravity: gravity,
        wrench: Some(wrench),
        move_cp: Some(move_cp),
        pose_topic,
    })
}

/// The most one connection attempt (the node, its subscriptions and publishers) may take.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// What a ROS 1 link's status says while connecting: the attempt and why the one before it
/// failed (the MTM input's and the SimulatorNode's).
pub(crate) fn connecting_detail(
    master_uri: &str,
    attempt: u64,
    last_failure: Option<&str>,
) -> String {
    match last_failure {
        None => format!("connecting to the ROS master at {master_uri}"),
        Some(why) => format!(
            "connecting to the ROS master at {master_uri} (attempt {attempt}; the last one: {why})"
        ),
    }
}

async fn supervise(
    config: RosConfig,
    link: Arc<InputLink>,
    mut stop: watch::Receiver<bool>,
    mut wrench: mpsc::Receiver<Command>,
    mode: Mode,
) {
    let topics = config.resolved_topics();
    let period = Duration::try_from_secs_f64(config.master_check_period_secs)
        .unwrap_or(Duration::from_millis(500));
    let uri = config.master_uri.clone();
    let mut attempts = 0u64;
    let mut last_failure: Option<String> = None;
    while !*stop.borrow() {
        link.set_connected(false);
        attempts += 1;
        link.set_detail(connecting_detail(&uri, attempts, last_failure.as_deref()));
        // A deadline on the whole handshake (XML-RPC calls have none of their own): a master
        // that stops answering mid-way gets a retry, not an input stuck at "connecting".
        let attempt = tokio::select! {
            _ = stop.changed() => return,
            attempt = tokio::time::timeout(CONNECT_TIMEOUT, connect(&config, &topics, &link, mode)) => {
                attempt.unwrap_or_else(|_| Err(format!(
                    "registering the node and its topics took over {} s",
                    CONNECT_TIMEOUT.as_secs()
                )))
            }
        };
        let session = match attempt {
            Ok(session) => session,
            Err(why) => {
                link.set_detail(format!("ROS master at {uri}: {why}; retrying"));
                last_failure = Some(why);
                tokio::select! {
                    _ = stop.changed() => return,
                    _ = tokio::time::sleep(period) => continue,
                }
            }
        };
        link.set_connected(true);
        link.set_detail(format!(
            "connected to {uri}, subscribed to {}",
            topics.measured_cp
        ));
        attempts = 0;
        let mut check = tokio::time::interval(period);
        check.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                _ = stop.changed() => return,
                _ = check.tick() => {
                    if !session.still_registered().await {
                        link.set_detail(format!("lost the ROS master at {uri}; reconnecting"));
                        last_failure = Some("the master lost the node's registration".into());
                        break;
                    }
                }
                Some(command) = wrench.recv() => session.publish(command).await,
            }
        }
        drop(session);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use roslibrust::codegen::integral_types::Time;

    fn header(frame: &str) -> std_msgs::Header {
        std_msgs::Header {
            seq: 7,
            stamp: Time {
                secs: 100,
                nsecs: 500_000_000,
            },
            frame_id: frame.into(),
        }
    }

    #[test]
    fn measured_cp_decodes_as_pose_stamped_or_transform_stamped() {
        let pose = geometry_msgs::PoseStamped {
            header: header("MTML_base"),
            pose: geometry_msgs::Pose {
                position: geometry_msgs::Point {
                    x: 0.1,
                    y: -0.2,
                    z: 0.3,
                },
                orientation: geometry_msgs::Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                },
            },
        };
        let bytes = roslibrust_serde_rosmsg::to_vec(&pose).unwrap();
        match decode_pose(&bytes) {
            Some(RawInput::Pose {
                translation_m,
                stamp_secs,
                rotation_rows,
            }) => {
                assert_eq!(translation_m, [0.1, -0.2, 0.3]);
                assert_eq!(stamp_secs, 100.5);
                assert_eq!(rotation_rows[0], [1.0, 0.0, 0.0]);
            }
            other => panic!("{other:?}"),
        }
        let transform = geometry_msgs::TransformStamped {
            header: header("MTML_base"),
            child_frame_id: "MTML".into(),
            transform: geometry_msgs::Transform {
                translation: geometry_msgs::Vector3 {
                    x: 0.4,
                    y: 0.5,
                    z: 0.6,
                },
                rotation: geometry_msgs::Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 1.0,
                    w: 0.0,
                },
            },
        };
        let bytes = roslibrust_serde_rosmsg::to_vec(&transform).unwrap();
        match decode_pose(&bytes) {
            Some(RawInput::Pose {
                translation_m,
                rotation_rows,
                ..
            }) => {
                assert_eq!(translation_m, [0.4, 0.5, 0.6]);
                // 180 deg about z
                assert!((rotation_rows[0][0] + 1.0).abs() < 1e-12);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(decode_pose(&bytes[..bytes.len() - 3]), None);
        assert_eq!(decode_pose(&[1, 2, 3]), None);
    }

    #[test]
    fn pedals_and_queue_overflow_messages_decode() {
        let joy = |b: Vec<i32>| sensor_msgs::Joy {
            header: header(""),
            axes: vec![],
            buttons: b,
        };
        assert_eq!(
            decode_pedal(Pedal::Clutch, &joy(vec![1])),
            Some(RawInput::Pedal {
                pedal: Pedal::Clutch,
                pressed: true
            })
        );
        assert_eq!(decode_pedal(Pedal::Clutch, &joy(vec![2])), None);
        assert_eq!(decode_pedal(Pedal::Clutch, &joy(vec![])), None);
        assert_eq!(
            lagged_count("you are too slow, 12 messages were skipped"),
            Some(12)
        );
        assert_eq!(lagged_count("serde_rosmsg Error: eof"), None);
    }
}
