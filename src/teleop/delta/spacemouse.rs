//! 3Dconnexion SpaceMouse over HID, as robosuite reads it: int16 axes / 350, clipped to [-1, 1],
//! then x 0.005 x sensitivity; the output is scaled x125 (position) and x50 (rotation) and
//! clipped. Left button holds the gripper closed, right button asks for a reset.
//!
//! Reports: id 1 carries x, y, z (and, on current models, roll, pitch, yaw in bytes 7-12); id 2
//! carries roll, pitch, yaw on older models; id 3 the buttons (bit 0 left, bit 1 right).

use super::{DeltaAction, Sensitivity, scaled_clipped};

/// 3Dconnexion's USB vendor id.
pub const VENDOR_ID_3DCONNEXION: u16 = 0x256f;
/// The SpaceMouse Compact, robosuite's default product.
pub const PRODUCT_ID_SPACEMOUSE_COMPACT: u16 = 0xc635;

const AXIS_SCALE: f64 = 350.0;
const STEP_PER_UNIT: f64 = 0.005;
pub const SPACEMOUSE_POSITION_GAIN: f64 = 125.0;
pub const SPACEMOUSE_ROTATION_GAIN: f64 = 50.0;

fn axis(report: &[u8], index: usize) -> Option<f64> {
    let lo = *report.get(index)?;
    let hi = *report.get(index + 1)?;
    let raw = i16::from_le_bytes([lo, hi]) as f64;
    Some((raw / AXIS_SCALE).clamp(-1.0, 1.0))
}

/// The device state robosuite keeps: control = [x, y, z, roll, pitch, yaw] in [-1, 1].
#[derive(Clone, Debug, Default)]
pub struct SpaceMouseState {
    pub control: [f64; 6],
    pub left_button: bool,
    pub right_button: bool,
}

impl SpaceMouseState {
    /// Applies one HID input report; reports it does not know are ignored.
    pub fn apply_report(&mut self, report: &[u8]) {
        match report.first() {
            Some(1) => {
                // robosuite swaps the first two axes and flips z
                if let (Some(a), Some(b), Some(c)) =
                    (axis(report, 1), axis(report, 3), axis(report, 5))
                {
                    self.control[1] = a;
                    self.control[0] = b;
                    self.control[2] = -c;
                }
                if let (Some(r), Some(p), Some(y)) =
                    (axis(report, 7), axis(report, 9), axis(report, 11))
                {
                    self.control[3] = r;
                    self.control[4] = p;
                    self.control[5] = y;
                }
            }
            Some(2) => {
                if let (Some(r), Some(p), Some(y)) =
                    (axis(report, 1), axis(report, 3), axis(report, 5))
                {
                    self.control[3] = r;
                    self.control[4] = p;
                    self.control[5] = y;
                }
            }
            Some(3) => {
                let bits = report.get(1).copied().unwrap_or(0);
                self.left_button = bits & 1 != 0;
                self.right_button = bits & 2 != 0;
            }
            _ => {}
        }
    }

    /// robosuite's action from this state: dpos = control[0..3] x 0.005 x sensitivity, rotation
    /// (roll, pitch, yaw) likewise, reordered to (pitch, roll, -yaw) as its input2action does.
    pub fn action(&self, sensitivity: Sensitivity) -> DeltaAction {
        let s_p = STEP_PER_UNIT * sensitivity.position;
        let s_r = STEP_PER_UNIT * sensitivity.rotation;
        let c = &self.control;
        let dpos = [c[0] * s_p, c[1] * s_p, c[2] * s_p];
        let drot = [c[4] * s_r, c[3] * s_r, -c[5] * s_r];
        DeltaAction {
            arm: scaled_clipped(
                dpos,
                drot,
                SPACEMOUSE_POSITION_GAIN,
                SPACEMOUSE_ROTATION_GAIN,
            ),
            gripper: if self.left_button { 1.0 } else { -1.0 },
            reset: self.right_button,
        }
    }
}

