//! `ds4d gui` (and `ds4d` alone): the operator window over a live session.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::bail;

use super::TeleopSettings;
use super::render_cmd::parse_size;
use crate::app::{InputKind, Session, SessionOptions};
use crate::teleop::delta::Sensitivity;
use crate::ui::{WindowOptions, run_window};

fn parse_input(name: &str) -> Result<InputKind, String> {
    InputKind::from_name(name).ok_or_else(|| {
        let known: Vec<&str> = InputKind::ALL.iter().map(|k| k.name()).collect();
        format!("unknown input `{name}`; one of {}", known.join(", "))
    })
}

#[derive(Debug, clap::Args)]
pub struct GuiArgs {
    /// A built-in task (lift, stack, pick_place_can, nut_assembly_square, nut_assembly_round,
    /// door) or a task file.
    #[arg(long, default_value = "lift")]
    task: String,
    /// What drives the robot: keyboard, spacemouse, gamepad (delta devices), or an MTM backend:
    /// udp, ros1, ros2, or replay, a recorded master stream (settings from --config / --set,
    /// e.g. --set backend.replay_file=run.jsonl).
    #[arg(long, default_value = "keyboard", value_parser = parse_input)]
    input: InputKind,
    /// The operator's name, stored with each demonstration (default: $USER); with --study, the
    /// operator's id in the study file.
    #[arg(long)]
    operator: Option<String>,
    /// The robomimic dataset demonstrations go to (created at the first demonstration; default
    /// demos.hdf5); with --study, the folder for trials.csv and demos_<task>.hdf5 (default
    /// runs/<study name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Walk --operator through their trials of this study file (seeded order, rest breaks);
    /// each trial's metrics go to OUT/trials.csv (operator_kind human). The trials then choose
    /// the task, input, layout seed and sensitivities (--task, --input, --seed are not used);
    /// an mtm interface reads the master through its teleop_config file's backend.
    #[arg(long)]
    study: Option<PathBuf>,
    /// lambda, the MTM motion scale (overrides mapping.scale).
    #[arg(long)]
    scale: Option<f64>,
    #[command(flatten)]
    settings: TeleopSettings,
    /// The camera shown first.
    #[arg(long, default_value = "agentview")]
    camera: String,
    /// Window size, WIDTHxHEIGHT pixels.
    #[arg(long, default_value = "1280x720")]
    size: String,
    /// Layout seed of the first episode.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Record low-dimensional observations only (no 84x84 agentview / eye-in-hand images).
    #[arg(long)]
    no_images: bool,
    /// Start with the pointing cue off (C switches it).
    #[arg(long)]
    no_pointing_cue: bool,
    #[command(flatten)]
    publish: super::PublishArgs,
    /// Close after this many frames (smoke runs, tests).
    #[arg(long)]
    frames: Option<u64>,
    /// Print the window's and the session's report as JSON when it closes.
    #[arg(long)]
    json: bool,
}

impl GuiArgs {
    /// `ds4d gui` with every default (what `ds4d` alone runs).
    pub fn defaults() -> GuiArgs {
        use clap::Parser;
        #[derive(Parser)]
        struct Defaults {
            #[command(flatten)]
            args: GuiArgs,
        }
        Defaults::parse_from(["ds4d"]).args
    }
}

#[derive(serde::Serialize)]
struct GuiReport {
    #[serde(flatten)]
    window: crate::ui::WindowReport,
    session: crate::app::SessionSummary,
}

pub fn run(args: &GuiArgs) -> anyhow::Result<ExitCode> {
    let (width, height) = parse_size(&args.size)?;
    let mut teleop = super::teleop_cmd::load_config_for(
        args.settings.config.as_deref(),
        &args.settings.overrides,
        args.input.web_device(),
    )?;
    if let Some(scale) = args.scale {
        if !(scale.is_finite() && scale > 0.0) {
            bail!("--scale {scale}: lambda must be a finite number > 0");
        }
        teleop.mapping.scale = scale;
        teleop.validate()?;
    }
    let operator = args
        .operator
        .clone()
        .or_else(|| std::env::var("USER").ok())
        .filter(|name| !name.trim().is_empty())
        .unwrap_or_else(|| "operator".into());
    let study = match &args.study {
        Some(file) => {
            let config = crate::study::StudyConfig::from_file(file)?;
            let Some(operator) = &args.operator else {
                bail!("--study needs --operator (one of the study file's operator ids)");
            };
            let out = args
                .out
                .clone()
                .unwrap_or_else(|| PathBuf::from("runs").join(&config.study.name));
            Some(crate::app::StudyOptions {
                study_dir: file
                    .parent()
                    .filter(|p| !p.as_os_str().is_empty())
                    .unwrap_or(std::path::Path::new("."))
                    .to_path_buf(),
                config,
                operator: operator.clone(),
                out,
            })
        }
        None => None,
    };
    let title = match &study {
        Some(s) => format!("ds4d: study {} ({})", s.config.study.name, s.operator),
        None => String::new(),
    };
    let mut session = Session::new(SessionOptions {
        task: args.task.clone(),
        input: args.input,
        operator,
        dataset: args
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("demos.hdf5")),
        study,
        images: !args.no_images,
        seed: args.seed,
        mapping_camera: args.camera.clone(),
        teleop,
        sensitivity: Sensitivity::default(),
        publish: args.publish.options()?,
    })?;
    if let Some(pairing) = session.pairing() {
        super::teleop_cmd::print_pairing(pairing, args.json);
    }
    // refuse an unknown camera before opening a window
    {
        use crate::ui::OperatorApp;
        let geometry = session.scene();
        let state = crate::render::SceneState::new(
            geometry,
            &vec![crate::spatial::Se3::identity(); geometry.robot_body_count],
        )?;
        geometry.camera_view(&state, &args.camera)?;
    }
    let options = WindowOptions {
        title: if title.is_empty() {
            format!("ds4d: {}", session.task_name())
        } else {
            title
        },
        width,
        height,
        camera: args.camera.clone(),
        pointing_cue: !args.no_pointing_cue,
        max_frames: args.frames,
    };
    let window = run_window(options, &mut session);
    // the session ends with the window (a demonstration in progress is kept as rejected)
    let summary = session.stop();
    let report = GuiReport {
        window: window?,
        session: summary,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        let w = &report.window;
        let s = &report.session;
        println!(
            "{} frames in {:.1} s (median {:.1} fps) at {}x{} on {}",
            w.frames, w.seconds, w.median_fps, w.width, w.height, w.adapter
        );
        println!(
            "{}: {} control steps with {} ({:.2}x real time; substeps {} late, {} given up), \
             {} demonstrations and {} rejected attempts written to {}",
            s.task,
            s.control_steps,
            s.input,
            s.realtime_factor,
            s.late_substeps,
            s.dropped_substeps,
            s.demos_written,
            s.attempts_rejected,
            s.dataset
        );
        if let Some(study) = &s.study {
            println!(
                "study {} ({}): {} of {} trials done, {} successes; rows in {}",
                study.study,
                study.operator,
                study.trials_done,
                study.trials,
                study.successes,
                study.trials_csv
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
