//! Comparison input devices (keyboard, SpaceMouse, gamepad) as robosuite has them: each turns raw
//! device state into a normalised delta action for `OperationalSpaceController::
//! set_goal_from_delta_action` (entries in [-1, 1]; 1 = 0.05 m or 0.5 rad per control step).

pub mod gamepad;
pub mod keyboard;
pub mod spacemouse;

use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::device::DeviceError;
use super::input::{RawInput, Recorder};
use super::replay::read_recording;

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

impl<D: DeltaDevice + ?Sized> DeltaDevice for Box<D> {
    fn name(&self) -> &'static str {
        (**self).name()
    }

    fn take_action(&mut self) -> DeltaAction {
        (**self).take_action()
    }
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

/// Wraps a delta device and records every action it yields, in the replay format (JSON lines of
/// `RawInput::Delta` with their times).
pub struct RecordingDevice<D> {
    inner: D,
    recorder: Recorder,
}

impl<D> std::fmt::Debug for RecordingDevice<D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingDevice").finish()
    }
}

impl<D: DeltaDevice> RecordingDevice<D> {
    pub fn new(inner: D, recorder: Recorder) -> Self {
        Self { inner, recorder }
    }

    /// Flushes the recording and returns the device.
    pub fn finish(mut self) -> D {
        self.recorder.flush();
        self.inner
    }
}

impl<D: DeltaDevice> DeltaDevice for RecordingDevice<D> {
    fn name(&self) -> &'static str {
        self.inner.name()
    }

    fn take_action(&mut self) -> DeltaAction {
        let action = self.inner.take_action();
        self.recorder.write(
            &RawInput::Delta {
                arm: action.arm,
                gripper: action.gripper,
                reset: action.reset,
            },
            Instant::now(),
        );
        action
    }
}

/// A recorded delta stream played back at its own timing: each `take_action` returns the
/// actions that came due since the previous call, summed (clipped to [-1, 1]), with the last
/// gripper command and any reset; between recorded actions the arm is still.
#[derive(Clone, Debug)]
pub struct DeltaReplay {
    actions: Vec<(f64, DeltaAction)>,
    next: usize,
    start: Option<Instant>,
    gripper: f64,
}

impl DeltaReplay {
    /// The `Delta` events of a recording (other events are skipped).
    pub fn open(path: &Path) -> Result<Self, DeviceError> {
        let actions = read_recording(path)?
            .into_iter()
            .filter_map(|line| match line.input {
                RawInput::Delta {
                    arm,
                    gripper,
                    reset,
                } => Some((
                    line.t_secs,
                    DeltaAction {
                        arm,
                        gripper,
                        reset,
                    },
                )),
                _ => None,
            })
            .collect();
        Ok(Self::new(actions))
    }

    pub fn new(actions: Vec<(f64, DeltaAction)>) -> Self {
        Self {
            actions,
            next: 0,
            start: None,
            gripper: -1.0,
        }
    }

    /// Every recorded action has been returned.
    pub fn finished(&self) -> bool {
        self.next >= self.actions.len()
    }

    /// The actions due at `now` (the first call starts the clock).
    pub fn take_action_at(&mut self, now: Instant) -> DeltaAction {
        let start = *self.start.get_or_insert(now);
        let elapsed = now.saturating_duration_since(start).as_secs_f64();
        let mut sum = [0.0; 6];
        let mut reset = false;
        while let Some((t, action)) = self.actions.get(self.next) {
            if *t > elapsed {
                break;
            }
            for (s, a) in sum.iter_mut().zip(action.arm) {
                *s += if a.is_finite() { a } else { 0.0 };
            }
            if action.gripper.is_finite() {
                self.gripper = action.gripper.clamp(-1.0, 1.0);
            }
            reset |= action.reset;
            self.next += 1;
        }
        DeltaAction {
            arm: sum.map(|x| x.clamp(-1.0, 1.0)),
            gripper: self.gripper,
            reset,
        }
    }
}

impl DeltaDevice for DeltaReplay {
    fn name(&self) -> &'static str {
        "replay"
    }

    fn take_action(&mut self) -> DeltaAction {
        self.take_action_at(Instant::now())
    }
}

#[cfg(test)]
mod tests {
    use super::keyboard::{Key, Keyboard};
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_recorded_keyboard_session_replays_the_same_actions_at_their_times() {
        let path = std::env::temp_dir().join(format!("ds4d-delta-{}.jsonl", std::process::id()));
        let file = std::fs::File::create(&path).unwrap();
        let mut device = RecordingDevice::new(
            Keyboard::new(Sensitivity {
                position: 0.1,
                rotation: 1.0,
            }),
            Recorder::new(Box::new(std::io::BufWriter::new(file))),
        );
        let mut recorded = Vec::new();
        for step in 0..5 {
            if step == 1 {
                device.inner.press(Key::Right);
            }
            if step == 3 {
                device.inner.press(Key::Space);
                device.inner.press(Key::E);
            }
            recorded.push(device.take_action());
            std::thread::sleep(Duration::from_millis(10));
        }
        device.finish();
        let mut replay = DeltaReplay::open(&path).unwrap();
        assert_eq!(replay.actions.len(), 5);
        // played back at recorded times: everything due by the last time, one by one before
        let t0 = Instant::now();
        let first = replay.take_action_at(t0);
        assert_eq!(first, recorded[0]);
        let times: Vec<f64> = replay.actions.iter().map(|(t, _)| *t).collect();
        for (k, t) in times.iter().enumerate().skip(1) {
            let action = replay.take_action_at(t0 + Duration::from_secs_f64(*t));
            assert_eq!(action, recorded[k], "step {k}");
        }
        assert!(replay.finished());
        assert!((recorded[1].arm[1] - 0.375).abs() < 1e-12);
        assert_eq!(recorded[3].gripper, 1.0);
        let _ = std::fs::remove_file(&path);
    }
}