/// A SpaceMouse read on a thread named `teleop-spacemouse` (feature `spacemouse`).
#[cfg(feature = "spacemouse")]
pub struct SpaceMouse {
    state: std::sync::Arc<std::sync::Mutex<SpaceMouseState>>,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    sensitivity: Sensitivity,
}

#[cfg(feature = "spacemouse")]
impl std::fmt::Debug for SpaceMouse {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SpaceMouse").finish()
    }
}

#[cfg(feature = "spacemouse")]
impl SpaceMouse {
    /// Opens the first HID device with this vendor/product id (hidraw: needs read access to
    /// /dev/hidraw*).
    pub fn open(
        vendor_id: u16,
        product_id: u16,
        sensitivity: Sensitivity,
    ) -> Result<Self, crate::teleop::DeviceError> {
        use std::sync::atomic::{AtomicBool, Ordering};
        use std::sync::{Arc, Mutex};
        let err = |e: hidapi::HidError| crate::teleop::DeviceError::Backend(format!("hid: {e}"));
        let api = hidapi::HidApi::new().map_err(err)?;
        let device = api.open(vendor_id, product_id).map_err(err)?;
        let state = Arc::new(Mutex::new(SpaceMouseState::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = std::thread::Builder::new()
            .name("teleop-spacemouse".into())
            .spawn({
                let (state, stop) = (state.clone(), stop.clone());
                move || {
                    let mut buffer = [0u8; 64];
                    while !stop.load(Ordering::Relaxed) {
                        match device.read_timeout(&mut buffer, 50) {
                            Ok(0) => {}
                            Ok(n) => {
                                if let Ok(mut s) = state.lock() {
                                    s.apply_report(&buffer[..n]);
                                }
                            }
                            Err(e) => {
                                tracing::warn!("spacemouse read failed, stopping: {e}");
                                return;
                            }
                        }
                    }
                }
            })?;
        Ok(Self {
            state,
            stop,
            thread: Some(thread),
            sensitivity,
        })
    }
}

#[cfg(feature = "spacemouse")]
impl super::DeltaDevice for SpaceMouse {
    fn name(&self) -> &'static str {
        "spacemouse"
    }

    fn take_action(&mut self) -> DeltaAction {
        self.state
            .lock()
            .map(|s| s.action(self.sensitivity))
            .unwrap_or_default()
    }
}

#[cfg(feature = "spacemouse")]
impl Drop for SpaceMouse {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reports_decode_to_robosuite_actions() {
        let mut state = SpaceMouseState::default();
        // id 1: raw axis0 = 175 (-> y 0.5), axis1 = -350 (-> x -1), axis2 = 700 (-> z -1 clipped)
        let mut report = vec![1u8];
        for v in [175i16, -350, 700, 35, 0, -70] {
            report.extend_from_slice(&v.to_le_bytes());
        }
        state.apply_report(&report);
        assert_eq!(state.control, [-1.0, 0.5, -1.0, 0.1, 0.0, -0.2]);
        state.apply_report(&[3, 1]);
        let a = state.action(Sensitivity::default());
        // position: -1 * 0.005 * 125 = -0.625; 0.5 -> 0.3125
        assert!((a.arm[0] + 0.625).abs() < 1e-12);
        assert!((a.arm[1] - 0.3125).abs() < 1e-12);
        // rotation: (pitch, roll, -yaw) * 0.005 * 50 = (0, 0.025, 0.05)
        assert!((a.arm[4] - 0.025).abs() < 1e-12);
        assert!((a.arm[5] - 0.05).abs() < 1e-12);
        assert_eq!(a.gripper, 1.0);
        assert!(!a.reset);
        state.apply_report(&[3, 2]);
        let b = state.action(Sensitivity::default());
        assert_eq!(b.gripper, -1.0);
        assert!(b.reset);
        // short or unknown reports change nothing
        state.apply_report(&[1, 0]);
        state.apply_report(&[9, 1, 2, 3]);
        assert_eq!(state.control[0], -1.0);
    }
}
