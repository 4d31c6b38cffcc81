//! Teleoperation settings: the mapping (scale, frames, alignment, gripper), input limits, and the
//! backend (UDP port, ROS topic presets), read from a TOML file and overridable field by field.

use std::net::SocketAddr;
use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::spatial::{Se3, quaternion_wxyz_to_matrix, rpy_to_matrix};

/// Everything `teleop` reads from `config/teleop.toml` (every field has a default).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TeleopConfig {
    pub mapping: MappingConfig,
    pub limits: InputLimits,
    pub backend: BackendConfig,
    pub force_feedback: ForceFeedbackConfig,
}

/// Errors reading or checking a configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("bad override '{0}': expected KEY=VALUE with a dotted key, e.g. mapping.scale=0.5")]
    OverrideSyntax(String),
    #[error("invalid setting: {0}")]
    Invalid(String),
}

/// How the operator frame R sits relative to the MTM base frame B (`R_R_B`).
///
/// R has the axes of the monitor camera C as the operator sees the screen: x right, y up, z out of
/// the screen toward the operator (the camera looks along -z, MuJoCo's and OpenGL's convention),
/// so a master motion to the operator's right moves the gripper to the right on the monitor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OperatorFramePreset {
    /// `measured_cp` in the JHU console's `MTML_base` frame: the dVRK's HRSV rotation (rows
    /// [[-1,0,0],[0,0.866,0.5],[0,0.5,-0.866]]: HRSV x left, y up, z away from the user), turned
    /// into R's axes (x right, z toward the operator) by diag(-1, 1, -1).
    Hrsv,
    /// `measured_cp` already expressed in the HRSV frame (the console has its base frame set to
    /// HRSV, `header.frame_id == "HRSV"`): only HRSV -> R's axes, diag(-1, 1, -1).
    HrsvFrame,
    /// B is already R (a test rig, or a device that reports in the camera's axes).
    Identity,
    /// Any rotation: URDF-style roll, pitch, yaw in radians (`Rz(yaw) Ry(pitch) Rx(roll)`).
    Rpy([f64; 3]),
    /// Any rotation: a row-major 3x3 matrix (checked to be a rotation).
    Matrix([[f64; 3]; 3]),
}

/// The HRSV frame's axes (x left, y up, z away) -> the operator frame R's (x right, y up, z toward
/// the operator).
fn operator_from_hrsv() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, -1.0))
}

/// The JHU console's MTML base frame in HRSV (dVRK console configuration; MTMR has the same
/// rotation).
pub fn hrsv_from_mtm_base() -> Matrix3<f64> {
    let (c, s) = (0.866_025_403_784_438_6, 0.5);
    Matrix3::new(-1.0, 0.0, 0.0, 0.0, c, s, 0.0, s, -c)
}

impl OperatorFramePreset {
    /// `R_R_B`, checked to be a proper rotation.
    pub fn operator_from_base(&self) -> Result<Matrix3<f64>, ConfigError> {
        let rotation = match self {
            Self::Hrsv => operator_from_hrsv() * hrsv_from_mtm_base(),
            Self::HrsvFrame => operator_from_hrsv(),
            Self::Identity => Matrix3::identity(),
            Self::Rpy([roll, pitch, yaw]) => rpy_to_matrix(*roll, *pitch, *yaw),
            Self::Matrix(rows) => Matrix3::from_fn(|i, j| rows[i][j]),
        };
        check_rotation(&rotation, 1e-3)
            .map_err(|why| ConfigError::Invalid(format!("operator_frame: {why}")))?;
        Ok(rotation)
    }
}

/// Ok when `rotation` is orthonormal with determinant +1 within `tolerance`.
pub fn check_rotation(rotation: &Matrix3<f64>, tolerance: f64) -> Result<(), String> {
    if !rotation.iter().all(|x| x.is_finite()) {
        return Err("not finite".into());
    }
    let orthogonality = (rotation.transpose() * rotation - Matrix3::identity())
        .abs()
        .max();
    if orthogonality > tolerance {
        return Err(format!(
            "not orthonormal (|R^T R - I| max {orthogonality:.2e})"
        ));
    }
    let det = rotation.determinant();
    if (det - 1.0).abs() > tolerance {
        return Err(format!("determinant {det:.4}, not +1"));
    }
    Ok(())
}

/// A pose in a config file: position (m) and orientation as a quaternion (w, x, y, z).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseConfig {
    pub position_m: [f64; 3],
    pub quaternion_wxyz: [f64; 4],
}

