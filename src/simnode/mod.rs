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
//! | `<ns>/<camera>/image_raw` | `sensor_msgs/Image` | each camera (feature `gui`), `rgb8`, at `camera_rate_hz`, frame `<camera>_optical_frame` |
//! | `<ns>/<camera>/camera_info` | `sensor_msgs/CameraInfo` | its pinhole intrinsics (no distortion), with every image |
//!
//! The cameras are drawn on a third thread (`simnode-cameras`, [`cameras`]) from the newest
//! frame's joint positions and task body poses, with the offscreen renderer that draws dataset
//! images, so rendering slows neither the simulation nor the state topics; the optical frames
//! (x right, y down, z forward) go on `/tf` with each image.
//!
//! ROS 1: connecting waits for the ROS master (retrying every `retry_secs`; one attempt, the
//! node and all its publishers registered, has 5 s, so a master that accepts and never answers
//! is retried too, and the status names the attempt and why the last one failed); a master
//! that goes away makes the node reconnect. ROS 2: a DDS participant on `domain_id` (loopback only unless
//! `loopback_only = false`), the same names and types. Nothing received over ROS reaches this
//! module.

#[cfg(all(feature = "gui", any(feature = "ros1", feature = "ros2")))]
pub mod cameras;
#[cfg(any(feature = "ros1", feature = "ros2"))]
mod node;
#[cfg(feature = "ros1")]
mod ros1;
#[cfg(feature = "ros2")]
mod ros2;

#[cfg(any(feature = "ros1", feature = "ros2"))]
pub use node::*;

/// Which ROS the node speaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SimNodeBackend {
    Ros1,
    Ros2,
}

/// What a command line asks of the node (`--publish-ros1|--publish-ros2`, the rates, the image
/// size); the ROS endpoints come from the teleop settings' `backend.ros`.
#[derive(Clone, Debug, PartialEq)]
pub struct PublishOptions {
    pub backend: SimNodeBackend,
    pub rate_hz: f64,
    pub camera_rate_hz: f64,
    pub camera_width: u32,
    pub camera_height: u32,
}

/// What the node has done, for the UI and tests.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct SimNodeStatus {
    pub connected: bool,
    pub frames_published: u64,
    pub detail: String,
    /// Camera frames published (every camera's image and info once each).
    pub images_published: u64,
    /// Camera periods (1 / `camera_rate_hz`) in which no drawing started because the last one
    /// was still running or the drawing thread (nice +10) was not scheduled: the machine could
    /// not hold the camera rate. 0 when it kept up.
    pub camera_ticks_missed: u64,
    /// The cameras' state: off, drawing, or why they could not start.
    pub cameras: String,
}
