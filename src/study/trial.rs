//! What every trial records and how it becomes a row, whoever runs it (simulated operators in
//! `simulate`, a person in the operator window): `SeriesRecorder` gathers a trial's time series
//! from the operator session's control-step reports, and `trial_row` turns the series' metrics
//! into the `trials.csv` row stored with the demonstration.

use super::config::{PlannedTrial, StudyConfig};
use super::metrics::{InputRecord, TrialMetrics, TrialSeries};
use super::table::{OperatorKind, TrialRow};
use crate::env::{CONTROL_RATE_HZ, Env};
use crate::operate::ControlStepReport;
use crate::sim::BodyId as SimBody;

/// Whether a robot link (the fixed base excepted) touches any body not named in `targets`.
pub fn robot_touches_non_target(env: &Env, targets: &[String]) -> bool {
    let world = env.world();
    let bodies = world.model().body_names.len();
    (1..bodies).any(|i| {
        world.touching(SimBody::Robot(i)).is_ok_and(|touching| {
            touching.iter().any(|b| match b {
                SimBody::Object(h) => world
                    .object_name(*h)
                    .is_ok_and(|name| !targets.iter().any(|t| t == name)),
                SimBody::Robot(_) => false,
            })
        })
    })
}

/// A trial's time series, gathered one control step at a time: the gripper position before
/// the first step and after each, the success and non-target contact flags of each step, and
/// the delta action of each (for delta devices; a master's stream is recorded by its runner).
#[derive(Clone, Debug)]
pub struct SeriesRecorder {
    series: TrialSeries,
    deltas: Vec<[f64; 7]>,
    targets: Vec<String>,
}

impl SeriesRecorder {
    /// A series starting from `env`'s state now; `targets` are the bodies the robot may touch.
    pub fn new(env: &Env, targets: Vec<String>) -> SeriesRecorder {
        SeriesRecorder {
            series: TrialSeries {
                control_period_s: 1.0 / CONTROL_RATE_HZ,
                gripper_position_m: vec![env.world_from_gripper().translation.into()],
                success_hold_steps: env.spec().success_hold_steps as usize,
                ..TrialSeries::default()
            },
            deltas: Vec::new(),
            targets,
        }
    }

    /// Adds the control step `report` closed; `env` is the session's env after it.
    pub fn push(&mut self, report: &ControlStepReport, env: &Env) {
        self.series
            .gripper_position_m
            .push(report.world_from_gripper_after.translation.into());
        self.series.success.push(report.info.success);
        self.series
            .non_target_contact
            .push(robot_touches_non_target(env, &self.targets));
        self.deltas.push(report.action_delta);
    }

    pub fn steps(&self) -> usize {
        self.series.steps()
    }

    /// The series; `master` is the master's stream for an absolute master, None for a delta
    /// device (its actions are the input record).
    pub fn finish(self, master: Option<InputRecord>) -> TrialSeries {
        TrialSeries {
            input: master.unwrap_or(InputRecord::Delta {
                actions: self.deltas,
            }),
            ..self.series
        }
    }
}

/// The `trials.csv` row of a finished trial (the demonstration's place is filled in by whoever
/// writes it).
pub fn trial_row(
    config: &StudyConfig,
    planned: &PlannedTrial,
    operator_kind: OperatorKind,
    task_name: &str,
    metrics: TrialMetrics,
    control_steps: usize,
) -> TrialRow {
    let interface_kind = config
        .interface(&planned.interface)
        .map_or("", |i| i.kind.label());
    TrialRow {
        study: config.study.name.clone(),
        operator_kind,
        index: planned.index,
        operator: planned.operator.clone(),
        interface: planned.interface.clone(),
        interface_kind: interface_kind.into(),
        task: task_name.into(),
        trial: planned.trial,
        operator_sequence: planned.operator_sequence,
        layout_seed: planned.layout_seed,
        outcome: if metrics.success {
            "success"
        } else {
            "give-up"
        }
        .into(),
        control_steps,
        demonstration: String::new(),
        metrics,
    }
}
