//! The master-device trait every MTM backend implements (backends import it; opening the
//! configured backend is `session::open_device`, above them).

use std::sync::Arc;
use std::time::Instant;

use nalgebra::Vector3;

use super::haptics::WrenchSink;
use super::input::{InputLink, LinkStatus};

/// Errors opening or talking to a device.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    #[error("{0}")]
    Config(#[from] super::config::ConfigError),
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
    #[error("backend '{0}' is not built in (enable the cargo feature of the same name)")]
    NotBuilt(&'static str),
    #[error("{0}")]
    Backend(String),
    #[error("this device has no force feedback")]
    NoForceFeedback,
    #[error("this device cannot be moved (mapping.align = \"master\" needs udp, ros1 or ros2)")]
    CannotMove,
}

/// Refuses a force-feedback wrench with a NaN or infinite component, before any backend sends
/// it to a master.
pub(crate) fn check_wrench_finite(
    force_n: &Vector3<f64>,
    torque_nm: &Vector3<f64>,
) -> Result<(), DeviceError> {
    if force_n
        .iter()
        .chain(torque_nm.iter())
        .all(|v| v.is_finite())
    {
        Ok(())
    } else {
        Err(DeviceError::Backend("non-finite wrench".into()))
    }
}

/// A master input. Its thread (named `teleop-<backend>`) validates each raw sample into the
/// shared `InputLink`; dropping the device stops the thread.
pub trait MasterDevice: Send {
    /// Backend name: "udp", "ros1", "ros2", "replay".
    fn name(&self) -> &'static str;
    /// Where the newest accepted state lands.
    fn link(&self) -> &Arc<InputLink>;
    /// Connection state, message rate, last-message age, latency and counters.
    fn status(&self, now: Instant) -> LinkStatus {
        self.link().status(now)
    }
    /// Its poses are world-frame gripper goals (an external node's), not a master's tip: the
    /// mapping passes them through (`TeleopMapping::step_world_goal`).
    fn world_goals(&self) -> bool {
        false
    }
    /// Drives the master's tip to `base_from_tip` (`move_cp`: the console's own trajectory).
    /// Devices that cannot be moved return `CannotMove`.
    fn move_tip(&self, _base_from_tip: &crate::spatial::Se3) -> Result<(), DeviceError> {
        Err(DeviceError::CannotMove)
    }
    /// How to pair a phone or headset with this input (the web backend): None for the others.
    fn pairing(&self) -> Option<&super::web::Pairing> {
        None
    }
    /// Whether `move_tip` reaches a master.
    fn can_move(&self) -> bool {
        false
    }
    /// Where wrenches go, shareable with the device thread (force feedback at the master's
    /// rate). None: no haptics (a replayed stream).
    fn wrench_sink(&self) -> Option<Arc<dyn WrenchSink>> {
        None
    }
    /// Force feedback: a wrench on the master's tip in its body frame (N, N m), sent as
    /// `body/servo_cf`. Devices without haptics return `NoForceFeedback`.
    fn send_body_wrench(
        &self,
        force_n: Vector3<f64>,
        torque_nm: Vector3<f64>,
    ) -> Result<(), DeviceError> {
        check_wrench_finite(&force_n, &torque_nm)?;
        self.wrench_sink()
            .ok_or(DeviceError::NoForceFeedback)?
            .send(force_n, torque_nm)
            .map_err(DeviceError::Backend)
    }
}

impl std::fmt::Debug for dyn MasterDevice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "MasterDevice({})", self.name())
    }
}
