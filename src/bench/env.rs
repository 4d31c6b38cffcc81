//! `ds4d bench env`: environment steps per second (20 Hz control steps, each 25 physics substeps
//! of 2 ms with the OSC and finger controllers, no rendering) and the physics time per 2 ms step,
//! against robosuite 1.5.2 on MuJoCo 3.3.7 on this machine class.

use std::time::Instant;

use crate::env::{Env, EnvConfig, SUBSTEPS_PER_CONTROL_STEP};
use crate::policy::{Plan, ScriptedExpert};
use crate::tasks::TaskSpec;

/// robosuite env steps/s (Panda, OSC_POSE, no rendering) per task, and raw MuJoCo's Lift step.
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
    /// Median over samples of control steps per wall second.
    pub env_steps_per_sec: f64,
    pub env_steps_per_sec_samples: Vec<f64>,
    /// Median wall microseconds per 2 ms physics substep, controllers included.
    pub substep_us: f64,
    pub robosuite_env_steps_per_sec: f64,
    /// ours / robosuite (above 1: faster).
    pub speedup_vs_robosuite: f64,
    pub mujoco_lift_step_us: f64,
    /// our substep / MuJoCo's Lift step (below 2 meets the target).
    pub substep_ratio_vs_mujoco: f64,
    /// The same from CPU time instead of wall time (median over samples): on a shared, loaded
    /// machine this is the cost of a step; the wall figures include time given to others.
    pub cpu_env_steps_per_sec: f64,
    pub cpu_substep_us: f64,
    pub cpu_speedup_vs_robosuite: f64,
    pub cpu_substep_ratio_vs_mujoco: f64,
}

/// Times `samples` batches of `steps` control steps of the scripted expert (episodes restart
/// from the next seed when one ends).
pub fn run(
    spec: TaskSpec,
    steps: usize,
    samples: usize,
) -> Result<EnvBenchReport, crate::env::EnvError> {
    let task = spec.name.clone();
    // tasks without an expert are timed with the Lift plan's actions (the arm still moves)
    let plan = Plan::for_task(&task).unwrap_or(Plan::Lift);
    let mut env = Env::new(spec, EnvConfig::default(), 0)?;
    let mut expert = ScriptedExpert::new(plan);
    let mut seed = 0;
    let mut rates = Vec::with_capacity(samples);
    let mut cpu_rates = Vec::with_capacity(samples);
    for _ in 0..samples.max(1) {
        let start = Instant::now();
        let cpu_start = super::process_cpu_secs();
        for _ in 0..steps.max(1) {
            let action = expert.act(&env);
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
    let reference = ROBOSUITE_ENV_STEPS_PER_SEC
        .iter()
        .find(|(n, _)| *n == task)
        .map_or(f64::NAN, |(_, r)| *r);
    let substep_us = 1e6 / (median * SUBSTEPS_PER_CONTROL_STEP as f64);
    let cpu_substep_us = 1e6 / (cpu_median * SUBSTEPS_PER_CONTROL_STEP as f64);
    Ok(EnvBenchReport {
        task,
        env_steps_per_sec: median,
        env_steps_per_sec_samples: rates,
        substep_us,
        robosuite_env_steps_per_sec: reference,
        speedup_vs_robosuite: median / reference,
        mujoco_lift_step_us: MUJOCO_LIFT_STEP_US,
        substep_ratio_vs_mujoco: substep_us / MUJOCO_LIFT_STEP_US,
        cpu_env_steps_per_sec: cpu_median,
        cpu_substep_us,
        cpu_speedup_vs_robosuite: cpu_median / reference,
        cpu_substep_ratio_vs_mujoco: cpu_substep_us / MUJOCO_LIFT_STEP_US,
    })
}

impl EnvBenchReport {
    pub fn to_text(&self) -> String {
        format!(
            "ds4d bench env: {}\nenv steps/s (median of {} samples): {:.0}  robosuite: {:.0}  speedup: {:.2}x\nwall us per 2 ms physics step (controllers included): {:.1}  MuJoCo mj_step (Lift): {:.0}  ratio: {:.2}\nby CPU time: env steps/s {:.0} (speedup {:.2}x), us per physics step {:.1} (ratio {:.2})\n",
            self.task,
            self.env_steps_per_sec_samples.len(),
            self.env_steps_per_sec,
            self.robosuite_env_steps_per_sec,
            self.speedup_vs_robosuite,
            self.substep_us,
            self.mujoco_lift_step_us,
            self.substep_ratio_vs_mujoco,
            self.cpu_env_steps_per_sec,
            self.cpu_speedup_vs_robosuite,
            self.cpu_substep_us,
            self.cpu_substep_ratio_vs_mujoco
        )
    }
}
