//! Comparison input devices (keyboard, SpaceMouse, gamepad) as robosuite has them: each turns raw
//! device state into a normalised delta action for `OperationalSpaceController::
//! set_goal_from_delta_action` (entries in [-1, 1]; 1 = 0.05 m or 0.5 rad per control step).

pub mod gamepad;
pub mod keyboard;
pub mod spacemouse;

use serde::{Deserialize, Serialize};

/// One control step's command from a delta device.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DeltaAction {
    /// dx, dy, dz (world axes), then the rotation vector, each clipped to [-1, 1].
    pub arm: [f64; 6],
    /// robosuite's gripper action: -1 open, +1 closed.
    pub gripper: f64,
    /// The operator asked for an episode reset.
    pub reset: bool,
}

/// Position and rotation sensitivities (robosuite's `pos_sensitivity`, `rot_sensitivity`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sensitivity {
    pub position: f64,
    pub rotation: f64,
}

impl Default for Sensitivity {
    fn default() -> Self {
        Self {
            position: 1.0,
            rotation: 1.0,
        }
    }
}

/// A device that yields one delta action per control step.
pub trait DeltaDevice {
    fn name(&self) -> &'static str;
    /// The action for the control step now starting (consumes what accumulated since the last).
    fn take_action(&mut self) -> DeltaAction;
}

/// robosuite's output scaling: position and rotation deltas scaled, then clipped to [-1, 1].
pub(crate) fn scaled_clipped(
    dpos: [f64; 3],
    drot: [f64; 3],
    pos_gain: f64,
    rot_gain: f64,
) -> [f64; 6] {
    let clip = |x: f64| {
        if x.is_finite() {
            x.clamp(-1.0, 1.0)
        } else {
            0.0
        }
    };
    [
        clip(dpos[0] * pos_gain),
        clip(dpos[1] * pos_gain),
        clip(dpos[2] * pos_gain),
        clip(drot[0] * rot_gain),
        clip(drot[1] * rot_gain),
        clip(drot[2] * rot_gain),
    ]
}
