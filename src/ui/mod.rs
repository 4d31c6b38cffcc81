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
pub use window::{OperatorApp, WindowOptions, WindowReport, run_window};

/// Whether the operator is driving the robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TeleopState {
    /// No input device is driving the robot.
    Idle,
    /// The device moves the gripper.
    Engaged,
    /// The clutch is held: the device moves, the robot holds still.
    Clutched,
}

/// The input device's health as the teleop layer reports it.
#[derive(Clone, Debug, PartialEq)]
pub struct InputHealth {
    pub device: String,
    /// Messages per second over the last second.
    pub rate_hz: f64,
    /// Age of the newest message, seconds.
    pub last_message_age_s: f64,
    pub ok: bool,
}

/// What the recorder is doing.
#[derive(Clone, Debug, PartialEq)]
pub enum RecordingState {
    Off,
    Recording { episode: u32, steps: u64 },
    Saved { episode: u32, steps: u64 },
}

/// One frame's read-only view of the session, for the overlay.
#[derive(Clone, Debug, PartialEq)]
pub struct OperatorView {
    pub task: String,
    pub teleop: TeleopState,
    pub input: Option<InputHealth>,
    /// Time since the episode started, seconds.
    pub episode_time_s: f64,
    pub success: bool,
    /// Consecutive control steps the success check has held, and how many it must hold.
    pub success_hold: (u32, u32),
    pub recording: RecordingState,
    /// The task's cameras and the one shown.
    pub cameras: Vec<String>,
    pub camera: String,
    pub pointing_cue: bool,
    /// A line for the operator (the last command's outcome, a warning).
    pub status: String,
}

/// What the operator asked for this frame.
#[derive(Clone, Debug, PartialEq)]
pub enum UiCommand {
    /// Show another task camera (handled by the window).
    SelectCamera(String),
    /// Switch the pointing cue (handled by the window).
    SetPointingCue(bool),
    StartRecording,
    StopRecording,
    /// Drop the episode being recorded.
    DiscardEpisode,
    /// Start a new episode (new layout).
    ResetEpisode,
    Quit,
}

impl UiCommand {
    /// Commands the window applies itself: what is shown, not what is simulated.
    pub fn is_view_command(&self) -> bool {
        matches!(
            self,
            UiCommand::SelectCamera(_) | UiCommand::SetPointingCue(_)
        )
    }
}

/// Why the window could not run.
#[derive(Debug, thiserror::Error)]
pub enum UiError {
    #[error("cannot open a window: {0} (is DISPLAY set? under CI, run it inside Xvfb)")]
    Window(String),
    #[error(transparent)]
    Render(#[from] crate::render::RenderError),
}
