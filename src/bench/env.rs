//! `ds4d bench env`: environment steps per second (20 Hz control steps, each 25 physics substeps
//! of 2 ms with the OSC and finger controllers, no rendering) and the physics time per 2 ms step,
//! against robosuite: measured in the same run when an interpreter with robosuite is given
//! (`benches/peers/robosuite_env.py`, its samples alternating with ds4d's), otherwise against constants measured elsewhere, and
//! labelled so.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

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
    /// Median of robosuite's samples (measured) or the constant (reference).
    pub robosuite_env_steps_per_sec: f64,
    /// robosuite's samples, each timed right after the ds4d sample of the same index (empty
    /// for the constant).
    pub robosuite_env_steps_per_sec_samples: Vec<f64>,
    /// "measured" (robosuite ran beside ds4d in this run) or "reference" (a constant).
    pub robosuite_source: String,
    /// What the robosuite figures are: versions and interpreter, or where the constants are from.
    pub robosuite_note: String,
    /// ours / robosuite (above 1: faster): measured, the median of the per-pair ratios (each
    /// ds4d sample over the robosuite sample timed right after it); reference, our median over
    /// the constant.
    pub speedup_vs_robosuite: f64,
    /// The per-pair ratios (empty for the constant).
    pub pair_speedups: Vec<f64>,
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

/// robosuite's side as a running process (`benches/peers/robosuite_env.py`): one env built
/// once, timed one sample at a time on request, so ds4d's samples and robosuite's alternate
/// and both see the same machine load.
pub struct RobosuiteProcess {
    python: String,
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    stderr: Arc<Mutex<String>>,
    /// The "ready" line: versions.
    hello: serde_json::Value,
}

impl std::fmt::Debug for RobosuiteProcess {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobosuiteProcess")
            .field("python", &self.python)
            .finish()
    }
}

