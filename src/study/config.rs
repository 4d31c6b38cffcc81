//! The study file (TOML, `docs/study.md`): operators, interfaces, tasks, trials per cell, the
//! order (seeded), rest breaks and the give-up limit; parsed with errors that name the file, the
//! field and the line, then validated; and the schedule it implies (`Schedule`).

use std::path::Path;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

/// Errors reading or checking a study file.
#[derive(Debug, thiserror::Error)]
pub enum StudyConfigError {
    #[error("cannot read {file}: {source}")]
    Read {
        file: String,
        source: std::io::Error,
    },
    #[error("{file}{}: {}{message}", line.map(|l| format!(":{l}")).unwrap_or_default(), if field.is_empty() { String::new() } else { format!("field `{field}`: ") })]
    Parse {
        file: String,
        field: String,
        line: Option<usize>,
        message: String,
    },
}

/// How trials are ordered for each operator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Order {
    /// One block per interface, blocks in a seeded random order per operator (counterbalanced);
    /// inside a block the tasks' trials are shuffled, each task's trials keep their numbers in
    /// time order.
    Blocked,
    /// Every trial of the operator shuffled together (trial numbers per cell stay ascending).
    Interleaved,
    /// Interfaces, then tasks, then trials, as written: no randomisation.
    Fixed,
}

/// Which input path an interface drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InterfaceKind {
    /// An absolute-position master (dVRK MTM): poses, gripper angle and pedals through the
    /// teleoperation mapping (`teleop::Teleop`).
    Mtm,
    /// A rate-controlled 3D mouse (`teleop::delta::spacemouse`, robosuite's scaling).
    Spacemouse,
    /// Discrete key presses (`teleop::delta::keyboard`, robosuite 1.5's key map).
    Keyboard,
    /// A phone held as a 6-DoF pointer (WebXR `immersive-ar`, `teleop::web`): its pose through
    /// the teleoperation mapping, an on-screen hold-to-move button, a gripper slider.
    Phone,
    /// A VR headset's controller (WebXR `immersive-vr`): trigger -> gripper, grip button held
    /// -> move.
    Vr,
}

