//! The operator's input devices behind the window: the keyboard (fed by the window's key
//! events), the SpaceMouse and the gamepad (robosuite-style delta actions), and the MTM backends
//! (udp, ros1, ros2) through `teleop::Teleop`. Each yields one action per control step and
//! reports its health and teleop state for the overlay.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use crate::env::{Action, Env};
use crate::teleop::delta::keyboard::{Key, Keyboard};
use crate::teleop::delta::{DeltaAction, DeltaDevice, Sensitivity};
use crate::teleop::{BackendKind, Teleop, TeleopConfig, TeleopState as MappingState};
use crate::ui::{InputHealth, TeleopState};

/// Which device drives the robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputKind {
    Keyboard,
    SpaceMouse,
    Gamepad,
    Udp,
    Ros1,
    Ros2,
}

impl InputKind {
    pub const ALL: [InputKind; 6] = [
        InputKind::Keyboard,
        InputKind::SpaceMouse,
        InputKind::Gamepad,
        InputKind::Udp,
        InputKind::Ros1,
        InputKind::Ros2,
    ];

    pub fn name(self) -> &'static str {
        match self {
            InputKind::Keyboard => "keyboard",
            InputKind::SpaceMouse => "spacemouse",
            InputKind::Gamepad => "gamepad",
            InputKind::Udp => "udp",
            InputKind::Ros1 => "ros1",
            InputKind::Ros2 => "ros2",
        }
    }

    pub fn from_name(name: &str) -> Option<InputKind> {
        InputKind::ALL.into_iter().find(|k| k.name() == name)
    }

    /// An MTM backend (pose following with clutch and operator-present pedals).
    pub fn is_master(self) -> bool {
        matches!(self, InputKind::Udp | InputKind::Ros1 | InputKind::Ros2)
    }
}

/// Key presses over the last second, for the keyboard's health line.
#[derive(Debug, Default)]
struct KeyLog {
    presses: VecDeque<Instant>,
    last: Option<Instant>,
}

impl KeyLog {
    fn press(&mut self, now: Instant) {
        self.presses.push_back(now);
        self.last = Some(now);
        self.trim(now);
    }

    fn trim(&mut self, now: Instant) {
        while let Some(t) = self.presses.front() {
            if now.saturating_duration_since(*t) > Duration::from_secs(1) {
                self.presses.pop_front();
            } else {
                break;
            }
        }
    }
}

/// The pedals' state at one control step (MTM backends only).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PedalState {
    pub clutch: bool,
    pub operator_present: bool,
}

/// What one control step's input asks for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepInput {
    pub action: Action,
    /// The device asked for a new episode (robosuite's reset key/button).
    pub reset: bool,
    /// The arm moved (a non-zero delta, or a following master).
    pub moving: bool,
}

enum Device {
    Keyboard {
        keyboard: Keyboard,
        log: KeyLog,
    },
    Delta(Box<dyn DeltaDevice>),
    Master {
        teleop: Box<Teleop>,
        last: MappingState,
    },
}

/// One open input device.
pub struct InputDevice {
    kind: InputKind,
    device: Device,
    /// Control steps since opening, and the last one's time (for the delta devices' rate).
    steps: u64,
    last_step: Option<Instant>,
}

impl std::fmt::Debug for InputDevice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InputDevice")
            .field("kind", &self.kind)
            .finish_non_exhaustive()
    }
}

impl InputDevice {
    /// Opens the device; MTM backends read their settings from `teleop` (its backend kind is
    /// set from `kind`).
    pub fn open(
        kind: InputKind,
        teleop: &TeleopConfig,
        sensitivity: Sensitivity,
    ) -> Result<InputDevice, String> {
        let device = match kind {
            InputKind::Keyboard => Device::Keyboard {
                keyboard: Keyboard::new(sensitivity),
                log: KeyLog::default(),
            },
            InputKind::SpaceMouse => Device::Delta(open_spacemouse(sensitivity)?),
            InputKind::Gamepad => Device::Delta(open_gamepad(sensitivity)?),
            InputKind::Udp | InputKind::Ros1 | InputKind::Ros2 => {
                let mut config = teleop.clone();
                config.backend.kind = match kind {
                    InputKind::Udp => BackendKind::Udp,
                    InputKind::Ros1 => BackendKind::Ros1,
                    _ => BackendKind::Ros2,
                };
                let teleop = Teleop::open(&config).map_err(|e| format!("{}: {e}", kind.name()))?;
                Device::Master {
                    teleop: Box::new(teleop),
                    last: MappingState::InputStale,
                }
            }
        };
        Ok(InputDevice {
            kind,
            device,
            steps: 0,
            last_step: None,
        })
    }

    pub fn kind(&self) -> InputKind {
        self.kind
    }

    /// A key from the window (only the keyboard device listens).
    pub fn key(&mut self, name: &str, now: Instant) {
        if let Device::Keyboard { keyboard, log } = &mut self.device
            && let Some(key) = Key::from_name(name)
        {
            keyboard.press(key);
            log.press(now);
        }
    }

    /// The pedals (MTM backends; none otherwise).
    pub fn pedals(&self) -> Option<PedalState> {
        match &self.device {
            Device::Master { teleop, .. } => {
                let snapshot = teleop.device().link().snapshot();
                Some(PedalState {
                    clutch: snapshot.clutch_pressed,
                    operator_present: snapshot.operator_present,
                })
            }
            _ => None,
        }
    }

