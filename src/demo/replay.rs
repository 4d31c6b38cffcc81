//! Replay of recorded demonstrations: from their states (every stored state restored and read
//! back, and the observations recomputed from it, must match bit for bit) and from their actions
//! (the delta actions re-executed from the first state: how far the replay drifts and whether
//! it still succeeds) — the check robosuite users miss (robosuite issues 173, 462).

use std::collections::BTreeMap;

use crate::env::{Action, Env, EnvConfig};
use crate::record::{Column, ObsValue, StoredDemo};

/// Replaying one demo from its states.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct StateReplay {
    /// Every restored state read back identical and every low-dim observation recomputed
    /// from it identical to the stored one.
    pub exact: bool,
    /// Steps whose state or observation differed.
    pub mismatched_steps: usize,
    pub max_state_error: f64,
    pub max_obs_error: f64,
    /// The observation key with the largest error (empty when exact).
    pub worst_obs_key: String,
}

/// Replaying one demo from its actions.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ActionReplay {
    /// `reset`: the env's reset for the demo's seed reproduced its first state bit for bit;
    /// `restored`: the first state was restored with `set_state` (the demo did not start at a
    /// reset, e.g. recording began at the first motion).
    pub start: String,
    pub max_state_error: f64,
    /// Largest gripper (eef) position difference to the recorded trajectory, m.
    pub max_eef_error_m: f64,
    pub final_eef_error_m: f64,
    /// Largest difference of the `object` observation's first three values (the first object's
    /// position), m.
    pub max_object_error_m: f64,
    /// The replay's success check held for the task's hold steps at some step.
    pub success: bool,
    /// The replay reproduced every state bit for bit.
    pub exact: bool,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DemoReplay {
    pub name: String,
    pub seed: u64,
    pub steps: usize,
    pub recorded_success: bool,
    pub states: StateReplay,
    pub actions: ActionReplay,
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    a.iter()
        .zip(b)
        .map(|(x, y)| if x == y { 0.0 } else { (x - y).abs() })
        .fold(0.0, f64::max)
}

fn row(column: &Column, step: usize) -> Option<&[f64]> {
    match column {
        Column::LowDim { width, values } => values.get(step * width..(step + 1) * width),
        Column::Image { .. } => None,
    }
}

fn row3_distance(a: &[f64], b: &[f64]) -> f64 {
    if a.len() < 3 || b.len() < 3 {
        return 0.0;
    }
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn low_dim_map(env: &Env) -> BTreeMap<String, Vec<f64>> {
    env.observations()
        .to_map()
        .into_iter()
        .filter_map(|(k, v)| match v {
            ObsValue::LowDim(v) => Some((k, v)),
            ObsValue::Image { .. } => None,
        })
        .collect()
}

/// Restores every stored state and compares what the env reads back and observes.
pub fn replay_states(
    env: &mut Env,
    demo: &StoredDemo,
) -> Result<StateReplay, crate::env::EnvError> {
    let mut report = StateReplay {
        exact: true,
        mismatched_steps: 0,
        max_state_error: 0.0,
        max_obs_error: 0.0,
        worst_obs_key: String::new(),
    };
    for (k, state) in demo.states.iter().enumerate() {
        env.set_state(state)?;
        let state_error = max_abs_diff(&env.state(), state);
        let mut step_ok = env.state() == *state;
        report.max_state_error = report.max_state_error.max(state_error);
        for (key, values) in low_dim_map(env) {
            let Some(stored) = demo.obs.get(&key).and_then(|c| row(c, k)) else {
                continue;
            };
            let error = max_abs_diff(&values, stored);
            if values.as_slice() != stored {
                step_ok = false;
            }
            if error > report.max_obs_error {
                report.max_obs_error = error;
                report.worst_obs_key = key.clone();
            }
        }
        if !step_ok {
            report.mismatched_steps += 1;
            report.exact = false;
        }
    }
    Ok(report)
}

/// Re-executes the stored delta actions from the demo's first state (`env` fresh from
/// `Env::new` or `reset` for the demo's seed).
pub fn replay_actions(
    env: &mut Env,
    demo: &StoredDemo,
) -> Result<ActionReplay, crate::env::EnvError> {
    env.reset(demo.seed)?;
    let first = demo.states.first().cloned().unwrap_or_default();
    let start = if env.state() == first {
        "reset"
    } else {
        env.set_state(&first)?;
        "restored"
    };
    let mut report = ActionReplay {
        start: start.into(),
        max_state_error: 0.0,
        max_eef_error_m: 0.0,
        final_eef_error_m: 0.0,
        max_object_error_m: 0.0,
        success: false,
        exact: true,
    };
    let n = demo.actions.len();
    for (k, action) in demo.actions.iter().enumerate() {
        let info = env.step(&Action::Delta(*action))?;
        if info.success_held {
            report.success = true;
        }
        let obs = low_dim_map(env);
        // after action k: the stored state k + 1, or next_obs of the last step
        if k + 1 < n {
            let state = env.state();
            let error = max_abs_diff(&state, &demo.states[k + 1]);
            report.max_state_error = report.max_state_error.max(error);
            if state != demo.states[k + 1] {
                report.exact = false;
            }
        }
        let recorded = |key: &str| demo.next_obs.get(key).and_then(|c| row(c, k));
        if let (Some(now), Some(then)) = (obs.get("robot0_eef_pos"), recorded("robot0_eef_pos")) {
            let d = row3_distance(now, then);
            report.max_eef_error_m = report.max_eef_error_m.max(d);
            if k + 1 == n {
                report.final_eef_error_m = d;
            }
        }
        if let (Some(now), Some(then)) = (obs.get("object"), recorded("object")) {
            report.max_object_error_m = report.max_object_error_m.max(row3_distance(now, then));
        }
        if info.diverged {
            report.exact = false;
            break;
        }
    }
    Ok(report)
}

/// Both replays of one demo in a fresh env of its task and seed.
pub fn replay_demo(
    spec: &crate::tasks::TaskSpec,
    config: &EnvConfig,
    demo: &StoredDemo,
) -> Result<DemoReplay, crate::env::EnvError> {
    let mut env = Env::new(spec.clone(), config.clone(), demo.seed)?;
    let states = replay_states(&mut env, demo)?;
    // a fresh env: the restores above leave the world in the last stored state
    let mut env = Env::new(spec.clone(), config.clone(), demo.seed)?;
    let actions = replay_actions(&mut env, demo)?;
    Ok(DemoReplay {
        name: demo.name.clone(),
        seed: demo.seed,
        steps: demo.actions.len(),
        recorded_success: demo.success,
        states,
        actions,
    })
}
