//! `Teleop`: a master device plus the mapping; the sim loop calls `update` once per physics step.

use std::time::Instant;

use nalgebra::Vector3;

use super::config::{BackendKind, TeleopConfig};
use super::device::{DeviceError, MasterDevice};
use super::haptics::{ForceFeedback, HapticStatus};
use super::input::{InputLink, LinkStatus};
use super::mapping::{TeleopMapping, TeleopOutput};
use crate::spatial::Se3;

/// A running teleoperation input. In the sim loop, once per physics step (2 ms):
///
/// ```no_run
/// # use ds4d::spatial::Se3;
/// # use ds4d::teleop::{Teleop, TeleopConfig};
/// # fn measured_world_from_gripper() -> Se3 { Se3::identity() }
/// let mut teleop = Teleop::open(&TeleopConfig::default())?;
/// let now = std::time::Instant::now(); // wall clock: input arrives in real time
/// let out = teleop.update(now, &measured_world_from_gripper());
/// // osc.set_goal(out.world_from_gripper_goal); gripper target: out.gripper_width_m;
/// // the UI shows out.state.reason() and teleop.status(now)
/// # Ok::<(), ds4d::teleop::DeviceError>(())
/// ```
///
/// `now` must be the wall clock (`Instant::now()`): staleness compares it with receive times,
/// and the alignment and gripper rate limits use the time between successive calls.
#[derive(Debug)]
pub struct Teleop {
    device: Box<dyn MasterDevice>,
    mapping: TeleopMapping,
    /// Some when `force_feedback.enabled` and the device can send wrenches.
    force_feedback: Option<ForceFeedback>,
    /// The master goal last sent with `move_tip` during this alignment (`align = "master"`).
    master_goal_sent: Option<Se3>,
    /// `move_tip` failures (each alignment logs its first).
    pub move_failures: u64,
}

impl Teleop {
    /// Opens the configured backend and builds the mapping.
    pub fn open(config: &TeleopConfig) -> Result<Self, DeviceError> {
        // a recorded stream cannot be moved: say so before opening it
        if config.mapping.align == super::config::AlignMode::Master
            && config.backend.kind == BackendKind::Replay
        {
            return Err(DeviceError::CannotMove);
        }
        let device = open_device(config)?;
        Self::with_device(device, config)
    }

    /// The mapping over a device opened elsewhere.
    pub fn with_device(
        device: Box<dyn MasterDevice>,
        config: &TeleopConfig,
    ) -> Result<Self, DeviceError> {
        let mapping = TeleopMapping::new(config.mapping.clone(), &config.limits)?;
        if config.mapping.align == super::config::AlignMode::Master && !device.can_move() {
            return Err(DeviceError::CannotMove);
        }
        let force_feedback = if config.force_feedback.enabled {
            let sink = device.wrench_sink().ok_or(DeviceError::NoForceFeedback)?;
            device.link().set_wrench_sink(Some(sink));
            Some(ForceFeedback::new(config.force_feedback.clone()))
        } else {
            None
        };
        Ok(Self {
            device,
            mapping,
            force_feedback,
            master_goal_sent: None,
            move_failures: 0,
        })
    }

    /// Whether simulated forces are sent to the master (`force_feedback.enabled`).
    pub fn force_feedback_enabled(&self) -> bool {
        self.force_feedback.is_some()
    }

    /// Force feedback, once per physics step after the physics: `world_force_n` is the force
    /// the simulation put on the robot's gripper (contacts, a grasped object's load). Shaped by
    /// [`ForceFeedback`] and rendered only while following; the device thread sends it in the
    /// tip frame with each master pose. Does nothing unless force feedback is enabled.
    pub fn feed_force(&mut self, now: Instant, world_force_n: &Vector3<f64>) {
        let following = self.mapping.state() == super::mapping::TeleopState::Following;
        let base_from_world = self.mapping.base_from_world_rotation();
        if let Some(ff) = self.force_feedback.as_mut() {
            let target = ff.step(now, &base_from_world, world_force_n, following);
            self.device.link().set_haptic_target(target);
        }
    }

    /// What the master was last sent (all zeros and `outlet: false` without force feedback).
    pub fn haptic_status(&self) -> HapticStatus {
        self.device.link().haptic_status()
    }

    /// The shaping state (None without force feedback): clamped, NaN inputs seen.
    pub fn force_feedback(&self) -> Option<&ForceFeedback> {
        self.force_feedback.as_ref()
    }

    /// One physics step: reads the newest master state (no waiting) and maps it, given the
    /// robot's measured gripper pose `W_X_G`. Hand `world_from_gripper_goal` to
    /// `OperationalSpaceController::set_goal` and `gripper_width_m` to the finger controller.
    pub fn update(&mut self, now: Instant, robot_world_from_gripper: &Se3) -> TeleopOutput {
        let master = self.device.link().take_for_step();
        let out = if self.device.world_goals() {
            self.mapping
                .step_world_goal(now, &master, robot_world_from_gripper)
        } else {
            self.mapping.step(now, &master, robot_world_from_gripper)
        };
        self.drive_master(&out);
        out
    }