impl PoseConfig {
    pub fn to_se3(&self) -> Result<Se3, ConfigError> {
        let q = self.quaternion_wxyz;
        let norm = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        if !(norm.is_finite() && norm > 1e-9 && self.position_m.iter().all(|x| x.is_finite())) {
            return Err(ConfigError::Invalid(format!(
                "pose {:?} / {:?} is not finite or has a zero quaternion",
                self.position_m, self.quaternion_wxyz
            )));
        }
        Ok(Se3::new(
            quaternion_wxyz_to_matrix(q),
            Vector3::from(self.position_m),
        ))
    }
}

/// Who turns to meet whom when following begins.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AlignMode {
    /// The robot's gripper turns to the master's mapped orientation (the seed paper's way).
    Robot,
    /// The master's wrist is driven to the orientation that maps to the gripper's (`move_cp` on
    /// the MTM, the dVRK's `align_mtm`); the robot holds. Following starts when the operator
    /// lets the wrist get within `start_orientation_tolerance_rad`.
    Master,
}

/// Who says the operator is at the console.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OperatorPresence {
    /// The operator-present input (the coag pedal, or the console's head sensor topic) must be
    /// held; releasing it holds the robot.
    Pedal,
    /// Always present (bench tests, devices without a pedal).
    Always,
}

/// The pose mapping and its start/clutch/gripper behaviour.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MappingConfig {
    /// lambda: gripper displacement per master displacement (> 0). The dVRK's PSM default is
    /// 0.2; the Panda's workspace is larger than the MTM's, so 1.0 here.
    pub scale: f64,
    /// `R_R_B`: the operator frame relative to the MTM base frame.
    pub operator_frame: OperatorFramePreset,
    /// `W_X_C`: the monitor camera in the sim world (camera looks along its -z, x right, y up).
    /// The default looks at the table from the front, like robosuite's frontview, level.
    pub world_from_camera: PoseConfig,
    /// Extra constant rotation `M_R_G` from the MTM tip frame to the gripper frame, roll/pitch/yaw
    /// (rad). The seed paper's mapping is `C_R_G = R_R_B B_R_M` (zero here); a non-zero value lets
    /// a natural hand pose command a gripper that points down.
    pub tip_from_gripper_rpy_rad: [f64; 3],
    /// Translation only: the gripper keeps the orientation it had when following began.
    pub rotation_locked: bool,
    /// Following starts when the gripper's orientation is within this of the master's (rad); the
    /// dVRK uses 5 degrees.
    pub start_orientation_tolerance_rad: f64,
    /// While aligning, the commanded gripper orientation turns toward the master's at most this
    /// fast (rad/s).
    pub alignment_rate_rad_per_s: f64,
    /// Alignment lasts at most this long (s): then following begins with the orientation offset
    /// reached kept (relative orientation, as the dVRK's teleop does with `align_mtm` off), so an
    /// orientation the robot cannot reach never leaves the operator waiting. The offset is shown
    /// with the state.
    pub alignment_timeout_secs: f64,
    /// Who gates following.
    pub operator_presence: OperatorPresence,
    /// Who turns at engagement: "robot" (the gripper turns to the master) or "master" (the
    /// MTM's wrist is driven to the gripper's mapped orientation, as the dVRK does).
    pub align: AlignMode,
    /// Axis-aligned workspace box for the gripper target, world frame, metres (min corner).
    pub workspace_min_m: [f64; 3],
    /// Max corner of the workspace box, metres.
    pub workspace_max_m: [f64; 3],
    /// Master gripper angle that maps to a closed Panda gripper (rad).
    pub gripper_closed_angle_rad: f64,
    /// Master gripper angle that maps to a fully open Panda gripper (rad, dVRK: 60 deg).
    pub gripper_open_angle_rad: f64,
    /// Panda finger opening at `gripper_open_angle_rad` (m).
    pub gripper_max_width_m: f64,
    /// After (re)engaging, the width moves at most this fast until it meets the master's (m/s).
    /// The dVRK moves the PSM jaw at 36 deg/s over a 60 deg range: 0.6 of the range per second.
    pub gripper_rate_limit_m_per_s: f64,
    /// The width has met the master's when within this (m; the dVRK's 2 deg of 60 deg).
    pub gripper_match_tolerance_m: f64,
}

