//! What every trial records and how it becomes a row, whoever runs it (simulated operators in
//! `simulate`, a person in the operator window): `SeriesRecorder` gathers a trial's time series
//! from the operator session's control-step reports, `MasterStream` the master's own samples as
//! they arrive (an absolute master's path, gripper and clutch), and `trial_row` turns the
//! series' metrics into the `trials.csv` row stored with the demonstration.

use super::config::{PlannedTrial, StudyConfig};
use super::metrics::{
    InputRecord, MASTER_GRIPPER_THRESHOLD_RAD, MASTER_MOTION_THRESHOLD_M, TrialMetrics, TrialSeries,
};
use super::table::{OperatorKind, TrialRow};
use crate::env::{CONTROL_RATE_HZ, Env};
use crate::operate::ControlStepReport;
use crate::sim::BodyId as SimBody;
use crate::teleop::{Pedal, RawInput};

/// Columns of a master's `input_stream` in a demonstration: one row per accepted sample, the
/// tip position in the MTM base frame, the gripper angle, the clutch and operator-present
/// pedals (1 pressed, 0 released) as they stood after it.
pub const MASTER_STREAM_COLUMNS: [&str; 7] = [
    "t_s",
    "x_m",
    "y_m",
    "z_m",
    "gripper_rad",
    "clutch",
    "present",
];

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

/// A master's samples over a trial, noted as they are delivered: the tip positions (with the
/// gripper angle in effect) and the clutch presses, on the trial's clock, for the metrics'
/// master path, smoothness and clutch count. The pedal and gripper state carries across
/// `restart`.
#[derive(Clone, Debug)]
pub struct MasterStream {
    t_s: Vec<f64>,
    tip_position_m: Vec<[f64; 3]>,
    gripper_angle_rad: Vec<f64>,
    clutch_press_t_s: Vec<f64>,
    clutch: bool,
    present: bool,
    angle_rad: f64,
    last_tip_m: [f64; 3],
    /// The tip and gripper angle of the last pose sample before the last restart (or of the
    /// first one after it, when there was none), for `moved_since_restart`.
    reference: Option<([f64; 3], f64)>,
    /// The tip and gripper angle of the newest pose sample.
    newest: Option<([f64; 3], f64)>,
}

impl MasterStream {
    /// A stream whose master stands at `tip_m` with its gripper at `angle_rad` and the pedals
    /// as given (what the link's newest state says before the first sample).
    pub fn new(tip_m: [f64; 3], angle_rad: f64, clutch: bool, present: bool) -> MasterStream {
        MasterStream {
            t_s: Vec::new(),
            tip_position_m: Vec::new(),
            gripper_angle_rad: Vec::new(),
            clutch_press_t_s: Vec::new(),
            clutch,
            present,
            angle_rad,
            last_tip_m: tip_m,
            reference: None,
            newest: None,
        }
    }

    /// Notes one input delivered at trial time `t_s`; returns the `input_stream` row it adds
    /// (`MASTER_STREAM_COLUMNS`), None for an input that is not a master's.
    pub fn note(&mut self, t_s: f64, input: &RawInput) -> Option<[f64; 7]> {
        match input {
            RawInput::Pose { translation_m, .. } => {
                self.t_s.push(t_s);
                self.tip_position_m.push(*translation_m);
                self.gripper_angle_rad.push(self.angle_rad);
                self.last_tip_m = *translation_m;
                self.newest = Some((*translation_m, self.angle_rad));
                self.reference
                    .get_or_insert((*translation_m, self.angle_rad));
            }
            RawInput::Gripper { angle_rad, .. } => self.angle_rad = *angle_rad,
            RawInput::Pedal { pedal, pressed } => match pedal {
                Pedal::Clutch => {
                    if *pressed && !self.clutch {
                        self.clutch_press_t_s.push(t_s);
                    }
                    self.clutch = *pressed;
                }
                Pedal::OperatorPresent => self.present = *pressed,
            },
            RawInput::Delta { .. } => return None,
        }
        Some([
            t_s,
            self.last_tip_m[0],
            self.last_tip_m[1],
            self.last_tip_m[2],
            self.angle_rad,
            f64::from(u8::from(self.clutch)),
            f64::from(u8::from(self.present)),
        ])
    }

    /// Forgets the samples noted so far (the trial's clock starts again), keeping the state.
    pub fn restart(&mut self) {
        self.reference = self.newest;
        self.t_s.clear();
        self.tip_position_m.clear();
        self.gripper_angle_rad.clear();
        self.clutch_press_t_s.clear();
    }

