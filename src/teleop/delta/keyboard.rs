//! Keyboard teleoperation with robosuite 1.5's key map: each key press moves the target by
//! 0.05 x position sensitivity (or turns it by 0.1 x rotation sensitivity); the step's delta is
//! scaled x75 (position) and x1.5 (rotation) and clipped, so one press is a full-scale step
//! (0.05 m / 0.15 rad per control step at sensitivity 1). The window layer feeds key events.

use super::{DeltaAction, DeltaDevice, Sensitivity, scaled_clipped};

/// Keys the map uses (names as in robosuite's help text).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Key {
    Up,
    Down,
    Left,
    Right,
    /// `.`: down (-z)
    Period,
    /// `;`: up (+z)
    Semicolon,
    E,
    R,
    Y,
    H,
    O,
    P,
    Space,
    Q,
}

impl Key {
    /// From a key name ("up", "left", ".", ";", "e", "space", ...), case-insensitive.
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name.to_ascii_lowercase().as_str() {
            "up" | "arrowup" => Key::Up,
            "down" | "arrowdown" => Key::Down,
            "left" | "arrowleft" => Key::Left,
            "right" | "arrowright" => Key::Right,
            "." | "period" => Key::Period,
            ";" | "semicolon" => Key::Semicolon,
            "e" => Key::E,
            "r" => Key::R,
            "y" => Key::Y,
            "h" => Key::H,
            "o" => Key::O,
            "p" => Key::P,
            " " | "space" => Key::Space,
            "q" => Key::Q,
            _ => return None,
        })
    }
}

/// Accumulates key presses between control steps.
#[derive(Clone, Debug, Default)]
pub struct Keyboard {
    sensitivity: Sensitivity,
    dpos: [f64; 3],
    drot: [f64; 3],
    gripper_closed: bool,
    reset: bool,
}

/// Position per press at sensitivity 1 (robosuite: 0.05).
pub const KEY_POSITION_STEP: f64 = 0.05;
/// Rotation per press at sensitivity 1 (robosuite: 0.1).
pub const KEY_ROTATION_STEP: f64 = 0.1;
/// robosuite's keyboard output gains.
pub const KEY_POSITION_GAIN: f64 = 75.0;
pub const KEY_ROTATION_GAIN: f64 = 1.5;

impl Keyboard {
    pub fn new(sensitivity: Sensitivity) -> Self {
        Self {
            sensitivity,
            ..Self::default()
        }
    }

    /// A key went down (or auto-repeated).
    pub fn press(&mut self, key: Key) {
        let p = KEY_POSITION_STEP * self.sensitivity.position;
        let r = KEY_ROTATION_STEP * self.sensitivity.rotation;
        match key {
            // robosuite: up/down move along x (up = -x), left/right along y
            Key::Up => self.dpos[0] -= p,
            Key::Down => self.dpos[0] += p,
            Key::Left => self.dpos[1] -= p,
            Key::Right => self.dpos[1] += p,
            Key::Period => self.dpos[2] -= p,
            Key::Semicolon => self.dpos[2] += p,
            Key::E => self.drot[0] += r,
            Key::R => self.drot[0] -= r,
            Key::Y => self.drot[1] += r,
            Key::H => self.drot[1] -= r,
            Key::O => self.drot[2] += r,
            Key::P => self.drot[2] -= r,
            Key::Space => self.gripper_closed = !self.gripper_closed,
            Key::Q => self.reset = true,
        }
    }
}

impl DeltaDevice for Keyboard {
    fn name(&self) -> &'static str {
        "keyboard"
    }

    fn take_action(&mut self) -> DeltaAction {
        let arm = scaled_clipped(self.dpos, self.drot, KEY_POSITION_GAIN, KEY_ROTATION_GAIN);
        self.dpos = [0.0; 3];
        self.drot = [0.0; 3];
        let reset = std::mem::take(&mut self.reset);
        DeltaAction {
            arm,
            gripper: if self.gripper_closed { 1.0 } else { -1.0 },
            reset,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_presses_give_robosuite_scaled_clipped_deltas() {
        let mut keyboard = Keyboard::new(Sensitivity {
            position: 0.1,
            rotation: 1.0,
        });
        keyboard.press(Key::Right);
        keyboard.press(Key::E);
        keyboard.press(Key::Space);
        let a = keyboard.take_action();
        // 0.05 * 0.1 * 75 = 0.375; 0.1 * 1.0 * 1.5 = 0.15
        assert!((a.arm[1] - 0.375).abs() < 1e-12);
        assert!((a.arm[3] - 0.15).abs() < 1e-12);
        assert_eq!(a.gripper, 1.0);
        // consumed: the next step is still, the gripper stays toggled
        let b = keyboard.take_action();
        assert_eq!(b.arm, [0.0; 6]);
        assert_eq!(b.gripper, 1.0);
        // at sensitivity 1 one press saturates: 0.05 * 75 = 3.75 -> 1
        let mut full = Keyboard::new(Sensitivity::default());
        full.press(Key::Up);
        full.press(Key::Q);
        let c = full.take_action();
        assert_eq!(c.arm[0], -1.0);
        assert!(c.reset);
        assert_eq!(Key::from_name(";"), Some(Key::Semicolon));
    }
}
