//! The tidy trial table (`trials.csv`, one row a trial) and its summaries: the paper's Table 1
//! (completion time per interface and task: mean, standard deviation, n) and every other
//! metric the same way, as Markdown and CSV. Who the operators were (people or simulated
//! stand-ins) travels in every row and into every title.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::metrics::TrialMetrics;

/// Whether the operator was a person or a simulated stand-in (`study::operators`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OperatorKind {
    Human,
    Simulated,
}

impl OperatorKind {
    pub fn label(self) -> &'static str {
        match self {
            OperatorKind::Human => "human",
            OperatorKind::Simulated => "simulated",
        }
    }
}

/// One trial: who, what, and its metrics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialRow {
    pub study: String,
    pub operator_kind: OperatorKind,
    pub index: usize,
    pub operator: String,
    pub interface: String,
    pub interface_kind: String,
    pub task: String,
    pub trial: usize,
    pub operator_sequence: usize,
    pub layout_seed: u64,
    /// "success", "give-up", or "diverged" (the simulation diverged and the trial ended there).
    pub outcome: String,
    pub control_steps: usize,
    /// Where the demonstration went (`demos.hdf5:/data/demo_3`, `.../rejected/attempt_0`), or
    /// empty.
    pub demonstration: String,
    #[serde(flatten)]
    pub metrics: TrialMetrics,
}

/// Column order of `trials.csv`.
pub const CSV_COLUMNS: [&str; 25] = [
    "study",
    "operator_kind",
    "index",
    "operator",
    "interface",
    "interface_kind",
    "task",
    "trial",
    "operator_sequence",
    "layout_seed",
    "outcome",
    "success",
    "completion_time_s",
    "first_motion_s",
    "active_time_s",
    "clutch_count",
    "gripper_path_m",
    "master_path_m",
    "idle_time_s",
    "gripper_ldlj",
    "master_ldlj",
    "collisions",
    "contact_time_s",
    "control_steps",
    "demonstration",
];

#[derive(Debug, thiserror::Error)]
pub enum TableError {
    #[error("{file}: {source}")]
    Io {
        file: String,
        source: std::io::Error,
    },
    #[error("{file}:{line}: {message}")]
    Format {
        file: String,
        line: usize,
        message: String,
    },
}

fn csv_field(value: &str) -> String {
    if value.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", value.replace('"', "\"\""))
    } else {
        value.to_string()
    }
}

/// Splits one CSV line (RFC 4180 quoting, no embedded newlines).
fn csv_split(line: &str) -> Result<Vec<String>, String> {
    let mut fields = Vec::new();
    let mut field = String::new();
    let mut chars = line.chars().peekable();
    let mut quoted = false;
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                field.push('"');
                chars.next();
            }
            (true, '"') => quoted = false,
            (false, '"') if field.is_empty() => quoted = true,
            (false, ',') => fields.push(std::mem::take(&mut field)),
            (_, c) => field.push(c),
        }
    }
    if quoted {
        return Err("unterminated quote".into());
    }
    fields.push(field);
    Ok(fields)
}

/// Shortest text that reads back as the same f64 (the table round-trips exactly).
fn num(value: f64) -> String {
    format!("{value}")
}

fn opt(value: Option<f64>) -> String {
    value.map(num).unwrap_or_default()
}

impl TrialRow {
    fn csv_values(&self) -> Vec<String> {
        let m = &self.metrics;
        vec![
            self.study.clone(),
            self.operator_kind.label().into(),
            self.index.to_string(),
            self.operator.clone(),
            self.interface.clone(),
            self.interface_kind.clone(),
            self.task.clone(),
            self.trial.to_string(),
            self.operator_sequence.to_string(),
            self.layout_seed.to_string(),
            self.outcome.clone(),
            u8::from(m.success).to_string(),
            opt(m.completion_time_s),
            opt(m.first_motion_s),
            num(m.active_time_s),
            m.clutch_count.to_string(),
            num(m.gripper_path_m),
            opt(m.master_path_m),
            num(m.idle_time_s),
            opt(m.gripper_ldlj),
            opt(m.master_ldlj),
            m.collisions.to_string(),
            num(m.contact_time_s),
            self.control_steps.to_string(),
            self.demonstration.clone(),
        ]
    }