impl Default for MappingConfig {
    fn default() -> Self {
        Self {
            scale: 1.0,
            operator_frame: OperatorFramePreset::Hrsv,
            // In front of the table (+x), at 1.45 m, level, looking along -x: camera x = world +y
            // (the viewer's right), camera y = world z, camera z = world x; quaternion
            // (0.5, 0.5, 0.5, 0.5).
            world_from_camera: PoseConfig {
                position_m: [1.6, 0.0, 1.45],
                quaternion_wxyz: [0.5, 0.5, 0.5, 0.5],
            },
            tip_from_gripper_rpy_rad: [0.0, 0.0, 0.0],
            rotation_locked: false,
            start_orientation_tolerance_rad: 5f64.to_radians(),
            alignment_rate_rad_per_s: 1.5,
            alignment_timeout_secs: 1.2,
            operator_presence: OperatorPresence::Pedal,
            align: AlignMode::Robot,
            workspace_min_m: [-0.6, -0.6, 0.80],
            workspace_max_m: [0.6, 0.6, 1.6],
            gripper_closed_angle_rad: 0.0,
            gripper_open_angle_rad: 60f64.to_radians(),
            gripper_max_width_m: 0.08,
            gripper_rate_limit_m_per_s: 0.048,
            gripper_match_tolerance_m: 0.08 * 2.0 / 60.0,
        }
    }
}

impl MappingConfig {
    /// Checks every value; the mapping is only built from a checked config.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |what: &str| Err(ConfigError::Invalid(what.to_string()));
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return bad("mapping.scale must be finite and > 0");
        }
        self.operator_frame.operator_from_base()?;
        self.world_from_camera.to_se3()?;
        if !self.tip_from_gripper_rpy_rad.iter().all(|x| x.is_finite()) {
            return bad("mapping.tip_from_gripper_rpy_rad must be finite");
        }
        if !(self.start_orientation_tolerance_rad > 0.0
            && self.start_orientation_tolerance_rad < std::f64::consts::PI)
        {
            return bad("mapping.start_orientation_tolerance_rad must be in (0, pi)");
        }
        if !(self.alignment_rate_rad_per_s.is_finite() && self.alignment_rate_rad_per_s > 0.0) {
            return bad("mapping.alignment_rate_rad_per_s must be > 0");
        }
        if !(self.alignment_timeout_secs.is_finite() && self.alignment_timeout_secs >= 0.0) {
            return bad("mapping.alignment_timeout_secs must be finite and >= 0");
        }
        for k in 0..3 {
            let (lo, hi) = (self.workspace_min_m[k], self.workspace_max_m[k]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return bad("mapping.workspace_min_m must be below workspace_max_m on every axis");
            }
        }
        if !(self.gripper_open_angle_rad - self.gripper_closed_angle_rad).is_normal()
            || self.gripper_open_angle_rad <= self.gripper_closed_angle_rad
        {
            return bad("mapping.gripper_open_angle_rad must exceed gripper_closed_angle_rad");
        }
        if !(self.gripper_max_width_m.is_finite() && self.gripper_max_width_m > 0.0) {
            return bad("mapping.gripper_max_width_m must be > 0");
        }
        if !(self.gripper_rate_limit_m_per_s.is_finite() && self.gripper_rate_limit_m_per_s > 0.0) {
            return bad("mapping.gripper_rate_limit_m_per_s must be > 0");
        }
        if !(self.gripper_match_tolerance_m.is_finite() && self.gripper_match_tolerance_m >= 0.0) {
            return bad("mapping.gripper_match_tolerance_m must be >= 0");
        }
        Ok(())
    }
}

/// Force feedback: the simulated gripper's contact force, felt at the master's tip. Off unless
/// `force_feedback.enabled = true` (`--set force_feedback.enabled=true`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ForceFeedbackConfig {
    pub enabled: bool,
    /// Master force per unit of simulated force (the motion scale's counterpart).
    pub scale: f64,
    /// First-order low-pass on the scaled force, Hz (contact forces at 500 Hz are spiky).
    pub cutoff_hz: f64,
    /// The force sent never exceeds this norm, N (an MTM renders up to ~5 N comfortably).
    pub max_force_n: f64,
    /// The force sent changes by at most this much per second, N/s: engaging ramps up, a sudden
    /// contact arrives within a few milliseconds but never as a step.
    pub max_rate_n_per_s: f64,
}

impl Default for ForceFeedbackConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            scale: 0.2,
            cutoff_hz: 15.0,
            max_force_n: 3.0,
            max_rate_n_per_s: 100.0,
        }
    }
}

impl ForceFeedbackConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |what: &str| Err(ConfigError::Invalid(what.to_string()));
        if !(self.scale.is_finite() && self.scale >= 0.0) {
            return bad("force_feedback.scale must be finite and >= 0");
        }
        if !(self.cutoff_hz.is_finite() && self.cutoff_hz > 0.0) {
            return bad("force_feedback.cutoff_hz must be > 0");
        }
        if !(self.max_force_n.is_finite() && self.max_force_n >= 0.0) {
            return bad("force_feedback.max_force_n must be finite and >= 0");
        }
        if !(self.max_rate_n_per_s.is_finite() && self.max_rate_n_per_s > 0.0) {
            return bad("force_feedback.max_rate_n_per_s must be > 0");
        }
        Ok(())
    }
}

