//! The `ds4d` command line: argument parsing (clap) and the commands, each printing text or JSON.

mod bench_cmd;
#[cfg(feature = "gui")]
mod gui_cmd;
mod headless_cmd;
mod model_cmd;
mod record_cmd;
#[cfg(feature = "gui")]
mod render_cmd;
mod study_cmd;
mod teleop_cmd;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};

/// "WxH" -> (width, height) for the image-size flag `flag`, each side in 1..=`max_side`.
pub(crate) fn parse_image_size(
    flag: &str,
    size: &str,
    max_side: u32,
) -> anyhow::Result<(u32, u32)> {
    let (w, h) = size
        .split_once(['x', 'X'])
        .with_context(|| format!("{flag} '{size}': expected WIDTHxHEIGHT, e.g. 84x84"))?;
    let parse = |s: &str| -> anyhow::Result<u32> {
        let v: u32 = s
            .trim()
            .parse()
            .with_context(|| format!("{flag} '{size}': '{s}' is not a whole number"))?;
        if v == 0 || v > max_side {
            bail!("{flag} '{size}': each side must lie in 1..={max_side} pixels");
        }
        Ok(v)
    };
    Ok((parse(w)?, parse(h)?))
}

/// What `dataset export` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportFormat {
    /// LeRobot v3.0 (LeRobot 0.4's `LeRobotDataset`).
    Lerobot,
}

/// `--gripper-action`: `target` or `robosuite` (`env::GripperAction`'s names).
fn gripper_action_parser() -> impl clap::builder::TypedValueParser<Value = crate::env::GripperAction>
{
    use clap::builder::TypedValueParser;
    // the parser admits only the two names, each of which from_name knows
    clap::builder::PossibleValuesParser::new(["target", "robosuite"])
        .map(|name| crate::env::GripperAction::from_name(&name).unwrap_or_default())
}

/// What `record` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RecordFormat {
    /// robomimic's HDF5 layout.
    Robomimic,
    /// LeRobot v3.0 (through the robomimic file and `dataset export`).
    Lerobot,
}

/// How `dataset export` stores camera images.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportVideo {
    /// H.264 MP4 files under videos/ (yuv420p, no B-frames, a keyframe every 2 frames), through
    /// ffmpeg's libx264 (Debian: apt install ffmpeg; or $DS4D_FFMPEG).
    H264,
    /// PNG images (lossless) in the data files.
    None,
}

/// The SimulatorNode's flags (`teleop headless`, `gui`, `record`).
#[derive(Debug, Clone, clap::Args)]
pub struct PublishArgs {
    /// Publish the simulation over ROS 1 as the SimulatorNode (joint states, gripper pose, /tf,
    /// robot_description, task state and camera images under /ds4d) on the ROS master of the
    /// teleop settings' backend.ros.master_uri (teleop headless: --master-uri; record:
    /// $ROS_MASTER_URI, else http://localhost:11311).
    #[arg(long)]
    pub publish_ros1: bool,
    /// The same over ROS 2 (DDS domain backend.ros.domain_id, teleop headless: --domain-id,
    /// record: $ROS_DOMAIN_ID; loopback only unless backend.ros.loopback_only = false).
    #[arg(long, conflicts_with = "publish_ros1")]
    pub publish_ros2: bool,
    /// SimulatorNode state frames per second.
    #[arg(long, default_value_t = 100.0)]
    pub publish_rate_hz: f64,
    /// Images per second of each camera (agentview, robot0_eye_in_hand: sensor_msgs/Image
    /// rgb8 and CameraInfo); 0: no images.
    #[arg(long, default_value_t = 10.0)]
    pub publish_camera_rate_hz: f64,
    /// The published images' size, WIDTHxHEIGHT.
    #[arg(long, default_value = "256x256")]
    pub publish_image_size: String,
}

