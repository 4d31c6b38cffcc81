//! `ds4d headless`: episodes of a policy without a window, with their success rate.

use std::process::ExitCode;

use anyhow::Context;

use crate::env::{Env, EnvConfig, GripperAction};
use crate::policy::episodes::run_batch;
use crate::policy::{Plan, ScriptedExpert};
use crate::tasks::{TaskSpec, load_builtin_or_file};

/// A builtin task by name, or a task file by path.
pub fn task_spec(task: &str) -> anyhow::Result<TaskSpec> {
    Ok(load_builtin_or_file(task)?)
}

pub fn run(
    task: &str,
    episodes: usize,
    seed: u64,
    gripper_action: GripperAction,
    json: bool,
) -> anyhow::Result<ExitCode> {
    let spec = task_spec(task)?;
    let plan = Plan::for_task(&spec.name)
        .with_context(|| format!("task '{}' has no scripted expert (there are experts for lift, stack, pick_place_can, nut_assembly_square, nut_assembly_round)", spec.name))?;
    let name = spec.name.clone();
    let config = EnvConfig {
        gripper_action,
        ..EnvConfig::default()
    };
    let mut env = Env::new(spec, config, seed)?;
    let mut expert = ScriptedExpert::new(plan);
    let (results, wall_secs) = run_batch(&mut env, &mut expert, seed, episodes)?;
    let successes = results.iter().filter(|r| r.success).count();
    let rate = successes as f64 / episodes.max(1) as f64;
    let total_steps: usize = results.iter().map(|r| r.steps).sum();
    let mean_steps = total_steps as f64 / episodes.max(1) as f64;
    let divergences: usize = results.iter().map(|r| r.divergences).sum();
    let failed: Vec<u64> = results
        .iter()
        .filter(|r| !r.success)
        .map(|r| r.seed)
        .collect();
    if json {
        let out = serde_json::json!({
            "task": name, "policy": "scripted", "gripper_action": gripper_action.name(), "episodes": episodes, "first_seed": seed,
            "successes": successes, "success_rate": rate, "mean_episode_steps": mean_steps,
            "wall_secs": wall_secs, "env_steps_per_sec": total_steps as f64 / wall_secs.max(1e-9),
            "divergences": divergences, "failed_seeds": failed, "episodes_detail": results,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "{name}: scripted expert, {episodes} episodes from seed {seed} (gripper action: {})",
            gripper_action.name()
        );
        println!("success rate {:.1}% ({successes}/{episodes})", 100.0 * rate);
        println!(
            "mean episode length {mean_steps:.1} control steps ({:.2} s simulated)",
            mean_steps / 20.0
        );
        println!(
            "wall time {wall_secs:.2} s ({:.0} env steps/s)",
            total_steps as f64 / wall_secs.max(1e-9)
        );
        if divergences > 0 {
            println!("simulation divergences: {divergences} (each ended its episode as a failure)");
        }
        if !failed.is_empty() {
            println!("failed seeds: {failed:?}");
        }
    }
    Ok(ExitCode::SUCCESS)
}