/// What input is rejected, and when it is too old to use.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InputLimits {
    /// The robot holds when the newest accepted pose is older than this (s).
    pub input_timeout_secs: f64,
    /// A pose farther than this from the previous accepted one is rejected as a jump (m).
    pub max_jump_m: f64,
    /// ... unless this many consecutive samples agree with the new place: then it is accepted as
    /// a relocation, and the mapping re-anchors (no robot jump).
    pub jump_confirm_samples: u32,
    /// A rotation is rejected when `|R^T R - I|` or `|det R - 1|` exceeds this.
    pub orthonormal_tolerance: f64,
}

impl Default for InputLimits {
    fn default() -> Self {
        Self {
            input_timeout_secs: 0.1,
            max_jump_m: 0.05,
            jump_confirm_samples: 5,
            orthonormal_tolerance: 1e-3,
        }
    }
}

impl InputLimits {
    /// `input_timeout_secs` as a Duration (an unchecked bad value becomes 1 s, never a panic).
    pub fn input_timeout(&self) -> std::time::Duration {
        std::time::Duration::try_from_secs_f64(self.input_timeout_secs)
            .unwrap_or(std::time::Duration::from_secs(1))
            .min(std::time::Duration::from_secs(3600))
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.input_timeout_secs > 0.0 && self.input_timeout_secs <= 3600.0) {
            return Err(ConfigError::Invalid(
                "limits.input_timeout_secs must be in (0, 3600]".into(),
            ));
        }
        if !(self.max_jump_m.is_finite() && self.max_jump_m > 0.0) {
            return Err(ConfigError::Invalid("limits.max_jump_m must be > 0".into()));
        }
        if self.jump_confirm_samples == 0 {
            return Err(ConfigError::Invalid(
                "limits.jump_confirm_samples must be >= 1".into(),
            ));
        }
        if !(self.orthonormal_tolerance.is_finite() && self.orthonormal_tolerance > 0.0) {
            return Err(ConfigError::Invalid(
                "limits.orthonormal_tolerance must be > 0".into(),
            ));
        }
        Ok(())
    }
}

/// Which master input to open.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BackendKind {
    Udp,
    Ros1,
    Ros2,
    Replay,
    /// An external ROS 1 node's world-frame goals (the seed paper's InterfaceNode).
    Ros1Goal,
    /// The same over ROS 2.
    Ros2Goal,
    /// A phone or VR controller through WebXR in its browser (`backend.web`).
    Web,
}

/// The backend and its connection settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BackendConfig {
    pub kind: BackendKind,
    pub udp: UdpConfig,
    pub ros: RosConfig,
    pub web: WebConfig,
    /// For `replay`: the recorded stream file.
    pub replay_file: String,
}

impl Default for BackendConfig {
    fn default() -> Self {
        Self {
            kind: BackendKind::Udp,
            udp: UdpConfig::default(),
            ros: RosConfig::default(),
            web: WebConfig::default(),
            replay_file: String::new(),
        }
    }
}

/// sawSocketStreamer input.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UdpConfig {
    /// Where we listen; loopback unless set otherwise (MTML streams to 48054, MTMR to 48055).
    pub bind: String,
    /// JSON key of the pose datagrams.
    pub pose_key: String,
    /// JSON key of the gripper joint-state datagrams.
    pub gripper_key: String,
    /// JSON keys of pedal events.
    pub clutch_key: String,
    pub operator_present_key: String,
    /// SCHED_FIFO priority (1-99) of the receiving thread, which also sends the force feedback,
    /// so that a loaded machine does not delay a clutch's zero by a scheduler slice (the dVRK's
    /// own loops run real-time). 0: normal scheduling. Needs CAP_SYS_NICE or an rtprio limit
    /// (/etc/security/limits.d); where refused, normal scheduling and the status says why.
    pub realtime_priority: u8,
}

impl Default for UdpConfig {
    fn default() -> Self {
        Self {
            bind: "127.0.0.1:48054".into(),
            pose_key: "measured_cp".into(),
            gripper_key: "gripper/measured_js".into(),
            clutch_key: "clutch".into(),
            operator_present_key: "coag".into(),
            realtime_priority: 0,
        }
    }
}

impl UdpConfig {
    pub fn bind_addr(&self) -> Result<SocketAddr, ConfigError> {
        if self.realtime_priority > 99 {
            return Err(ConfigError::Invalid(format!(
                "backend.udp.realtime_priority {} (1-99, or 0 for normal scheduling)",
                self.realtime_priority
            )));
        }
        self.bind
            .parse()
            .map_err(|e| ConfigError::Invalid(format!("backend.udp.bind '{}': {e}", self.bind)))
    }
}

