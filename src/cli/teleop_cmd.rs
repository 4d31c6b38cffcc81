//! `ds4d teleop ...`: show the resolved teleoperation settings and frame check, monitor a
//! master backend live (state, rate, age, latency, rejections), optionally recording its stream,
//! and run the simulation following a master without a window (`headless`).

use std::io::Write;
use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use nalgebra::{Matrix3, Vector3};

use crate::spatial::Se3;
use crate::teleop::{Recorder, Teleop, TeleopConfig, TeleopMapping, WebDevice};

/// The config file (or the defaults) with command-line overrides applied.
pub fn load_config(path: Option<&Path>, overrides: &[String]) -> anyhow::Result<TeleopConfig> {
    load_config_for(path, overrides, None)
}

/// The same for a phone or VR controller (`--input phone|vr`): without a file, the web
/// defaults (`TeleopConfig::for_web`); the backend is the web one for that device either way.
pub fn load_config_for(
    path: Option<&Path>,
    overrides: &[String],
    web: Option<WebDevice>,
) -> anyhow::Result<TeleopConfig> {
    let mut config = TeleopConfig::from_file_or_defaults(path, web)?;
    config.apply_overrides(overrides)?;
    Ok(config)
}

/// How to pair a phone or headset (the web input): the URL, a QR code and the certificate's
/// fingerprint on stdout; with `json`, one JSON line `{"pairing": ...}` before anything else.
pub fn print_pairing(pairing: &crate::teleop::web::Pairing, json: bool) {
    if json {
        println!("{}", serde_json::json!({ "pairing": pairing }));
        return;
    }
    println!(
        "open this on the {} ({}; the token changes at every start):\n  {}\n{}",
        match pairing.device {
            WebDevice::Vr => "VR headset's browser",
            WebDevice::Phone => "phone's browser",
        },
        pairing.device.xr_mode(),
        pairing.url,
        pairing.qr_text()
    );
    if let (Some(sha), Some(path)) = (&pairing.certificate_sha256, &pairing.certificate_path) {
        println!(
            "certificate {} ({}, self-signed: the browser warns once; compare its SHA-256):\n  {sha}",
            path.display(),
            if pairing.certificate_made {
                "made now"
            } else {
                "reused"
            }
        );
    }
}

fn rows(m: &Matrix3<f64>) -> String {
    (0..3)
        .map(|i| format!("[{:7.4}, {:7.4}, {:7.4}]", m[(i, 0)], m[(i, 1)], m[(i, 2)]))
        .collect::<Vec<_>>()
        .join(" ")
}

fn axis_name(v: &Vector3<f64>) -> String {
    let names = ["x", "y", "z"];
    let (k, value) = v
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
        .map(|(k, x)| (k, *x))
        .unwrap_or((0, 0.0));
    format!(
        "{}{} ({:+.3}, {:+.3}, {:+.3})",
        if value < 0.0 { "-" } else { "+" },
        names[k],
        v.x,
        v.y,
        v.z
    )
}

