//! The operator's window: winit + egui over the renderer. The overlay draws a read-only
//! `OperatorView` (task, teleop state, input health, timer, success, recording state) and
//! turns clicks and keys into `UiCommand`s; whoever owns the simulation applies them after the
//! frame (egui's "panels return commands"). The UI never mutates the simulation.
//!
//! ```text
//! OperatorApp::frame(dt) --> (&SceneState, OperatorView)
//!   --> Renderer (scene) + overlay (egui) --> the window's surface
//! overlay clicks/keys --> Vec<UiCommand> --> view commands (camera, cue) kept by the window,
//!   the rest --> OperatorApp::apply
//! ```

mod overlay;
mod window;

pub use overlay::{KEY_BINDINGS, draw_overlay};
pub use window::{OperatorApp, WindowOptions, WindowReport, key_name, run_window};

/// What the teleoperation is doing, as the overlay shows it (each with its own colour).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TeleopState {
    /// No input device is open.
    NoInput,
    /// The master's input is too old (or the device is disconnected): the robot holds.
    InputStale,
    /// The operator-present pedal (coag) or head sensor is released: the robot holds.
    OperatorAbsent,
    /// The clutch is held: the master moves, the robot holds.
    Clutched,
    /// The gripper turns toward the master's orientation, or waits to reach it, before following.
    WaitingForAlignment,
    /// The gripper follows the input.
    Following,
}

impl TeleopState {
    pub fn label(self) -> &'static str {
        match self {
            TeleopState::NoInput => "no input",
            TeleopState::InputStale => "input stale",
            TeleopState::OperatorAbsent => "operator absent",
            TeleopState::Clutched => "clutched",
            TeleopState::WaitingForAlignment => "waiting for alignment",
            TeleopState::Following => "following",
        }
    }
}

/// The input device's health as the teleop layer reports it.
#[derive(Clone, Debug, PartialEq)]
pub struct InputHealth {
    pub device: String,
    /// Messages (or key presses) per second over the last second.
    pub rate_hz: f64,
    /// Age of the newest message, seconds; None before the first.
    pub last_message_age_s: Option<f64>,
    /// Sender stamp to receipt, seconds, where the transport stamps with wall-clock time.
    pub latency_s: Option<f64>,
    /// The device is delivering what it should (a master: fresh poses; a local device: open).
    pub ok: bool,
    /// A short note from the backend (address, connection), may be empty.
    pub detail: String,
}

/// Force feedback's bar: the force last sent to the master.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceBar {
    /// Norm of the force at the master's tip, N.
    pub force_n: f64,
    /// The clamp (the bar's full length), N.
    pub max_force_n: f64,
    /// Rendering (following); false: held at zero.
    pub active: bool,
}

/// What the recorder is doing.
#[derive(Clone, Debug, PartialEq)]
pub enum RecordingState {
    /// Not recording; the next start writes demonstration `next_demo`.
    Off,
    Recording {
        demo: String,
        steps: u64,
    },
    /// The last demonstration was written.
    Saved {
        demo: String,
        steps: u64,
    },
    /// The last attempt was dropped (discarded, or failed).
    Discarded {
        reason: String,
    },
}

/// Whether the simulation keeps up with wall time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RealTime {
    /// Simulated seconds per wall second over the last second (1 = real time).
    pub ratio: f64,
    /// How far the simulation is behind the wall clock now, seconds.
    pub behind_s: f64,
    /// Control steps dropped to catch up since the episode started.
    pub dropped_steps: u64,
}

impl RealTime {
    /// Slower than real time by more than 5 %, or more than one control step behind.
    pub fn short(&self) -> bool {
        self.ratio < 0.95 || self.behind_s > 0.05 || self.dropped_steps > 0
    }
}

/// One frame's read-only view of the session, for the overlay.
#[derive(Clone, Debug, PartialEq)]
pub struct OperatorView {
    pub task: String,
    /// The task's goal in words (its file's description).
    pub goal: String,
    /// The task picker's choices.
    pub tasks: Vec<String>,
    pub teleop: TeleopState,
    /// Why the robot does (not) move, in a sentence (may be empty).
    pub teleop_reason: String,
    /// The input picker: the kind in use and the choices.
    pub input_kind: String,
    pub inputs: Vec<String>,
    pub input: Option<InputHealth>,
    /// Force feedback (None when it is off).
    pub force_feedback: Option<ForceBar>,
    pub operator: String,
    /// lambda: gripper displacement per master displacement.
    pub scale: f64,
    /// Time since the episode started (simulated), seconds.
    pub episode_time_s: f64,
    pub success: bool,
    /// Consecutive control steps the success check has held, and how many it must hold.
    pub success_hold: (u32, u32),
    pub recording: RecordingState,
    /// Demonstrations in the dataset.
    pub demos: u64,
    /// Where demonstrations go.
    pub dataset: String,
    pub realtime: RealTime,
    /// The task's cameras and the one shown (filled in by the window).
    pub cameras: Vec<String>,
    pub camera: String,
    pub pointing_cue: bool,
    /// A line for the operator (the last command's outcome, a warning).
    pub status: String,
    /// A study being walked through (`ds4d gui --study`), if any.
    pub study: Option<StudyView>,
    /// How to pair a phone or VR headset (the web input), if it drives.
    pub pairing: Option<std::sync::Arc<PairingView>>,
}