impl InterfaceKind {
    pub fn label(self) -> &'static str {
        match self {
            InterfaceKind::Mtm => "mtm",
            InterfaceKind::Spacemouse => "spacemouse",
            InterfaceKind::Keyboard => "keyboard",
            InterfaceKind::Phone => "phone",
            InterfaceKind::Vr => "vr",
        }
    }

    /// An absolute pose device (the MTM, a phone, a VR controller): its poses go through the
    /// teleoperation mapping, and its trials record the master stream.
    pub fn follows_poses(self) -> bool {
        matches!(
            self,
            InterfaceKind::Mtm | InterfaceKind::Phone | InterfaceKind::Vr
        )
    }

    /// The WebXR device of `phone` and `vr`.
    pub fn web_device(self) -> Option<crate::teleop::WebDevice> {
        match self {
            InterfaceKind::Phone => Some(crate::teleop::WebDevice::Phone),
            InterfaceKind::Vr => Some(crate::teleop::WebDevice::Vr),
            _ => None,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudySection {
    pub name: String,
    /// Seeds the order and, in `study simulate`, the simulated operators.
    #[serde(default)]
    pub seed: u64,
    pub trials_per_cell: usize,
    #[serde(default = "default_order")]
    pub order: Order,
    /// A trial that has not succeeded after this long (from its start) counts as a give-up.
    #[serde(default = "default_give_up")]
    pub give_up_after_secs: f64,
    /// Layout seed of the first trial; trial k of the study (in schedule order) uses this + k.
    #[serde(default = "default_first_layout_seed")]
    pub first_layout_seed: u64,
    /// Keep, in the demonstrations, the idle control steps: those a master spends clutched from
    /// start to end (the robot holds its pose while the hand is brought back), and no-ops (the
    /// arm's delta under `operate::IDLE_DELTA` in every axis and the gripper command unchanged). Off by
    /// default: such a step repeats the previous state with a zero action, and a policy
    /// trained on a second of them at the same place learns to wait there (the no-op actions
    /// OpenVLA's and DROID's pipelines drop). The trial's metrics count them either way.
    #[serde(default)]
    pub record_idle_steps: bool,
    /// What the recorded actions' gripper value means: `"target"` (ds4d's opening target, the
    /// pinch's opening as it is) or `"robosuite"` (robosuite's sign rule: the pinch as its grasp
    /// toggle, +1 below half open, -1 above; `Env::set_goal_now`).
    #[serde(default)]
    pub gripper_action: crate::env::GripperAction,
    /// When a master's (mtm, phone, vr) target becomes the robot's goal in `study simulate`:
    /// `"every-substep"` (the live session's lowest-latency path) or `"per-control-step"`
    /// (robosuite's: one delta action a control step, held; the demonstrations then replay
    /// from their actions). `operate::MasterGoal`.
    #[serde(default)]
    pub master_goal: crate::operate::MasterGoal,
}

fn default_order() -> Order {
    Order::Blocked
}
fn default_give_up() -> f64 {
    60.0
}
fn default_first_layout_seed() -> u64 {
    1000
}

/// Rest breaks the session offers (the UI counts them down; `study plan` lists them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RestSection {
    /// A break after every this many trials of an operator (0: none).
    #[serde(default)]
    pub every_trials: usize,
    /// A break whenever the interface changes.
    #[serde(default = "default_true")]
    pub between_interfaces: bool,
    #[serde(default = "default_rest_secs")]
    pub duration_secs: f64,
}

fn default_true() -> bool {
    true
}
fn default_rest_secs() -> f64 {
    60.0
}

impl Default for RestSection {
    fn default() -> Self {
        Self {
            every_trials: 0,
            between_interfaces: true,
            duration_secs: default_rest_secs(),
        }
    }
}

/// Parameters of a simulated operator (`study simulate` only; see `study::operators`). Every
/// field has a default; a person's entry needs none of them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulatedOperatorConfig {
    /// Visual reaction time before a new sub-movement, s.
    pub reaction_time_s: f64,
    /// Fitts's law MT = a + b log2(D/W + 1): intercept, s.
    pub fitts_a_s: f64,
    /// Fitts's law slope on the first trial, s per bit.
    pub fitts_b_s_per_bit: f64,
    /// Slope after full practice, s per bit (power law of practice from the first value).
    pub fitts_b_practised_s_per_bit: f64,
    /// Power-law exponent of practice: b_k = b_inf + (b_1 - b_inf) k^-alpha.
    pub practice_exponent: f64,
    /// Physiological tremor of the hand, RMS per axis, m (at about 9 Hz).
    pub tremor_rms_m: f64,
    /// Endpoint scatter of a reach, standard deviation as a fraction of its amplitude.
    pub endpoint_noise_fraction: f64,
    /// Radius of the comfortable hand workspace of a master around its home, m: a reach that
    /// would leave it is preceded by a clutch and a return toward home.
    pub hand_workspace_radius_m: f64,
}

impl Default for SimulatedOperatorConfig {
    fn default() -> Self {
        Self {
            reaction_time_s: 0.25,
            fitts_a_s: 0.2,
            fitts_b_s_per_bit: 0.22,
            fitts_b_practised_s_per_bit: 0.12,
            practice_exponent: 0.7,
            tremor_rms_m: 0.00015,
            endpoint_noise_fraction: 0.06,
            hand_workspace_radius_m: 0.15,
        }
    }
}

