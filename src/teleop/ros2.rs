//! The `ros2` backend: pure-Rust DDS through ros2-client (RustDDS), the same CRTK topics and
//! types as ROS 2's (`geometry_msgs::msg::dds_::PoseStamped_` on `rt/MTML/measured_cp`).
//!
//! QoS: a reliable reader never matches a best-effort writer (silently), and a transient-local
//! reader never matches a volatile writer, so the data readers are best-effort + volatile, which
//! match every writer. Pedal topics, which the console latches (transient-local), get a second,
//! reliable transient-local reader so their current state arrives on connect. Discovery and data
//! stay on 127.0.0.1 when `loopback_only` is set.

use std::collections::HashMap;
use std::net::{IpAddr, Ipv4Addr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::config::RosConfig;
use super::device::{DeviceError, MasterDevice};
use super::haptics::WrenchSink;
use super::input::{InputLink, Pedal, RawInput, gripper_from_joint_state, pedal_from_joy_buttons};
use nalgebra::Vector3;
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::dds::{Context, Node, Publisher, Subscription};
use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::{Gid, MessageTypeName, Name, NodeName, NodeOptions, QosProfile};

/// ROS 2 message layouts (CDR field order as in the .msg files).
pub mod msgs {
    use serde::{Deserialize, Serialize};

    /// builtin_interfaces/Time
    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Time {
        pub sec: i32,
        pub nanosec: u32,
    }

    impl Time {
        pub fn secs(&self) -> f64 {
            f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
        }

        pub fn now() -> Self {
            let t = super::super::input::wall_clock_secs();
            Self {
                sec: t.floor() as i32,
                nanosec: ((t - t.floor()) * 1e9) as u32,
            }
        }
    }

    /// std_msgs/Header
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Header {
        pub stamp: Time,
        pub frame_id: String,
    }

    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Point {
        pub x: f64,
        pub y: f64,
        pub z: f64,
    }

    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Quaternion {
        pub x: f64,
        pub y: f64,
        pub z: f64,
        pub w: f64,
    }

    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Pose {
        pub position: Point,
        pub orientation: Quaternion,
    }

    /// geometry_msgs/PoseStamped
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct PoseStamped {
        pub header: Header,
        pub pose: Pose,
    }

    /// sensor_msgs/JointState
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct JointState {
        pub header: Header,
        pub name: Vec<String>,
        pub position: Vec<f64>,
        pub velocity: Vec<f64>,
        pub effort: Vec<f64>,
    }

    /// sensor_msgs/Joy
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Joy {
        pub header: Header,
        pub axes: Vec<f32>,
        pub buttons: Vec<i32>,
    }

    /// std_msgs/Bool
    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Bool {
        pub data: bool,
    }

    /// geometry_msgs/Vector3 (same layout as Point)
    pub type Vector3 = Point;

    /// geometry_msgs/Wrench
    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Wrench {
        pub force: Vector3,
        pub torque: Vector3,
    }

    /// geometry_msgs/WrenchStamped
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct WrenchStamped {
        pub header: Header,
        pub wrench: Wrench,
    }

    /// geometry_msgs/Transform
    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Transform {
        pub translation: Vector3,
        pub rotation: Quaternion,
    }

    /// geometry_msgs/TransformStamped
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct TransformStamped {
        pub header: Header,
        pub child_frame_id: String,
        pub transform: Transform,
    }

    /// tf2_msgs/TFMessage
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct TFMessage {
        pub transforms: Vec<TransformStamped>,
    }

    /// std_msgs/String
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct StringMessage {
        pub data: String,
    }

    /// std_msgs/Float64
    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Float64 {
        pub data: f64,
    }

    /// sensor_msgs/Image
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct Image {
        pub header: Header,
        pub height: u32,
        pub width: u32,
        pub encoding: String,
        pub is_bigendian: u8,
        pub step: u32,
        pub data: Vec<u8>,
    }

    /// sensor_msgs/RegionOfInterest
    #[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct RegionOfInterest {
        pub x_offset: u32,
        pub y_offset: u32,
        pub height: u32,
        pub width: u32,
        pub do_rectify: bool,
    }

    /// sensor_msgs/CameraInfo (fixed-size arrays: no length in CDR)
    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    pub struct CameraInfo {
        pub header: Header,
        pub height: u32,
        pub width: u32,
        pub distortion_model: String,
        pub d: Vec<f64>,
        pub k: [f64; 9],
        pub r: [f64; 9],
        pub p: [f64; 12],
        pub binning_x: u32,
        pub binning_y: u32,
        pub roi: RegionOfInterest,
    }
}

