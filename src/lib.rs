//! ds4d: a da Vinci master (dVRK MTM) as a fast source of robot-learning demonstrations, with a
//! simulated Franka Panda. See ARCHITECTURE.md for what each module owns.

pub mod bench;
pub mod cli;
pub mod control;
pub mod model;
pub mod record;
#[cfg(feature = "gui")]
pub mod render;
pub mod spatial;
pub mod tasks;
#[cfg(feature = "gui")]
pub mod ui;