    /// Whether the master moved since the last restart, as the metrics define an input
    /// motion (compared at pose samples): the tip's net travel above
    /// `MASTER_MOTION_THRESHOLD_M`, the gripper angle's change above
    /// `MASTER_GRIPPER_THRESHOLD_RAD`, or a clutch press.
    pub fn moved_since_restart(&self) -> bool {
        let moved = match (self.reference, self.newest) {
            (Some((tip0, angle0)), Some((tip1, angle1))) => {
                let travel_m = tip1
                    .iter()
                    .zip(&tip0)
                    .map(|(a, b)| (a - b).powi(2))
                    .sum::<f64>()
                    .sqrt();
                travel_m > MASTER_MOTION_THRESHOLD_M
                    || (angle1 - angle0).abs() > MASTER_GRIPPER_THRESHOLD_RAD
            }
            _ => false,
        };
        moved || !self.clutch_press_t_s.is_empty()
    }

    pub fn samples(&self) -> usize {
        self.t_s.len()
    }

    /// The samples noted since the last restart as the metrics read them, on a clock starting
    /// at `origin_s` (of the clock the samples were noted on); then restarts.
    pub fn take_record(&mut self, origin_s: f64) -> InputRecord {
        let shifted = |times: &mut Vec<f64>| -> Vec<f64> {
            std::mem::take(times)
                .into_iter()
                .map(|t| t - origin_s)
                .collect()
        };
        let record = InputRecord::Master {
            t_s: shifted(&mut self.t_s),
            tip_position_m: std::mem::take(&mut self.tip_position_m),
            gripper_angle_rad: std::mem::take(&mut self.gripper_angle_rad),
            clutch_press_t_s: shifted(&mut self.clutch_press_t_s),
        };
        self.restart();
        record
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_master_stream_notes_poses_gripper_and_clutch_presses_and_restarts() {
        let mut stream = MasterStream::new([0.0; 3], 1.0, false, true);
        assert!(!stream.moved_since_restart());
        let pose = |x: f64| RawInput::Pose {
            rotation_rows: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            translation_m: [x, 0.0, 0.0],
            stamp_secs: 1.0,
        };
        let clutch = |pressed| RawInput::Pedal {
            pedal: Pedal::Clutch,
            pressed,
        };
        assert_eq!(
            stream.note(0.0, &pose(0.1)),
            Some([0.0, 0.1, 0.0, 0.0, 1.0, 0.0, 1.0])
        );
        // the first sample is where the master stands, not a motion from the origin
        assert!(!stream.moved_since_restart());
        let gripper = RawInput::Gripper {
            angle_rad: 0.25,
            stamp_secs: 1.0,
        };
        assert_eq!(
            stream.note(0.01, &gripper),
            Some([0.01, 0.1, 0.0, 0.0, 0.25, 0.0, 1.0])
        );
        stream.note(0.02, &clutch(true));
        // a repeated press event is not a second press
        stream.note(0.03, &clutch(true));
        stream.note(0.04, &clutch(false));
        stream.note(0.05, &pose(0.2));
        let delta = RawInput::Delta {
            arm: [0.0; 6],
            gripper: 0.0,
            reset: false,
        };
        assert_eq!(stream.note(0.06, &delta), None);
        assert!(stream.moved_since_restart());
        // on the clock of a trial that began at 0.01
        let record = stream.take_record(0.01);
        assert_eq!(
            record,
            InputRecord::Master {
                t_s: vec![-0.01, 0.04],
                tip_position_m: vec![[0.1, 0.0, 0.0], [0.2, 0.0, 0.0]],
                gripper_angle_rad: vec![1.0, 0.25],
                clutch_press_t_s: vec![0.01],
            }
        );
        // taking the record restarts the stream
        assert_eq!(stream.samples(), 0);
        assert!(!stream.moved_since_restart());
        stream.note(0.07, &clutch(true));
        stream.restart();
        assert_eq!(stream.samples(), 0);
        assert!(!stream.moved_since_restart());
        // tremor-sized travel is not a motion, 1.5 mm is
        stream.note(0.01, &pose(0.2005));
        assert!(!stream.moved_since_restart());
        stream.note(0.02, &pose(0.2015));
        assert!(stream.moved_since_restart());
        stream.restart();
        // the clutch is still down after the restart: releasing and pressing again counts once
        stream.note(0.0, &clutch(true));
        stream.note(0.1, &clutch(false));
        stream.note(0.2, &clutch(true));
        match stream.take_record(0.0) {
            InputRecord::Master {
                clutch_press_t_s, ..
            } => assert_eq!(clutch_press_t_s, vec![0.2]),
            other => panic!("{other:?}"),
        }
    }
}