/// `ds4d teleop config`: the settings in effect, `R_R_B`, `W_X_C`, and where a master motion
/// along each base axis moves the gripper in the world (the "robot moves opposite" check).
pub fn show_config(config: &TeleopConfig, json: bool) -> anyhow::Result<ExitCode> {
    let mapping = TeleopMapping::new(config.mapping.clone(), &config.limits)?;
    let operator_r_base = mapping.operator_from_base();
    let world_from_camera = mapping.world_from_camera();
    let directions: Vec<(String, Vector3<f64>)> = ["x", "y", "z"]
        .iter()
        .enumerate()
        .map(|(k, name)| {
            let mut e = Vector3::zeros();
            e[k] = 1.0;
            (
                format!("+{name}"),
                world_from_camera.rotation * (operator_r_base * e),
            )
        })
        .collect();
    if json {
        let value = serde_json::json!({
            "config": config,
            "operator_from_base": operator_r_base.transpose().as_slice(),
            "world_from_camera_rotation": world_from_camera.rotation.transpose().as_slice(),
            "topics": config.backend.ros.resolved_topics(),
            "master_axis_to_world": directions
                .iter()
                .map(|(k, v)| (k.clone(), vec![v.x, v.y, v.z]))
                .collect::<std::collections::BTreeMap<_, _>>(),
        });
        println!("{}", serde_json::to_string_pretty(&value)?);
        return Ok(ExitCode::SUCCESS);
    }
    print!("{}", toml::to_string_pretty(config)?);
    println!("\n# resolved");
    println!("R_R_B (rows): {}", rows(&operator_r_base));
    println!("W_R_C (rows): {}", rows(&world_from_camera.rotation));
    println!(
        "W_p_C: ({:.3}, {:.3}, {:.3}) m",
        world_from_camera.translation.x,
        world_from_camera.translation.y,
        world_from_camera.translation.z
    );
    let topics = config.backend.ros.resolved_topics();
    println!(
        "ROS topics: pose {}, gripper {}, clutch {}, operator present {}, gravity {}, wrench {}, move {}",
        topics.measured_cp,
        topics.gripper_measured_js,
        topics.clutch,
        topics.operator_present,
        topics.use_gravity_compensation,
        topics.body_servo_cf,
        topics.move_cp
    );
    println!("master motion along the MTM base axis -> gripper motion in the world:");
    for (name, v) in &directions {
        println!("  {name:>2} -> {}", axis_name(&(v * config.mapping.scale)));
    }
    Ok(ExitCode::SUCCESS)
}

/// `ds4d teleop monitor`: runs the backend and the mapping at 500 Hz against an ideal robot
/// (its gripper goes where the goal says), printing the state twice a second.
pub fn monitor(
    config: &TeleopConfig,
    duration_secs: f64,
    record: Option<&Path>,
    json: bool,
) -> anyhow::Result<ExitCode> {
    let mut teleop = Teleop::open(config)?;
    if let Some(pairing) = teleop.device().pairing() {
        print_pairing(pairing, json);
    }
    if let Some(path) = record {
        let file = std::fs::File::create(path)
            .with_context(|| format!("cannot create {}", path.display()))?;
        teleop
            .device()
            .link()
            .set_recorder(Some(Recorder::new(Box::new(std::io::BufWriter::new(file)))));
    }
    // an ideal robot, gripper pointing down above the table
    let mut robot = Se3::new(
        Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)),
        Vector3::new(0.0, 0.0, 1.0),
    );
    let start = Instant::now();
    let step = Duration::from_millis(2);
    let mut next = start;
    let mut next_print = start;
    let forever = !(duration_secs.is_finite() && duration_secs > 0.0);
    loop {
        let now = Instant::now();
        if !forever && now.duration_since(start).as_secs_f64() >= duration_secs {
            break;
        }
        let out = teleop.update(now, &robot);
        robot = out.world_from_gripper_goal;
        // no simulation here: force feedback renders zero while following (the wrench path
        // to the master is exercised, nothing pushes)
        teleop.feed_force(now, &Vector3::zeros());
        if now >= next_print {
            next_print += Duration::from_millis(500);
            let status = teleop.status(now);
            if json {
                let line = serde_json::json!({
                    "t_secs": now.duration_since(start).as_secs_f64(),
                    "state": out.state,
                    "reason": out.reason(),
                    "orientation_offset_rad": out.orientation_offset_rad,
                    "goal_position_m": [robot.translation.x, robot.translation.y, robot.translation.z],
                    "gripper_width_m": out.gripper_width_m,
                    "status": status,
                    "mapping": out.mapping,
                    "force_feedback": teleop.force_feedback_enabled().then(|| teleop.haptic_status()),
                });
                println!("{line}");
            } else {
                let c = &status.counters;
                println!(
                    "{:7.2}s {} | {} | {:.0} Hz, age {}, latency {} | goal ({:+.3}, {:+.3}, {:+.3}) m, \
                     width {:.3} m | accepted {}, rejected {} (malformed {}, non-finite {}, \
                     not orthonormal {}, invalid {}, jump {}), lost {} | {}{}",
                    now.duration_since(start).as_secs_f64(),
                    if status.connected {
                        "connected"
                    } else {
                        "not connected"
                    },
                    out.reason(),
                    status.message_rate_hz,
                    status
                        .last_message_age_secs
                        .map_or("-".into(), |a| format!("{:.1} ms", a * 1e3)),
                    status
                        .transport_latency_secs
                        .map_or("-".into(), |a| format!("{:.2} ms", a * 1e3)),
                    robot.translation.x,
                    robot.translation.y,
                    robot.translation.z,
                    out.gripper_width_m,
                    c.poses_accepted,
                    c.rejected_total(),
                    c.rejected_malformed,
                    c.rejected_non_finite,
                    c.rejected_not_orthonormal,
                    c.rejected_invalid,
                    c.rejected_jump,
                    c.lost_in_queue,
                    if status.refused.is_empty() {
                        status.detail.clone()
                    } else {
                        format!(
                            "{} | refused: {}",
                            status.detail,
                            status
                                .refused
                                .iter()
                                .map(|(why, n)| format!("{why} {n}"))
                                .collect::<Vec<_>>()
                                .join(", ")
                        )
                    },
                    force_feedback_text(
                        teleop
                            .force_feedback_enabled()
                            .then(|| teleop.haptic_status())
                            .as_ref()
                    ),
                );
            }
        }
        next += step;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
    }
    teleop.device().link().flush_recorder();
    Ok(ExitCode::SUCCESS)
}