/// A `PoseStamped` as the link's raw pose (an MTM's `measured_cp` or an external goal).
fn pose_input(m: &msgs::PoseStamped) -> RawInput {
    let (p, q) = (&m.pose.position, &m.pose.orientation);
    RawInput::pose_from_quaternion_xyzw(
        [p.x, p.y, p.z],
        [q.x, q.y, q.z, q.w],
        m.header.stamp.secs(),
    )
}

/// A reader QoS every writer matches: best-effort, volatile, keep the last `depth`.
pub fn accept_all_reader_qos(depth: usize) -> QosProfile {
    QosProfile::subscription_default()
        .reliability(Reliability::BestEffort)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth })
}

/// The reader QoS that receives a latched (transient-local, reliable) writer's last sample.
pub fn latched_reader_qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::DEFAULT,
        })
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
}

fn create_error(e: impl std::fmt::Display) -> DeviceError {
    DeviceError::Backend(format!("ros2: {e}"))
}

fn topic_name(topic: &str) -> Result<Name, DeviceError> {
    Name::parse(topic).map_err(|e| DeviceError::Backend(format!("ros2 topic '{topic}': {e}")))
}

/// A DDS participant on the master's topics, read on a thread named `teleop-ros2`.
pub struct Ros2Master {
    link: Arc<InputLink>,
    stop: Arc<AtomicBool>,
    wrench: Arc<Ros2WrenchSink>,
    move_cp: Mutex<Publisher<msgs::PoseStamped>>,
    _gravity: Option<Publisher<msgs::Bool>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl std::fmt::Debug for Ros2Master {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros2Master").finish()
    }
}

struct Readers {
    pose: Subscription<msgs::PoseStamped>,
    gripper: Subscription<msgs::JointState>,
    pedals: Vec<(Pedal, Subscription<msgs::Joy>)>,
}

const POSE: Token = Token(0);
const GRIPPER: Token = Token(1);
const PEDAL_BASE: usize = 10;