/// Which WebXR device the web page asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WebDevice {
    /// A VR headset's controller (`immersive-vr`): trigger -> gripper, grip button -> move.
    Vr,
    /// A phone held as the controller (`immersive-ar`, the phone's own pose): an on-screen
    /// hold-to-move button and a gripper slider.
    Phone,
}

impl WebDevice {
    pub fn name(self) -> &'static str {
        match self {
            WebDevice::Vr => "vr",
            WebDevice::Phone => "phone",
        }
    }

    /// The WebXR session mode the page requests.
    pub fn xr_mode(self) -> &'static str {
        match self {
            WebDevice::Vr => "immersive-vr",
            WebDevice::Phone => "immersive-ar",
        }
    }
}

/// The phone / VR input: an HTTPS page and a WebSocket the device's browser streams WebXR
/// poses over (`teleop::web`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WebConfig {
    /// Where the server listens: loopback unless set otherwise. A phone on the LAN needs an
    /// explicit address (`0.0.0.0:8443`, or this machine's LAN address); a USB-connected phone or
    /// Quest reaches loopback through `adb reverse tcp:8443 tcp:8443`.
    pub bind: String,
    /// Which device the page asks for (`--input phone|vr` sets it).
    pub device: WebDevice,
    /// HTTPS with a self-signed certificate (WebXR needs a secure context). Off: plain HTTP,
    /// which browsers treat as secure only at `http://localhost` (the `adb reverse` path).
    pub tls: bool,
    /// Where the certificate and its key are kept (made once, reused); empty: the user's config
    /// directory (`$XDG_CONFIG_HOME/ds4d/web-tls`, else `~/.config/ds4d/web-tls`).
    pub cert_dir: String,
    /// The host name or address the phone opens (in the shown URL and the certificate); empty:
    /// the bound address, or for `0.0.0.0` this machine's address on its default route.
    pub public_host: String,
    /// Longer messages are refused and close the connection (bytes).
    pub max_message_bytes: usize,
    /// Messages beyond this rate are dropped and counted (per second; XR frames come at 60-120).
    pub max_rate_hz: f64,
}

impl Default for WebConfig {
    fn default() -> Self {
        Self {
            bind: "127.0.0.1:8443".into(),
            device: WebDevice::Vr,
            tls: true,
            cert_dir: String::new(),
            public_host: String::new(),
            max_message_bytes: 1024,
            max_rate_hz: 250.0,
        }
    }
}

impl WebConfig {
    pub fn bind_addr(&self) -> Result<SocketAddr, ConfigError> {
        if !(64..=65_536).contains(&self.max_message_bytes) {
            return Err(ConfigError::Invalid(format!(
                "backend.web.max_message_bytes {} (64-65536)",
                self.max_message_bytes
            )));
        }
        if !(self.max_rate_hz.is_finite() && (1.0..=10_000.0).contains(&self.max_rate_hz)) {
            return Err(ConfigError::Invalid(format!(
                "backend.web.max_rate_hz {} (1-10000)",
                self.max_rate_hz
            )));
        }
        self.bind
            .parse()
            .map_err(|e| ConfigError::Invalid(format!("backend.web.bind '{}': {e}", self.bind)))
    }
}

/// dVRK software generations whose topic names differ.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TopicPreset {
    /// dVRK 1.x: `/dvrk/MTML/position_cartesian_current`, `/dvrk/footpedals/clutch`, ...
    Dvrk1,
    /// dVRK 2.0 - 2.2: CRTK names, pedals under `/footpedals/`, coag as operator present.
    Dvrk2_0,
    /// dVRK 2.4: CRTK names, `/console/clutch` and `/console/operator_present`.
    Dvrk2_4,
}

/// ROS topic names (ROS 1 and ROS 2 use the same names since dVRK 2.3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RosTopics {
    pub measured_cp: String,
    pub gripper_measured_js: String,
    pub clutch: String,
    pub operator_present: String,
    pub use_gravity_compensation: String,
    pub body_servo_cf: String,
    /// `body_servo_cf` takes a WrenchStamped (dVRK 2.x) rather than a Wrench (1.x).
    pub body_servo_cf_stamped: bool,
    /// Moves the master's tip to a pose (`mapping.align = "master"`): `move_cp`, a PoseStamped
    /// (dVRK 2.x), or `set_position_goal_cartesian`, a Pose (1.x).
    pub move_cp: String,
    /// `move_cp` takes a PoseStamped (dVRK 2.x) rather than a Pose (1.x).
    pub move_cp_stamped: bool,
}