impl PublishArgs {
    /// The node these flags ask for (None: neither --publish-ros1 nor --publish-ros2).
    pub fn options(&self) -> anyhow::Result<Option<crate::simnode::PublishOptions>> {
        use crate::simnode::{PublishOptions, SimNodeBackend};
        let backend = match (self.publish_ros1, self.publish_ros2) {
            (false, false) => return Ok(None),
            (true, true) => bail!("--publish-ros1 and --publish-ros2 exclude each other"),
            (true, false) => SimNodeBackend::Ros1,
            (false, true) => SimNodeBackend::Ros2,
        };
        let (camera_width, camera_height) =
            parse_image_size("--publish-image-size", &self.publish_image_size, 4096)?;
        Ok(Some(PublishOptions {
            backend,
            rate_hz: self.publish_rate_hz,
            camera_rate_hz: self.publish_camera_rate_hz,
            camera_width,
            camera_height,
        }))
    }
}

#[derive(Debug, Parser)]
#[command(
    name = "ds4d",
    version,
    about = "dVRK-Simulator-for-Demonstration: teleoperate a simulated Panda, record robomimic datasets"
)]
pub struct Cli {
    /// Without a command: the operator window on Lift with the keyboard (`ds4d gui`).
    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Inspect and validate robot models.
    #[command(subcommand)]
    Model(ModelCommand),
    /// Speed measurements (medians, with ratios against the references).
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Teleoperation input: settings, frame check, live monitor of a master backend.
    #[command(subcommand)]
    Teleop(TeleopCommand),
    /// Interface studies: the schedule of a study file, a study run by simulated operators, and
    /// the report (Table 1, figures).
    #[command(subcommand)]
    Study(StudyCommand),
    /// Run whole episodes of a policy without a window; prints the success rate, mean episode
    /// length and wall time.
    Headless {
        /// Task name (lift, stack, pick_place_can, nut_assembly_square, nut_assembly_round, door)
        /// or a task file.
        #[arg(long)]
        task: String,
        /// Which policy acts: the task's scripted expert.
        #[arg(long, value_enum, default_value_t = PolicyKind::Scripted)]
        policy: PolicyKind,
        #[arg(long, default_value_t = 10)]
        episodes: usize,
        /// Seed of the first episode; episode k uses seed + k.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// What the action's gripper value means: ds4d's opening target (`target`), or
        /// robosuite's sign rule (`robosuite`: the value's sign moves the command a quarter of
        /// its range per control step, the experts act with its grasp toggle, +1 / -1; written
        /// into the dataset's env_kwargs as `gripper_action`).
        #[arg(long, value_parser = gripper_action_parser(), default_value = "target")]
        gripper_action: crate::env::GripperAction,
        #[arg(long)]
        json: bool,
    },
    /// Collect demonstrations headless with the scripted expert into a robomimic HDF5 dataset
    /// (appending continues its numbering); failed attempts go to /rejected with the reason.
    /// Prints steps/s, the real-time factor, per-step costs and episode write times.
    Record {
        /// Task name (lift, stack, pick_place_can, nut_assembly_square, nut_assembly_round) or a
        /// task file.
        #[arg(long)]
        task: String,
        #[arg(long, value_enum, default_value_t = PolicyKind::Scripted)]
        policy: PolicyKind,
        #[arg(long, default_value_t = 10)]
        episodes: usize,
        /// The dataset file (created, or appended to); with --format lerobot, the dataset's folder.
        #[arg(long)]
        out: PathBuf,
        /// robomimic HDF5, or a LeRobot v3.0 dataset (recorded to a hidden robomimic file beside
        /// it, durable episode by episode, then exported into it or appended to it; the file is
        /// removed after the export, kept if the export fails).
        #[arg(long, value_enum, default_value_t = RecordFormat::Robomimic)]
        format: RecordFormat,
        /// With --format lerobot: the cameras as H.264 video or PNG images.
        #[arg(long, value_enum, default_value_t = ExportVideo::H264)]
        video: ExportVideo,
        /// Record camera observations too (needs a GPU adapter or lavapipe).
        #[arg(long)]
        images: bool,
        /// Cameras for --images, comma separated.
        #[arg(long, default_value = "agentview,robot0_eye_in_hand")]
        cameras: String,
        /// Image size for --images, WIDTHxHEIGHT.
        #[arg(long, default_value = "84x84")]
        size: String,
        /// Seed of the first episode; episode k uses seed + k.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Operator name stored with each episode.
        #[arg(long, default_value = "scripted")]
        operator: String,
        /// Standard deviation of Gaussian noise added to the expert's six arm action entries
        /// (normalised units, 0..1) before they are executed and recorded; the closed-loop expert
        /// corrects it, so the demonstrations include recoveries (MimicGen uses 0.05). Stored
        /// with each episode as `action_noise_std`.
        #[arg(long, default_value_t = 0.0)]
        action_noise: f64,
        /// What the action's gripper value means: ds4d's opening target (`target`), or
        /// robosuite's sign rule (`robosuite`: the value's sign moves the command a quarter of
        /// its range per control step, the experts act with its grasp toggle, +1 / -1; written
        /// into the dataset's env_kwargs as `gripper_action`).
        #[arg(long, value_parser = gripper_action_parser(), default_value = "target")]
        gripper_action: crate::env::GripperAction,
        #[command(flatten)]
        publish: PublishArgs,
        #[arg(long)]
        json: bool,
    },
    /// Inspect, verify and extend recorded datasets.
    #[command(subcommand)]
    Dataset(DatasetCommand),
    /// Render one task camera to a PNG (rows top to bottom); exits 2 with the reason when no
    /// GPU adapter (or lavapipe) is available.
    #[cfg(feature = "gui")]
    Screenshot {
        /// A built-in task (lift, stack, pick_place_can, nut_assembly_square,
        /// nut_assembly_round, door) or a task file.
        #[arg(long)]
        task: String,
        /// One of the task's cameras.
        #[arg(long, default_value = "agentview")]
        camera: String,
        /// Image size, WIDTHxHEIGHT pixels.
        #[arg(long, default_value = "512x512")]
        size: String,
        /// Layout seed (object sizes and start poses).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Draw the pointing-direction cue.
        #[arg(long)]
        pointing_cue: bool,
        #[arg(long)]
        out: PathBuf,
    },
    /// The operator window: the task's live simulation driven by an input device, the monitor
    /// view with the pointing cue and the overlay (teleop state, input health, timer, success,
    /// recording); records demonstrations into a robomimic dataset. `ds4d` alone runs this on
    /// Lift with the keyboard. Exits 2 with the reason when no window can open (no DISPLAY).
    #[cfg(feature = "gui")]
    #[command(alias = "view")]
    Gui(gui_cmd::GuiArgs),
}