/// Which comparison device `ds4d teleop delta` reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DeltaDeviceKind {
    Spacemouse,
    Gamepad,
    /// A recording made with `--record` (played at its own timing).
    Replay,
}

/// `ds4d teleop delta`: reads a comparison device at the 20 Hz control rate and prints its
/// robosuite-style delta actions (optionally recording them for replay).
// built without both device features, only replay is left and `sensitivity` goes unused
#[cfg_attr(
    not(any(feature = "spacemouse", feature = "gamepad")),
    allow(unused_variables)
)]
pub fn delta(
    kind: DeltaDeviceKind,
    replay_file: Option<&Path>,
    sensitivity: crate::teleop::delta::Sensitivity,
    duration_secs: f64,
    record: Option<&Path>,
) -> anyhow::Result<ExitCode> {
    use crate::teleop::delta::{DeltaDevice, DeltaReplay, RecordingDevice};
    let device: Box<dyn DeltaDevice> = match kind {
        #[cfg(feature = "spacemouse")]
        DeltaDeviceKind::Spacemouse => {
            use crate::teleop::delta::spacemouse::{
                PRODUCT_ID_SPACEMOUSE_COMPACT, SpaceMouse, VENDOR_ID_3DCONNEXION,
            };
            Box::new(SpaceMouse::open(
                VENDOR_ID_3DCONNEXION,
                PRODUCT_ID_SPACEMOUSE_COMPACT,
                sensitivity,
            )?)
        }
        #[cfg(not(feature = "spacemouse"))]
        DeltaDeviceKind::Spacemouse => anyhow::bail!("built without the spacemouse feature"),
        #[cfg(feature = "gamepad")]
        DeltaDeviceKind::Gamepad => {
            Box::new(crate::teleop::delta::gamepad::Gamepad::open(sensitivity)?)
        }
        #[cfg(not(feature = "gamepad"))]
        DeltaDeviceKind::Gamepad => anyhow::bail!("built without the gamepad feature"),
        DeltaDeviceKind::Replay => {
            let path = replay_file.context("--device replay needs --replay-file FILE")?;
            Box::new(DeltaReplay::open(path)?)
        }
    };
    let mut device: Box<dyn DeltaDevice> = match record {
        Some(path) => {
            let file = std::fs::File::create(path)
                .with_context(|| format!("cannot create {}", path.display()))?;
            Box::new(RecordingDevice::new(
                device,
                Recorder::new(Box::new(std::io::BufWriter::new(file))),
            ))
        }
        None => device,
    };
    let period = Duration::from_millis(50);
    let start = Instant::now();
    let mut next = start;
    while duration_secs <= 0.0 || start.elapsed().as_secs_f64() < duration_secs {
        let a = device.take_action();
        println!(
            "{:7.2}s {} arm [{:+.3}, {:+.3}, {:+.3}, {:+.3}, {:+.3}, {:+.3}] gripper {:+.0}{}",
            start.elapsed().as_secs_f64(),
            device.name(),
            a.arm[0],
            a.arm[1],
            a.arm[2],
            a.arm[3],
            a.arm[4],
            a.arm[5],
            a.gripper,
            if a.reset { " reset" } else { "" }
        );
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Which master backend `ds4d teleop headless` reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MasterInputKind {
    Udp,
    Ros1,
    Ros2,
    Replay,
    /// An external ROS 1 node's world-frame goals: PoseStamped on /ds4d/goal_pose, Float64
    /// finger opening (m) on /ds4d/goal_gripper_width.
    #[value(name = "ros1-goal")]
    Ros1Goal,
    /// The same over ROS 2 (rt/ds4d/goal_pose, rt/ds4d/goal_gripper_width).
    #[value(name = "ros2-goal")]
    Ros2Goal,
    /// A phone through WebXR (`immersive-ar`) in its browser: the page's URL and QR code are
    /// printed at the start.
    Phone,
    /// A VR headset's controller through WebXR (`immersive-vr`).
    Vr,
}

impl MasterInputKind {
    /// The web device of `phone` and `vr`.
    pub fn web_device(self) -> Option<WebDevice> {
        match self {
            MasterInputKind::Phone => Some(WebDevice::Phone),
            MasterInputKind::Vr => Some(WebDevice::Vr),
            _ => None,
        }
    }
}

/// Backend options of `ds4d teleop headless` (each overrides the settings file).
#[derive(Debug, Default)]
pub struct BackendOptions {
    pub bind: Option<String>,
    pub master_uri: Option<String>,
    pub domain_id: Option<u16>,
    pub replay_file: Option<std::path::PathBuf>,
    /// Write one JSON line per control step (time, gripper pose and goal, finger opening,
    /// state) to this file.
    pub trace: Option<std::path::PathBuf>,
    /// Publish the simulation as the SimulatorNode (on `backend.ros`'s master or domain).
    pub publish: Option<crate::simnode::PublishOptions>,
}

/// `ds4d teleop headless`: the task's simulation follows a master, paced to the wall clock,
/// for `duration_secs`; prints a line per second and a summary (rate, receive-to-substep
/// latency, samples, tracking error, real-time shortfall).
#[allow(clippy::too_many_arguments)]
pub fn headless(
    mut config: TeleopConfig,
    input: MasterInputKind,
    backend: &BackendOptions,
    task: &str,
    camera: &str,
    seed: u64,
    duration_secs: f64,
    json: bool,
) -> anyhow::Result<ExitCode> {
    use crate::operate::{OperateConfig, OperatorInput, Session};
    use crate::teleop::BackendKind;
    config.backend.kind = match input {
        MasterInputKind::Udp => BackendKind::Udp,
        MasterInputKind::Ros1 => BackendKind::Ros1,
        MasterInputKind::Ros2 => BackendKind::Ros2,
        MasterInputKind::Replay => BackendKind::Replay,
        MasterInputKind::Ros1Goal => BackendKind::Ros1Goal,
        MasterInputKind::Ros2Goal => BackendKind::Ros2Goal,
        MasterInputKind::Phone | MasterInputKind::Vr => BackendKind::Web,
    };
    if let Some(device) = input.web_device() {
        config.backend.web.device = device;
    }
    if let Some(bind) = &backend.bind {
        match input {
            MasterInputKind::Phone | MasterInputKind::Vr => config.backend.web.bind = bind.clone(),
            _ => config.backend.udp.bind = bind.clone(),
        }
    }
    if let Some(uri) = &backend.master_uri {
        config.backend.ros.master_uri = uri.clone();
    }
    if let Some(domain) = backend.domain_id {
        config.backend.ros.domain_id = domain;
    }
    if let Some(file) = &backend.replay_file {
        config.backend.replay_file = file.to_string_lossy().into_owned();
    }
    anyhow::ensure!(
        duration_secs.is_finite() && duration_secs > 0.0,
        "--duration-secs must be a positive number of seconds"
    );
    let spec = super::headless_cmd::task_spec(task)?;
    let env = crate::env::Env::new(spec, crate::env::EnvConfig::default(), seed)?;
    let teleop = Teleop::open(&config)?;
    if let Some(pairing) = teleop.device().pairing() {
        print_pairing(pairing, json);
    }
    let mut trace = match &backend.trace {
        Some(path) => Some(std::io::BufWriter::new(
            std::fs::File::create(path)
                .with_context(|| format!("cannot create {}", path.display()))?,
        )),
        None => None,
    };
    let mut trace_error: Option<std::io::Error> = None;
    let operate = OperateConfig {
        camera: camera.to_string(),
        ..OperateConfig::default()
    };
    let mut session = Session::new(env, OperatorInput::Master(teleop), &operate)?;
    if let Some(publish) = &backend.publish {
        session.publish(publish, &config.backend.ros)?;
    }
    let mut next_print = Instant::now() + Duration::from_secs(1);
    let started = Instant::now();
    session.run_for(Duration::from_secs_f64(duration_secs), |session, report| {
        if let (Some(out), None) = (trace.as_mut(), &trace_error) {
            let p = report.world_from_gripper_after.translation;
            // robot0_gripper_qpos: the two finger joints (+q, -q)
            let opening = match report.obs_after.get("robot0_gripper_qpos") {
                Some(crate::record::ObsValue::LowDim(q)) if q.len() == 2 => Some(q[0] - q[1]),
                _ => None,
            };
            let g = report.world_from_gripper_goal.translation;
            let line = serde_json::json!({
                "t_secs": started.elapsed().as_secs_f64(),
                "wall_clock_secs": crate::teleop::input::wall_clock_secs(),
                "sim_time_secs": report.sim_time_secs,
                "gripper_position_m": [p.x, p.y, p.z],
                "goal_position_m": [g.x, g.y, g.z],
                "finger_opening_m": opening,
                "target_opening_m": session.env().gripper_target_width_m(),
                "state": report.teleop.map(|o| o.state),
            });
            if let Err(e) = writeln!(out, "{line}") {
                trace_error = Some(e);
            }
        }
        if !json && Instant::now() >= next_print {
            next_print += Duration::from_secs(1);
            let s = session.summary();
            let state = report
                .teleop
                .map_or_else(|| "-".to_string(), |o| o.reason());
            println!(
                "{:5.1}s | {} | {:.0} Hz | latency newest p99 {:.2} ms | received {}, applied {}, \
                 rejected {}, lost {} | tracking median {} | {}{}",
                started.elapsed().as_secs_f64(),
                state,
                s.link.as_ref().map_or(0.0, |l| l.message_rate_hz),
                s.newest_sample_latency_ms.p99,
                s.samples.received,
                s.samples.applied,
                s.samples.rejected,
                s.samples.lost_in_queue,
                if s.tracking.following_steps == 0 {
                    "- (not following)".to_string()
                } else {
                    format!("{:.1} mm", s.tracking.position_error_m.median * 1e3)
                },
                report.realtime.describe(),
                force_feedback_text(s.force_feedback.as_ref()),
            );
        }
        false
    })?;
    if let Some(mut out) = trace.take() {
        use std::io::Write as _;
        if trace_error.is_none() {
            trace_error = out.flush().err();
        }
    }
    if let (Some(e), Some(path)) = (trace_error, &backend.trace) {
        anyhow::bail!("writing the trace {}: {e}", path.display());
    }
    let s = session.summary();
    let sim_node = session.sim_node_status();
    if json {
        let mut value = serde_json::to_value(&s)?;
        value["sim_node"] = serde_json::to_value(&sim_node)?;
        println!("{}", serde_json::to_string_pretty(&value)?);
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(node) = &sim_node {
        println!(
            "  SimulatorNode {} frames and {} camera frames published ({}{}); cameras: {}{}",
            node.frames_published,
            node.images_published,
            if node.connected {
                "connected"
            } else {
                "not connected"
            },
            if node.detail.is_empty() {
                String::new()
            } else {
                format!(": {}", node.detail)
            },
            node.cameras,
            super::record_cmd::missed_camera_ticks(node)
        );
    }
    let c = &s.samples.input;
    println!(
        "input {} on task {} (camera {camera}), {:.1} s",
        s.input,
        session.env().spec().name,
        duration_secs
    );
    println!("  message rate      {:.1} Hz", s.message_rate_hz);
    if let Some(ff) = &s.force_feedback {
        println!(
            "  force feedback    {} wrenches sent ({} failed), last {:.2} N at the tip",
            ff.sent,
            ff.send_failures,
            nalgebra::Vector3::from(ff.last_sent_tip_n).norm()
        );
    }
    println!(
        "  latency           receive -> applying substep: newest sample median {:.3} ms, p99 {:.3} ms, max {:.3} ms; \
         oldest new sample median {:.3} ms, p99 {:.3} ms ({} substeps with a new sample)",
        s.newest_sample_latency_ms.median,
        s.newest_sample_latency_ms.p99,
        s.newest_sample_latency_ms.max,
        s.oldest_sample_latency_ms.median,
        s.oldest_sample_latency_ms.p99,
        s.newest_sample_latency_ms.count,
    );
    if s.sent_sample_latency_ms.count > 0 {
        println!(
            "  latency           sender's stamp -> applying substep (same clock): median {:.3} ms, \
             p99 {:.3} ms, max {:.3} ms ({} samples)",
            s.sent_sample_latency_ms.median,
            s.sent_sample_latency_ms.p99,
            s.sent_sample_latency_ms.max,
            s.sent_sample_latency_ms.count
        );
    }
    println!(
        "  samples           received {}, applied {}, superseded {}, rejected {} (malformed {}, \
         non-finite {}, not orthonormal {}, invalid {}, jump {}), lost in our queues {}",
        s.samples.received,
        s.samples.applied,
        s.samples.superseded,
        s.samples.rejected,
        c.rejected_malformed,
        c.rejected_non_finite,
        c.rejected_not_orthonormal,
        c.rejected_invalid,
        c.rejected_jump,
        s.samples.lost_in_queue
    );
    if s.tracking.following_steps == 0 {
        println!(
            "  tracking          never following (the robot was still aligning its gripper to \
             the master, or the master was clutched, absent or stale)"
        );
    } else {
        println!(
            "  tracking          {} control steps following: position error median {:.2} mm, \
             max {:.2} mm; orientation median {:.2} deg, max {:.2} deg",
            s.tracking.following_steps,
            s.tracking.position_error_m.median * 1e3,
            s.tracking.position_error_m.max * 1e3,
            s.tracking.rotation_error_rad.median.to_degrees(),
            s.tracking.rotation_error_rad.max.to_degrees(),
        );
    }
    println!(
        "  real time         sim {:.3} s of {:.3} s clock; {}; {} substeps late, {} given up",
        s.realtime.sim_time_secs,
        s.realtime.clock_time_secs,
        s.realtime.describe(),
        s.realtime.late_substeps,
        s.realtime.dropped_substeps
    );
    println!("  state             {}", s.reason);
    Ok(ExitCode::SUCCESS)
}

/// " | force <N> N at the master" while force feedback is on (empty when it is off).
fn force_feedback_text(status: Option<&crate::teleop::HapticStatus>) -> String {
    status.map_or_else(String::new, |ff| {
        let force = nalgebra::Vector3::from(ff.last_sent_tip_n);
        format!(
            " | force feedback {:.2} N at the master ({})",
            force.norm(),
            if ff.active {
                "rendering"
            } else {
                "zero: not following"
            }
        )
    })
}
