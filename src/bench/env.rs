//! `ds4d bench env`: environment steps per second (20 Hz control steps, each 25 physics substeps
//! of 2 ms with the OSC and finger controllers, no rendering) and the physics time per 2 ms step,
//! against robosuite: measured in the same run when an interpreter with robosuite is given
//! (`benches/peers/robosuite_env.py`), otherwise against constants measured elsewhere, and
//! labelled so.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use rand::{Rng, SeedableRng};

use crate::env::{Action, Env, EnvConfig, SUBSTEPS_PER_CONTROL_STEP};
use crate::policy::{Plan, ScriptedExpert};
use crate::tasks::TaskSpec;

/// robosuite's side, run by the interpreter given with `--robosuite-python`.
const ROBOSUITE_PEER_SCRIPT: &str = include_str!("../../benches/peers/robosuite_env.py");

/// Where the reference constants come from (used when robosuite is not run beside ds4d).
pub const REFERENCE_SOURCE: &str = "constants measured on another machine (robosuite 1.5.2 on \
    MuJoCo 3.3.7, the 2-core CI machine class), not in this run: the ratios compare runs on \
    different machines; pass --robosuite-python (or set DS4D_ROBOSUITE_PYTHON) to measure \
    robosuite beside ds4d";

/// robosuite env steps/s (Panda, OSC_POSE, no rendering) per task, and raw MuJoCo's Lift step:
/// measured on another machine (see [`REFERENCE_SOURCE`]).
pub const ROBOSUITE_ENV_STEPS_PER_SEC: [(&str, f64); 6] = [
    ("lift", 153.0),
    ("pick_place_can", 116.0),
    ("stack", 130.0),
    ("nut_assembly_round", 107.0),
    ("nut_assembly_square", 107.0),
    ("door", 142.0),
];
pub const MUJOCO_LIFT_STEP_US: f64 = 36.0;

#[derive(Clone, Debug, serde::Serialize)]
pub struct EnvBenchReport {
    pub task: String,
    /// What acted (robosuite's side always takes uniform random actions).
    pub actions: BenchActions,
    /// Median over samples of control steps per wall second.
    pub env_steps_per_sec: f64,
    pub env_steps_per_sec_samples: Vec<f64>,
    /// Median wall microseconds per 2 ms physics substep, controllers included.
    pub substep_us: f64,
    pub robosuite_env_steps_per_sec: f64,
    /// "measured" (robosuite ran beside ds4d in this run) or "reference" (a constant).
    pub robosuite_source: String,
    /// What the robosuite figures are: versions and interpreter, or where the constants are from.
    pub robosuite_note: String,
    /// ours / robosuite (above 1: faster).
    pub speedup_vs_robosuite: f64,
    /// MuJoCo's bare `mj_step` on the task's robosuite model (measured), or on Lift (reference).
    pub mujoco_step_us: f64,
    /// our substep / MuJoCo's step (below 2 meets the target).
    pub substep_ratio_vs_mujoco: f64,
    /// The same from CPU time instead of wall time (median over samples): on a shared, loaded
    /// machine this is the cost of a step; the wall figures include time given to others.
    pub cpu_env_steps_per_sec: f64,
    pub cpu_substep_us: f64,
    pub cpu_speedup_vs_robosuite: f64,
    pub cpu_substep_ratio_vs_mujoco: f64,
}

/// robosuite's figures for one task, from a run beside ds4d or from the constants.
#[derive(Clone, Debug, PartialEq)]
pub struct RobosuitePeer {
    pub env_steps_per_sec: f64,
    pub cpu_env_steps_per_sec: f64,
    pub mujoco_step_us: f64,
    pub source: &'static str,
    pub note: String,
}

