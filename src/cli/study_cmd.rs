//! `ds4d study ...`: the schedule of a study file, a whole study run by simulated operators, and
//! the report (Table 1 as Markdown and CSV, figures as PNG and SVG) from a trial table.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;

use crate::study::simulate::simulate_study;
use crate::study::table::{cells, population_label};
use crate::study::{Schedule, StudyConfig, read_trials_csv, write_report};

fn study_dir(config: &Path) -> PathBuf {
    config
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .to_path_buf()
}

/// `ds4d study plan`: the trials in order with their rest breaks.
pub fn plan(config_path: &Path, json: bool) -> anyhow::Result<ExitCode> {
    let config = StudyConfig::from_file(config_path)?;
    let schedule = Schedule::new(&config);
    if json {
        println!("{}", serde_json::to_string_pretty(&schedule)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "study {}: {} trials ({} operators x {} interfaces x {} tasks x {} trials), order {:?}, seed {}",
        config.study.name,
        schedule.trials.len(),
        config.operators.len(),
        config.interfaces.len(),
        config.tasks.len(),
        config.study.trials_per_cell,
        config.study.order,
        config.study.seed
    );
    for t in &schedule.trials {
        if t.rest_before_secs > 0.0 {
            println!("        -- rest {:.0} s --", t.rest_before_secs);
        }
        println!(
            "{:5}  {:<10} {:<12} {:<20} trial {:<3} layout seed {}",
            t.index, t.operator, t.interface, t.task, t.trial, t.layout_seed
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `ds4d study report DIR [--out DIR]`.
pub fn report(dir: &Path, out: Option<&Path>, json: bool) -> anyhow::Result<ExitCode> {
    let csv = dir.join("trials.csv");
    let rows = read_trials_csv(&csv)?;
    let out = out.unwrap_or(dir);
    let files = write_report(&rows, out).map_err(anyhow::Error::msg)?;
    print_summary(&rows, &files, json, None)
}

fn print_summary(
    rows: &[crate::study::TrialRow],
    files: &[PathBuf],
    json: bool,
    timing: Option<(f64, f64)>,
) -> anyhow::Result<ExitCode> {
    let population = population_label(rows);
    let cells = cells(rows);
    if json {
        let value = serde_json::json!({
            "operators": population,
            "trials": rows.len(),
            "cells": cells,
            "files": files,
            "sim_seconds": timing.map(|t| t.0),
            "wall_seconds": timing.map(|t| t.1),
        });
        println!("{}", serde_json::to_string_pretty(&value)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!("{} trials — {population}", rows.len());
    println!("completion time (s), first input motion to success, over successful trials:");
    for c in &cells {
        let time = c
            .metrics
            .get("completion_time_s")
            .map(|s| {
                if s.n < 2 {
                    format!("{:.2} (n = {})", s.mean, s.n)
                } else {
                    format!("{:.2} ± {:.2} (n = {})", s.mean, s.sd, s.n)
                }
            })
            .unwrap_or_else(|| "-".into());
        println!(
            "  {:<12} {:<20} {time}   success {}/{}",
            c.interface, c.task, c.successes, c.trials
        );
    }
    if let Some((sim, wall)) = timing {
        println!(
            "simulated {sim:.1} s of trials in {wall:.1} s wall ({:.1}x real time)",
            sim / wall.max(1e-9)
        );
    }
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// `ds4d study simulate --config FILE [--out DIR]`.
pub fn simulate(config_path: &Path, out: Option<&Path>, json: bool) -> anyhow::Result<ExitCode> {
    let config = StudyConfig::from_file(config_path)?;
    let out = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("runs").join(&config.study.name));
    let run = simulate_study(&config, &study_dir(config_path), &out, |row| {
        if !json {
            eprintln!(
                "trial {:4}  {:<8} {:<12} {:<8} #{:<3} {:<8} {}",
                row.index,
                row.operator,
                row.interface,
                row.task,
                row.trial,
                row.outcome,
                row.metrics
                    .completion_time_s
                    .map(|t| format!("{t:.2} s"))
                    .unwrap_or_default()
            );
        }
    })?;
    let mut files = run.files.clone();
    files.extend(
        write_report(&run.rows, &out)
            .map_err(anyhow::Error::msg)
            .with_context(|| format!("writing the report into {}", out.display()))?,
    );
    print_summary(
        &run.rows,
        &files,
        json,
        Some((run.sim_seconds, run.wall_seconds)),
    )
}
