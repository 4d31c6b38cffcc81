//! The operator's input devices behind the window, opened for an `operate::Session`: the
//! keyboard (fed by the window's key events through a shared `Keyboard`), the SpaceMouse and
//! the gamepad (robosuite-style delta actions), and the MTM backends (udp, ros1, ros2) through
//! `teleop::Teleop`. Also their health and teleop state for the overlay.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::operate::{OperatorInput, Session as OperateSession};
use crate::teleop::delta::keyboard::{Key, Keyboard};
use crate::teleop::delta::{DeltaAction, DeltaDevice, Sensitivity};
use crate::teleop::{BackendKind, Teleop, TeleopConfig, TeleopState as MappingState, WebDevice};
use crate::ui::{InputHealth, TeleopState};

/// Which device drives the robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum InputKind {
    Keyboard,
    SpaceMouse,
    Gamepad,
    Udp,
    Ros1,
    Ros2,
    /// A recorded master stream (`backend.replay_file` of the teleop settings) played back at
    /// its own timing.
    Replay,
    /// A phone through WebXR in its browser (the web backend; the window shows the pairing QR
    /// code).
    Phone,
    /// A VR headset's controller through WebXR.
    Vr,
}

impl InputKind {
    pub const ALL: [InputKind; 9] = [
        InputKind::Keyboard,
        InputKind::SpaceMouse,
        InputKind::Gamepad,
        InputKind::Udp,
        InputKind::Ros1,
        InputKind::Ros2,
        InputKind::Replay,
        InputKind::Phone,
        InputKind::Vr,
    ];

    pub fn name(self) -> &'static str {
        match self {
            InputKind::Keyboard => "keyboard",
            InputKind::SpaceMouse => "spacemouse",
            InputKind::Gamepad => "gamepad",
            InputKind::Udp => "udp",
            InputKind::Ros1 => "ros1",
            InputKind::Ros2 => "ros2",
            InputKind::Replay => "replay",
            InputKind::Phone => "phone",
            InputKind::Vr => "vr",
        }
    }

    pub fn from_name(name: &str) -> Option<InputKind> {
        InputKind::ALL.into_iter().find(|k| k.name() == name)
    }

    /// The teleop backend of an MTM input (pose following with clutch and operator-present
    /// pedals); None for a delta device.
    pub fn backend(self) -> Option<BackendKind> {
        match self {
            InputKind::Udp => Some(BackendKind::Udp),
            InputKind::Ros1 => Some(BackendKind::Ros1),
            InputKind::Ros2 => Some(BackendKind::Ros2),
            InputKind::Replay => Some(BackendKind::Replay),
            InputKind::Phone | InputKind::Vr => Some(BackendKind::Web),
            InputKind::Keyboard | InputKind::SpaceMouse | InputKind::Gamepad => None,
        }
    }

    /// The WebXR device of `phone` and `vr`.
    pub fn web_device(self) -> Option<WebDevice> {
        match self {
            InputKind::Phone => Some(WebDevice::Phone),
            InputKind::Vr => Some(WebDevice::Vr),
            _ => None,
        }
    }

    /// An MTM backend.
    pub fn is_master(self) -> bool {
        self.backend().is_some()
    }

    /// The dataset's `interface` name (`mtm-udp`, ..., `phone`, `vr`, `keyboard`, ...).
    pub fn interface(self) -> String {
        if self.is_master() && self.web_device().is_none() {
            format!("mtm-{}", self.name())
        } else {
            self.name().to_string()
        }
    }
}

/// The window's keyboard device: the session reads actions from it, the window's keys press it.
#[derive(Clone, Debug, Default)]
pub struct SharedKeyboard(pub Arc<Mutex<Keyboard>>);

impl SharedKeyboard {
    pub fn press(&self, key: Key) {
        self.0.lock().unwrap_or_else(|e| e.into_inner()).press(key);
    }
}

impl DeltaDevice for SharedKeyboard {
    fn name(&self) -> &'static str {
        "keyboard"
    }

    fn take_action(&mut self) -> DeltaAction {
        self.0
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take_action()
    }
}