/// The web input's pairing as the overlay shows it: the URL with the token, as text and as a QR
/// code, and the certificate's fingerprint.
#[derive(Clone, Debug, PartialEq)]
pub struct PairingView {
    /// "phone" or "VR headset".
    pub device: String,
    pub url: String,
    /// SHA-256 of the self-signed certificate (None over plain HTTP).
    pub certificate_sha256: Option<String>,
    /// `qr_width` x `qr_width` modules, row-major, true = dark (no quiet zone).
    pub qr_width: usize,
    pub qr_modules: Vec<bool>,
}

/// The study walk-through as the overlay shows it (built by the session, which knows the
/// study; the overlay only draws it).
#[derive(Clone, Debug, PartialEq)]
pub struct StudyView {
    pub study: String,
    /// "trial k of N: interface X, task T, trial n" (or the closing line when done).
    pub trial_line: String,
    /// "rest", "ready", "running" or "done".
    pub phase: String,
    /// What to do now.
    pub instruction: String,
    /// The rest break's countdown, s (during a rest).
    pub rest_remaining_s: Option<f64>,
    pub trials_done: usize,
    pub trials: usize,
}

impl OperatorView {
    /// An empty view of a task (no input, not recording).
    pub fn new(task: &str) -> OperatorView {
        OperatorView {
            task: task.to_string(),
            goal: String::new(),
            tasks: Vec::new(),
            teleop: TeleopState::NoInput,
            teleop_reason: String::new(),
            input_kind: String::new(),
            inputs: Vec::new(),
            input: None,
            force_feedback: None,
            operator: String::new(),
            scale: 1.0,
            episode_time_s: 0.0,
            success: false,
            success_hold: (0, 0),
            recording: RecordingState::Off,
            demos: 0,
            dataset: String::new(),
            realtime: RealTime {
                ratio: 1.0,
                ..RealTime::default()
            },
            cameras: Vec::new(),
            camera: String::new(),
            pointing_cue: false,
            status: String::new(),
            study: None,
            pairing: None,
        }
    }
}

/// What the operator asked for this frame.
#[derive(Clone, Debug, PartialEq)]
pub enum UiCommand {
    /// Show another task camera (handled by the window).
    SelectCamera(String),
    /// Switch the pointing cue (handled by the window).
    SetPointingCue(bool),
    /// Open a file dialog for the dataset (handled by the window; its answer comes back as
    /// `SetDataset`).
    ChooseDataset,
    /// Write demonstrations to this file from the next one on.
    SetDataset(std::path::PathBuf),
    /// Switch to another task (a new episode).
    SelectTask(String),
    /// Switch to another input device.
    SelectInput(String),
    StartRecording,
    /// Stop and save the demonstration being recorded.
    StopRecording,
    /// Drop the demonstration being recorded.
    DiscardEpisode,
    /// Start a new episode (new layout); a demonstration being recorded is dropped.
    ResetEpisode,
    /// Study: end the rest break (the continue key, Enter).
    StudyContinue,
    /// Study: give the current trial up (G).
    StudyGiveUp,
    Quit,
}

impl UiCommand {
    /// Commands the window applies itself: what is shown, not what is simulated.
    pub fn is_view_command(&self) -> bool {
        matches!(
            self,
            UiCommand::SelectCamera(_) | UiCommand::SetPointingCue(_) | UiCommand::ChooseDataset
        )
    }
}

/// A key the window did not use for the overlay (no text field had focus), for the input
/// device: its name as `teleop::delta::keyboard::Key::from_name` reads it ("up", "left", ".",
/// ";", "e", "space", ...).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct KeyPress {
    pub name: String,
    /// An auto-repeat of a held key.
    pub repeat: bool,
}

/// Why the window could not run.
#[derive(Debug, thiserror::Error)]
pub enum UiError {
    #[error("cannot open a window: {0} (is DISPLAY set? under CI, run it inside Xvfb)")]
    Window(String),
    #[error(transparent)]
    Render(#[from] crate::render::RenderError),
}