impl SimulatedOperatorConfig {
    fn validate(&self, field: &str) -> Result<(), String> {
        let checks: [(&str, f64, f64, f64); 8] = [
            ("reaction_time_s", self.reaction_time_s, 0.0, 2.0),
            ("fitts_a_s", self.fitts_a_s, 0.0, 5.0),
            ("fitts_b_s_per_bit", self.fitts_b_s_per_bit, 0.01, 5.0),
            (
                "fitts_b_practised_s_per_bit",
                self.fitts_b_practised_s_per_bit,
                0.01,
                5.0,
            ),
            ("practice_exponent", self.practice_exponent, 0.0, 5.0),
            ("tremor_rms_m", self.tremor_rms_m, 0.0, 0.01),
            (
                "endpoint_noise_fraction",
                self.endpoint_noise_fraction,
                0.0,
                0.5,
            ),
            (
                "hand_workspace_radius_m",
                self.hand_workspace_radius_m,
                0.02,
                0.5,
            ),
        ];
        for (name, value, lo, hi) in checks {
            if !(lo..=hi).contains(&value) {
                return Err(format!("{field}.{name}: {value} is outside [{lo}, {hi}]"));
            }
        }
        Ok(())
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorEntry {
    /// Short pseudonymous id (letters, digits, `-`, `_`): it appears in file names and tables.
    pub id: String,
    #[serde(default)]
    pub simulated: SimulatedOperatorConfig,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InterfaceEntry {
    /// Name in tables and file names (e.g. `mtm`, `spacemouse-slow`).
    pub id: String,
    pub kind: InterfaceKind,
    /// MTM, phone, VR: the teleoperation settings file (like config/teleop.toml); absent, the
    /// defaults (for a phone or VR controller the web defaults, `TeleopConfig::for_web`).
    #[serde(default)]
    pub teleop_config: Option<String>,
    /// MTM, phone, VR: motion scale lambda (overrides the teleop file's `mapping.scale`).
    #[serde(default)]
    pub scale: Option<f64>,
    /// MTM: master stream rate, Hz.
    #[serde(default = "default_master_rate")]
    pub master_rate_hz: f64,
    /// Phone, VR, in `study simulate`: the XR frame rate (default: phone 60 Hz, ARCore's
    /// camera rate; VR 90 Hz, a Quest's display).
    #[serde(default)]
    pub xr_rate_hz: Option<f64>,
    /// Phone, VR, in `study simulate`: the device's tracking jitter, position RMS per axis (m;
    /// default phone 0.002, inside-out camera tracking of a hand-held phone; VR 0.0005,
    /// controller tracking).
    #[serde(default)]
    pub tracking_noise_m: Option<f64>,
    /// Phone, VR, in `study simulate`: orientation jitter RMS about each axis (rad; default
    /// phone 0.01, VR 0.003).
    #[serde(default)]
    pub tracking_noise_rad: Option<f64>,
    /// SpaceMouse / keyboard: robosuite's pos_sensitivity.
    #[serde(default)]
    pub pos_sensitivity: Option<f64>,
    /// SpaceMouse / keyboard: robosuite's rot_sensitivity.
    #[serde(default)]
    pub rot_sensitivity: Option<f64>,
}

fn default_master_rate() -> f64 {
    200.0
}

impl InterfaceEntry {
    /// Position sensitivity in effect: given, else 1 for the SpaceMouse and 0.15 for the
    /// keyboard (robosuite's 1.0 makes one key press a full 5 cm step).
    pub fn position_sensitivity(&self) -> f64 {
        self.pos_sensitivity.unwrap_or(match self.kind {
            InterfaceKind::Keyboard => 0.15,
            _ => 1.0,
        })
    }

    pub fn rotation_sensitivity(&self) -> f64 {
        self.rot_sensitivity.unwrap_or(1.0)
    }

    /// The pose stream's rate in effect (Hz): the MTM's `master_rate_hz`, a phone's or VR
    /// controller's `xr_rate_hz`.
    pub fn pose_rate_hz(&self) -> f64 {
        match self.kind {
            InterfaceKind::Phone => self.xr_rate_hz.unwrap_or(60.0),
            InterfaceKind::Vr => self.xr_rate_hz.unwrap_or(90.0),
            _ => self.master_rate_hz,
        }
    }

    /// A phone's or VR controller's tracking jitter in effect (m, rad RMS); zero otherwise.
    pub fn tracking_noise(&self) -> (f64, f64) {
        let (m, rad) = match self.kind {
            InterfaceKind::Phone => (0.002, 0.01),
            InterfaceKind::Vr => (0.0005, 0.003),
            _ => (0.0, 0.0),
        };
        (
            self.tracking_noise_m.unwrap_or(m),
            self.tracking_noise_rad.unwrap_or(rad),
        )
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskEntry {
    /// A built-in task name or a task file.
    pub name: String,
    /// Bodies the robot is meant to touch; contact with any other body (the table, fixtures,
    /// other objects) counts as a collision. Default: the task's manipulated object.
    #[serde(default)]
    pub target_objects: Option<Vec<String>>,
}

impl TaskEntry {
    /// The target objects in effect (the default for the built-in tasks).
    pub fn targets(&self) -> Vec<String> {
        if let Some(t) = &self.target_objects {
            return t.clone();
        }
        let default: &[&str] = match self.name.as_str() {
            "lift" => &["cube"],
            "stack" => &["cubeA"],
            "pick_place_can" => &["can"],
            "nut_assembly_square" => &["square_nut"],
            "nut_assembly_round" => &["round_nut"],
            "door" => &["door", "latch"],
            _ => &[],
        };
        default.iter().map(|s| s.to_string()).collect()
    }
}

/// A whole study file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyConfig {
    pub study: StudySection,
    #[serde(default)]
    pub rest: RestSection,
    pub operators: Vec<OperatorEntry>,
    pub interfaces: Vec<InterfaceEntry>,
    pub tasks: Vec<TaskEntry>,
}

fn valid_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= 40
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

impl StudyConfig {
    pub fn from_file(path: &Path) -> Result<Self, StudyConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| StudyConfigError::Read {
            file: file.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &file)
    }

    /// Parses and validates; `file` names the source in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, StudyConfigError> {
        let line_of = |span| crate::tasks::line_of_span(text, span);
        let deserializer =
            toml::Deserializer::parse(text).map_err(|e| StudyConfigError::Parse {
                file: file.into(),
                field: String::new(),
                line: line_of(e.span()),
                message: e.message().to_string(),
            })?;
        let config: StudyConfig = serde_path_to_error::deserialize(deserializer).map_err(|e| {
            let field = e.path().to_string();
            let inner = e.into_inner();
            StudyConfigError::Parse {
                file: file.into(),
                field: if field == "." { String::new() } else { field },
                line: line_of(inner.span()),
                message: inner.message().to_string(),
            }
        })?;
        config
            .validate()
            .map_err(|(field, message)| StudyConfigError::Parse {
                file: file.into(),
                field,
                line: None,
                message,
            })?;
        Ok(config)
    }

    /// Checks values serde cannot: (field, problem) of the first bad one.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let s = &self.study;
        if s.name.trim().is_empty() {
            return Err(("study.name".into(), "must not be empty".into()));
        }
        if s.trials_per_cell == 0 || s.trials_per_cell > 1000 {
            return Err((
                "study.trials_per_cell".into(),
                format!("{} is outside 1..=1000", s.trials_per_cell),
            ));
        }
        if !(s.give_up_after_secs.is_finite()
            && s.give_up_after_secs > 0.0
            && s.give_up_after_secs <= 3600.0)
        {
            return Err((
                "study.give_up_after_secs".into(),
                format!("{} is outside (0, 3600]", s.give_up_after_secs),
            ));
        }
        if !(self.rest.duration_secs.is_finite() && self.rest.duration_secs >= 0.0) {
            return Err((
                "rest.duration_secs".into(),
                "must be a non-negative number".into(),
            ));
        }
        for (list, ids) in [
            (
                "operators",
                self.operators
                    .iter()
                    .map(|o| o.id.as_str())
                    .collect::<Vec<_>>(),
            ),
            (
                "interfaces",
                self.interfaces.iter().map(|i| i.id.as_str()).collect(),
            ),
        ] {
            if ids.is_empty() {
                return Err((list.into(), "needs at least one entry".into()));
            }
            for (k, id) in ids.iter().enumerate() {
                if !valid_id(id) {
                    return Err((
                        format!("{list}[{k}].id"),
                        format!("'{id}' must be 1-40 letters, digits, '-' or '_'"),
                    ));
                }
                if ids[..k].contains(id) {
                    return Err((format!("{list}[{k}].id"), format!("'{id}' appears twice")));
                }
            }
        }
        for (k, o) in self.operators.iter().enumerate() {
            o.simulated
                .validate(&format!("operators[{k}].simulated"))
                .map_err(|m| (format!("operators[{k}].simulated"), m))?;
        }
        for (k, i) in self.interfaces.iter().enumerate() {
            let field = |name: &str| format!("interfaces[{k}].{name}");
            if let Some(scale) = i.scale
                && !(scale.is_finite() && scale > 0.0 && scale <= 10.0)
            {
                return Err((field("scale"), format!("{scale} is outside (0, 10]")));
            }
            if !(i.master_rate_hz.is_finite() && (20.0..=2000.0).contains(&i.master_rate_hz)) {
                return Err((
                    field("master_rate_hz"),
                    format!("{} is outside [20, 2000]", i.master_rate_hz),
                ));
            }
            for (name, v) in [
                ("pos_sensitivity", i.pos_sensitivity),
                ("rot_sensitivity", i.rot_sensitivity),
            ] {
                if let Some(v) = v
                    && !(v.is_finite() && v > 0.0 && v <= 10.0)
                {
                    return Err((field(name), format!("{v} is outside (0, 10]")));
                }
            }
            if !i.kind.follows_poses() && (i.teleop_config.is_some() || i.scale.is_some()) {
                return Err((
                    field("kind"),
                    "teleop_config and scale apply to kind = \"mtm\", \"phone\" and \"vr\" only"
                        .into(),
                ));
            }
            let xr = i.kind.web_device().is_some();
            for (name, value, lo, hi) in [
                ("xr_rate_hz", i.xr_rate_hz, 10.0, 240.0),
                ("tracking_noise_m", i.tracking_noise_m, 0.0, 0.02),
                ("tracking_noise_rad", i.tracking_noise_rad, 0.0, 0.2),
            ] {
                let Some(v) = value else { continue };
                if !xr {
                    return Err((
                        field(name),
                        "applies to kind = \"phone\" and \"vr\" only".into(),
                    ));
                }
                if !(v.is_finite() && (lo..=hi).contains(&v)) {
                    return Err((field(name), format!("{v} is outside [{lo}, {hi}]")));
                }
            }
        }
        if self.tasks.is_empty() {
            return Err(("tasks".into(), "needs at least one entry".into()));
        }
        for (k, t) in self.tasks.iter().enumerate() {
            if t.name.trim().is_empty() {
                return Err((format!("tasks[{k}].name"), "must not be empty".into()));
            }
            if self.tasks[..k].iter().any(|u| u.name == t.name) {
                return Err((
                    format!("tasks[{k}].name"),
                    format!("'{}' appears twice", t.name),
                ));
            }
        }
        let total =
            self.operators.len() * self.interfaces.len() * self.tasks.len() * s.trials_per_cell;
        if total > 100_000 {
            return Err((
                "study.trials_per_cell".into(),
                format!("the study would have {total} trials (at most 100000)"),
            ));
        }
        Ok(())
    }

    pub fn interface(&self, id: &str) -> Option<&InterfaceEntry> {
        self.interfaces.iter().find(|i| i.id == id)
    }

    pub fn operator(&self, id: &str) -> Option<&OperatorEntry> {
        self.operators.iter().find(|o| o.id == id)
    }

    pub fn task(&self, name: &str) -> Option<&TaskEntry> {
        self.tasks.iter().find(|t| t.name == name)
    }
}

/// One trial in the schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlannedTrial {
    /// Position in the whole study, from 0 (operators one after another).
    pub index: usize,
    pub operator: String,
    pub interface: String,
    pub task: String,
    /// Repetition within the operator x interface x task cell, from 1 (the learning-curve axis).
    pub trial: usize,
    /// Position among this operator's trials, from 1.
    pub operator_sequence: usize,
    /// The task layout seed.
    pub layout_seed: u64,
    /// A rest break is due before this trial (s; 0 none).
    pub rest_before_secs: f64,
}