    fn from_csv(values: &BTreeMap<&str, &str>) -> Result<Self, String> {
        fn get<'a>(v: &BTreeMap<&str, &'a str>, key: &str) -> Result<&'a str, String> {
            v.get(key)
                .copied()
                .ok_or_else(|| format!("column `{key}` is missing"))
        }
        fn num<T: std::str::FromStr>(v: &BTreeMap<&str, &str>, key: &str) -> Result<T, String> {
            let text = get(v, key)?;
            text.trim()
                .parse()
                .map_err(|_| format!("column `{key}`: '{text}' is not a number of the right kind"))
        }
        fn maybe(v: &BTreeMap<&str, &str>, key: &str) -> Result<Option<f64>, String> {
            let text = get(v, key)?.trim();
            if text.is_empty() {
                return Ok(None);
            }
            let x: f64 = text
                .parse()
                .map_err(|_| format!("column `{key}`: '{text}' is not a number"))?;
            if x.is_finite() {
                Ok(Some(x))
            } else {
                Err(format!("column `{key}`: '{text}' is not finite"))
            }
        }
        let operator_kind = match get(values, "operator_kind")? {
            "human" => OperatorKind::Human,
            "simulated" => OperatorKind::Simulated,
            other => {
                return Err(format!(
                    "column `operator_kind`: '{other}' is neither human nor simulated"
                ));
            }
        };
        let success = match get(values, "success")? {
            "1" => true,
            "0" => false,
            other => return Err(format!("column `success`: '{other}' is not 0 or 1")),
        };
        Ok(Self {
            study: get(values, "study")?.into(),
            operator_kind,
            index: num(values, "index")?,
            operator: get(values, "operator")?.into(),
            interface: get(values, "interface")?.into(),
            interface_kind: get(values, "interface_kind")?.into(),
            task: get(values, "task")?.into(),
            trial: num(values, "trial")?,
            operator_sequence: num(values, "operator_sequence")?,
            layout_seed: num(values, "layout_seed")?,
            outcome: get(values, "outcome")?.into(),
            control_steps: num(values, "control_steps")?,
            demonstration: get(values, "demonstration")?.into(),
            metrics: TrialMetrics {
                success,
                first_motion_s: maybe(values, "first_motion_s")?,
                completion_time_s: maybe(values, "completion_time_s")?,
                active_time_s: num(values, "active_time_s")?,
                clutch_count: num(values, "clutch_count")?,
                gripper_path_m: num(values, "gripper_path_m")?,
                master_path_m: maybe(values, "master_path_m")?,
                idle_time_s: num(values, "idle_time_s")?,
                gripper_ldlj: maybe(values, "gripper_ldlj")?,
                master_ldlj: maybe(values, "master_ldlj")?,
                collisions: num(values, "collisions")?,
                contact_time_s: num(values, "contact_time_s")?,
            },
        })
    }
}

/// `trials.csv` text: a header and one line per trial.
pub fn trials_csv(rows: &[TrialRow]) -> String {
    let mut out = CSV_COLUMNS.join(",");
    out.push('\n');
    for row in rows {
        let line: Vec<String> = row.csv_values().iter().map(|v| csv_field(v)).collect();
        out.push_str(&line.join(","));
        out.push('\n');
    }
    out
}

/// Reads `trials.csv`; errors name the file, the line and the column.
pub fn read_trials_csv(path: &Path) -> Result<Vec<TrialRow>, TableError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| TableError::Io {
        file: file.clone(),
        source,
    })?;
    parse_trials_csv(&text, &file)
}

