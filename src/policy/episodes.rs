//! Runs whole episodes of a policy in an environment (the headless batch behind `ds4d headless`).

use std::time::Instant;

use super::scripted::ScriptedExpert;
use crate::env::{Env, EnvError};

/// How one episode ended.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EpisodeResult {
    pub seed: u64,
    pub success: bool,
    /// Control steps until success was held (or the horizon, or the step that diverged).
    pub steps: usize,
    pub divergences: usize,
}

/// Runs `expert` for one episode of `env` from `seed`; ends when success has held for the task's
/// hold steps, or at the horizon.
pub fn run_episode(
    env: &mut Env,
    expert: &mut ScriptedExpert,
    seed: u64,
) -> Result<EpisodeResult, EnvError> {
    env.reset(seed)?;
    expert.reset();
    let divergences_before = env.divergences;
    loop {
        let action = expert.act(env);
        let steps_before = env.steps();
        let info = env.step(&action)?;
        // a diverged simulation ends the episode as a failure (the env has already reset): the
        // steps are those it reached, the one that diverged included
        if info.diverged {
            return Ok(EpisodeResult {
                seed,
                success: false,
                steps: steps_before + 1,
                divergences: env.divergences - divergences_before,
            });
        }
        if info.success_held || info.horizon_reached {
            return Ok(EpisodeResult {
                seed,
                success: info.success_held,
                steps: env.steps(),
                divergences: env.divergences - divergences_before,
            });
        }
    }
}

/// Many episodes with consecutive seeds from `first_seed`; returns the results and wall seconds.
pub fn run_batch(
    env: &mut Env,
    expert: &mut ScriptedExpert,
    first_seed: u64,
    episodes: usize,
) -> Result<(Vec<EpisodeResult>, f64), EnvError> {
    let start = Instant::now();
    let mut results = Vec::with_capacity(episodes);
    for k in 0..episodes {
        results.push(run_episode(env, expert, first_seed + k as u64)?);
    }
    Ok((results, start.elapsed().as_secs_f64()))
}