#[derive(Debug, Subcommand)]
pub enum DatasetCommand {
    /// Demos, samples, success, operators, interfaces, lengths, late control steps, masks and
    /// rejected attempts of a dataset.
    Info {
        file: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Replay every demo from its states (must match bit for bit) and from its actions (reports
    /// the drift and whether the replay still succeeds). With --verify, exit 1 when a state
    /// replay does not match.
    Replay {
        file: PathBuf,
        #[arg(long)]
        verify: bool,
        /// Task file, when the dataset's task is not a built-in one.
        #[arg(long)]
        task: Option<String>,
        #[arg(long)]
        json: bool,
    },
    /// Write a dataset in another format: a LeRobot v3.0 dataset (parquet data and metadata,
    /// cameras as H.264 video or PNG images) that LeRobot's LeRobotDataset opens, demos in
    /// order. Written to a hidden
    /// folder and renamed into place at the end; an existing dataset is refused without
    /// --overwrite or --append.
    Export {
        file: PathBuf,
        #[arg(long, value_enum, default_value_t = ExportFormat::Lerobot)]
        format: ExportFormat,
        /// The dataset's folder.
        #[arg(long)]
        out: PathBuf,
        /// Frames per second (ds4d's control rate).
        #[arg(long, default_value_t = 20)]
        fps: u32,
        /// The task string of every episode (default: the task's description).
        #[arg(long)]
        task_description: Option<String>,
        /// Camera images as H.264 video files or as PNG images in the data files.
        #[arg(long, value_enum, default_value_t = ExportVideo::H264)]
        video: ExportVideo,
        /// x264's constant rate factor for --video h264 (0 lossless, 51 worst).
        #[arg(long, default_value_t = 18, value_parser = clap::value_parser!(u8).range(0..=51))]
        crf: u8,
        /// Replace a dataset already at --out.
        #[arg(long, conflicts_with = "append")]
        overwrite: bool,
        /// Add the file's demos to the dataset ds4d exported at --out (episode and frame
        /// indices continue; a new task description becomes a new task; the statistics cover
        /// every frame).
        #[arg(long)]
        append: bool,
        #[arg(long)]
        json: bool,
    },
    /// Add camera observations (obs and next_obs `<camera>_image`, uint8, chunked + gzip) to
    /// every demo from its states, like robomimic's dataset_states_to_obs.py. Exits 2 with the
    /// reason when no GPU adapter (or lavapipe) is available.
    Render {
        file: PathBuf,
        #[arg(long, default_value = "agentview,robot0_eye_in_hand")]
        cameras: String,
        /// WIDTHxHEIGHT.
        #[arg(long, default_value = "84x84")]
        size: String,
        #[arg(long)]
        task: Option<String>,
        #[arg(long)]
        json: bool,
    },
}

/// Policies `ds4d headless` can run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PolicyKind {
    /// The waypoint expert of the task (policy::scripted).
    Scripted,
}

/// A phone or a VR controller (`ds4d teleop monitor --input`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum WebInputKind {
    Phone,
    Vr,
}