/// Why robosuite's side could not be measured.
#[derive(Debug, thiserror::Error)]
pub enum PeerError {
    #[error("could not start {python}: {error}")]
    Spawn {
        python: String,
        error: std::io::Error,
    },
    #[error("robosuite's benchmark failed under {python} (exit {code:?}): {stderr}")]
    Failed {
        python: String,
        code: Option<i32>,
        stderr: String,
    },
    #[error("robosuite's benchmark printed no report: {0}")]
    BadReport(String),
    #[error(transparent)]
    Env(#[from] crate::env::EnvError),
}

/// The constants for `task` (NaN for a task without one).
pub fn reference_peer(task: &str) -> RobosuitePeer {
    let rate = ROBOSUITE_ENV_STEPS_PER_SEC
        .iter()
        .find(|(n, _)| *n == task)
        .map_or(f64::NAN, |(_, r)| *r);
    RobosuitePeer {
        env_steps_per_sec: rate,
        cpu_env_steps_per_sec: rate,
        mujoco_step_us: MUJOCO_LIFT_STEP_US,
        source: "reference",
        note: REFERENCE_SOURCE.to_string(),
    }
}

/// Runs robosuite's side with `python` (an interpreter that imports robosuite and mujoco): the
/// same task, steps and samples.
pub fn measure_robosuite(
    python: &Path,
    task: &str,
    steps: usize,
    samples: usize,
) -> Result<RobosuitePeer, PeerError> {
    let name = python.display().to_string();
    let output = Command::new(python)
        .arg("-c")
        .arg(ROBOSUITE_PEER_SCRIPT)
        .arg(crate::env::robosuite_env_name(task))
        .arg(steps.max(1).to_string())
        .arg(samples.max(1).to_string())
        .output()
        .map_err(|error| PeerError::Spawn {
            python: name.clone(),
            error,
        })?;
    let stderr = String::from_utf8_lossy(&output.stderr);
    if !output.status.success() {
        let tail: Vec<&str> = stderr.lines().rev().take(5).collect();
        return Err(PeerError::Failed {
            python: name,
            code: output.status.code(),
            stderr: tail.into_iter().rev().collect::<Vec<_>>().join("\n"),
        });
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    let report: serde_json::Value = stdout
        .lines()
        .rev()
        .find_map(|line| serde_json::from_str(line).ok())
        .ok_or_else(|| PeerError::BadReport(stdout.trim().chars().take(300).collect()))?;
    let number = |key: &str| {
        report[key]
            .as_f64()
            .ok_or_else(|| PeerError::BadReport(format!("no number '{key}' in {report}")))
    };
    let text = |key: &str| report[key].as_str().unwrap_or("?").to_string();
    Ok(RobosuitePeer {
        env_steps_per_sec: number("env_steps_per_sec")?,
        cpu_env_steps_per_sec: number("cpu_env_steps_per_sec")?,
        mujoco_step_us: number("mj_step_us")?,
        source: "measured",
        note: format!(
            "robosuite {} on MuJoCo {}, measured in this run by {name} (same task, steps and samples; uniform random actions)",
            text("robosuite_version"),
            text("mujoco_version")
        ),
    })
}

/// What acts during the timed steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum BenchActions {
    /// The task's scripted expert (reaches, grasps, carries: contact-heavy).
    Expert,
    /// Delta actions drawn uniformly from [-1, 1] with a fixed seed, robosuite's peer workload.
    Random,
}

/// Times `samples` batches of `steps` control steps (episodes restart from the next seed when
/// one ends).
/// With `robosuite_python`, robosuite is timed afterwards on the same task, steps and samples.
pub fn run(
    spec: TaskSpec,
    steps: usize,
    samples: usize,
    actions: BenchActions,
    robosuite_python: Option<&Path>,
) -> Result<EnvBenchReport, PeerError> {
    let task = spec.name.clone();
    // tasks without an expert are timed with the Lift plan's actions (the arm still moves)
    let plan = Plan::for_task(&task).unwrap_or(Plan::Lift);
    let mut env = Env::new(spec, EnvConfig::default(), 0)?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    let mut expert = ScriptedExpert::new(plan);
    let mut seed = 0;
    let mut rates = Vec::with_capacity(samples);
    let mut cpu_rates = Vec::with_capacity(samples);
    for _ in 0..samples.max(1) {
        let start = Instant::now();
        let cpu_start = super::process_cpu_secs();
        for _ in 0..steps.max(1) {
            let action = match actions {
                BenchActions::Expert => expert.act(&env),
                BenchActions::Random => {
                    Action::Delta(std::array::from_fn(|_| rng.random_range(-1.0..=1.0)))
                }
            };
            let info = env.step(&action)?;
            if info.success_held || info.horizon_reached || info.diverged {
                seed += 1;
                env.reset(seed)?;
                expert.reset();
            }
        }
        rates.push(steps.max(1) as f64 / start.elapsed().as_secs_f64());
        cpu_rates.push(steps.max(1) as f64 / (super::process_cpu_secs() - cpu_start));
    }
    let median_of = |values: &[f64]| {
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        sorted[sorted.len() / 2]
    };
    let median = median_of(&rates);
    let cpu_median = median_of(&cpu_rates);
    let peer = match robosuite_python {
        Some(python) => measure_robosuite(python, &task, steps, samples)?,
        None => reference_peer(&task),
    };
    let substep_us = 1e6 / (median * SUBSTEPS_PER_CONTROL_STEP as f64);
    let cpu_substep_us = 1e6 / (cpu_median * SUBSTEPS_PER_CONTROL_STEP as f64);
    Ok(EnvBenchReport {
        task,
        actions,
        env_steps_per_sec: median,
        env_steps_per_sec_samples: rates,
        substep_us,
        robosuite_env_steps_per_sec: peer.env_steps_per_sec,
        robosuite_source: peer.source.to_string(),
        robosuite_note: peer.note,
        speedup_vs_robosuite: median / peer.env_steps_per_sec,
        mujoco_step_us: peer.mujoco_step_us,
        substep_ratio_vs_mujoco: substep_us / peer.mujoco_step_us,
        cpu_env_steps_per_sec: cpu_median,
        cpu_substep_us,
        cpu_speedup_vs_robosuite: cpu_median / peer.cpu_env_steps_per_sec,
        cpu_substep_ratio_vs_mujoco: cpu_substep_us / peer.mujoco_step_us,
    })
}

impl EnvBenchReport {
    pub fn to_text(&self) -> String {
        let label = if self.robosuite_source == "measured" {
            "robosuite (this run)"
        } else {
            "robosuite (constant from elsewhere)"
        };
        format!(
            "ds4d bench env: {} ({:?} actions)\nenv steps/s (median of {} samples): {:.0}  {label}: {:.0}  speedup: {:.2}x\nwall us per 2 ms physics step (controllers included): {:.1}  MuJoCo mj_step: {:.0}  ratio: {:.2}\nby CPU time: env steps/s {:.0} (speedup {:.2}x), us per physics step {:.1} (ratio {:.2})\nrobosuite figures: {}\n",
            self.task,
            self.actions,
            self.env_steps_per_sec_samples.len(),
            self.env_steps_per_sec,
            self.robosuite_env_steps_per_sec,
            self.speedup_vs_robosuite,
            self.substep_us,
            self.mujoco_step_us,
            self.substep_ratio_vs_mujoco,
            self.cpu_env_steps_per_sec,
            self.cpu_speedup_vs_robosuite,
            self.cpu_substep_us,
            self.cpu_substep_ratio_vs_mujoco,
            self.robosuite_note
        )
    }
}