impl Default for RosTopics {
    fn default() -> Self {
        Self::preset(TopicPreset::Dvrk2_0, "MTML", "")
    }
}

impl RosTopics {
    /// Topic names of a dVRK generation for one arm (`MTML` / `MTMR`); `console` names the 2.4
    /// console namespace (`console`, or e.g. `console1` in the JHU configuration).
    pub fn preset(preset: TopicPreset, arm: &str, console: &str) -> Self {
        let console = if console.is_empty() {
            "console"
        } else {
            console
        };
        match preset {
            TopicPreset::Dvrk1 => Self {
                measured_cp: format!("/dvrk/{arm}/position_cartesian_current"),
                gripper_measured_js: format!("/dvrk/{arm}/state_gripper_current"),
                clutch: "/dvrk/footpedals/clutch".into(),
                operator_present: "/dvrk/footpedals/coag".into(),
                use_gravity_compensation: format!("/dvrk/{arm}/set_gravity_compensation"),
                body_servo_cf: format!("/dvrk/{arm}/set_wrench_body"),
                body_servo_cf_stamped: false,
                move_cp: format!("/dvrk/{arm}/set_position_goal_cartesian"),
                move_cp_stamped: false,
            },
            TopicPreset::Dvrk2_0 => Self {
                measured_cp: format!("/{arm}/measured_cp"),
                gripper_measured_js: format!("/{arm}/gripper/measured_js"),
                clutch: "/footpedals/clutch".into(),
                operator_present: "/footpedals/coag".into(),
                use_gravity_compensation: format!("/{arm}/use_gravity_compensation"),
                body_servo_cf: format!("/{arm}/body/servo_cf"),
                body_servo_cf_stamped: true,
                move_cp: format!("/{arm}/move_cp"),
                move_cp_stamped: true,
            },
            TopicPreset::Dvrk2_4 => Self {
                measured_cp: format!("/{arm}/measured_cp"),
                gripper_measured_js: format!("/{arm}/gripper/measured_js"),
                clutch: format!("/{console}/clutch"),
                operator_present: format!("/{console}/operator_present"),
                use_gravity_compensation: format!("/{arm}/use_gravity_compensation"),
                body_servo_cf: format!("/{arm}/body/servo_cf"),
                body_servo_cf_stamped: true,
                move_cp: format!("/{arm}/move_cp"),
                move_cp_stamped: true,
            },
        }
    }
}

/// ROS connection settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RosConfig {
    /// A preset fills `topics` when the file does not name them; explicit topic names win.
    pub preset: TopicPreset,
    pub arm: String,
    /// dVRK 2.4's console namespace (empty: `console`).
    pub console: String,
    pub topics: Option<RosTopics>,
    /// ROS 1 master.
    pub master_uri: String,
    pub node_name: String,
    /// ROS 2 (DDS) domain.
    pub domain_id: u16,
    /// ROS 2: advertise and multicast only on loopback (127.0.0.1).
    pub loopback_only: bool,
    /// Ask the console to hold the arm's weight on connect.
    pub request_gravity_compensation: bool,
    /// Transport queue depth per topic, samples (a full queue drops, counted as lost).
    pub queue_depth: usize,
    /// How often the ROS 1 backend checks that the master still knows us (s).
    pub master_check_period_secs: f64,
    /// `ros1-goal` / `ros2-goal`: world-frame gripper goals (`geometry_msgs/PoseStamped`).
    pub goal_pose_topic: String,
    /// `ros1-goal` / `ros2-goal`: finger opening goals, m (`std_msgs/Float64`).
    pub goal_gripper_width_topic: String,
}

impl Default for RosConfig {
    fn default() -> Self {
        Self {
            preset: TopicPreset::Dvrk2_0,
            arm: "MTML".into(),
            console: String::new(),
            topics: None,
            master_uri: "http://localhost:11311".into(),
            node_name: "ds4d_teleop".into(),
            domain_id: 0,
            loopback_only: true,
            request_gravity_compensation: true,
            queue_depth: 1000,
            master_check_period_secs: 0.5,
            goal_pose_topic: "/ds4d/goal_pose".into(),
            goal_gripper_width_topic: "/ds4d/goal_gripper_width".into(),
        }
    }
}

impl RosConfig {
    /// The topics in use: explicit names, or the preset's.
    pub fn resolved_topics(&self) -> RosTopics {
        self.topics
            .clone()
            .unwrap_or_else(|| RosTopics::preset(self.preset, &self.arm, &self.console))
    }
}