impl Ros2Master {
    pub fn open(config: &RosConfig, link: Arc<InputLink>) -> Result<Self, DeviceError> {
        let topics = config.resolved_topics();
        let mut builder = DomainParticipantBuilder::new(config.domain_id);
        if config.loopback_only {
            builder = builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
        }
        let participant = builder.build().map_err(create_error)?;
        let context = Context::from_domain_participant(participant).map_err(create_error)?;
        let node_name = NodeName::new("/", &config.node_name).map_err(create_error)?;
        let mut node: Node = context
            .new_node(node_name, NodeOptions::new().enable_rosout(false))
            .map_err(create_error)?;
        let depth = config.queue_depth;
        let data_qos = accept_all_reader_qos(depth);
        let pose_topic = node
            .create_topic(
                &topic_name(&topics.measured_cp)?,
                MessageTypeName::new("geometry_msgs", "PoseStamped"),
                &data_qos,
            )
            .map_err(create_error)?;
        let gripper_topic = node
            .create_topic(
                &topic_name(&topics.gripper_measured_js)?,
                MessageTypeName::new("sensor_msgs", "JointState"),
                &data_qos,
            )
            .map_err(create_error)?;
        let pose = node
            .create_subscription(&pose_topic, Some(data_qos.clone()))
            .map_err(create_error)?;
        let gripper = node
            .create_subscription(&gripper_topic, Some(data_qos.clone()))
            .map_err(create_error)?;
        let mut pedals = Vec::new();
        for (pedal, topic) in [
            (Pedal::Clutch, &topics.clutch),
            (Pedal::OperatorPresent, &topics.operator_present),
        ] {
            let joy_topic = node
                .create_topic(
                    &topic_name(topic)?,
                    MessageTypeName::new("sensor_msgs", "Joy"),
                    &accept_all_reader_qos(16),
                )
                .map_err(create_error)?;
            for qos in [accept_all_reader_qos(16), latched_reader_qos()] {
                pedals.push((
                    pedal,
                    node.create_subscription(&joy_topic, Some(qos))
                        .map_err(create_error)?,
                ));
            }
        }
        let writer_qos = QosProfile::publisher_default();
        let wrench_topic = node
            .create_topic(
                &topic_name(&topics.body_servo_cf)?,
                MessageTypeName::new("geometry_msgs", "WrenchStamped"),
                &writer_qos,
            )
            .map_err(create_error)?;
        let wrench = node
            .create_publisher(&wrench_topic, Some(writer_qos.clone()))
            .map_err(create_error)?;
        let move_topic = node
            .create_topic(
                &topic_name(&topics.move_cp)?,
                MessageTypeName::new("geometry_msgs", "PoseStamped"),
                &writer_qos,
            )
            .map_err(create_error)?;
        let move_cp = node
            .create_publisher(&move_topic, Some(writer_qos.clone()))
            .map_err(create_error)?;
        let gravity = if config.request_gravity_compensation {
            let latched = writer_qos
                .clone()
                .durability(Durability::TransientLocal)
                .history(History::KeepLast { depth: 1 });
            let topic = node
                .create_topic(
                    &topic_name(&topics.use_gravity_compensation)?,
                    MessageTypeName::new("std_msgs", "Bool"),
                    &latched,
                )
                .map_err(create_error)?;
            let publisher: Publisher<msgs::Bool> = node
                .create_publisher(&topic, Some(latched))
                .map_err(create_error)?;
            publisher
                .publish(msgs::Bool { data: true })
                .map_err(create_error)?;
            Some(publisher)
        } else {
            None
        };
        link.set_detail(format!(
            "DDS domain {}{}, reading {}",
            config.domain_id,
            if config.loopback_only {
                " (loopback only)"
            } else {
                ""
            },
            topics.measured_cp
        ));
        let stop = Arc::new(AtomicBool::new(false));
        let readers = Readers {
            pose,
            gripper,
            pedals,
        };
        let thread = std::thread::Builder::new()
            .name("teleop-ros2".into())
            .spawn({
                let (link, stop) = (link.clone(), stop.clone());
                move || read_loop(node, context, readers, &link, &stop)
            })?;
        Ok(Self {
            link,
            stop,
            wrench: Arc::new(Ros2WrenchSink(Mutex::new(wrench))),
            move_cp: Mutex::new(move_cp),
            _gravity: gravity,
            thread: Some(thread),
        })
    }
}

/// Counts samples missing from each writer's sequence numbers (lost before we read them).
#[derive(Default)]
struct GapCounter {
    last: HashMap<Gid, i64>,
}

impl GapCounter {
    fn gap(&mut self, writer: Gid, sequence: i64) -> u64 {
        match self.last.insert(writer, sequence) {
            Some(previous) if sequence > previous + 1 => (sequence - previous - 1) as u64,
            _ => 0,
        }
    }
}

fn read_loop(
    node: Node,
    context: Context,
    mut readers: Readers,
    link: &InputLink,
    stop: &AtomicBool,
) {
    // node and context live as long as the readers
    let _keep = (node, context);
    let mut poll = match Poll::new() {
        Ok(poll) => poll,
        Err(e) => {
            link.set_detail(format!("ros2: cannot poll: {e}"));
            return;
        }
    };
    let mut ok = poll
        .registry()
        .register(&mut readers.pose, POSE, Interest::READABLE)
        .is_ok()
        && poll
            .registry()
            .register(&mut readers.gripper, GRIPPER, Interest::READABLE)
            .is_ok();
    for (i, (_, reader)) in readers.pedals.iter_mut().enumerate() {
        ok &= poll
            .registry()
            .register(reader, Token(PEDAL_BASE + i), Interest::READABLE)
            .is_ok();
    }
    if !ok {
        link.set_detail("ros2: cannot register the readers");
        return;
    }
    let mut events = Events::with_capacity(16);
    let mut gaps = GapCounter::default();
    let mut last_pose: Option<Instant> = None;
    while !stop.load(Ordering::Relaxed) {
        if poll
            .poll(&mut events, Some(Duration::from_millis(50)))
            .is_err()
        {
            std::thread::sleep(Duration::from_millis(5));
            continue;
        }
        // edge-triggered: drain every reader that may have data (cheap when empty)
        loop {
            match readers.pose.take() {
                Ok(Some((m, info))) => {
                    let received_at = Instant::now();
                    last_pose = Some(received_at);
                    link.set_connected(true);
                    let lost = gaps.gap(info.publisher_gid(), info.sequence_number());
                    if lost > 0 {
                        link.note_lost(lost);
                    }
                    let _ = link.push(pose_input(&m), received_at);
                }
                Ok(None) => break,
                Err(_) => link.reject_malformed(),
            }
        }
        loop {
            match readers.gripper.take() {
                Ok(Some((m, _))) => {
                    let received_at = Instant::now();
                    match gripper_from_joint_state(&m.name, &m.position, m.header.stamp.secs()) {
                        Some(input) => {
                            let _ = link.push(input, received_at);
                        }
                        None => link.reject_malformed(),
                    }
                }
                Ok(None) => break,
                Err(_) => link.reject_malformed(),
            }
        }
        for (pedal, reader) in &readers.pedals {
            loop {
                match reader.take() {
                    Ok(Some((m, _))) => {
                        if let Some(input) = pedal_from_joy_buttons(*pedal, &m.buttons) {
                            let _ = link.push(input, Instant::now());
                        }
                    }
                    Ok(None) => break,
                    Err(_) => link.reject_malformed(),
                }
            }
        }
        if last_pose.is_some_and(|t| t.elapsed() > Duration::from_secs(1)) {
            link.set_connected(false);
        }
    }
}

