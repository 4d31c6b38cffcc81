//! One demonstration in memory: the per-step columns robomimic reads (actions, states, rewards,
//! dones, observations), the raw input stream, metadata, and the episode lifecycle (start,
//! automatic success after a hold, failure, discard) with control-rate monitoring.

use std::collections::BTreeMap;

/// Per-step values of one observation key.
#[derive(Clone, Debug, PartialEq)]
pub enum Column {
    /// `width` floats per step (stored as float64).
    LowDim { width: usize, values: Vec<f64> },
    /// `height x width x channels` bytes per step, rows top to bottom (stored as uint8).
    Image {
        height: usize,
        width: usize,
        channels: usize,
        pixels: Vec<u8>,
    },
}

impl Column {
    pub fn steps(&self) -> usize {
        match self {
            Column::LowDim { width, values } => values.len().checked_div(*width).unwrap_or(0),
            Column::Image {
                height,
                width,
                channels,
                pixels,
            } => pixels
                .len()
                .checked_div(height * width * channels)
                .unwrap_or(0),
        }
    }
}

/// One observation value for one step.
#[derive(Clone, Debug, PartialEq)]
pub enum ObsValue {
    LowDim(Vec<f64>),
    Image {
        height: usize,
        width: usize,
        channels: usize,
        pixels: Vec<u8>,
    },
}

/// Observations of one step, by robomimic key (e.g. `robot0_eef_pos`, `agentview_image`).
pub type Observation = BTreeMap<String, ObsValue>;

/// Why an episode did not become a training demonstration.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Rejection {
    /// The operator threw it away (key, pedal or UI), with their reason.
    Discarded(String),
    /// It ended without success (timeout, give-up, a simulation fault), with the reason.
    Failed(String),
}

impl Rejection {
    pub fn kind(&self) -> &'static str {
        match self {
            Rejection::Discarded(_) => "discarded",
            Rejection::Failed(_) => "failed",
        }
    }

    pub fn reason(&self) -> &str {
        match self {
            Rejection::Discarded(r) | Rejection::Failed(r) => r,
        }
    }
}

/// Who, what and when: stored as attributes of the episode's group.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeMeta {
    pub task: String,
    pub seed: u64,
    pub operator: String,
    /// Input interface: `mtm-udp`, `mtm-ros1`, `keyboard`, `spacemouse`, `scripted`, ...
    pub interface: String,
    /// Teleoperation motion scale, when the interface has one.
    pub motion_scale: Option<f64>,
    /// Standard deviation of the Gaussian noise added to a scripted expert's six arm action
    /// entries before they were executed (and recorded as executed), when there was any.
    pub action_noise_std: Option<f64>,
    pub started_unix_s: f64,
    pub ended_unix_s: f64,
    pub control_rate_hz: f64,
    /// Control steps that started later than 1.5 periods after the previous one.
    pub late_steps: usize,
    /// Largest gap between consecutive control steps, seconds.
    pub max_step_gap_s: f64,
    pub ds4d_version: String,
    /// The interface-study trial this episode was (its `trials.csv` row as a JSON object, with
    /// the metrics): written as the JSON attribute `study_trial_json`, and each number in it as an
    /// attribute `study_<key>`.
    pub study_trial: Option<serde_json::Value>,
}

impl EpisodeMeta {
    pub fn new(task: &str, seed: u64, operator: &str, interface: &str) -> Self {
        Self {
            task: task.into(),
            seed,
            operator: operator.into(),
            interface: interface.into(),
            motion_scale: None,
            action_noise_std: None,
            started_unix_s: 0.0,
            ended_unix_s: 0.0,
            control_rate_hz: 20.0,
            late_steps: 0,
            max_step_gap_s: 0.0,
            ds4d_version: env!("CARGO_PKG_VERSION").into(),
            study_trial: None,
        }
    }
}

/// The raw input stream at its full rate: one row per device sample, `columns` names them
/// (the first column is the receive time, seconds since the episode started).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct InputStream {
    pub columns: Vec<String>,
    pub rows: Vec<f64>,
}

