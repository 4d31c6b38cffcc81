//! `ds4d bench ...`: runs a benchmark and prints its report.

use std::process::ExitCode;

use crate::bench;

pub fn dynamics(samples: usize, calls: usize, json: bool) -> anyhow::Result<ExitCode> {
    let report = bench::dynamics::run(samples, calls);
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(ExitCode::SUCCESS)
}

pub fn env(
    task: &str,
    steps: usize,
    samples: usize,
    actions: bench::env::BenchActions,
    robosuite_python: Option<&std::path::Path>,
    json: bool,
) -> anyhow::Result<ExitCode> {
    let spec = super::headless_cmd::task_spec(task)?;
    let report = bench::env::run(spec, steps, samples, actions, robosuite_python)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(ExitCode::SUCCESS)
}