impl WebInputKind {
    fn device(self) -> crate::teleop::WebDevice {
        match self {
            WebInputKind::Phone => crate::teleop::WebDevice::Phone,
            WebInputKind::Vr => crate::teleop::WebDevice::Vr,
        }
    }
}

/// Where the teleoperation settings come from (shared by the `teleop` commands).
#[derive(Debug, clap::Args)]
pub struct TeleopSettings {
    /// A TOML file like config/teleop.toml; the defaults when omitted.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override one setting: a dotted KEY=VALUE, e.g. mapping.scale=0.5,
    /// mapping.operator_frame=identity, backend.kind=ros1, backend.ros.preset=dvrk2-4.
    /// Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
}

#[derive(Debug, Subcommand)]
pub enum TeleopCommand {
    /// Print the settings in effect, R_R_B, W_X_C and where a master motion along each MTM
    /// base axis moves the gripper in the world.
    Config {
        #[command(flatten)]
        settings: TeleopSettings,
        #[arg(long)]
        json: bool,
    },
    /// Open the configured backend and print its state twice a second: connection, rate,
    /// last-message age, latency, rejections, and the mapping's state against an ideal robot.
    Monitor {
        #[command(flatten)]
        settings: TeleopSettings,
        /// Stop after this many seconds (0: run until interrupted).
        #[arg(long, default_value_t = 0.0)]
        duration_secs: f64,
        /// Record the raw input stream (JSON lines) for `backend.kind=replay`.
        #[arg(long)]
        record: Option<PathBuf>,
        /// A phone or VR controller (the web backend, its defaults unless --config); otherwise
        /// the settings' backend.kind.
        #[arg(long, value_enum)]
        input: Option<WebInputKind>,
        #[arg(long)]
        json: bool,
    },
    /// The task's simulation follows a master (udp / ros1 / ros2 / replay, a phone or a VR
    /// controller) without a window,
    /// paced to the wall clock: prints message rate, receive-to-substep latency (median, p99),
    /// samples received / applied / rejected / lost, tracking error and real-time shortfall.
    Headless {
        #[command(flatten)]
        settings: TeleopSettings,
        /// A built-in task or a task file.
        #[arg(long, default_value = "lift")]
        task: String,
        /// The master backend.
        #[arg(long, value_enum)]
        input: teleop_cmd::MasterInputKind,
        /// udp, phone, vr: the address to bind (defaults 127.0.0.1:48054, 127.0.0.1:8443;
        /// port 0 picks a free one).
        #[arg(long)]
        bind: Option<String>,
        /// ros1: the ROS master, e.g. http://localhost:11311.
        #[arg(long)]
        master_uri: Option<String>,
        /// ros2: the DDS domain.
        #[arg(long)]
        domain_id: Option<u16>,
        /// replay: a recording made with `ds4d teleop monitor --record`.
        #[arg(long)]
        replay_file: Option<PathBuf>,
        /// The task camera the operator watches (the mapping's monitor camera).
        #[arg(long, default_value = "agentview")]
        camera: String,
        /// Layout seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, visible_alias = "duration", default_value_t = 10.0)]
        duration_secs: f64,
        /// Write one JSON line per control step (time, gripper pose and goal, finger opening,
        /// state) to this file.
        #[arg(long)]
        trace: Option<PathBuf>,
        #[command(flatten)]
        publish: PublishArgs,
        #[arg(long)]
        json: bool,
    },
    /// Read a comparison device (SpaceMouse, gamepad, or a recording) at the 20 Hz control rate
    /// and print its robosuite-style delta actions (entries in [-1, 1]; 1 = 0.05 m or 0.5 rad).
    Delta {
        #[arg(long, value_enum)]
        device: teleop_cmd::DeltaDeviceKind,
        /// For `--device replay`: a file written with `--record`.
        #[arg(long)]
        replay_file: Option<PathBuf>,
        /// robosuite's pos_sensitivity.
        #[arg(long, default_value_t = 1.0)]
        pos_sensitivity: f64,
        /// robosuite's rot_sensitivity.
        #[arg(long, default_value_t = 1.0)]
        rot_sensitivity: f64,
        /// Stop after this many seconds (0: run until interrupted).
        #[arg(long, default_value_t = 0.0)]
        duration_secs: f64,
        /// Record the actions (JSON lines) for `--device replay`.
        #[arg(long)]
        record: Option<PathBuf>,
    },
}

