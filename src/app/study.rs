//! A study run from the operator window: one person walks through their trials of a study
//! file (`study::walkthrough`) in its seeded order. The session thread sets each trial up (its
//! interface's input, its task, its layout seed), records it from the first input motion with
//! `demo::Recorder`, gathers its series with `study::trial::SeriesRecorder`, and when it ends
//! (success held, the give-up key, the study's time limit) writes its metrics (`study::metrics`)
//! as a row of `DIR/trials.csv` (`operator_kind = human`) and stores the same row with the
//! demonstration, as `ds4d study simulate` does. An mtm trial's master comes through the
//! backend its teleop file names (udp, ros1, ros2, replay); its samples, taken from the input
//! link's trace, start the trial and give the master's metrics.

use std::path::{Path, PathBuf};

use super::input::{InputKind, master_input_kind};
use crate::study::config::{InterfaceEntry, InterfaceKind, PlannedTrial, StudyConfig};
use crate::study::table::{OperatorKind, TrialRow, read_trials_csv, trials_csv};
use crate::study::trial::SeriesRecorder;
use crate::study::walkthrough::{Phase, Walkthrough};
use crate::teleop::{BackendKind, TeleopConfig};
use crate::ui::StudyView;

/// What a study session needs: the study file (parsed), where it lies (task and teleop files
/// are relative to it), the person's operator id and the output folder.
#[derive(Clone, Debug)]
pub struct StudyOptions {
    pub config: StudyConfig,
    pub study_dir: PathBuf,
    pub operator: String,
    pub out: PathBuf,
}

/// What the study did, for `ds4d gui --json` and the tests.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct StudySummary {
    pub study: String,
    pub operator: String,
    pub phase: String,
    /// This operator's trials finished (rows written) and scheduled.
    pub trials_done: usize,
    pub trials: usize,
    pub successes: usize,
    pub trials_csv: String,
}

/// The input device of a study interface in the window, and for an absolute master (`mtm`)
/// its teleoperation settings: the interface's `teleop_config` file chooses the backend (udp,
/// ros1, ros2, or replay of a recorded stream) and its connection, as `ds4d gui --config` would.
pub fn interface_input(
    interface: &InterfaceEntry,
    study_dir: &Path,
) -> Result<(InputKind, Option<TeleopConfig>), String> {
    match interface.kind {
        InterfaceKind::Keyboard => Ok((InputKind::Keyboard, None)),
        InterfaceKind::Spacemouse => Ok((InputKind::SpaceMouse, None)),
        InterfaceKind::Mtm | InterfaceKind::Phone | InterfaceKind::Vr => {
            let config = crate::study::simulate::teleop_config(interface, study_dir)?;
            if config.backend.kind == BackendKind::Replay {
                let file = Path::new(&config.backend.replay_file);
                if !file.is_file() {
                    return Err(format!(
                        "teleop_config: backend.replay_file {} is not a file",
                        file.display()
                    ));
                }
            }
            Ok((master_input_kind(&config), Some(config)))
        }
    }
}

/// The study's state on the session thread.
#[derive(Debug)]
pub(super) struct StudyRun {
    pub options: StudyOptions,
    pub walk: Walkthrough,
    /// The running trial's series (from the step before its first motion).
    pub series: Option<SeriesRecorder>,
    /// An mtm trial: when its clock starts (before its first motion, the current step's start),
    /// in seconds of the session's master stream (None for a delta device).
    pub master_origin_s: Option<f64>,
    /// Every row of `trials.csv`: earlier operators' first, then this session's.
    pub rows: Vec<TrialRow>,
    pub written: usize,
    pub successes: usize,
}