impl TeleopConfig {
    /// Reads a TOML file (missing fields take their defaults) and checks it.
    pub fn from_toml_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        let config = Self::from_toml_str(&text).map_err(|e| match e {
            ConfigError::Parse { message, .. } => ConfigError::Parse {
                path: path.display().to_string(),
                message,
            },
            other => other,
        })?;
        Ok(config)
    }

    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: "<text>".into(),
            message: e.to_string(),
        })?;
        config.validate()?;
        Ok(config)
    }

    /// The defaults for a phone or VR controller (`backend.web`): WebXR's reference space
    /// already has the operator frame's axes when the operator starts the session facing the
    /// monitor (x right, y up, z toward the operator), and the device's orientation is taken
    /// relative to the gripper's from the moment following begins (nobody can line a phone up
    /// with a gripper: `alignment_timeout_secs = 0`).
    pub fn for_web(device: WebDevice) -> Self {
        let mut config = Self::default();
        config.select_web(device);
        config.mapping.operator_frame = OperatorFramePreset::Identity;
        config.mapping.alignment_timeout_secs = 0.0;
        config
    }

    /// The web backend for `device`.
    fn select_web(&mut self, device: WebDevice) {
        self.backend.kind = BackendKind::Web;
        self.backend.web.device = device;
    }

    /// `path`'s settings, else the defaults (for a phone or VR controller the web defaults,
    /// `for_web`); with `web`, the web backend for that device either way.
    pub fn from_file_or_defaults(
        path: Option<&Path>,
        web: Option<WebDevice>,
    ) -> Result<Self, ConfigError> {
        let mut config = match (path, web) {
            (Some(path), _) => Self::from_toml_file(path)?,
            (None, Some(device)) => Self::for_web(device),
            (None, None) => Self::default(),
        };
        if let Some(device) = web {
            config.select_web(device);
        }
        Ok(config)
    }

    /// These settings for a phone or VR controller: the web backend for `device`, and where the
    /// operator frame is still the dVRK console's (`hrsv`, the MTM default: an XR device never
    /// reports in it) the web defaults' frame and relative orientation (`for_web`).
    pub fn web_variant(&self, device: WebDevice) -> Self {
        let mut config = self.clone();
        config.select_web(device);
        if config.mapping.operator_frame == OperatorFramePreset::Hrsv {
            let web = Self::for_web(device);
            config.mapping.operator_frame = web.mapping.operator_frame;
            config.mapping.alignment_timeout_secs = web.mapping.alignment_timeout_secs;
        }
        config
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        self.mapping.validate()?;
        self.limits.validate()?;
        self.force_feedback.validate()?;
        if self.backend.ros.queue_depth == 0 {
            return Err(ConfigError::Invalid(
                "backend.ros.queue_depth must be >= 1".into(),
            ));
        }
        self.backend.web.bind_addr()?;
        let period = self.backend.ros.master_check_period_secs;
        if !(period > 0.0 && period <= 3600.0) {
            return Err(ConfigError::Invalid(
                "backend.ros.master_check_period_secs must be in (0, 3600]".into(),
            ));
        }
        Ok(())
    }

    /// Applies command-line overrides `KEY=VALUE`, where KEY is a dotted path into the file's
    /// tables (`mapping.scale=0.5`, `backend.kind="ros1"`, `mapping.operator_frame="identity"`)
    /// and VALUE is a TOML value (a bare word is taken as a string).
    pub fn apply_overrides(&mut self, overrides: &[String]) -> Result<(), ConfigError> {
        if overrides.is_empty() {
            return Ok(());
        }
        let mut tree = toml::Value::try_from(&*self)
            .map_err(|e| ConfigError::Invalid(format!("cannot serialise the config: {e}")))?;
        for entry in overrides {
            let (key, value) = entry
                .split_once('=')
                .ok_or_else(|| ConfigError::OverrideSyntax(entry.clone()))?;
            let value = parse_toml_value(value.trim());
            let mut node = &mut tree;
            let parts: Vec<&str> = key.trim().split('.').collect();
            for (i, part) in parts.iter().enumerate() {
                let table = node
                    .as_table_mut()
                    .ok_or_else(|| ConfigError::OverrideSyntax(entry.clone()))?;
                if i + 1 == parts.len() {
                    table.insert((*part).to_string(), value.clone());
                    break;
                }
                node = table
                    .entry((*part).to_string())
                    .or_insert_with(|| toml::Value::Table(toml::map::Map::new()));
            }
        }
        let updated: Self = tree
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Parse {
                path: "command-line overrides".into(),
                message: e.to_string(),
            })?;
        updated.validate()?;
        *self = updated;
        Ok(())
    }
}

