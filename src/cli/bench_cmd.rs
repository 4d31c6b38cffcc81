//! `ds4d bench ...`: runs a benchmark and prints its report.

use std::process::ExitCode;

use crate::bench;

pub fn dynamics(samples: usize, calls: usize, json: bool) -> anyhow::Result<ExitCode> {
    let report = bench::dynamics::run(samples, calls);
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(ExitCode::SUCCESS)
}

/// `ds4d bench export`.
pub fn export(
    file: Option<&std::path::Path>,
    demos: usize,
    samples: usize,
    lerobot_python: Option<&std::path::Path>,
    video: Option<crate::record::video::H264Settings>,
    json: bool,
) -> anyhow::Result<ExitCode> {
    use anyhow::Context;
    let scratch = std::env::temp_dir().join(format!("ds4d-bench-demos-{}", std::process::id()));
    let file = match file {
        Some(file) => file.to_path_buf(),
        None => {
            // the dataset: scripted Lift demos with both cameras, recorded by this binary
            std::fs::create_dir_all(&scratch)?;
            let path = scratch.join("lift_images.hdf5");
            eprintln!("recording {demos} scripted Lift demos with images (not timed) ...");
            let status = std::process::Command::new(std::env::current_exe()?)
                .args(["record", "--task", "lift", "--images", "--episodes"])
                .arg(demos.max(1).to_string())
                .arg("--out")
                .arg(&path)
                .stdout(std::process::Stdio::null())
                .status()
                .context("running ds4d record")?;
            anyhow::ensure!(status.success(), "ds4d record failed ({status})");
            path
        }
    };
    let options = crate::record::lerobot::ExportOptions {
        fps: 20,
        task_description: "Lift the red cube off the table.".into(),
        robot_type: "panda".into(),
        overwrite: true,
        append: false,
        video,
    };
    let mut bar = super::record_cmd::Progress::new("bench export", samples.max(1));
    let report = bench::export::run(&file, lerobot_python, samples, &options, |done, _| {
        bar.update(done, "")
    });
    let _ = std::fs::remove_dir_all(&scratch);
    let report = report?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(ExitCode::SUCCESS)
}

pub fn env(
    task: &str,
    steps: usize,
    samples: usize,
    actions: bench::env::BenchActions,
    robosuite_python: Option<&std::path::Path>,
    json: bool,
) -> anyhow::Result<ExitCode> {
    let spec = super::headless_cmd::task_spec(task)?;
    let report = bench::env::run(spec, steps, samples, actions, robosuite_python)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(ExitCode::SUCCESS)
}