impl StudyRun {
    /// Checks the study for this window (the operator exists, every interface of theirs can
    /// run here, every task loads) and the output folder (an existing `trials.csv` must be of
    /// the same study, and hold no trial of this operator yet).
    pub fn new(options: StudyOptions) -> Result<StudyRun, String> {
        let walk = Walkthrough::new(&options.config, &options.operator)?;
        for (k, interface) in options.config.interfaces.iter().enumerate() {
            if walk.trials().iter().any(|t| t.interface == interface.id) {
                interface_input(interface, &options.study_dir)
                    .map_err(|e| format!("interfaces[{k}]: {e}"))?;
            }
        }
        for (k, task) in options.config.tasks.iter().enumerate() {
            let spec = crate::study::simulate::load_task(&task.name, &options.study_dir)
                .map_err(|e| format!("tasks[{k}].name: {e}"))?;
            for target in task.targets() {
                if spec.body_id(&target).is_none() {
                    return Err(format!(
                        "tasks[{k}].target_objects: task '{}' has no body '{target}'",
                        spec.name
                    ));
                }
            }
        }
        let csv = options.out.join("trials.csv");
        let rows = if csv.exists() {
            let rows = read_trials_csv(&csv).map_err(|e| e.to_string())?;
            if let Some(other) = rows.iter().find(|r| r.study != options.config.study.name) {
                return Err(format!(
                    "{} holds trials of study '{}', not '{}': choose another --out",
                    csv.display(),
                    other.study,
                    options.config.study.name
                ));
            }
            if rows.iter().any(|r| r.operator == options.operator) {
                return Err(format!(
                    "{} already holds trials of operator '{}': choose another --out (or remove \
                     those rows)",
                    csv.display(),
                    options.operator
                ));
            }
            rows
        } else {
            Vec::new()
        };
        std::fs::create_dir_all(&options.out)
            .map_err(|e| format!("{}: {e}", options.out.display()))?;
        Ok(StudyRun {
            options,
            walk,
            series: None,
            master_origin_s: None,
            rows,
            written: 0,
            successes: 0,
        })
    }

    pub fn csv_path(&self) -> PathBuf {
        self.options.out.join("trials.csv")
    }

    /// Where a task's demonstrations go.
    pub fn dataset_path(&self, task_name: &str) -> PathBuf {
        self.options.out.join(dataset_file(task_name))
    }

    /// Appends a finished trial's row and rewrites `trials.csv` with the table code.
    pub fn add_row(&mut self, row: TrialRow) -> Result<(), String> {
        if row.metrics.success {
            self.successes += 1;
        }
        self.rows.push(row);
        self.written += 1;
        write_csv(&self.csv_path(), &self.rows)
    }

    pub fn view(&self) -> StudyView {
        let (k, n) = self.walk.position();
        let trial_line = match self.walk.current() {
            Some(t) => trial_line(k, n, t),
            None => format!(
                "study {} complete: {n} trials",
                self.options.config.study.name
            ),
        };
        let (instruction, rest_remaining_s) = match self.walk.phase() {
            Phase::Rest { remaining_s } => (
                if *remaining_s > 0.0 {
                    "rest break: press Enter to continue".to_string()
                } else {
                    "rest over: press Enter to continue".to_string()
                },
                Some(*remaining_s),
            ),
            Phase::Ready => (
                "move the input to start the trial (G: give up)".to_string(),
                None,
            ),
            Phase::Running { steps } => (
                format!(
                    "trial running: {:.1} s of {:.0} s (G: give up)",
                    *steps as f64 / crate::env::CONTROL_RATE_HZ,
                    self.options.config.study.give_up_after_secs
                ),
                None,
            ),
            Phase::Done => (
                format!(
                    "all trials done ({} successes); rows in {} (ds4d study report {}); Esc quits",
                    self.successes,
                    self.csv_path().display(),
                    self.options.out.display()
                ),
                None,
            ),
        };
        StudyView {
            study: self.options.config.study.name.clone(),
            trial_line,
            phase: self.walk.phase().label().into(),
            instruction,
            rest_remaining_s,
            trials_done: self.walk.done(),
            trials: n,
        }
    }

    pub fn summary(&self) -> StudySummary {
        StudySummary {
            study: self.options.config.study.name.clone(),
            operator: self.options.operator.clone(),
            phase: self.walk.phase().label().into(),
            trials_done: self.walk.done(),
            trials: self.walk.trials().len(),
            successes: self.successes,
            trials_csv: self.csv_path().display().to_string(),
        }
    }
}

/// "trial k of N: interface X, task T, trial n".
pub fn trial_line(k: usize, n: usize, trial: &PlannedTrial) -> String {
    format!(
        "trial {k} of {n}: interface {}, task {}, trial {}",
        trial.interface, trial.task, trial.trial
    )
}

/// `demos_<task>.hdf5`, as `study simulate` names it.
pub fn dataset_file(task_name: &str) -> String {
    format!("demos_{task_name}.hdf5")
}

fn write_csv(path: &Path, rows: &[TrialRow]) -> Result<(), String> {
    // written next to it and renamed: a crash never leaves half a table
    let partial = path.with_extension("csv.partial");
    std::fs::write(&partial, trials_csv(rows))
        .and_then(|()| std::fs::rename(&partial, path))
        .map_err(|e| format!("{}: {e}", path.display()))
}

/// The row kind of every trial run from the window.
pub const OPERATOR_KIND: OperatorKind = OperatorKind::Human;
