//! Interface studies: a study file (operators x interfaces x tasks x trials, seeded order, rest
//! breaks), per-trial metrics computed from the recorded time series, the tidy trial table, the
//! report (the paper's Table 1 and figures), and simulated operators that run a whole study
//! headless through the real input paths.
//!
//! - `config`: the study file and its `Schedule`.
//! - `metrics`: `TrialSeries` -> `TrialMetrics` (completion time, clutches, path lengths, idle
//!   time, log dimensionless jerk, collisions).
//! - `table`: `trials.csv` rows, summaries (mean, SD, n), Markdown and CSV.
//! - `plot`: the figures (plotters, PNG and SVG).
//! - `operators`: the simulated operators (stand-ins for people, never human data).
//! - `simulate`: runs a study with them on a virtual clock.
//! - `trial`: a trial's series from the session's control-step reports, and its row (shared by
//!   the simulated runs and the operator window's walk-through).
//! - `walkthrough`: one person's trials in the study's order, with rest breaks (the state
//!   machine the operator window drives).

pub mod config;
pub mod metrics;
pub mod operators;
pub mod plot;
pub mod simulate;
pub mod table;
pub mod trial;
pub mod walkthrough;

use std::path::{Path, PathBuf};

pub use config::{InterfaceKind, Order, PlannedTrial, Schedule, StudyConfig, StudyConfigError};
pub use metrics::{InputRecord, TrialMetrics, TrialSeries};
pub use table::{OperatorKind, TrialRow, read_trials_csv};

/// Writes the report for `rows` into `out`: `report.md` (Table 1, success rates, every
/// metric), `table1.csv` (tidy summary), and the figures as PNG and SVG. Returns the files.
pub fn write_report(rows: &[TrialRow], out: &Path) -> Result<Vec<PathBuf>, String> {
    if rows.is_empty() {
        return Err("the trial table has no rows".into());
    }
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let study = rows[0].study.clone();
    let mut files = Vec::new();
    let md = out.join("report.md");
    std::fs::write(&md, table::markdown(rows, &study))
        .map_err(|e| format!("{}: {e}", md.display()))?;
    files.push(md);
    let csv = out.join("table1.csv");
    std::fs::write(&csv, table::summary_csv(rows))
        .map_err(|e| format!("{}: {e}", csv.display()))?;
    files.push(csv);
    files.extend(plot::write_figures(out, rows)?);
    Ok(files)
}