pub fn parse_trials_csv(text: &str, file: &str) -> Result<Vec<TrialRow>, TableError> {
    let error = |line: usize, message: String| TableError::Format {
        file: file.into(),
        line,
        message,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines
        .next()
        .ok_or_else(|| error(1, "empty: no header line".into()))?;
    let header = csv_split(header).map_err(|m| error(1, m))?;
    for column in CSV_COLUMNS {
        if !header.iter().any(|h| h == column) {
            return Err(error(1, format!("the header has no column `{column}`")));
        }
    }
    let mut rows = Vec::new();
    for (index, line) in lines {
        let fields = csv_split(line).map_err(|m| error(index + 1, m))?;
        if fields.len() != header.len() {
            return Err(error(
                index + 1,
                format!("{} fields, the header has {}", fields.len(), header.len()),
            ));
        }
        let values: BTreeMap<&str, &str> = header
            .iter()
            .map(String::as_str)
            .zip(fields.iter().map(String::as_str))
            .collect();
        rows.push(TrialRow::from_csv(&values).map_err(|m| error(index + 1, m))?);
    }
    Ok(rows)
}

/// Mean, sample standard deviation and count.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub mean: f64,
    /// Sample (n - 1) standard deviation; NaN for n < 2.
    pub sd: f64,
    pub n: usize,
}

impl Summary {
    pub fn of(values: &[f64]) -> Option<Summary> {
        let n = values.len();
        if n == 0 {
            return None;
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let sd = if n > 1 {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            f64::NAN
        };
        Some(Summary { mean, sd, n })
    }
}

/// The metrics summarised, in report order: (column, label, unit, value of a row).
pub type MetricFn = fn(&TrialRow) -> Option<f64>;

pub const METRICS: [(&str, &str, &str, MetricFn); 9] = [
    ("completion_time_s", "completion time", "s", |r| {
        r.metrics.completion_time_s
    }),
    ("clutch_count", "clutches", "", |r| {
        Some(r.metrics.clutch_count as f64)
    }),
    ("gripper_path_m", "gripper path", "m", |r| {
        Some(r.metrics.gripper_path_m)
    }),
    ("master_path_m", "master path", "m", |r| {
        r.metrics.master_path_m
    }),
    ("idle_time_s", "idle time", "s", |r| {
        Some(r.metrics.idle_time_s)
    }),
    ("gripper_ldlj", "gripper LDLJ", "", |r| {
        r.metrics.gripper_ldlj
    }),
    ("master_ldlj", "master LDLJ", "", |r| r.metrics.master_ldlj),
    ("collisions", "collisions", "", |r| {
        Some(r.metrics.collisions as f64)
    }),
    ("contact_time_s", "contact time", "s", |r| {
        Some(r.metrics.contact_time_s)
    }),
];

/// One interface x task cell of the report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Cell {
    pub interface: String,
    pub task: String,
    pub trials: usize,
    pub successes: usize,
    /// Per metric column; summaries over successful trials (give-ups have no completion and
    /// their other numbers measure an unfinished attempt).
    pub metrics: BTreeMap<String, Summary>,
}

/// Who the table describes, for every title: never lets simulated data pass as human.
pub fn population_label(rows: &[TrialRow]) -> &'static str {
    let simulated = rows
        .iter()
        .filter(|r| r.operator_kind == OperatorKind::Simulated)
        .count();
    if simulated == 0 {
        "human operators"
    } else if simulated == rows.len() {
        "SIMULATED operators (model stand-ins, not human data)"
    } else {
        "MIXED human and SIMULATED operators (simulated rows are model stand-ins, not human data)"
    }
}

/// Interface and task names in first-appearance order.
fn ordered(rows: &[TrialRow], key: fn(&TrialRow) -> &str) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for r in rows {
        if !out.iter().any(|x| x == key(r)) {
            out.push(key(r).to_string());
        }
    }
    out
}

pub fn interfaces_of(rows: &[TrialRow]) -> Vec<String> {
    ordered(rows, |r| &r.interface)
}

pub fn tasks_of(rows: &[TrialRow]) -> Vec<String> {
    ordered(rows, |r| &r.task)
}

pub fn operators_of(rows: &[TrialRow]) -> Vec<String> {
    ordered(rows, |r| &r.operator)
}