#[derive(Debug, Subcommand)]
pub enum StudyCommand {
    /// The study file's trials in order (seeded), with the rest breaks.
    Plan {
        #[arg(long)]
        config: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Run the whole study headless with SIMULATED operators (stand-ins, not people) on a
    /// virtual clock; writes trials.csv, the input streams, the demonstrations (HDF5) and the
    /// report into --out (default runs/<study name>).
    Simulate {
        #[arg(long)]
        config: PathBuf,
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Table 1 (per interface and task: mean, standard deviation, n) as Markdown and CSV, and
    /// the figures as PNG and SVG, from DIR/trials.csv; into --out (default DIR).
    Report {
        dir: PathBuf,
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// Joints, limits, masses, total mass and frames of a URDF (default: the shipped Panda).
    Info {
        /// URDF file; the shipped Panda when omitted.
        urdf: Option<PathBuf>,
        /// Lock a joint at a position: NAME=VALUE (rad or m). Repeatable.
        #[arg(long = "lock", value_name = "NAME=VALUE")]
        locked: Vec<String>,
        #[arg(long)]
        json: bool,
    },
    /// Compare every quantity of a reference dynamics file (Pinocchio's format, e.g.
    /// tests/fixtures/panda_pinocchio.json) with ds4d's algorithms; exit 1 when an error
    /// exceeds the tolerance.
    Check {
        file: PathBuf,
        /// URDF the reference was computed from; the shipped Panda when omitted.
        #[arg(long)]
        urdf: Option<PathBuf>,
        /// Largest allowed absolute error per value.
        #[arg(long, default_value_t = 1e-8)]
        tolerance: f64,
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Median ns per call of FK, frame Jacobian, RNEA, CRBA, ABA and a full OSC step (7-DoF),
    /// with ratios against Pinocchio 2.7.
    Dynamics {
        /// Number of timed batches.
        #[arg(long, default_value_t = 200)]
        samples: usize,
        /// Calls per batch.
        #[arg(long, default_value_t = 2000)]
        calls: usize,
        #[arg(long)]
        json: bool,
    },
    /// Environment steps per second (20 Hz steps: 25 physics substeps with the controllers, no
    /// rendering) and physics microseconds per 2 ms step, against robosuite on MuJoCo.
    Env {
        /// Task name or file.
        #[arg(long)]
        task: String,
        /// Control steps per timed sample (the scripted expert acts, episodes restart as needed).
        #[arg(long, default_value_t = 200)]
        steps: usize,
        /// Number of timed samples.
        #[arg(long, default_value_t = 7)]
        samples: usize,
        /// A Python interpreter with robosuite and mujoco (e.g. a venv's bin/python): robosuite
        /// is timed in the same run, on the same task, steps and samples. Without it the ratios
        /// are against constants measured on another machine, and say so.
        #[arg(long, value_name = "PYTHON")]
        robosuite_python: Option<std::path::PathBuf>,
        /// What acts: uniform random delta actions (the workload robosuite's side runs, so the
        /// ratio compares like with like), or the scripted expert (grasps and carries: more
        /// contacts; robosuite's side still takes random actions).
        #[arg(long, value_enum, default_value = "random")]
        actions: crate::bench::env::BenchActions,
        #[arg(long)]
        json: bool,
    },
    /// `dataset export --format lerobot` speed: frames per second against LeRobot's own writer
    /// fed the same frames, timed in the same run (samples alternate), target 5x.
    Export {
        /// A ds4d dataset with images (default: record --demos scripted Lift demos with two
        /// 84x84 cameras first, untimed).
        #[arg(long)]
        file: Option<PathBuf>,
        #[arg(long, default_value_t = 200)]
        demos: usize,
        #[arg(long, default_value_t = 3)]
        samples: usize,
        /// A Python interpreter with lerobot 0.4 (e.g. .venv/bin/python; or
        /// $DS4D_LEROBOT_PYTHON). Without it only ds4d is timed.
        #[arg(long, value_name = "PYTHON")]
        lerobot_python: Option<PathBuf>,
        /// The cameras as H.264 video (both writers encode) or PNG images.
        #[arg(long, value_enum, default_value_t = ExportVideo::H264)]
        video: ExportVideo,
        #[arg(long)]
        json: bool,
    },
    /// `ds4d record` speed: median control steps/s and real-time factor of scripted collection
    /// (with --images: two 84x84 cameras), against the 10x real-time target; per-step recording
    /// and camera costs, background episode write times.
    Record {
        #[arg(long, default_value = "lift")]
        task: String,
        #[arg(long)]
        images: bool,
        /// Episodes per timed sample.
        #[arg(long, default_value_t = 2)]
        episodes: usize,
        #[arg(long, default_value_t = 3)]
        samples: usize,
        #[arg(long)]
        json: bool,
    },
    /// The phone / VR input's latency over loopback: a real Chromium with a scripted XR device
    /// streams to a Lift session at each XR rate; the page's send -> the applying physics
    /// substep (median, p99), against the 5 ms p99 target.
    Web {
        /// XR frame rates to run, comma-separated (Hz).
        #[arg(long, default_value = "72,90")]
        rates: String,
        /// Seconds of XR session per rate.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// The browser driver (python3, stdlib only; Debian's chromium).
        #[arg(long, default_value = "tests/peers/webxr_browser.py")]
        driver: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Frames per second of the monitor view (1280x720) and of two-camera 84x84 observations,
    /// with the ratio to robosuite's 5.5-7.7 env steps/s.
    #[cfg(feature = "gui")]
    Render {
        /// Number of timed batches.
        #[arg(long, default_value_t = 5)]
        samples: usize,
        /// Monitor frames per batch (observation batches are 8 times longer).
        #[arg(long, default_value_t = 20)]
        frames: usize,
        #[arg(long)]
        json: bool,
    },
}

/// Runs a parsed command; errors are printed by the caller.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    let Some(command) = cli.command else {
        #[cfg(feature = "gui")]
        return gui_cmd::run(&gui_cmd::GuiArgs::defaults());
        #[cfg(not(feature = "gui"))]
        anyhow::bail!(
            "this ds4d was built without the `gui` feature: name a command (ds4d --help)"
        );
    };
    match command {
        Command::Model(ModelCommand::Info { urdf, locked, json }) => {
            model_cmd::info(urdf.as_deref(), &locked, json)
        }
        Command::Model(ModelCommand::Check {
            file,
            urdf,
            tolerance,
            json,
        }) => model_cmd::check(&file, urdf.as_deref(), tolerance, json),
        Command::Bench(BenchCommand::Dynamics {
            samples,
            calls,
            json,
        }) => bench_cmd::dynamics(samples, calls, json),
        Command::Bench(BenchCommand::Record {
            task,
            images,
            episodes,
            samples,
            json,
        }) => record_cmd::bench_record(&task, images, episodes, samples, json),
        Command::Bench(BenchCommand::Web {
            rates,
            seconds,
            driver,
            json,
        }) => {
            let rates = rates
                .split(',')
                .map(|r| r.trim().parse::<f64>())
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| anyhow::anyhow!("--rates {rates}: {e}"))?;
            anyhow::ensure!(
                rates.iter().all(|r| (1.0..=1000.0).contains(r)) && seconds > 0.0,
                "--rates must be 1-1000 Hz and --seconds > 0"
            );
            let report = crate::bench::web::run(&driver, &rates, seconds)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", report.to_text());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench(BenchCommand::Export {
            file,
            demos,
            samples,
            lerobot_python,
            video,
            json,
        }) => {
            let python =
                lerobot_python.or_else(|| std::env::var_os("DS4D_LEROBOT_PYTHON").map(Into::into));
            let video = (video == ExportVideo::H264).then(Default::default);
            bench_cmd::export(
                file.as_deref(),
                demos,
                samples,
                python.as_deref(),
                video,
                json,
            )
        }
        Command::Bench(BenchCommand::Env {
            task,
            steps,
            samples,
            robosuite_python,
            actions,
            json,
        }) => {
            // the flag, or the environment (so scripts can set it once)
            let python = robosuite_python
                .or_else(|| std::env::var_os("DS4D_ROBOSUITE_PYTHON").map(Into::into));
            bench_cmd::env(&task, steps, samples, actions, python.as_deref(), json)
        }
        Command::Headless {
            task,
            policy: PolicyKind::Scripted,
            episodes,
            seed,
            gripper_action,
            json,
        } => headless_cmd::run(&task, episodes, seed, gripper_action, json),
        Command::Record {
            task,
            policy: PolicyKind::Scripted,
            episodes,
            out,
            format,
            video,
            images,
            cameras,
            size,
            seed,
            operator,
            action_noise,
            gripper_action,
            publish,
            json,
        } => record_cmd::record(&record_cmd::RecordRequest {
            task: &task,
            episodes,
            out: &out,
            images,
            cameras: &cameras,
            size: &size,
            seed,
            operator: &operator,
            action_noise_std: action_noise,
            gripper_action,
            publish: publish.options()?,
            lerobot: (format == RecordFormat::Lerobot).then(|| {
                (video == ExportVideo::H264).then(crate::record::video::H264Settings::default)
            }),
            json,
        }),
        Command::Dataset(DatasetCommand::Info { file, json }) => record_cmd::info(&file, json),
        Command::Dataset(DatasetCommand::Export {
            file,
            format: ExportFormat::Lerobot,
            out,
            fps,
            task_description,
            video,
            crf,
            overwrite,
            append,
            json,
        }) => record_cmd::export_lerobot(
            &file,
            &out,
            task_description.as_deref(),
            crate::record::lerobot::ExportOptions {
                fps,
                task_description: String::new(),
                robot_type: "panda".into(),
                overwrite,
                append,
                video: (video == ExportVideo::H264).then(|| crate::record::video::H264Settings {
                    crf,
                    ..Default::default()
                }),
            },
            json,
        ),
        Command::Dataset(DatasetCommand::Replay {
            file,
            verify,
            task,
            json,
        }) => record_cmd::replay(&file, task.as_deref(), verify, json),
        Command::Dataset(DatasetCommand::Render {
            file,
            cameras,
            size,
            task,
            json,
        }) => record_cmd::render(&file, &cameras, &size, task.as_deref(), json),
        Command::Study(StudyCommand::Plan { config, json }) => study_cmd::plan(&config, json),
        Command::Study(StudyCommand::Simulate { config, out, json }) => {
            study_cmd::simulate(&config, out.as_deref(), json)
        }
        Command::Study(StudyCommand::Report { dir, out, json }) => {
            study_cmd::report(&dir, out.as_deref(), json)
        }
        Command::Teleop(TeleopCommand::Config { settings, json }) => {
            let config = teleop_cmd::load_config(settings.config.as_deref(), &settings.overrides)?;
            teleop_cmd::show_config(&config, json)
        }
        Command::Teleop(TeleopCommand::Monitor {
            settings,
            duration_secs,
            record,
            input,
            json,
        }) => {
            let config = teleop_cmd::load_config_for(
                settings.config.as_deref(),
                &settings.overrides,
                input.map(WebInputKind::device),
            )?;
            teleop_cmd::monitor(&config, duration_secs, record.as_deref(), json)
        }
        Command::Teleop(TeleopCommand::Headless {
            settings,
            task,
            input,
            bind,
            master_uri,
            domain_id,
            replay_file,
            camera,
            seed,
            duration_secs,
            trace,
            publish,
            json,
        }) => {
            let config = teleop_cmd::load_config_for(
                settings.config.as_deref(),
                &settings.overrides,
                input.web_device(),
            )?;
            teleop_cmd::headless(
                config,
                input,
                &teleop_cmd::BackendOptions {
                    bind,
                    master_uri,
                    domain_id,
                    replay_file,
                    trace,
                    publish: publish.options()?,
                },
                &task,
                &camera,
                seed,
                duration_secs,
                json,
            )
        }
        Command::Teleop(TeleopCommand::Delta {
            device,
            replay_file,
            pos_sensitivity,
            rot_sensitivity,
            duration_secs,
            record,
        }) => teleop_cmd::delta(
            device,
            replay_file.as_deref(),
            crate::teleop::delta::Sensitivity {
                position: pos_sensitivity,
                rotation: rot_sensitivity,
            },
            duration_secs,
            record.as_deref(),
        ),
        #[cfg(feature = "gui")]
        Command::Bench(BenchCommand::Render {
            samples,
            frames,
            json,
        }) => render_cmd::bench_render(samples, frames, json),
        #[cfg(feature = "gui")]
        Command::Screenshot {
            task,
            camera,
            size,
            seed,
            pointing_cue,
            out,
        } => render_cmd::screenshot(&task, &camera, &size, seed, pointing_cue, &out),
        #[cfg(feature = "gui")]
        Command::Gui(args) => gui_cmd::run(&args),
    }
}