    /// The action for the control step now starting; `gripper_max_width_m` turns a master's
    /// gripper width into robosuite's gripper command.
    pub fn step(&mut self, now: Instant, env: &Env, gripper_max_width_m: f64) -> StepInput {
        self.steps += 1;
        self.last_step = Some(now);
        match &mut self.device {
            Device::Keyboard { keyboard, .. } => delta_input(keyboard.take_action()),
            Device::Delta(device) => delta_input(device.take_action()),
            Device::Master { teleop, last } => {
                let out = teleop.update(now, &env.world_from_gripper());
                *last = out.state;
                let gripper =
                    (1.0 - 2.0 * out.gripper_width_m / gripper_max_width_m).clamp(-1.0, 1.0);
                StepInput {
                    action: Action::Absolute {
                        world_from_gripper_goal: out.world_from_gripper_goal,
                        gripper,
                    },
                    reset: false,
                    moving: out.state == MappingState::Following,
                }
            }
        }
    }

    /// The teleop state and the sentence behind it.
    pub fn state(&self, now: Instant) -> (TeleopState, String) {
        match &self.device {
            Device::Keyboard { .. } => (
                TeleopState::Following,
                "keys move the gripper (robosuite's map)".into(),
            ),
            Device::Delta(device) => (
                TeleopState::Following,
                format!("the {} moves the gripper", device.name()),
            ),
            Device::Master { teleop, last } => {
                let status = teleop.status(now);
                let state = if !status.connected && status.last_message_age_secs.is_none() {
                    TeleopState::InputStale
                } else {
                    ui_state(*last)
                };
                (state, last.reason().to_string())
            }
        }
    }

    /// Rate, age and latency of the device's input.
    pub fn health(&mut self, now: Instant) -> InputHealth {
        match &mut self.device {
            Device::Keyboard { log, .. } => {
                log.trim(now);
                InputHealth {
                    device: "keyboard".into(),
                    rate_hz: log.presses.len() as f64,
                    last_message_age_s: log
                        .last
                        .map(|t| now.saturating_duration_since(t).as_secs_f64()),
                    latency_s: None,
                    ok: true,
                    detail: String::new(),
                }
            }
            Device::Delta(device) => InputHealth {
                device: device.name().into(),
                // polled once per control step
                rate_hz: crate::env::CONTROL_RATE_HZ,
                last_message_age_s: self
                    .last_step
                    .map(|t| now.saturating_duration_since(t).as_secs_f64()),
                latency_s: None,
                ok: true,
                detail: String::new(),
            },
            Device::Master { teleop, .. } => {
                let status = teleop.status(now);
                let timeout = teleop.device().link().limits().input_timeout_secs;
                let fresh = status
                    .last_message_age_secs
                    .is_some_and(|age| age <= timeout);
                InputHealth {
                    device: self.kind.name().into(),
                    rate_hz: status.message_rate_hz,
                    last_message_age_s: status.last_message_age_secs,
                    latency_s: status.transport_latency_secs,
                    ok: status.connected && fresh,
                    detail: status.detail,
                }
            }
        }
    }

    /// The mapping's scale lambda (MTM backends), or None.
    pub fn scale(&self) -> Option<f64> {
        match &self.device {
            Device::Master { teleop, .. } => Some(teleop.mapping().config().scale),
            _ => None,
        }
    }
}

fn delta_input(a: DeltaAction) -> StepInput {
    StepInput {
        action: Action::Delta([
            a.arm[0], a.arm[1], a.arm[2], a.arm[3], a.arm[4], a.arm[5], a.gripper,
        ]),
        reset: a.reset,
        moving: a.arm.iter().any(|x| *x != 0.0),
    }
}

/// The overlay's state for the mapping's.
pub fn ui_state(state: MappingState) -> TeleopState {
    match state {
        MappingState::InputStale => TeleopState::InputStale,
        MappingState::OperatorAbsent => TeleopState::OperatorAbsent,
        MappingState::Clutched => TeleopState::Clutched,
        MappingState::Aligning | MappingState::WaitingForAlignment => {
            TeleopState::WaitingForAlignment
        }
        MappingState::Following => TeleopState::Following,
    }
}

#[cfg(feature = "spacemouse")]
fn open_spacemouse(sensitivity: Sensitivity) -> Result<Box<dyn DeltaDevice>, String> {
    use crate::teleop::delta::spacemouse::{
        PRODUCT_ID_SPACEMOUSE_COMPACT, SpaceMouse, VENDOR_ID_3DCONNEXION,
    };
    SpaceMouse::open(
        VENDOR_ID_3DCONNEXION,
        PRODUCT_ID_SPACEMOUSE_COMPACT,
        sensitivity,
    )
    .map(|d| Box::new(d) as Box<dyn DeltaDevice>)
    .map_err(|e| format!("spacemouse: {e}"))
}

#[cfg(not(feature = "spacemouse"))]
fn open_spacemouse(_: Sensitivity) -> Result<Box<dyn DeltaDevice>, String> {
    Err("spacemouse: not built in (cargo feature `spacemouse`)".into())
}

#[cfg(feature = "gamepad")]
fn open_gamepad(sensitivity: Sensitivity) -> Result<Box<dyn DeltaDevice>, String> {
    crate::teleop::delta::gamepad::Gamepad::open(sensitivity)
        .map(|d| Box::new(d) as Box<dyn DeltaDevice>)
        .map_err(|e| format!("gamepad: {e}"))
}

#[cfg(not(feature = "gamepad"))]
fn open_gamepad(_: Sensitivity) -> Result<Box<dyn DeltaDevice>, String> {
    Err("gamepad: not built in (cargo feature `gamepad`)".into())
}