/// The cells, interfaces outer, tasks inner.
pub fn cells(rows: &[TrialRow]) -> Vec<Cell> {
    let mut out = Vec::new();
    for interface in interfaces_of(rows) {
        for task in tasks_of(rows) {
            let in_cell: Vec<&TrialRow> = rows
                .iter()
                .filter(|r| r.interface == interface && r.task == task)
                .collect();
            if in_cell.is_empty() {
                continue;
            }
            let succeeded: Vec<&TrialRow> = in_cell
                .iter()
                .copied()
                .filter(|r| r.metrics.success)
                .collect();
            let mut metrics = BTreeMap::new();
            for (column, _, _, value) in METRICS {
                let values: Vec<f64> = succeeded.iter().filter_map(|r| value(r)).collect();
                if let Some(s) = Summary::of(&values) {
                    metrics.insert(column.to_string(), s);
                }
            }
            out.push(Cell {
                interface: interface.clone(),
                task: task.clone(),
                trials: in_cell.len(),
                successes: succeeded.len(),
                metrics,
            });
        }
    }
    out
}

fn fmt_summary(s: Option<&Summary>, decimals: usize) -> String {
    match s {
        None => "-".into(),
        Some(s) if s.n < 2 => format!("{:.*} (n = {})", decimals, s.mean, s.n),
        Some(s) => format!(
            "{:.*} ± {:.*} (n = {})",
            decimals, s.mean, decimals, s.sd, s.n
        ),
    }
}

/// The report in Markdown: Table 1 (completion time), success rates, then every metric.
pub fn markdown(rows: &[TrialRow], study: &str) -> String {
    let population = population_label(rows);
    let cells = cells(rows);
    let tasks = tasks_of(rows);
    let operators = operators_of(rows);
    let mut md = String::new();
    md.push_str(&format!("# Study `{study}`: {population}\n\n"));
    if rows
        .iter()
        .any(|r| r.operator_kind == OperatorKind::Simulated)
    {
        md.push_str(
            "> These numbers come from simulated operators (minimum-jerk reaches with Fitts's-law \
             durations and tremor, a rate-controlled SpaceMouse model, a key-press model) driving \
             the real input paths. They are a reproducible baseline for the software, **not** \
             measurements of people.\n\n",
        );
    }
    md.push_str(&format!(
        "{} trials, {} operators, {} interfaces, {} tasks. Means ± sample standard deviation \
         over successful trials; n = number of demonstrations.\n\n",
        rows.len(),
        operators.len(),
        interfaces_of(rows).len(),
        tasks.len()
    ));
    md.push_str(&format!(
        "## Table 1: completion time (s), first input motion to success — {population}\n\n"
    ));
    md.push_str("| interface |");
    for t in &tasks {
        md.push_str(&format!(" {t} |"));
    }
    md.push_str("\n|---|");
    md.push_str(&"---|".repeat(tasks.len()));
    md.push('\n');
    for interface in interfaces_of(rows) {
        md.push_str(&format!("| {interface} |"));
        for t in &tasks {
            let cell = cells
                .iter()
                .find(|c| c.interface == interface && &c.task == t);
            let text = cell.map_or("-".into(), |c| {
                fmt_summary(c.metrics.get("completion_time_s"), 2)
            });
            md.push_str(&format!(" {text} |"));
        }
        md.push('\n');
    }
    md.push_str(&format!("\n## Success rate — {population}\n\n"));
    md.push_str("| interface | task | successes / trials | rate |\n|---|---|---|---|\n");
    for c in &cells {
        md.push_str(&format!(
            "| {} | {} | {} / {} | {:.0} % |\n",
            c.interface,
            c.task,
            c.successes,
            c.trials,
            100.0 * c.successes as f64 / c.trials.max(1) as f64
        ));
    }
    md.push_str(&format!(
        "\n## All metrics (successful trials) — {population}\n\n| interface | task |"
    ));
    for (_, label, unit, _) in METRICS {
        if unit.is_empty() {
            md.push_str(&format!(" {label} |"));
        } else {
            md.push_str(&format!(" {label} ({unit}) |"));
        }
    }
    md.push_str("\n|---|---|");
    md.push_str(&"---|".repeat(METRICS.len()));
    md.push('\n');
    for c in &cells {
        md.push_str(&format!("| {} | {} |", c.interface, c.task));
        for (column, _, _, _) in METRICS {
            md.push_str(&format!(" {} |", fmt_summary(c.metrics.get(column), 3)));
        }
        md.push('\n');
    }
    md.push_str(
        "\nDefinitions: docs/study.md. LDLJ: log dimensionless jerk (Balasubramanian et al. \
         2015), higher is smoother, a minimum-jerk reach is -5.32.\n",
    );
    md
}

