//! Gamepad teleoperation (DualSense layout, robosuite's conventions): left stick x/y, L2/L1 z,
//! right stick roll/pitch, R2/R1 yaw, hold Circle (east) to grip, Options (start) resets; the
//! same scaling as the SpaceMouse (x 0.005 x sensitivity, then x125 / x50, clipped).

use super::{DeltaAction, Sensitivity, scaled_clipped};
use crate::teleop::delta::spacemouse::{SPACEMOUSE_POSITION_GAIN, SPACEMOUSE_ROTATION_GAIN};

const STEP_PER_UNIT: f64 = 0.005;

/// The gamepad inputs the map reads: sticks in [-1, 1] (y up positive), triggers in [0, 1].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GamepadState {
    pub left_x: f64,
    pub left_y: f64,
    pub right_x: f64,
    pub right_y: f64,
    /// L2 (analog), L1 (button as 0/1), R2 (analog), R1 (button as 0/1).
    pub l2: f64,
    pub l1: f64,
    pub r2: f64,
    pub r1: f64,
    pub circle: bool,
    pub options: bool,
}

/// Stick values inside this are zero (sticks rest slightly off centre).
pub const STICK_DEAD_ZONE: f64 = 0.08;

fn dead_zone(x: f64) -> f64 {
    if !x.is_finite() || x.abs() < STICK_DEAD_ZONE {
        0.0
    } else {
        x.clamp(-1.0, 1.0)
    }
}

impl GamepadState {
    pub fn action(&self, sensitivity: Sensitivity) -> DeltaAction {
        let s_p = STEP_PER_UNIT * sensitivity.position;
        let s_r = STEP_PER_UNIT * sensitivity.rotation;
        // the robot faces +x with +y on its left: stick up -> +x, stick right -> -y
        let dpos = [
            dead_zone(self.left_y) * s_p,
            (0.0 - dead_zone(self.left_x)) * s_p,
            (self.l1 - self.l2) * s_p,
        ];
        let drot = [
            dead_zone(self.right_x) * s_r,
            dead_zone(self.right_y) * s_r,
            (self.r1 - self.r2) * s_r,
        ];
        DeltaAction {
            arm: scaled_clipped(
                dpos,
                drot,
                SPACEMOUSE_POSITION_GAIN,
                SPACEMOUSE_ROTATION_GAIN,
            ),
            gripper: if self.circle { 1.0 } else { -1.0 },
            reset: self.options,
        }
    }
}

/// The first connected gamepad, read through gilrs (feature `gamepad`); poll once per step.
#[cfg(feature = "gamepad")]
pub struct Gamepad {
    gilrs: gilrs::Gilrs,
    sensitivity: Sensitivity,
}

#[cfg(feature = "gamepad")]
impl std::fmt::Debug for Gamepad {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gamepad").finish()
    }
}

#[cfg(feature = "gamepad")]
impl Gamepad {
    pub fn open(sensitivity: Sensitivity) -> Result<Self, crate::teleop::DeviceError> {
        let gilrs = gilrs::Gilrs::new()
            .map_err(|e| crate::teleop::DeviceError::Backend(format!("gilrs: {e}")))?;
        if gilrs.gamepads().next().is_none() {
            tracing::warn!("no gamepad connected yet: actions are zero until one is");
        }
        Ok(Self { gilrs, sensitivity })
    }

    /// The current state of the first connected gamepad (all zero when none is).
    pub fn state(&mut self) -> GamepadState {
        use gilrs::{Axis, Button};
        while self.gilrs.next_event().is_some() {}
        let Some((_, pad)) = self.gilrs.gamepads().next() else {
            return GamepadState::default();
        };
        let trigger = |b: Button| pad.button_data(b).map_or(0.0, |d| f64::from(d.value()));
        let pressed = |b: Button| if pad.is_pressed(b) { 1.0 } else { 0.0 };
        GamepadState {
            left_x: f64::from(pad.value(Axis::LeftStickX)),
            left_y: f64::from(pad.value(Axis::LeftStickY)),
            right_x: f64::from(pad.value(Axis::RightStickX)),
            right_y: f64::from(pad.value(Axis::RightStickY)),
            l2: trigger(Button::LeftTrigger2),
            l1: pressed(Button::LeftTrigger),
            r2: trigger(Button::RightTrigger2),
            r1: pressed(Button::RightTrigger),
            circle: pad.is_pressed(Button::East),
            options: pad.is_pressed(Button::Start),
        }
    }
}

#[cfg(feature = "gamepad")]
impl super::DeltaDevice for Gamepad {
    fn name(&self) -> &'static str {
        "gamepad"
    }

    fn take_action(&mut self) -> DeltaAction {
        let state = self.state();
        state.action(self.sensitivity)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sticks_and_triggers_map_to_scaled_deltas_with_a_dead_zone() {
        let state = GamepadState {
            left_x: 0.05, // inside the dead zone
            left_y: 1.0,
            right_x: 0.4,
            l2: 0.5,
            r1: 1.0,
            circle: true,
            ..GamepadState::default()
        };
        let a = state.action(Sensitivity::default());
        // 1.0 * 0.005 * 125 = 0.625
        assert!((a.arm[0] - 0.625).abs() < 1e-12);
        assert_eq!(a.arm[1], 0.0);
        assert!((a.arm[2] + 0.3125).abs() < 1e-12);
        // 0.4 * 0.005 * 50 = 0.1; R1 -> 0.25
        assert!((a.arm[3] - 0.1).abs() < 1e-12);
        assert!((a.arm[5] - 0.25).abs() < 1e-12);
        assert_eq!(a.gripper, 1.0);
    }
}
