//! Headless collection with the scripted experts (`ds4d record`): one `Recorder` over many
//! seeds, exactly the per-step calls an operator session makes, with the figures that show
//! recording does not slow the loop.

use std::time::Instant;

use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use crate::env::{Action, Env};
use crate::policy::ScriptedExpert;

use super::recorder::{EpisodeEnd, Recorder, RecorderError, StepEvent, WriteReport};

/// After each episode, for the progress display.
#[derive(Clone, Debug, PartialEq)]
pub struct BatchProgress {
    pub done: usize,
    pub episodes: usize,
    pub successes: usize,
    pub steps: usize,
    pub elapsed_s: f64,
}

/// What a batch produced and what it cost.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BatchReport {
    pub episodes: usize,
    pub demos: usize,
    pub rejected: usize,
    pub control_steps: usize,
    pub wall_s: f64,
    /// Simulated seconds (control steps / 20 Hz).
    pub simulated_s: f64,
    pub steps_per_s: f64,
    /// Simulated time over wall time.
    pub real_time_factor: f64,
    /// Per recorded step: the recorder's own work (state copy, observation map, append), the
    /// observation sources (camera rendering), the env step, and the expert.
    pub recording_us_per_step: f64,
    pub cameras_us_per_step: f64,
    pub env_step_us_per_step: f64,
    pub policy_us_per_step: f64,
    /// Background write per episode (open, write, flush, close, fsync), seconds.
    pub write_s_mean: f64,
    pub write_s_max: f64,
    /// Total time episode starts waited for the previous episode to be durable.
    pub durability_wait_s: f64,
    pub writes: Vec<WriteReport>,
}

fn clip(a: [f64; 7]) -> [f64; 7] {
    a.map(|x| x.clamp(-1.0, 1.0))
}

/// Separates the action-noise stream from the other draws made from an episode's seed.
const ACTION_NOISE_STREAM: u64 = 0x6163_7469_6f6e_6e7a;

/// Gaussian noise on the six arm entries of a scripted expert's delta actions, drawn from the
/// episode's seed (MimicGen's practice for generated demonstrations: the expert, closed-loop,
/// corrects it, so the demonstrations show recoveries from states a noise-free expert never
/// visits). The noisy action is the one executed and recorded.
#[derive(Clone, Debug)]
pub struct ActionNoise {
    normal: Normal<f64>,
    rng: rand_chacha::ChaCha8Rng,
}

impl ActionNoise {
    /// `None` for a standard deviation of 0; an error for a negative or non-finite one, or one
    /// above 1 (the whole normalised action range).
    pub fn new(std: f64) -> Result<Option<Self>, String> {
        if !std.is_finite() || !(0.0..=1.0).contains(&std) {
            return Err(format!(
                "the action noise must be a standard deviation from 0 to 1 (normalised action units), not {std}"
            ));
        }
        if std == 0.0 {
            return Ok(None);
        }
        let normal = Normal::new(0.0, std).map_err(|e| e.to_string())?;
        Ok(Some(Self {
            normal,
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(ACTION_NOISE_STREAM),
        }))
    }

    pub fn std(&self) -> f64 {
        self.normal.std_dev()
    }

    /// Restarts the stream for the episode of `seed`.
    pub fn reset(&mut self, seed: u64) {
        self.rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ ACTION_NOISE_STREAM);
    }

    /// `action` with noise on its arm entries (the gripper entry unchanged), clipped to [-1, 1].
    pub fn apply(&mut self, action: [f64; 7]) -> [f64; 7] {
        let mut noisy = action;
        for x in noisy.iter_mut().take(6) {
            *x += self.normal.sample(&mut self.rng);
        }
        clip(noisy)
    }
}

/// Records `episodes` episodes of `expert` from seeds `first_seed`, `first_seed + 1`, ...; each
/// ends at success held (a demo) or the horizon (a rejected attempt). With `noise`, the expert's
/// actions are perturbed before they are executed (and recorded). `progress` is called after
/// every episode, `after_step` after every control step with the episode's index (a
/// SimulatorNode publishes from it).
#[allow(clippy::too_many_arguments)]
pub fn record_scripted(
    env: &mut Env,
    expert: &mut ScriptedExpert,
    mut noise: Option<ActionNoise>,
    mut recorder: Recorder,
    first_seed: u64,
    episodes: usize,
    mut progress: impl FnMut(&BatchProgress),
    mut after_step: impl FnMut(&mut Env, usize),
) -> Result<BatchReport, BatchError> {
    let clock = Instant::now();
    let mut steps = 0usize;
    let mut successes = 0usize;
    let mut env_s = 0.0;
    let mut policy_s = 0.0;
    for k in 0..episodes {
        let seed = first_seed + k as u64;
        env.reset(seed)?;
        expert.reset();
        if let Some(noise) = noise.as_mut() {
            noise.reset(seed);
        }
        recorder.start()?;
        loop {
            recorder.observe_before(env)?;
            let t = Instant::now();
            let action = expert.act(env);
            let mut delta = clip(match action {
                Action::Delta(a) => a,
                Action::Absolute {
                    world_from_gripper_goal,
                    gripper,
                } => env.delta_action_toward(&world_from_gripper_goal, gripper),
            });
            if let Some(noise) = noise.as_mut() {
                delta = noise.apply(delta);
            }
            let t_env = Instant::now();
            policy_s += (t_env - t).as_secs_f64();
            // the recorded action is the executed one
            let info = env.step(&Action::Delta(delta))?;
            env_s += t_env.elapsed().as_secs_f64();
            after_step(env, k);
            steps += 1;
            let event = recorder.record_step(
                env,
                delta,
                env.last_action_abs(),
                &info,
                clock.elapsed().as_secs_f64(),
            )?;
            if let StepEvent::Ended { end, .. } = event {
                if end == EpisodeEnd::Success {
                    successes += 1;
                }
                break;
            }
        }
        progress(&BatchProgress {
            done: k + 1,
            episodes,
            successes,
            steps,
            elapsed_s: clock.elapsed().as_secs_f64(),
        });
    }
    let (writes, stats) = recorder.finish()?;
    let wall_s = clock.elapsed().as_secs_f64();
    let per_step = |s: f64| 1e6 * s / steps.max(1) as f64;
    let write_times: Vec<f64> = writes.iter().map(|w| w.write_s).collect();
    let simulated_s = steps as f64 / crate::env::CONTROL_RATE_HZ;
    Ok(BatchReport {
        episodes,
        demos: writes
            .iter()
            .filter(|w| w.demo && w.error.is_none())
            .count(),
        rejected: writes
            .iter()
            .filter(|w| !w.demo && w.error.is_none())
            .count(),
        control_steps: steps,
        wall_s,
        simulated_s,
        steps_per_s: steps as f64 / wall_s.max(1e-9),
        real_time_factor: simulated_s / wall_s.max(1e-9),
        recording_us_per_step: per_step(stats.bookkeeping_s),
        cameras_us_per_step: per_step(stats.source_s),
        env_step_us_per_step: per_step(env_s),
        policy_us_per_step: per_step(policy_s),
        write_s_mean: write_times.iter().sum::<f64>() / write_times.len().max(1) as f64,
        write_s_max: write_times.iter().copied().fold(0.0, f64::max),
        durability_wait_s: stats.durability_wait_s,
        writes,
    })
}

#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    #[error(transparent)]
    Recorder(#[from] RecorderError),
    #[error("environment: {0}")]
    Env(#[from] crate::env::EnvError),
}