/// The summary as tidy CSV: one line per interface x task x metric, with mean, sd and n.
pub fn summary_csv(rows: &[TrialRow]) -> String {
    let population = if rows
        .iter()
        .any(|r| r.operator_kind == OperatorKind::Simulated)
    {
        if rows
            .iter()
            .all(|r| r.operator_kind == OperatorKind::Simulated)
        {
            "simulated"
        } else {
            "mixed"
        }
    } else {
        "human"
    };
    let mut out = String::from("operators,interface,task,metric,mean,sd,n,trials,successes\n");
    for c in cells(rows) {
        out.push_str(&format!(
            "{population},{},{},success_rate,{:.6},,{},{},{}\n",
            csv_field(&c.interface),
            csv_field(&c.task),
            c.successes as f64 / c.trials.max(1) as f64,
            c.trials,
            c.trials,
            c.successes
        ));
        for (column, _, _, _) in METRICS {
            if let Some(s) = c.metrics.get(column) {
                out.push_str(&format!(
                    "{population},{},{},{column},{:.6},{},{},{},{}\n",
                    csv_field(&c.interface),
                    csv_field(&c.task),
                    s.mean,
                    if s.sd.is_finite() {
                        format!("{:.6}", s.sd)
                    } else {
                        String::new()
                    },
                    s.n,
                    c.trials,
                    c.successes
                ));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(interface: &str, trial: usize, completion: Option<f64>) -> TrialRow {
        TrialRow {
            study: "t".into(),
            operator_kind: OperatorKind::Simulated,
            index: trial,
            operator: "P1".into(),
            interface: interface.into(),
            interface_kind: interface.into(),
            task: "lift".into(),
            trial,
            operator_sequence: trial,
            layout_seed: 7,
            outcome: if completion.is_some() {
                "success"
            } else {
                "give-up"
            }
            .into(),
            control_steps: 100,
            demonstration: "demos.hdf5:/data/demo_0".into(),
            metrics: TrialMetrics {
                success: completion.is_some(),
                completion_time_s: completion,
                first_motion_s: Some(0.3),
                master_path_m: None,
                gripper_ldlj: Some(-7.5),
                ..TrialMetrics::default()
            },
        }
    }

    #[test]
    fn csv_round_trips_and_summaries_use_successful_trials() {
        let rows = vec![
            row("mtm", 1, Some(3.0)),
            row("mtm", 2, Some(5.0)),
            row("mtm", 3, None),
            row("key,board", 1, Some(20.0)),
        ];
        let text = trials_csv(&rows);
        let back = parse_trials_csv(&text, "trials.csv").unwrap();
        assert_eq!(back, rows);
        let cells = cells(&rows);
        assert_eq!(cells.len(), 2);
        let mtm = &cells[0];
        assert_eq!((mtm.trials, mtm.successes), (3, 2));
        let c = mtm.metrics["completion_time_s"];
        assert_eq!((c.mean, c.n), (4.0, 2));
        assert!((c.sd - 2f64.sqrt()).abs() < 1e-12);
        let md = markdown(&rows, "t");
        assert!(md.contains("SIMULATED operators"), "{md}");
        assert!(md.contains("| mtm | 4.00 ± 1.41 (n = 2) |"), "{md}");
        assert!(md.contains("| key,board | 20.00 (n = 1) |"), "{md}");
        assert!(md.contains("| mtm | lift | 2 / 3 | 67 % |"), "{md}");
        let summary = summary_csv(&rows);
        assert!(summary.contains("simulated,mtm,lift,completion_time_s,4.000000,1.414214,2,3,2"));
        assert!(summary.contains("simulated,mtm,lift,success_rate,0.666667,,3,3,2"));
        // errors name the line and the column
        let broken = text.replacen(",give-up,0,", ",give-up,maybe,", 1);
        let e = parse_trials_csv(&broken, "trials.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("trials.csv:4") && e.contains("`success`"), "{e}");
        let e = parse_trials_csv("study,index\n", "x.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("operator_kind"), "{e}");
    }
}