/// A TOML value from the command line; anything that is not valid TOML becomes a string.
fn parse_toml_value(text: &str) -> toml::Value {
    let wrapped = format!("v = {text}");
    match toml::from_str::<toml::Table>(&wrapped) {
        Ok(mut table) => table
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(text.to_string())),
        Err(_) => toml::Value::String(text.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_rotations_and_hrsv_maps_base_x_to_operator_right() {
        for preset in [
            OperatorFramePreset::Hrsv,
            OperatorFramePreset::HrsvFrame,
            OperatorFramePreset::Identity,
        ] {
            preset.operator_from_base().unwrap();
        }
        let r = OperatorFramePreset::Hrsv.operator_from_base().unwrap();
        // rows [[1,0,0],[0,0.866,0.5],[0,-0.5,0.866]]: a -30 deg turn about x
        let expected = crate::spatial::rotation_about_axis(&Vector3::x(), -30f64.to_radians());
        assert!((r - expected).norm() < 1e-12, "{r}");
    }

    #[test]
    fn overrides_change_nested_fields_and_are_validated() {
        let mut config = TeleopConfig::default();
        config
            .apply_overrides(&[
                "mapping.scale=0.25".into(),
                "mapping.operator_frame=identity".into(),
                "backend.kind=ros1".into(),
                "backend.ros.preset=dvrk2-4".into(),
            ])
            .unwrap();
        assert_eq!(config.mapping.scale, 0.25);
        assert_eq!(config.mapping.operator_frame, OperatorFramePreset::Identity);
        assert_eq!(config.backend.kind, BackendKind::Ros1);
        assert_eq!(
            config.backend.ros.resolved_topics().clutch,
            "/console/clutch"
        );
        assert!(
            config
                .apply_overrides(&["mapping.scale=-1".into()])
                .is_err()
        );
        assert!(config.apply_overrides(&["nonsense".into()]).is_err());
        assert_eq!(
            config.mapping.scale, 0.25,
            "a failed override changes nothing"
        );
    }

    #[test]
    fn shipped_example_config_parses_to_the_defaults_it_documents() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/teleop.toml");
        let config = TeleopConfig::from_toml_file(&path).unwrap();
        assert_eq!(config, TeleopConfig::default());
    }

    #[test]
    fn the_web_defaults_and_their_checks() {
        let web = TeleopConfig::for_web(WebDevice::Phone);
        assert_eq!(web.backend.kind, BackendKind::Web);
        assert_eq!(web.backend.web.device.xr_mode(), "immersive-ar");
        assert_eq!(web.mapping.operator_frame, OperatorFramePreset::Identity);
        assert_eq!(web.mapping.alignment_timeout_secs, 0.0);
        assert!(
            web.backend.web.bind.starts_with("127.0.0.1:"),
            "loopback by default"
        );
        assert!(web.backend.web.tls);
        web.validate().unwrap();
        // an MTM file's console frame is not an XR device's: replaced; an explicit one kept
        let variant = TeleopConfig::default().web_variant(WebDevice::Vr);
        assert_eq!(
            variant.mapping.operator_frame,
            OperatorFramePreset::Identity
        );
        assert_eq!(variant.backend.web.device, WebDevice::Vr);
        let mut rpy = TeleopConfig::default();
        rpy.mapping.operator_frame = OperatorFramePreset::Rpy([0.0, 0.0, 0.5]);
        assert_eq!(
            rpy.web_variant(WebDevice::Vr).mapping.operator_frame,
            OperatorFramePreset::Rpy([0.0, 0.0, 0.5])
        );
        for (key, why) in [
            ("backend.web.max_message_bytes=10", "max_message_bytes"),
            ("backend.web.max_rate_hz=0.5", "max_rate_hz"),
            ("backend.web.bind=\"nowhere\"", "backend.web.bind"),
        ] {
            let mut bad = TeleopConfig::for_web(WebDevice::Vr);
            let error = bad
                .apply_overrides(&[key.to_string()])
                .and_then(|_| bad.validate())
                .unwrap_err()
                .to_string();
            assert!(error.contains(why), "{key}: {error}");
        }
    }

    #[test]
    fn topic_presets_name_each_generation() {
        let t1 = RosTopics::preset(TopicPreset::Dvrk1, "MTMR", "");
        assert_eq!(t1.measured_cp, "/dvrk/MTMR/position_cartesian_current");
        let t24 = RosTopics::preset(TopicPreset::Dvrk2_4, "MTML", "console1");
        assert_eq!(t24.operator_present, "/console1/operator_present");
        assert_eq!(t24.gripper_measured_js, "/MTML/gripper/measured_js");
    }
}