impl MasterDevice for Ros2Master {
    fn name(&self) -> &'static str {
        "ros2"
    }

    fn link(&self) -> &Arc<InputLink> {
        &self.link
    }

    fn wrench_sink(&self) -> Option<Arc<dyn WrenchSink>> {
        Some(self.wrench.clone())
    }

    /// `move_cp` as a `geometry_msgs/PoseStamped`.
    fn move_tip(&self, base_from_tip: &crate::spatial::Se3) -> Result<(), DeviceError> {
        if !base_from_tip.is_finite() {
            return Err(DeviceError::Backend("non-finite master goal".into()));
        }
        let q = crate::spatial::matrix_to_quaternion_wxyz(&base_from_tip.rotation);
        let t = &base_from_tip.translation;
        let message = msgs::PoseStamped {
            header: msgs::Header {
                stamp: msgs::Time::now(),
                frame_id: String::new(),
            },
            pose: msgs::Pose {
                position: msgs::Point {
                    x: t.x,
                    y: t.y,
                    z: t.z,
                },
                orientation: msgs::Quaternion {
                    x: q[1],
                    y: q[2],
                    z: q[3],
                    w: q[0],
                },
            },
        };
        let publisher = self
            .move_cp
            .lock()
            .map_err(|_| DeviceError::Backend("move_cp publisher poisoned".into()))?;
        publisher.publish(message).map_err(create_error)
    }

    fn can_move(&self) -> bool {
        true
    }
}

/// `body/servo_cf` as a `geometry_msgs/WrenchStamped`.
struct Ros2WrenchSink(Mutex<Publisher<msgs::WrenchStamped>>);

impl WrenchSink for Ros2WrenchSink {
    fn send(&self, force_n: Vector3<f64>, torque_nm: Vector3<f64>) -> Result<(), String> {
        super::device::check_wrench_finite(&force_n, &torque_nm).map_err(|e| e.to_string())?;
        let v = |v: Vector3<f64>| msgs::Point {
            x: v.x,
            y: v.y,
            z: v.z,
        };
        let message = msgs::WrenchStamped {
            header: msgs::Header {
                stamp: msgs::Time::now(),
                frame_id: String::new(),
            },
            wrench: msgs::Wrench {
                force: v(force_n),
                torque: v(torque_nm),
            },
        };
        let publisher = self
            .0
            .lock()
            .map_err(|_| "wrench publisher poisoned".to_string())?;
        publisher
            .publish(message)
            .map_err(|e| create_error(e).to_string())
    }
}

impl Drop for Ros2Master {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// An external ROS 2 node's world-frame goals (`ros2-goal`, the seed paper's InterfaceNode):
/// `geometry_msgs/PoseStamped` on `backend.ros.goal_pose_topic` and `std_msgs/Float64` finger
/// openings (m) on `backend.ros.goal_gripper_width_topic`, validated by the link like master
/// samples; the mapping passes them through (`MasterDevice::world_goals`).
pub struct Ros2GoalInput {
    link: Arc<InputLink>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl std::fmt::Debug for Ros2GoalInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros2GoalInput").finish()
    }
}