impl RobosuiteProcess {
    /// Starts robosuite's side under `python` and waits until its env is built.
    pub fn start(python: &Path, task: &str, steps: usize) -> Result<Self, PeerError> {
        let name = python.display().to_string();
        let mut child = Command::new(python)
            .arg("-c")
            .arg(ROBOSUITE_PEER_SCRIPT)
            .arg(crate::env::robosuite_env_name(task))
            .arg(steps.max(1).to_string())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|error| PeerError::Spawn {
                python: name.clone(),
                error,
            })?;
        let (Some(stdin), Some(stdout), Some(mut stderr_pipe)) =
            (child.stdin.take(), child.stdout.take(), child.stderr.take())
        else {
            let _ = child.kill();
            return Err(PeerError::BadReport("no pipes to the interpreter".into()));
        };
        // drained on a thread of its own, so warnings can never fill the pipe and stall it
        let stderr = Arc::new(Mutex::new(String::new()));
        let sink = stderr.clone();
        std::thread::spawn(move || {
            let mut text = String::new();
            let _ = stderr_pipe.read_to_string(&mut text);
            *sink.lock().unwrap_or_else(|e| e.into_inner()) = text;
        });
        let mut process = Self {
            python: name,
            child,
            stdin,
            stdout: BufReader::new(stdout),
            stderr,
            hello: serde_json::Value::Null,
        };
        let hello = process.read_reply()?;
        if hello["ready"] != serde_json::Value::Bool(true) {
            return Err(PeerError::BadReport(format!(
                "expected a ready line, got {hello}"
            )));
        }
        process.hello = hello;
        Ok(process)
    }

    /// The next JSON line; at the end of the output, the interpreter's exit and stderr.
    fn read_reply(&mut self) -> Result<serde_json::Value, PeerError> {
        loop {
            let mut line = String::new();
            let read = self.stdout.read_line(&mut line).unwrap_or(0);
            if read == 0 {
                return Err(self.failure());
            }
            // anything else a library prints on stdout is skipped
            if let Ok(value @ serde_json::Value::Object(_)) = serde_json::from_str(line.trim()) {
                return Ok(value);
            }
        }
    }

    fn failure(&mut self) -> PeerError {
        let status = self.child.wait().ok();
        // the stderr thread ends when the process has exited and the pipe closed
        let deadline = Instant::now() + Duration::from_secs(2);
        let text = loop {
            let text = self
                .stderr
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .clone();
            if !text.is_empty() || Instant::now() > deadline {
                break text;
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        let tail: Vec<&str> = text.lines().rev().take(5).collect();
        PeerError::Failed {
            python: self.python.clone(),
            code: status.and_then(|s| s.code()),
            stderr: tail.into_iter().rev().collect::<Vec<_>>().join("\n"),
        }
    }

    fn request(&mut self, command: &str, key: &str) -> Result<serde_json::Value, PeerError> {
        if writeln!(self.stdin, "{command}")
            .and_then(|()| self.stdin.flush())
            .is_err()
        {
            return Err(self.failure());
        }
        let reply = self.read_reply()?;
        if reply.get(key).and_then(|v| v.as_f64()).is_none() {
            return Err(PeerError::BadReport(format!(
                "no number '{key}' in {reply}"
            )));
        }
        Ok(reply)
    }

    /// One timed sample: (env steps per wall second, per CPU second).
    pub fn sample(&mut self) -> Result<(f64, f64), PeerError> {
        let reply = self.request("sample", "env_steps_per_sec")?;
        let cpu = reply["cpu_env_steps_per_sec"].as_f64().unwrap_or(f64::NAN);
        Ok((reply["env_steps_per_sec"].as_f64().unwrap_or(f64::NAN), cpu))
    }

    /// MuJoCo's bare step on the task's model, microseconds (the mean of 1000 steps).
    pub fn mujoco_step_us(&mut self) -> Result<f64, PeerError> {
        let reply = self.request("mujoco", "mj_step_us")?;
        Ok(reply["mj_step_us"].as_f64().unwrap_or(f64::NAN))
    }

    /// Versions and interpreter, for the report.
    pub fn note(&self) -> String {
        let text = |key: &str| self.hello[key].as_str().unwrap_or("?").to_string();
        format!(
            "robosuite {} on MuJoCo {}, measured in this run by {} (same task and steps, its samples alternating with ds4d's; uniform random actions)",
            text("robosuite_version"),
            text("mujoco_version"),
            self.python
        )
    }
}

impl Drop for RobosuiteProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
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
/// one ends). With `robosuite_python`, robosuite's samples alternate with ds4d's (ds4d,
/// robosuite, ds4d, ...) and the speedup is the median of the per-pair ratios.
pub fn run(
    spec: TaskSpec,
    steps: usize,
    samples: usize,
    actions: BenchActions,
    robosuite_python: Option<&Path>,
) -> Result<EnvBenchReport, PeerError> {
    let task = spec.name.clone();
    // started (robosuite imported, its env built) before anything is timed
    let mut peer_process = robosuite_python
        .map(|python| RobosuiteProcess::start(python, &task, steps))
        .transpose()?;
    // tasks without an expert are timed with the Lift plan's actions (the arm still moves)
    let plan = Plan::for_task(&task).unwrap_or(Plan::Lift);
    let mut env = Env::new(spec, EnvConfig::default(), 0)?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    let mut expert = ScriptedExpert::new(plan);
    let mut seed = 0;
    let samples = samples.max(1);
    let mut rates = Vec::with_capacity(samples);
    let mut cpu_rates = Vec::with_capacity(samples);
    let mut peer_rates = Vec::with_capacity(samples);
    let mut peer_cpu_rates = Vec::with_capacity(samples);
    for _ in 0..samples {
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
        if let Some(process) = peer_process.as_mut() {
            let (wall, cpu) = process.sample()?;
            peer_rates.push(wall);
            peer_cpu_rates.push(cpu);
        }
    }
    let median = super::median(&rates);
    let cpu_median = super::median(&cpu_rates);
    let (peer, speedup, cpu_speedup, pair_speedups) = match peer_process.as_mut() {
        Some(process) => {
            let mut mujoco_us = Vec::with_capacity(samples);
            for _ in 0..samples {
                mujoco_us.push(process.mujoco_step_us()?);
            }
            let pairs: Vec<f64> = rates.iter().zip(&peer_rates).map(|(a, b)| a / b).collect();
            let cpu_pairs: Vec<f64> = cpu_rates
                .iter()
                .zip(&peer_cpu_rates)
                .map(|(a, b)| a / b)
                .collect();
            let peer = RobosuitePeer {
                env_steps_per_sec: super::median(&peer_rates),
                cpu_env_steps_per_sec: super::median(&peer_cpu_rates),
                mujoco_step_us: super::median(&mujoco_us),
                source: "measured",
                note: process.note(),
            };
            (
                peer,
                super::median(&pairs),
                super::median(&cpu_pairs),
                pairs,
            )
        }
        None => {
            let peer = reference_peer(&task);
            let (speedup, cpu_speedup) = (
                median / peer.env_steps_per_sec,
                cpu_median / peer.cpu_env_steps_per_sec,
            );
            (peer, speedup, cpu_speedup, Vec::new())
        }
    };
    drop(peer_process);
    let substep_us = 1e6 / (median * SUBSTEPS_PER_CONTROL_STEP as f64);
    let cpu_substep_us = 1e6 / (cpu_median * SUBSTEPS_PER_CONTROL_STEP as f64);
    Ok(EnvBenchReport {
        task,
        actions,
        env_steps_per_sec: median,
        env_steps_per_sec_samples: rates,
        substep_us,
        robosuite_env_steps_per_sec: peer.env_steps_per_sec,
        robosuite_env_steps_per_sec_samples: peer_rates,
        robosuite_source: peer.source.to_string(),
        robosuite_note: peer.note,
        speedup_vs_robosuite: speedup,
        pair_speedups,
        mujoco_step_us: peer.mujoco_step_us,
        substep_ratio_vs_mujoco: substep_us / peer.mujoco_step_us,
        cpu_env_steps_per_sec: cpu_median,
        cpu_substep_us,
        cpu_speedup_vs_robosuite: cpu_speedup,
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
        ) + &self.pairs_text()
    }

    /// The per-pair ratios' spread, when robosuite ran beside ds4d.
    fn pairs_text(&self) -> String {
        if self.pair_speedups.is_empty() {
            return String::new();
        }
        let lo = self
            .pair_speedups
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        let hi = self
            .pair_speedups
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        format!(
            "speedup per pair of alternating samples (ds4d, then robosuite): median {:.2}x, range {lo:.2}x .. {hi:.2}x over {} pairs\n",
            self.speedup_vs_robosuite,
            self.pair_speedups.len()
        )
    }
}
