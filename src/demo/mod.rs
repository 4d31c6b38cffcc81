//! Demonstrations: the episode recorder every control loop drives one step at a time (GUI,
//! teleoperation session, headless batch), camera observations of an env (feature `gui`), the scripted batch behind `ds4d record`, and replay/verification and
//! image extraction of recorded datasets (`ds4d dataset ...`).

pub mod batch;
#[cfg(feature = "gui")]
pub mod cameras;
pub mod recorder;
pub mod replay;

pub use recorder::{
    EpisodeEnd, ObservationSource, Recorder, RecorderConfig, RecorderError, RecorderState,
    RecorderStats, StartMode, StepEvent, WriteReport,
};