/// The study's trials in the order they are run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Schedule {
    pub trials: Vec<PlannedTrial>,
}

impl Schedule {
    /// The order the file asks for; the same file and seed give the same schedule.
    pub fn new(config: &StudyConfig) -> Self {
        let s = &config.study;
        let mut trials = Vec::new();
        for (op_index, operator) in config.operators.iter().enumerate() {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
                s.seed ^ 0x0057_0d1e_0000_0000 ^ (op_index as u64).wrapping_mul(0x9e37_79b9),
            );
            // (interface, task) cells, each a list of its trial numbers
            let mut interfaces: Vec<&InterfaceEntry> = config.interfaces.iter().collect();
            let mut order: Vec<(&str, &str)> = Vec::new();
            match s.order {
                Order::Fixed | Order::Blocked => {
                    if s.order == Order::Blocked {
                        interfaces.shuffle(&mut rng);
                    }
                    for interface in interfaces {
                        let mut block: Vec<&str> = config
                            .tasks
                            .iter()
                            .flat_map(|t| std::iter::repeat_n(t.name.as_str(), s.trials_per_cell))
                            .collect();
                        if s.order == Order::Blocked {
                            block.shuffle(&mut rng);
                        }
                        order.extend(block.into_iter().map(|t| (interface.id.as_str(), t)));
                    }
                }
                Order::Interleaved => {
                    for interface in &config.interfaces {
                        for task in &config.tasks {
                            for _ in 0..s.trials_per_cell {
                                order.push((interface.id.as_str(), task.name.as_str()));
                            }
                        }
                    }
                    order.shuffle(&mut rng);
                }
            }
            let mut counts: std::collections::BTreeMap<(&str, &str), usize> = Default::default();
            let mut previous_interface: Option<&str> = None;
            for (k, (interface, task)) in order.into_iter().enumerate() {
                let count = counts.entry((interface, task)).or_insert(0);
                *count += 1;
                let mut rest = false;
                if let Some(prev) = previous_interface {
                    rest |= config.rest.between_interfaces && prev != interface;
                }
                rest |= config.rest.every_trials > 0 && k > 0 && k % config.rest.every_trials == 0;
                previous_interface = Some(interface);
                let index = trials.len();
                trials.push(PlannedTrial {
                    index,
                    operator: operator.id.clone(),
                    interface: interface.into(),
                    task: task.into(),
                    trial: *count,
                    operator_sequence: k + 1,
                    layout_seed: s.first_layout_seed + index as u64,
                    rest_before_secs: if rest { config.rest.duration_secs } else { 0.0 },
                });
            }
        }
        Self { trials }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = include_str!("../../studies/example.toml");

