//! Policies that act through the environment's actions: the scripted experts.

pub mod episodes;
pub mod scripted;

pub use scripted::{Plan, ScriptedExpert};
