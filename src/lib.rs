//! ds4d: a da Vinci master (dVRK MTM) as a fast source of robot-learning demonstrations, with a
//! simulated Franka Panda. See ARCHITECTURE.md for what each module owns.

#[cfg(feature = "gui")]
pub mod app;
pub mod bench;
pub mod cli;
pub mod control;
pub mod demo;
pub mod env;
pub mod model;
pub mod operate;
pub mod policy;
pub mod record;
#[cfg(feature = "gui")]
pub mod render;
pub mod sim;
pub mod simnode;
pub mod spatial;
pub mod study;
pub mod tasks;
pub mod teleop;
#[cfg(feature = "gui")]
pub mod ui;
