//! Benchmarks behind the `ds4d bench ...` commands: figures as medians over repeated samples,
//! with ratios against the reference each issue names.

pub mod dynamics;
pub mod env;
pub mod export;
#[cfg(feature = "gui")]
pub mod render;
mod timing;
pub mod web;

pub use timing::{Summary, measure, median, process_cpu_secs};