impl Ros2GoalInput {
    pub fn open(config: &RosConfig, link: Arc<InputLink>) -> Result<Self, DeviceError> {
        let mut builder = DomainParticipantBuilder::new(config.domain_id);
        if config.loopback_only {
            builder = builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
        }
        let participant = builder.build().map_err(create_error)?;
        let context = Context::from_domain_participant(participant).map_err(create_error)?;
        let node_name = NodeName::new("/", &config.node_name).map_err(create_error)?;
        let mut node: Node = context
            .new_node(node_name, NodeOptions::new().enable_rosout(false))
            .map_err(create_error)?;
        let qos = accept_all_reader_qos(config.queue_depth);
        let pose_topic = node
            .create_topic(
                &topic_name(&config.goal_pose_topic)?,
                MessageTypeName::new("geometry_msgs", "PoseStamped"),
                &qos,
            )
            .map_err(create_error)?;
        let width_topic = node
            .create_topic(
                &topic_name(&config.goal_gripper_width_topic)?,
                MessageTypeName::new("std_msgs", "Float64"),
                &qos,
            )
            .map_err(create_error)?;
        let pose: Subscription<msgs::PoseStamped> = node
            .create_subscription(&pose_topic, Some(qos.clone()))
            .map_err(create_error)?;
        let width: Subscription<msgs::Float64> = node
            .create_subscription(&width_topic, Some(qos))
            .map_err(create_error)?;
        link.set_detail(format!(
            "DDS domain {}, reading goals on {}",
            config.domain_id, config.goal_pose_topic
        ));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = std::thread::Builder::new()
            .name("teleop-ros2-goal".into())
            .spawn({
                let (link, stop) = (link.clone(), stop.clone());
                move || goal_loop(node, context, pose, width, &link, &stop)
            })?;
        Ok(Self {
            link,
            stop,
            thread: Some(thread),
        })
    }
}

fn goal_loop(
    node: Node,
    context: Context,
    mut pose: Subscription<msgs::PoseStamped>,
    mut width: Subscription<msgs::Float64>,
    link: &InputLink,
    stop: &AtomicBool,
) {
    let _keep = (node, context);
    let mut poll = match Poll::new() {
        Ok(poll) => poll,
        Err(e) => {
            link.set_detail(format!("ros2: cannot poll: {e}"));
            return;
        }
    };
    if poll
        .registry()
        .register(&mut pose, POSE, Interest::READABLE)
        .is_err()
        || poll
            .registry()
            .register(&mut width, GRIPPER, Interest::READABLE)
            .is_err()
    {
        link.set_detail("ros2: cannot register the readers");
        return;
    }
    let mut events = Events::with_capacity(16);
    let mut last_pose: Option<Instant> = None;
    while !stop.load(Ordering::Relaxed) {
        if poll
            .poll(&mut events, Some(Duration::from_millis(50)))
            .is_err()
        {
            std::thread::sleep(Duration::from_millis(5));
            continue;
        }
        loop {
            match pose.take() {
                Ok(Some((m, _))) => {
                    let received_at = Instant::now();
                    last_pose = Some(received_at);
                    link.set_connected(true);
                    let _ = link.push(pose_input(&m), received_at);
                }
                Ok(None) => break,
                Err(_) => link.reject_malformed(),
            }
        }
        loop {
            match width.take() {
                // the width (m) rides in the gripper sample; the link refuses a NaN
                Ok(Some((m, _))) => {
                    let _ = link.push(
                        RawInput::Gripper {
                            angle_rad: m.data,
                            stamp_secs: super::input::wall_clock_secs(),
                        },
                        Instant::now(),
                    );
                }
                Ok(None) => break,
                Err(_) => link.reject_malformed(),
            }
        }
        if last_pose.is_some_and(|t| t.elapsed() > Duration::from_secs(1)) {
            link.set_connected(false);
        }
    }
}

impl MasterDevice for Ros2GoalInput {
    fn name(&self) -> &'static str {
        "ros2-goal"
    }

    fn link(&self) -> &Arc<InputLink> {
        &self.link
    }

    fn world_goals(&self) -> bool {
        true
    }
}

impl Drop for Ros2GoalInput {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}