    #[test]
    fn the_example_parses_and_its_schedule_is_seeded_and_complete() {
        let config = StudyConfig::from_toml_str(EXAMPLE, "studies/example.toml").unwrap();
        let schedule = Schedule::new(&config);
        let n = config.operators.len()
            * config.interfaces.len()
            * config.tasks.len()
            * config.study.trials_per_cell;
        assert_eq!(schedule.trials.len(), n);
        assert_eq!(schedule, Schedule::new(&config));
        // every cell has trials 1..=trials_per_cell, in time order
        for op in &config.operators {
            for i in &config.interfaces {
                for t in &config.tasks {
                    let numbers: Vec<usize> = schedule
                        .trials
                        .iter()
                        .filter(|p| p.operator == op.id && p.interface == i.id && p.task == t.name)
                        .map(|p| p.trial)
                        .collect();
                    let expected: Vec<usize> = (1..=config.study.trials_per_cell).collect();
                    assert_eq!(numbers, expected);
                }
            }
        }
        // blocked: one interface at a time, a rest between blocks
        let first: Vec<&PlannedTrial> = schedule
            .trials
            .iter()
            .filter(|p| p.operator == config.operators[0].id)
            .collect();
        let changes = first
            .windows(2)
            .filter(|w| w[0].interface != w[1].interface)
            .count();
        assert_eq!(changes, config.interfaces.len() - 1);
        for w in first.windows(2) {
            if w[0].interface != w[1].interface {
                assert_eq!(w[1].rest_before_secs, config.rest.duration_secs);
            }
        }
        // another seed gives another order for some operator
        let mut other = config.clone();
        other.study.seed += 1;
        let orders = |s: &Schedule| {
            s.trials
                .iter()
                .map(|p| format!("{}{}", p.interface, p.task))
                .collect::<Vec<_>>()
        };
        assert_ne!(orders(&Schedule::new(&other)), orders(&schedule));
    }

    #[test]
    fn errors_name_the_field() {
        let bad_kind = EXAMPLE.replacen("kind = \"spacemouse\"", "kind = \"trackball\"", 1);
        let e = StudyConfig::from_toml_str(&bad_kind, "s.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("interfaces[1].kind") && e.contains("trackball"),
            "{e}"
        );
        let zero = EXAMPLE.replacen("trials_per_cell = 3", "trials_per_cell = 0", 1);
        let e = StudyConfig::from_toml_str(&zero, "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("study.trials_per_cell"), "{e}");
        let unknown = EXAMPLE.replacen("[study]", "[study]\ncolour = 1", 1);
        let e = StudyConfig::from_toml_str(&unknown, "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("colour") && e.contains("s.toml:"), "{e}");
        let twice = EXAMPLE.replacen("id = \"P2\"", "id = \"P1\"", 1);
        let e = StudyConfig::from_toml_str(&twice, "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("operators[1].id") && e.contains("twice"), "{e}");
        let noisy = EXAMPLE.replacen("tremor_rms_m = 0.00015", "tremor_rms_m = 0.5", 1);
        let e = StudyConfig::from_toml_str(&noisy, "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("operators[0].simulated.tremor_rms_m"), "{e}");
    }
}