impl InputStream {
    pub fn new(columns: &[&str]) -> Self {
        Self {
            columns: columns.iter().map(|c| c.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    /// Appends one sample; a row of the wrong width is refused.
    pub fn push(&mut self, row: &[f64]) -> Result<(), EpisodeError> {
        if row.len() != self.columns.len() {
            return Err(EpisodeError::Shape(format!(
                "input row has {} values, stream has {} columns",
                row.len(),
                self.columns.len()
            )));
        }
        self.rows.extend_from_slice(row);
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.rows.len().checked_div(self.columns.len()).unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EpisodeError {
    #[error("step does not fit the episode: {0}")]
    Shape(String),
    #[error("{0} is not finite")]
    NonFinite(&'static str),
}

/// A finished or in-progress episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    pub meta: EpisodeMeta,
    /// Normalised delta actions in [-1, 1] (N x 7).
    pub actions: Vec<[f64; 7]>,
    /// Absolute actions: gripper position (3), axis-angle orientation (3), gripper command (N x 7).
    pub actions_abs: Vec<[f64; 7]>,
    /// Full simulator state before each action (N x S), for exact replay.
    pub states: Vec<Vec<f64>>,
    pub rewards: Vec<f64>,
    pub dones: Vec<bool>,
    /// Observation before each action.
    pub obs: BTreeMap<String, Column>,
    /// Observation after each action (the next step's `obs`; the last one after the final action).
    pub next_obs: BTreeMap<String, Column>,
    pub input_stream: InputStream,
    /// Wall-clock time of each control step, seconds since the episode's first step (empty
    /// when the episode was not timed, e.g. a synthetic one): the measured control period, so a
    /// loop that fell behind its rate is visible in the data, not hidden.
    pub step_wall_s: Vec<f64>,
    /// The full state after the last action (the state `next_obs` of the last step was taken
    /// in), so image extraction from states is exact for every `next_obs` too.
    pub final_state: Option<Vec<f64>>,
    /// Whether the task's success check held for the required consecutive steps.
    pub success: bool,
}

/// Checks that `observation` fits `columns` (same keys, kinds and shapes, finite values) without
/// changing anything.
fn check(
    columns: &BTreeMap<String, Column>,
    observation: &Observation,
    steps: usize,
) -> Result<(), EpisodeError> {
    if steps > 0 && columns.len() != observation.len() {
        return Err(EpisodeError::Shape(format!(
            "{} observation keys, episode has {}",
            observation.len(),
            columns.len()
        )));
    }
    for (key, value) in observation {
        if let ObsValue::LowDim(v) = value
            && v.iter().any(|x| !x.is_finite())
        {
            return Err(EpisodeError::NonFinite("observation"));
        }
        if let ObsValue::Image {
            height,
            width,
            channels,
            pixels,
        } = value
            && pixels.len() != height * width * channels
        {
            return Err(EpisodeError::Shape(format!(
                "image '{key}' has {} bytes, not {height} x {width} x {channels}",
                pixels.len()
            )));
        }
        let fits = match (columns.get(key), value) {
            (None, _) => steps == 0,
            (Some(Column::LowDim { width, .. }), ObsValue::LowDim(v)) => v.len() == *width,
            (
                Some(Column::Image {
                    height,
                    width,
                    channels,
                    ..
                }),
                ObsValue::Image {
                    height: h,
                    width: w,
                    channels: c,
                    ..
                },
            ) => (h, w, c) == (height, width, channels),
            _ => false,
        };
        if !fits {
            return Err(EpisodeError::Shape(format!(
                "observation '{key}' changed shape or kind"
            )));
        }
    }
    Ok(())
}

/// Appends a checked observation (see `check`).
fn append(columns: &mut BTreeMap<String, Column>, observation: &Observation) {
    for (key, value) in observation {
        if !columns.contains_key(key) {
            let column = match value {
                ObsValue::LowDim(v) => Column::LowDim {
                    width: v.len(),
                    values: Vec::new(),
                },
                ObsValue::Image {
                    height,
                    width,
                    channels,
                    ..
                } => Column::Image {
                    height: *height,
                    width: *width,
                    channels: *channels,
                    pixels: Vec::new(),
                },
            };
            columns.insert(key.clone(), column);
        }
        match (columns.get_mut(key), value) {
            (Some(Column::LowDim { values, .. }), ObsValue::LowDim(v)) => {
                values.extend_from_slice(v)
            }
            (Some(Column::Image { pixels, .. }), ObsValue::Image { pixels: p, .. }) => {
                pixels.extend_from_slice(p)
            }
            // check() ruled out every other pairing
            _ => {}
        }
    }
}

impl Episode {
    pub fn new(meta: EpisodeMeta, input_columns: &[&str]) -> Self {
        Self {
            meta,
            actions: Vec::new(),
            actions_abs: Vec::new(),
            states: Vec::new(),
            rewards: Vec::new(),
            dones: Vec::new(),
            obs: BTreeMap::new(),
            next_obs: BTreeMap::new(),
            input_stream: InputStream::new(input_columns),
            step_wall_s: Vec::new(),
            final_state: None,
            success: false,
        }
    }

    pub fn len(&self) -> usize {
        self.actions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Appends one control step: the state and observation before the action, the action in
    /// both forms, the reward and done flag, and the observation after it. Nothing is appended
    /// when any part is malformed.
    pub fn push_step(
        &mut self,
        state: &[f64],
        obs: &Observation,
        action: [f64; 7],
        action_abs: [f64; 7],
        reward: f64,
        done: bool,
        next_obs: &Observation,
    ) -> Result<(), EpisodeError> {
        if action.iter().any(|x| !x.is_finite()) || action.iter().any(|x| x.abs() > 1.0) {
            return Err(EpisodeError::Shape(
                "normalised action outside [-1, 1] or not finite".into(),
            ));
        }
        if action_abs
            .iter()
            .chain(state)
            .chain(std::iter::once(&reward))
            .any(|x| !x.is_finite())
        {
            return Err(EpisodeError::NonFinite("absolute action, state or reward"));
        }
        if let Some(first) = self.states.first()
            && first.len() != state.len()
        {
            return Err(EpisodeError::Shape(format!(
                "state has {} values, episode has {}",
                state.len(),
                first.len()
            )));
        }
        // check both observations first, so a bad step leaves the episode untouched (and no
        // column is copied: a step costs the same at step 1 and step 1000)
        let steps = self.len();
        check(&self.obs, obs, steps)?;
        check(&self.next_obs, next_obs, steps)?;
        append(&mut self.obs, obs);
        append(&mut self.next_obs, next_obs);
        self.states.push(state.to_vec());
        self.actions.push(action);
        self.actions_abs.push(action_abs);
        self.rewards.push(reward);
        self.dones.push(done);
        Ok(())
    }
}

/// Where an episode stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EpisodeOutcome {
    Running,
    /// The success check held for `success_hold_steps` consecutive steps.
    Succeeded,
    /// The horizon was reached without success.
    TimedOut,
}

/// Decides when an episode ends and watches the control rate.
#[derive(Clone, Debug)]
pub struct EpisodeMonitor {
    pub success_hold_steps: usize,
    pub horizon_steps: usize,
    pub control_period_s: f64,
    streak: usize,
    steps: usize,
    last_step_s: Option<f64>,
    pub late_steps: usize,
    pub max_step_gap_s: f64,
}

impl EpisodeMonitor {
    /// robosuite/robomimic collection: success must hold 10 steps, horizon 1000, 20 Hz.
    pub fn new(success_hold_steps: usize, horizon_steps: usize, control_rate_hz: f64) -> Self {
        Self {
            success_hold_steps: success_hold_steps.max(1),
            horizon_steps,
            control_period_s: 1.0 / control_rate_hz,
            streak: 0,
            steps: 0,
            last_step_s: None,
            late_steps: 0,
            max_step_gap_s: 0.0,
        }
    }

    /// Records one control step taken at wall time `now_s` whose success check gave `success`.
    /// A step more than 1.5 periods after the previous one is counted late (the loop fell
    /// behind): reported in the metadata, never hidden.
    pub fn step(&mut self, now_s: f64, success: bool) -> EpisodeOutcome {
        if let Some(last) = self.last_step_s {
            let gap = now_s - last;
            self.max_step_gap_s = self.max_step_gap_s.max(gap);
            if gap > 1.5 * self.control_period_s {
                self.late_steps += 1;
            }
        }
        self.last_step_s = Some(now_s);
        self.steps += 1;
        self.streak = if success { self.streak + 1 } else { 0 };
        if self.streak >= self.success_hold_steps {
            EpisodeOutcome::Succeeded
        } else if self.steps >= self.horizon_steps {
            EpisodeOutcome::TimedOut
        } else {
            EpisodeOutcome::Running
        }
    }

    pub fn success_streak(&self) -> usize {
        self.streak
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(x: f64) -> Observation {
        BTreeMap::from([(
            "robot0_eef_pos".to_string(),
            ObsValue::LowDim(vec![x, 0.0, 0.9]),
        )])
    }

    #[test]
    fn steps_append_and_malformed_steps_change_nothing() {
        let mut e = Episode::new(
            EpisodeMeta::new("lift", 1, "alice", "keyboard"),
            &["t_s", "x"],
        );
        e.push_step(
            &[0.0; 4],
            &obs(0.1),
            [0.0; 7],
            [0.0; 7],
            0.0,
            false,
            &obs(0.2),
        )
        .unwrap();
        e.push_step(
            &[0.0; 4],
            &obs(0.2),
            [0.5; 7],
            [0.0; 7],
            1.0,
            true,
            &obs(0.3),
        )
        .unwrap();
        assert_eq!(e.len(), 2);
        assert_eq!(e.obs["robot0_eef_pos"].steps(), 2);
        let before = e.clone();
        assert!(
            e.push_step(
                &[0.0; 3],
                &obs(0.3),
                [0.0; 7],
                [0.0; 7],
                0.0,
                false,
                &obs(0.4)
            )
            .is_err()
        );
        assert!(
            e.push_step(
                &[0.0; 4],
                &obs(0.3),
                [1.5; 7],
                [0.0; 7],
                0.0,
                false,
                &obs(0.4)
            )
            .is_err()
        );
        assert!(
            e.push_step(
                &[0.0; 4],
                &obs(f64::NAN),
                [0.0; 7],
                [0.0; 7],
                0.0,
                false,
                &obs(0.4)
            )
            .is_err()
        );
        let wrong_width =
            BTreeMap::from([("robot0_eef_pos".to_string(), ObsValue::LowDim(vec![1.0]))]);
        assert!(
            e.push_step(
                &[0.0; 4],
                &obs(0.3),
                [0.0; 7],
                [0.0; 7],
                0.0,
                false,
                &wrong_width
            )
            .is_err()
        );
        assert_eq!(e, before);
        assert!(e.input_stream.push(&[0.1]).is_err());
        e.input_stream.push(&[0.1, 2.0]).unwrap();
        assert_eq!(e.input_stream.len(), 1);
    }

    #[test]
    fn success_must_hold_and_late_steps_are_counted() {
        let mut m = EpisodeMonitor::new(10, 1000, 20.0);
        let mut t = 0.0;
        for _ in 0..9 {
            assert_eq!(m.step(t, true), EpisodeOutcome::Running);
            t += 0.05;
        }
        // one failing step resets the streak
        assert_eq!(m.step(t, false), EpisodeOutcome::Running);
        t += 0.05;
        for k in 0..10 {
            let outcome = m.step(t, true);
            assert_eq!(outcome == EpisodeOutcome::Succeeded, k == 9);
            t += 0.05;
        }
        // a 120 ms gap at 20 Hz is late; 60 ms is not
        let mut m = EpisodeMonitor::new(10, 3, 20.0);
        m.step(0.0, false);
        m.step(0.06, false);
        assert_eq!(m.late_steps, 0);
        assert_eq!(m.step(0.18, false), EpisodeOutcome::TimedOut);
        assert_eq!(m.late_steps, 1);
        assert!((m.max_step_gap_s - 0.12).abs() < 1e-12);
    }
}
