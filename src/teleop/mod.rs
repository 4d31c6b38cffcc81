//! Teleoperation: master devices (raw samples) -> the mapping (frames, scale, clutch, alignment)
//! -> a gripper pose goal and width for the controller (intent).
//!
//! - `input`: raw input events, validation, and the one-sample link a device thread writes to.
//! - `mapping`: the pure master -> gripper mapping (`TeleopMapping::step`).
//! - `haptics`: force feedback, the sim's contact force shaped for the master and sent with
//!   every master pose.
//! - `session`: `Teleop`, a device plus the mapping, with the call the sim loop makes every
//!   physics step: `Teleop::update(now, &robot_world_from_gripper) -> TeleopOutput`.
//! - backends for the MTM: `udp` (sawSocketStreamer), `ros1` (TCPROS), `ros2` (DDS), `replay`;
//!   and `ros1`'s goal mode, an external node's world-frame goals (`MasterDevice::world_goals`).
//! - `delta`: the comparison devices (keyboard, SpaceMouse, gamepad) producing robosuite-style
//!   delta actions.

pub mod config;
pub mod delta;
pub mod device;
pub mod haptics;
pub mod input;
pub mod mapping;
pub mod replay;
#[cfg(feature = "ros1")]
pub mod ros1;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod session;
pub mod udp;
pub mod web;

pub use config::{
    AlignMode, BackendKind, ConfigError, ForceFeedbackConfig, InputLimits, MappingConfig,
    OperatorFramePreset, OperatorPresence, RosTopics, TeleopConfig, TopicPreset, WebConfig,
    WebDevice,
};
pub use device::{DeviceError, MasterDevice};
pub use haptics::{ForceFeedback, HapticStatus, WrenchSink};
pub use input::{
    InputCounters, InputLink, LinkStatus, MasterSnapshot, Pedal, RawInput, RecordLine, Recorder,
    Rejection, TracedInput,
};
pub use mapping::{MappingCounters, TeleopMapping, TeleopOutput, TeleopState};
pub use session::{Teleop, open_device};