    /// `align = "master"`: sends each alignment's master goal once (again if it moves), and
    /// when following begins frees the wrist from it with a zero wrench, as the dVRK's
    /// teleop does on entering ENABLED.
    fn drive_master(&mut self, out: &TeleopOutput) {
        match out.master_goal {
            Some(goal) => {
                let moved = self.master_goal_sent.is_none_or(|sent| {
                    (sent.translation - goal.translation).norm() > 1e-3
                        || crate::spatial::matrix_to_axis_angle(
                            &(sent.rotation.transpose() * goal.rotation),
                        )
                        .norm()
                            > 1e-2
                });
                if moved {
                    if let Err(why) = self.device.move_tip(&goal) {
                        if self.move_failures == 0 {
                            tracing::warn!("cannot move the master: {why}");
                        }
                        self.move_failures += 1;
                    }
                    self.master_goal_sent = Some(goal);
                }
            }
            None => {
                if self.master_goal_sent.take().is_some()
                    && out.state == super::mapping::TeleopState::Following
                {
                    let _ = self
                        .device
                        .send_body_wrench(Vector3::zeros(), Vector3::zeros());
                }
            }
        }
    }

    pub fn status(&self, now: Instant) -> LinkStatus {
        self.device.status(now)
    }

    pub fn device(&self) -> &dyn MasterDevice {
        self.device.as_ref()
    }

    pub fn mapping(&self) -> &TeleopMapping {
        &self.mapping
    }

    pub fn mapping_mut(&mut self) -> &mut TeleopMapping {
        &mut self.mapping
    }

    /// Force feedback from the sim: the gripper's contact force in the world frame (N), scaled
    /// by `scale` and turned into the master tip's body frame (needs a master pose).
    pub fn send_world_force(
        &self,
        world_force_n: Vector3<f64>,
        scale: f64,
    ) -> Result<(), DeviceError> {
        let pose = self
            .device
            .link()
            .snapshot()
            .pose
            .ok_or_else(|| DeviceError::Backend("no master pose yet".into()))?;
        let tip_force = self.mapping.tip_force_from_world_force(
            &pose.base_from_tip.rotation,
            &world_force_n,
            scale,
        );
        self.device.send_body_wrench(tip_force, Vector3::zeros())
    }

    /// Force feedback to the master (gripper contact force, N, in the master tip's body frame).
    pub fn send_body_wrench(
        &self,
        force_n: Vector3<f64>,
        torque_nm: Vector3<f64>,
    ) -> Result<(), DeviceError> {
        self.device.send_body_wrench(force_n, torque_nm)
    }
}

impl Drop for Teleop {
    /// The master is never left pushing: a force still applied is zeroed.
    fn drop(&mut self) {
        if self.force_feedback.is_some() {
            self.device.link().set_haptic_target(None);
            self.device.link().set_wrench_sink(None);
        }
    }
}

/// Opens the backend `config.backend.kind` names, with a fresh link.
pub fn open_device(config: &TeleopConfig) -> Result<Box<dyn MasterDevice>, DeviceError> {
    config.validate()?;
    let link = InputLink::new(config.limits.clone());
    match config.backend.kind {
        BackendKind::Udp => Ok(Box::new(super::udp::UdpMaster::open(
            &config.backend.udp,
            link,
        )?)),
        BackendKind::Replay => Ok(Box::new(super::replay::ReplayMaster::open(
            std::path::Path::new(&config.backend.replay_file),
            link,
        )?)),
        #[cfg(feature = "ros1")]
        BackendKind::Ros1 => Ok(Box::new(super::ros1::Ros1Master::open(
            &config.backend.ros,
            link,
        )?)),
        #[cfg(not(feature = "ros1"))]
        BackendKind::Ros1 => Err(DeviceError::NotBuilt("ros1")),
        #[cfg(feature = "ros1")]
        BackendKind::Ros1Goal => Ok(Box::new(super::ros1::Ros1Master::open_goal(
            &config.backend.ros,
            link,
        )?)),
        #[cfg(not(feature = "ros1"))]
        BackendKind::Ros1Goal => Err(DeviceError::NotBuilt("ros1")),
        #[cfg(feature = "ros2")]
        BackendKind::Ros2 => Ok(Box::new(super::ros2::Ros2Master::open(
            &config.backend.ros,
            link,
        )?)),
        #[cfg(not(feature = "ros2"))]
        BackendKind::Ros2 => Err(DeviceError::NotBuilt("ros2")),
        #[cfg(feature = "ros2")]
        BackendKind::Ros2Goal => Ok(Box::new(super::ros2::Ros2GoalInput::open(
            &config.backend.ros,
            link,
        )?)),
        #[cfg(not(feature = "ros2"))]
        BackendKind::Ros2Goal => Err(DeviceError::NotBuilt("ros2")),
        #[cfg(feature = "web")]
        BackendKind::Web => Ok(Box::new(super::web::WebMaster::open(config, link)?)),
        #[cfg(not(feature = "web"))]
        BackendKind::Web => Err(DeviceError::NotBuilt("web")),
    }
}