/// Key presses over the last second, for the keyboard's health line.
#[derive(Debug, Default)]
pub struct KeyLog {
    presses: VecDeque<Instant>,
    last: Option<Instant>,
}

impl KeyLog {
    pub fn press(&mut self, now: Instant) {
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

/// The pedals' state (MTM backends only).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PedalState {
    pub clutch: bool,
    pub operator_present: bool,
}

/// The keyboard as an operate input, and the handle the window's keys press.
pub fn keyboard_input(sensitivity: Sensitivity) -> (OperatorInput, SharedKeyboard) {
    let keyboard = SharedKeyboard(Arc::new(Mutex::new(Keyboard::new(sensitivity))));
    (OperatorInput::Delta(Box::new(keyboard.clone())), keyboard)
}

/// Opens `kind` as an operate input; for the keyboard, also the handle the window's keys press.
pub fn open_input(
    kind: InputKind,
    teleop: &TeleopConfig,
    sensitivity: Sensitivity,
) -> Result<(OperatorInput, Option<SharedKeyboard>), String> {
    if let Some(backend) = kind.backend() {
        let mut config = match kind.web_device() {
            Some(device) => teleop.web_variant(device),
            None => teleop.clone(),
        };
        config.backend.kind = backend;
        if backend == BackendKind::Replay && config.backend.replay_file.is_empty() {
            return Err(
                "replay: no stream file (set backend.replay_file in the teleop settings, \
                 e.g. --set backend.replay_file=run.jsonl)"
                    .into(),
            );
        }
        let teleop = Teleop::open(&config).map_err(|e| format!("{}: {e}", kind.name()))?;
        return Ok((OperatorInput::Master(teleop), None));
    }
    Ok(match kind {
        InputKind::Keyboard => {
            let (input, keyboard) = keyboard_input(sensitivity);
            (input, Some(keyboard))
        }
        InputKind::SpaceMouse => (OperatorInput::Delta(open_spacemouse(sensitivity)?), None),
        InputKind::Gamepad => (OperatorInput::Delta(open_gamepad(sensitivity)?), None),
        InputKind::Udp
        | InputKind::Ros1
        | InputKind::Ros2
        | InputKind::Replay
        | InputKind::Phone
        | InputKind::Vr => {
            return Err(format!("{}: a master input without a backend", kind.name()));
        }
    })
}

/// The pedals of a master session.
pub fn pedals(session: &OperateSession) -> Option<PedalState> {
    let snapshot = session.teleop()?.device().link().snapshot();
    Some(PedalState {
        clutch: snapshot.clutch_pressed,
        operator_present: snapshot.operator_present,
    })
}

/// How to pair the phone or headset (None unless the web input drives).
pub fn pairing_view(session: &OperateSession) -> Option<crate::ui::PairingView> {
    let pairing = session.teleop()?.device().pairing()?;
    Some(crate::ui::PairingView {
        device: match pairing.device {
            WebDevice::Phone => "phone".into(),
            WebDevice::Vr => "VR headset".into(),
        },
        url: pairing.url.clone(),
        certificate_sha256: pairing.certificate_sha256.clone(),
        qr_width: pairing.qr_width,
        qr_modules: pairing.qr_modules.clone(),
    })
}

/// Force feedback's bar (None unless a master with force feedback on drives).
pub fn force_bar(session: &OperateSession) -> Option<crate::ui::ForceBar> {
    let teleop = session.teleop()?;
    let ff = teleop.force_feedback()?;
    let status = teleop.haptic_status();
    Some(crate::ui::ForceBar {
        force_n: nalgebra::Vector3::from(status.last_sent_tip_n).norm(),
        max_force_n: ff.config().max_force_n,
        active: status.active,
    })
}

/// The teleop state and the sentence behind it.
pub fn teleop_state(session: &OperateSession) -> (TeleopState, String) {
    match session.input() {
        OperatorInput::Delta(device) => (
            TeleopState::Following,
            if device.name() == "keyboard" {
                "keys move the gripper (robosuite's map)".to_string()
            } else {
                format!("the {} moves the gripper", device.name())
            },
        ),
        OperatorInput::Master(_) => match session.last_teleop_output() {
            Some(out) => (ui_state(out.state), out.reason()),
            None => (
                TeleopState::InputStale,
                MappingState::InputStale.reason().to_string(),
            ),
        },
    }
}

/// Rate, age and latency of the device's input.
pub fn health(
    kind: InputKind,
    session: &OperateSession,
    keys: &mut KeyLog,
    last_control_step: Option<Instant>,
    now: Instant,
) -> InputHealth {
    match session.input() {
        OperatorInput::Delta(device) if kind == InputKind::Keyboard => {
            keys.trim(now);
            InputHealth {
                device: device.name().into(),
                rate_hz: keys.presses.len() as f64,
                last_message_age_s: keys
                    .last
                    .map(|t| now.saturating_duration_since(t).as_secs_f64()),
                latency_s: None,
                ok: true,
                detail: String::new(),
            }
        }
        OperatorInput::Delta(device) => InputHealth {
            device: device.name().into(),
            // polled once per control step
            rate_hz: crate::env::CONTROL_RATE_HZ,
            last_message_age_s: last_control_step
                .map(|t| now.saturating_duration_since(t).as_secs_f64()),
            latency_s: None,
            ok: true,
            detail: String::new(),
        },
        OperatorInput::Master(teleop) => {
            let status = teleop.status(now);
            let timeout = teleop.device().link().limits().input_timeout_secs;
            let fresh = status
                .last_message_age_secs
                .is_some_and(|age| age <= timeout);
            InputHealth {
                device: kind.name().into(),
                rate_hz: status.message_rate_hz,
                last_message_age_s: status.last_message_age_secs,
                latency_s: status.transport_latency_secs,
                ok: status.connected && fresh,
                detail: status.detail,
            }
        }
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
fn open_spacemouse(sensitivity: Sensitivity) -> Result<Box<dyn DeltaDevice + Send>, String> {
    use crate::teleop::delta::spacemouse::{
        PRODUCT_ID_SPACEMOUSE_COMPACT, SpaceMouse, VENDOR_ID_3DCONNEXION,
    };
    SpaceMouse::open(
        VENDOR_ID_3DCONNEXION,
        PRODUCT_ID_SPACEMOUSE_COMPACT,
        sensitivity,
    )
    .map(|d| Box::new(d) as Box<dyn DeltaDevice + Send>)
    .map_err(|e| format!("spacemouse: {e}"))
}

#[cfg(not(feature = "spacemouse"))]
fn open_spacemouse(_: Sensitivity) -> Result<Box<dyn DeltaDevice + Send>, String> {
    Err("spacemouse: not built in (cargo feature `spacemouse`)".into())
}

#[cfg(feature = "gamepad")]
fn open_gamepad(sensitivity: Sensitivity) -> Result<Box<dyn DeltaDevice + Send>, String> {
    crate::teleop::delta::gamepad::Gamepad::open(sensitivity)
        .map(|d| Box::new(d) as Box<dyn DeltaDevice + Send>)
        .map_err(|e| format!("gamepad: {e}"))
}

#[cfg(not(feature = "gamepad"))]
fn open_gamepad(_: Sensitivity) -> Result<Box<dyn DeltaDevice + Send>, String> {
    Err("gamepad: not built in (cargo feature `gamepad`)".into())
}

/// The window's input for the master backend of the teleop settings.
pub fn master_input_kind(config: &TeleopConfig) -> InputKind {
    if config.backend.kind == BackendKind::Web {
        return match config.backend.web.device {
            WebDevice::Phone => InputKind::Phone,
            WebDevice::Vr => InputKind::Vr,
        };
    }
    InputKind::ALL
        .into_iter()
        .find(|kind| kind.backend() == Some(config.backend.kind))
        .unwrap_or(InputKind::Udp)
}
