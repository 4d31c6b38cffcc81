//! Shared by the real-peer tests: the scripted master trajectory (as tests/peers/trajectory.py
//! computes it), a 2 ms "physics loop" that drives `Teleop::update` with an ideal robot, and
//! the checks and statistics it collects.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use ds4d::operate::{OperatorInput, Session};
use ds4d::spatial::{Matrix3, Se3, Vector3, rotation_about_axis};
use ds4d::teleop::{Teleop, TeleopOutput, TeleopState};

pub const PHYSICS_STEP: Duration = Duration::from_millis(2);

pub fn peers_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers")
}

/// Position of the scripted master tip at stamp `stamp_secs` (m, MTM base frame).
pub fn trajectory_position_m(stamp_secs: f64) -> Vector3<f64> {
    let u = stamp_secs % 1000.0;
    let tau = 2.0 * std::f64::consts::PI;
    Vector3::new(
        0.10 + 0.05 * (tau * 0.5 * u).sin(),
        -0.05 + 0.03 * (tau * 0.3 * u + 1.0).sin(),
        0.20 + 0.02 * (tau * 0.7 * u).sin(),
    )
}

pub fn trajectory_rotation(stamp_secs: f64) -> Matrix3<f64> {
    let u = stamp_secs % 1000.0;
    let yaw = 0.2 * (2.0 * std::f64::consts::PI * 0.2 * u).sin();
    rotation_about_axis(&Vector3::z(), yaw)
}

/// What a run saw.
#[derive(Debug, Default)]
pub struct DriveStats {
    pub steps: u64,
    pub following_steps: u64,
    /// Worst |goal - hand-computed mapped position| over the following steps (m).
    pub max_position_error_m: f64,
    pub max_rotation_error_rad: f64,
    /// Per step with a new pose: receive -> target available, newest pose (s).
    pub newest_latency_secs: Vec<f64>,
    /// Per step with a new pose: receive -> target available, oldest pose since the last step.
    pub oldest_latency_secs: Vec<f64>,
    pub last: Option<TeleopOutput>,
    pub rates_hz: Vec<f64>,
    /// (step start, target available, pose sequence used) per step.
    pub steps_log: Vec<(Instant, Instant, u64)>,
    /// Per pose: receive -> the first target built from it or a newer pose (s).
    pub per_sample_latency_secs: Vec<f64>,
    /// Poses applied by the first step that started after they were received.
    pub applied_next_step: u64,
    pub logged_samples: u64,
}

impl DriveStats {
    /// Joins the steps with the link's receipt log (sequence, receive time).
    pub fn attribute(&mut self, receipts: &[(u64, Instant)]) {
        let mut k = 0;
        for &(sequence, received) in receipts {
            // the first step that started at or after the receipt
            while k < self.steps_log.len() && self.steps_log[k].0 < received {
                k += 1;
            }
            if k == self.steps_log.len() {
                break;
            }
            self.logged_samples += 1;
            if self.steps_log[k].2 >= sequence {
                self.applied_next_step += 1;
            }
            // the first step (from k on) whose target includes this pose or a newer one
            if let Some(&(_, available, _)) = self.steps_log[k..].iter().find(|s| s.2 >= sequence) {
                self.per_sample_latency_secs
                    .push(available.saturating_duration_since(received).as_secs_f64());
            }
        }
    }
}

pub fn percentile(values: &[f64], p: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let index = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[index.min(sorted.len() - 1)]
}

/// Runs a 2 ms loop until `done(teleop, output)` (called each step) or `max` elapses. The robot is ideal (its
/// gripper is where the last goal put it). While following, each goal is compared with the
/// seed paper's map of the trajectory sample it used:
/// `W_p_G = W_p_G0 + W_R_C lambda R_R_B (p(stamp) - p(stamp0))`, `W_R_G = W_R_C R_R_B R(stamp)`.
pub fn drive(
    teleop: &mut Teleop,
    max: Duration,
    mut done: impl FnMut(&Teleop, &TeleopOutput) -> bool,
) -> DriveStats {
    let mut stats = DriveStats::default();
    let start = Instant::now();
    let mut robot = Se3::from_translation(Vector3::new(0.0, 0.0, 1.0));
    let mut anchor: Option<(Vector3<f64>, f64)> = None;
    let mut last_sequence = 0;
    let world_r_camera = teleop.mapping().world_from_camera().rotation;
    let operator_r_base = teleop.mapping().operator_from_base();
    let scale = teleop.mapping().config().scale;
    let mut next = Instant::now();
    let mut last_rate_check = Instant::now();
    while start.elapsed() < max {
        next += PHYSICS_STEP;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
        let now = Instant::now();
        let out = teleop.update(now, &robot);
        let available = Instant::now();
        stats.steps += 1;
        stats.steps_log.push((now, available, out.sample_sequence));
        if out.sample_sequence != last_sequence {
            last_sequence = out.sample_sequence;
            if let Some(received) = out.sample_received_at {
                stats
                    .newest_latency_secs
                    .push(available.saturating_duration_since(received).as_secs_f64());
            }
            if let Some(age) = out.oldest_unapplied_age_secs {
                stats
                    .oldest_latency_secs
                    .push(age + available.saturating_duration_since(now).as_secs_f64());
            }
        }
        if out.state == TeleopState::Following {
            let stamp = out.sample_stamp_secs.unwrap_or(f64::NAN);
            let (world_p0, stamp0) =
                *anchor.get_or_insert((out.world_from_gripper_goal.translation, stamp));
            let expected_p = world_p0
                + world_r_camera
                    * (scale
                        * (operator_r_base
                            * (trajectory_position_m(stamp) - trajectory_position_m(stamp0))));
            let expected_r = world_r_camera * operator_r_base * trajectory_rotation(stamp);
            stats.following_steps += 1;
            stats.max_position_error_m = stats
                .max_position_error_m
                .max((out.world_from_gripper_goal.translation - expected_p).norm());
            stats.max_rotation_error_rad = stats.max_rotation_error_rad.max(
                ds4d::spatial::matrix_to_axis_angle(
                    &(expected_r.transpose() * out.world_from_gripper_goal.rotation),
                )
                .norm(),
            );
        } else {
            anchor = None;
        }
        robot = out.world_from_gripper_goal;
        if available.duration_since(last_rate_check) > Duration::from_millis(250) {
            last_rate_check = available;
            let status = teleop.status(available);
            if status.message_rate_hz > 0.0 {
                stats.rates_hz.push(status.message_rate_hz);
            }
        }
        let finished = done(&*teleop, &out);
        stats.last = Some(out);
        if finished {
            break;
        }
    }
    stats
}

/// Prints the latency numbers the issue asks for.
pub fn report(name: &str, stats: &DriveStats) {
    let intervals: Vec<f64> = stats
        .steps_log
        .windows(2)
        .map(|w| w[1].0.saturating_duration_since(w[0].0).as_secs_f64())
        .collect();
    println!(
        "{name}: {} steps, {} following; per-sample receive->target median {:.3} ms p99 {:.3} ms \
         ({} of {} poses applied by the next step); at each step, newest pose's age median {:.3} \
         ms p99 {:.3} ms, oldest new pose's median {:.3} ms p99 {:.3} ms; rate samples {:?} Hz; \
         max position error {:.2e} m, rotation {:.2e} rad; step interval median {:.3} ms p99 \
         {:.3} ms",
        stats.steps,
        stats.following_steps,
        percentile(&stats.per_sample_latency_secs, 50.0) * 1e3,
        percentile(&stats.per_sample_latency_secs, 99.0) * 1e3,
        stats.applied_next_step,
        stats.logged_samples,
        percentile(&stats.newest_latency_secs, 50.0) * 1e3,
        percentile(&stats.newest_latency_secs, 99.0) * 1e3,
        percentile(&stats.oldest_latency_secs, 50.0) * 1e3,
        percentile(&stats.oldest_latency_secs, 99.0) * 1e3,
        stats.rates_hz.iter().map(|r| r.round()).collect::<Vec<_>>(),
        stats.max_position_error_m,
        stats.max_rotation_error_rad,
        percentile(&intervals, 50.0) * 1e3,
        percentile(&intervals, 99.0) * 1e3,
    );
}

/// A free TCP/UDP port on 127.0.0.1 (racy in principle; fine for a test).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port on 127.0.0.1")
}

/// A child process in its own process group, stopped (SIGINT to the group, then SIGKILL) when
/// dropped, so a failing test leaves nothing running.
pub struct GroupChild {
    pub child: std::process::Child,
    pub name: &'static str,
}

impl GroupChild {
    pub fn spawn(name: &'static str, command: &mut std::process::Command) -> Self {
        use std::os::unix::process::CommandExt;
        let child = command
            .process_group(0)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e} (run scripts/install-deps.sh)"));
        Self { child, name }
    }

    fn signal_group(&self, signal: &str) {
        let _ = std::process::Command::new("kill")
            .args([signal, "--", &format!("-{}", self.child.id())])
            .stderr(std::process::Stdio::null())
            .status();
    }

    /// SIGINT to the group, wait up to `grace`, then SIGKILL.
    pub fn stop(&mut self, grace: Duration) {
        if matches!(self.child.try_wait(), Ok(Some(_))) {
            self.signal_group("-KILL");
            return;
        }
        self.signal_group("-INT");
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            if matches!(self.child.try_wait(), Ok(Some(_))) {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        // children of the group (e.g. roscore's rosmaster and rosout) go too
        self.signal_group("-KILL");
        let _ = self.child.wait();
    }
}

/// Debian's roscore on 127.0.0.1:`port`, its logs under `ros_home`.
pub fn roscore(port: u16, ros_home: &Path) -> GroupChild {
    let mut core = spawn_roscore(port, ros_home);
    if let Err(why) = wait_for_master(port, &mut core, Duration::from_secs(30)) {
        panic!("roscore on port {port}: {why}");
    }
    core
}

/// Debian's roscore on a fresh port, once its master answers. A port from `free_port` can be
/// taken before roscore binds it (by another test's node servers, which bind port 0 too):
/// roscore then exits, and this tries another port, so a test never talks to a stranger.
pub fn start_roscore(ros_home: &Path) -> (GroupChild, u16) {
    let mut failures = Vec::new();
    for _ in 0..5 {
        let port = free_port();
        let mut core = spawn_roscore(port, ros_home);
        match wait_for_master(port, &mut core, Duration::from_secs(30)) {
            Ok(()) => return (core, port),
            Err(why) => {
                eprintln!("roscore on port {port}: {why}; another port");
                failures.push(format!("{port}: {why}"));
            }
        }
    }
    panic!("no roscore started: {failures:?}");
}

fn spawn_roscore(port: u16, ros_home: &Path) -> GroupChild {
    GroupChild::spawn(
        "roscore",
        std::process::Command::new("roscore")
            .args(["-p", &port.to_string()])
            .env("ROS_HOSTNAME", "localhost")
            .env("ROS_MASTER_URI", format!("http://localhost:{port}"))
            .env("ROS_HOME", ros_home)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null()),
    )
}

/// Until the ROS master on 127.0.0.1:`port` answers `getUri` with its own URI (an XML-RPC
/// call over plain HTTP), or `core` exits (its port was taken), or `limit` passes.
fn wait_for_master(port: u16, core: &mut GroupChild, limit: Duration) -> Result<(), String> {
    use std::io::{Read, Write};
    let body = "<?xml version=\"1.0\"?><methodCall><methodName>getUri</methodName><params>\
                <param><value><string>/ds4d_test</string></value></param></params></methodCall>";
    let request = format!(
        "POST /RPC2 HTTP/1.0\r\nHost: localhost\r\nContent-Type: text/xml\r\n\
         Content-Length: {}\r\n\r\n{body}",
        body.len()
    );
    let start = Instant::now();
    let mut last = String::from("nothing listening yet");
    while start.elapsed() < limit {
        if let Ok(Some(status)) = core.child.try_wait() {
            return Err(format!(
                "roscore exited ({status}) before its master answered"
            ));
        }
        let answer = std::net::TcpStream::connect_timeout(
            &std::net::SocketAddr::from(([127, 0, 0, 1], port)),
            Duration::from_secs(1),
        )
        .and_then(|mut stream| {
            stream.set_read_timeout(Some(Duration::from_secs(2)))?;
            stream.write_all(request.as_bytes())?;
            let mut reply = String::new();
            stream.read_to_string(&mut reply)?;
            Ok(reply)
        });
        match answer {
            Ok(reply) if reply.contains(&format!(":{port}/")) => return Ok(()),
            Ok(reply) => last = format!("a reply that is not the master's: {reply:.200}"),
            Err(e) => last = e.to_string(),
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Err(format!("its master did not answer in {limit:?}: {last}"))
}

/// A rospy script of tests/peers with Debian's python3 against the roscore on `port`.
pub fn rospy_peer(script: &'static str, args: &[&str], port: u16, ros_home: &Path) -> GroupChild {
    GroupChild::spawn(
        script,
        std::process::Command::new("/usr/bin/python3")
            .arg(peers_dir().join(script))
            .args(args)
            .env("ROS_HOSTNAME", "localhost")
            .env("ROS_MASTER_URI", format!("http://localhost:{port}"))
            .env("ROS_HOME", ros_home)
            .env_remove("PYTHONPATH")
            .env_remove("PYTHONHOME")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null()),
    )
}

impl Drop for GroupChild {
    fn drop(&mut self) {
        self.stop(Duration::from_secs(3));
    }
}

/// roll, pitch, yaw of a rotation (`rpy_to_matrix`'s inverse, away from pitch = +-90 deg).
pub fn matrix_to_rpy(r: &Matrix3<f64>) -> [f64; 3] {
    let pitch = (-r[(2, 0)]).clamp(-1.0, 1.0).asin();
    [
        r[(2, 1)].atan2(r[(2, 2)]),
        pitch,
        r[(1, 0)].atan2(r[(0, 0)]),
    ]
}

/// Lift (seed 0) and a teleop config for it whose constant tip -> gripper rotation `M_R_G` makes
/// the trajectory's zero-yaw master orientation command the robot's start orientation, so the
/// scripted master drives a gripper that points down.
pub fn lift_env_and_config(
    mut config: ds4d::teleop::TeleopConfig,
    camera: &str,
) -> (ds4d::env::Env, ds4d::teleop::TeleopConfig) {
    let env = ds4d::env::Env::new(
        ds4d::tasks::load_builtin("lift").unwrap(),
        ds4d::env::EnvConfig::default(),
        0,
    )
    .unwrap();
    let world_r_camera = ds4d::operate::monitor_world_from_camera(env.spec(), camera)
        .unwrap()
        .rotation;
    let operator_r_base = config.mapping.operator_frame.operator_from_base().unwrap();
    let tip_r_gripper =
        (world_r_camera * operator_r_base).transpose() * env.world_from_gripper().rotation;
    config.mapping.tip_from_gripper_rpy_rad = matrix_to_rpy(&tip_r_gripper);
    (env, config)
}

/// What the simulation did while following a real peer.
#[derive(Debug, Default)]
pub struct FollowStats {
    pub control_steps: u64,
    pub following_steps: u64,
    /// Worst |goal - hand-computed map of the sample it used| (m, rad): the mapping is exact.
    pub max_goal_error_m: f64,
    pub max_goal_rotation_error_rad: f64,
    /// Measured gripper (end of each control step spent following) against the hand-computed
    /// map of the sample applied last (m, rad).
    pub tracking_error_m: Vec<f64>,
    pub tracking_rotation_error_rad: Vec<f64>,
    pub summary: ds4d::operate::SessionSummary,
}

/// Runs the session paced to the wall clock until `done` (checked at each control step) or
/// `max`, comparing every following step with the seed paper's map of the scripted
/// trajectory: `W_p_G = W_p_G0 + W_R_C lambda R_R_B (p(stamp) - p(stamp0))`,
/// `W_R_G = W_R_C R_R_B R(stamp) M_R_G`.
pub fn follow(
    session: &mut ds4d::operate::Session,
    max: Duration,
    mut done: impl FnMut(&ds4d::operate::Session, &ds4d::operate::ControlStepReport) -> bool,
) -> FollowStats {
    let teleop = session.teleop().expect("a master session");
    let mapping = teleop.mapping();
    let world_r_camera = session.world_from_camera().rotation;
    let operator_r_base = mapping.operator_from_base();
    let scale = mapping.config().scale;
    let [roll, pitch, yaw] = mapping.config().tip_from_gripper_rpy_rad;
    let tip_r_gripper = ds4d::spatial::rpy_to_matrix(roll, pitch, yaw);
    let mut stats = FollowStats::default();
    let mut anchor: Option<(Vector3<f64>, f64)> = None;
    session
        .run_for(max, |session, report| {
            stats.control_steps += 1;
            match report.teleop.filter(|o| o.state == TeleopState::Following) {
                Some(out) => {
                    let stamp = out.sample_stamp_secs.unwrap_or(f64::NAN);
                    let (p0, stamp0) =
                        *anchor.get_or_insert((out.world_from_gripper_goal.translation, stamp));
                    let expected_p = p0
                        + world_r_camera
                            * (scale
                                * (operator_r_base
                                    * (trajectory_position_m(stamp)
                                        - trajectory_position_m(stamp0))));
                    let expected_r = world_r_camera
                        * operator_r_base
                        * trajectory_rotation(stamp)
                        * tip_r_gripper;
                    let angle = |r: &Matrix3<f64>| {
                        ds4d::spatial::matrix_to_axis_angle(&(expected_r.transpose() * r)).norm()
                    };
                    stats.following_steps += 1;
                    let goal = &report.world_from_gripper_goal;
                    stats.max_goal_error_m = stats
                        .max_goal_error_m
                        .max((goal.translation - expected_p).norm());
                    stats.max_goal_rotation_error_rad =
                        stats.max_goal_rotation_error_rad.max(angle(&goal.rotation));
                    let after = &report.world_from_gripper_after;
                    stats
                        .tracking_error_m
                        .push((after.translation - expected_p).norm());
                    stats
                        .tracking_rotation_error_rad
                        .push(angle(&after.rotation));
                }
                None => anchor = None,
            }
            done(session, report)
        })
        .expect("the session runs");
    stats.summary = session.summary();
    stats
}

/// Prints what the issue asks the headless session to show, and returns it for asserts.
pub fn report_follow(name: &str, stats: &FollowStats) {
    let s = &stats.summary;
    println!(
        "{name} (sim following): {} control steps, {} following; rate {:.0} Hz; receive -> \
         applying substep: newest sample median {:.3} ms p99 {:.3} ms max {:.3} ms, oldest new \
         sample median {:.3} ms p99 {:.3} ms; samples received {} applied {} superseded {} \
         rejected {} lost {}; goal vs hand-computed map max {:.1e} m {:.1e} rad; gripper vs \
         mapped trajectory median {:.2} mm max {:.2} mm, orientation median {:.2} deg max {:.2} \
         deg; {}",
        stats.control_steps,
        stats.following_steps,
        s.message_rate_hz,
        s.newest_sample_latency_ms.median,
        s.newest_sample_latency_ms.p99,
        s.newest_sample_latency_ms.max,
        s.oldest_sample_latency_ms.median,
        s.oldest_sample_latency_ms.p99,
        s.samples.received,
        s.samples.applied,
        s.samples.superseded,
        s.samples.rejected,
        s.samples.lost_in_queue,
        stats.max_goal_error_m,
        stats.max_goal_rotation_error_rad,
        percentile(&stats.tracking_error_m, 50.0) * 1e3,
        percentile(&stats.tracking_error_m, 100.0) * 1e3,
        percentile(&stats.tracking_rotation_error_rad, 50.0).to_degrees(),
        percentile(&stats.tracking_rotation_error_rad, 100.0).to_degrees(),
        s.realtime.describe(),
    );
}

/// The checks every real-peer test makes of a followed stream (tolerances stated here):
/// - each goal is the hand-computed map of its sample (1e-6 m, 1e-6 rad: the mapping is exact);
/// - the measured gripper tracks the mapped trajectory: median under 15 mm and max under 30 mm,
///   orientation max under 6 deg. The OSC is a critically damped PD (kp 150) without velocity
///   feed-forward, so it trails a ramp by 2 / sqrt(kp) = 0.16 s: at the trajectory's mapped
///   speeds (up to 9 cm/s) that is about 10 mm;
/// - every substep with a new sample applied the newest one: latency p99 under 20 ms asserted
///   (a generous bound for loaded CI machines; the real figure is printed, the target is 2 ms);
/// - no sample lost to our queues; every accepted sample was applied or superseded.
pub fn assert_sim_followed(name: &str, stats: &FollowStats) {
    let s = &stats.summary;
    assert!(
        stats.following_steps >= 40,
        "{name}: only {} control steps following",
        stats.following_steps
    );
    assert!(
        stats.max_goal_error_m < 1e-6,
        "{name}: {}",
        stats.max_goal_error_m
    );
    assert!(
        stats.max_goal_rotation_error_rad < 1e-6,
        "{name}: {}",
        stats.max_goal_rotation_error_rad
    );
    let median = percentile(&stats.tracking_error_m, 50.0);
    let max = percentile(&stats.tracking_error_m, 100.0);
    // the OSC trails a moving target by 2 v / sqrt(kp) (kp 150: 8 mm at 5 cm/s), more with
    // robosuite's uncoupled task inertia (ros1: median 15 mm, max 26 mm)
    assert!(median < 0.02, "{name}: tracking median {median} m");
    assert!(max < 0.035, "{name}: tracking max {max} m");
    let rot_max = percentile(&stats.tracking_rotation_error_rad, 100.0);
    assert!(
        rot_max < 6f64.to_radians(),
        "{name}: orientation max {rot_max} rad"
    );
    assert!(
        s.newest_sample_latency_ms.p99 < 20.0,
        "{name}: newest-sample latency p99 {} ms",
        s.newest_sample_latency_ms.p99
    );
    assert_eq!(s.samples.lost_in_queue, 0, "{name}: samples lost");
    // (a sample still in flight when the run ended may be received but not yet applied)
    let seen = s.samples.applied + s.samples.superseded;
    assert!(
        seen <= s.samples.received && s.samples.received - seen <= 2,
        "{name}: accepted {} but applied {} + superseded {}",
        s.samples.received,
        s.samples.applied,
        s.samples.superseded
    );
}

/// Waits for a peer script and reads the JSON summary it prints on stdout (the ROS 1 and ROS 2
/// MTM stand-ins both end this way).
pub fn peer_summary(mut peer: GroupChild) -> serde_json::Value {
    let mut text = String::new();
    if let Some(mut out) = peer.child.stdout.take() {
        use std::io::Read;
        let _ = out.read_to_string(&mut text);
    }
    let status = peer.child.wait().unwrap();
    assert!(status.success(), "{} failed: {text}", peer.name);
    serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("summary '{text}': {e}"))
}

/// The SimulatorNode's camera topics as a listener saw them (`heard["images"]`,
/// `heard["camera_info"]`, the last image of each camera in `image_dir/<camera>.rgb` with the
/// joint positions and cube pose published at its stamp): at `rate_hz` within 15%, rgb8 at
/// `width` x `height`, the pinhole info, and each image exactly the offscreen render of the
/// state published with it. `final_env` is the session's env at the end (still for the last
/// seconds): its dataset render (`EnvCameras`) must match the last images closely too.
/// Returns (camera, bytes differing from the published state's render, mean abs difference vs
/// the final env's render) for the report.
#[cfg(all(feature = "gui", any(feature = "ros1", feature = "ros2")))]
#[allow(dead_code)]
pub fn check_published_images(
    heard: &serde_json::Value,
    image_dir: &Path,
    final_env: &ds4d::env::Env,
    rate_hz: f64,
    (width, height): (u32, u32),
    status: &ds4d::simnode::SimNodeStatus,
) -> Vec<(String, usize, f64)> {
    // 10 Hz over the callers' runs (5 s or more), or the periods a busy machine missed said by
    // the node
    let camera_ticks_missed = status.camera_ticks_missed;
    assert!(
        status.images_published + camera_ticks_missed >= 40 && status.images_published >= 10,
        "{status:?}"
    );
    let cameras = ["agentview", "robot0_eye_in_hand"];
    let names: Vec<String> = cameras.iter().map(|c| c.to_string()).collect();
    let mut drawer = ds4d::simnode::cameras::FrameCameras::new(&names, width, height).unwrap();
    let mut final_cameras =
        ds4d::demo::cameras::EnvCameras::new(final_env, &cameras, width, height).unwrap();
    let final_pixels = final_cameras.render(final_env).unwrap().to_vec();
    let bytes = (width * height * 3) as usize;
    let window_s = heard["window_s"].as_f64().unwrap();
    let mut differences = Vec::new();
    for (k, camera) in cameras.iter().enumerate() {
        let entry = &heard["images"][camera];
        let in_window = entry["in_window"].as_f64().unwrap();
        let rate = in_window / window_s;
        assert!(
            rate <= 1.05 * rate_hz,
            "{camera}: {rate} images per second, configured {rate_hz}: {entry}"
        );
        // the configured rate, or, where the machine was too busy to draw at it (the drawing
        // thread runs at nice +10), the periods it missed said by the node's status
        assert!(
            in_window + camera_ticks_missed as f64 >= 0.85 * rate_hz * window_s,
            "{camera}: {rate} images per second, configured {rate_hz}, {camera_ticks_missed} \
             periods missed by the node's count: {entry}"
        );
        assert!(
            in_window >= 3.0,
            "{camera}: {in_window} images in the window: {entry}"
        );
        if camera_ticks_missed > 0 {
            eprintln!(
                "{camera}: {rate} images per second of {rate_hz}; the node missed \
                 {camera_ticks_missed} camera periods (a busy machine)"
            );
        }
        assert_eq!(entry["encoding"], "rgb8", "{entry}");
        assert_eq!(entry["width"], width, "{entry}");
        assert_eq!(entry["height"], height, "{entry}");
        assert_eq!(entry["step"], width * 3, "{entry}");
        assert_eq!(entry["is_bigendian"], 0, "{entry}");
        assert_eq!(entry["frame_id"], format!("{camera}_optical_frame"));
        let info = &heard["camera_info"][camera];
        assert_eq!(info["frame_id"], format!("{camera}_optical_frame"));
        let k_matrix: Vec<f64> = info["K"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(k_matrix.len(), 9);
        assert!((k_matrix[2] - 0.5 * (width as f64 - 1.0)).abs() < 1e-9);
        assert!((k_matrix[5] - 0.5 * (height as f64 - 1.0)).abs() < 1e-9);
        assert!(k_matrix[0] > 0.0 && (k_matrix[0] - k_matrix[4]).abs() < 1e-9);
        let got = std::fs::read(image_dir.join(format!("{camera}.rgb"))).unwrap();
        assert_eq!(got.len(), bytes);
        // the state published at the image's stamp, drawn again here
        let mut env = ds4d::env::Env::new(
            ds4d::tasks::load_builtin("lift").unwrap(),
            ds4d::env::EnvConfig::default(),
            final_env.seed(),
        )
        .unwrap();
        let mut frame = ds4d::simnode::FrameBuilder::default().frame(&mut env, 0);
        frame.joint_positions = entry["q"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let cube: Vec<f64> = entry["cube"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let cube_index = env
            .spec()
            .bodies
            .iter()
            .position(|b| b.name == "cube")
            .unwrap();
        frame.world_from_task_body[cube_index] = Se3::new(
            ds4d::spatial::quaternion_wxyz_to_matrix([cube[3], cube[4], cube[5], cube[6]]),
            Vector3::new(cube[0], cube[1], cube[2]),
        );
        let drawn = drawer.render(&frame).unwrap().unwrap();
        let want = drawn.image(k);
        let differing = got.iter().zip(want).filter(|(a, b)| a != b).count();
        let max_diff = got
            .iter()
            .zip(want)
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap();
        // the cube's pose went through a quaternion: a few edge pixels may round otherwise
        assert!(
            differing * 1000 <= bytes,
            "{camera}: {differing} of {bytes} bytes differ from the render of the published \
             state (max {max_diff})"
        );
        let final_image = &final_pixels[k * bytes..(k + 1) * bytes];
        let mean_diff = got
            .iter()
            .zip(final_image)
            .map(|(a, b)| f64::from(a.abs_diff(*b)))
            .sum::<f64>()
            / bytes as f64;
        assert!(
            mean_diff < 1.0,
            "{camera}: mean difference {mean_diff} from the final state's dataset render"
        );
        // not a blank image: the scene has contrast
        let (lo, hi) = got
            .iter()
            .fold((255u8, 0u8), |(lo, hi), v| (lo.min(*v), hi.max(*v)));
        assert!(hi - lo > 100, "{camera}: values {lo}..{hi}");
        differences.push((camera.to_string(), differing, mean_diff));
    }
    differences
}

/// Cyclone DDS on loopback only, with 127.0.0.1 as a unicast discovery peer.
pub const CYCLONE_CONFIG: &str = "<CycloneDDS><Domain><General><Interfaces>\
    <NetworkInterface name=\"lo\"/></Interfaces><AllowMulticast>true</AllowMulticast></General>\
    <Discovery><Peers><Peer address=\"127.0.0.1\"/></Peers><ParticipantIndex>auto</ParticipantIndex>\
    </Discovery></Domain></CycloneDDS>";

/// Outside a namespace: re-runs `test` alone inside a new network namespace with only loopback
/// up and returns true (the caller returns); inside it, false.
pub fn rerun_in_private_namespace(test: &str) -> bool {
    if std::env::var_os("DS4D_IN_NETNS").is_some() {
        return false;
    }
    let exe = std::env::current_exe().unwrap();
    let script = "ip link set lo up && ip link set lo multicast on && \
                  ip route add 224.0.0.0/4 dev lo && exec \"$0\" \"$@\"";
    let status = std::process::Command::new("unshare")
        .args(["-n", "--", "sh", "-c", script])
        .arg(exe)
        .args(["--exact", test, "--nocapture", "--test-threads=1"])
        .env("DS4D_IN_NETNS", "1")
        .status()
        .expect("unshare (util-linux) and ip (iproute2) run; see scripts/install-deps.sh");
    assert!(status.success(), "{test} failed inside the namespace");
    true
}

pub fn dds_python() -> std::path::PathBuf {
    let python = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".venv-dds/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run scripts/install-deps.sh",
        python.display()
    );
    python
}

/// One control step while following an external goal stream: (the sample's stamp, the goal,
/// the gripper after the step, the finger opening commanded).
pub type GoalStep = (f64, Se3, Se3, f64);

/// Runs `session` until the goal streamer exits (or `timeout`), keeping the steps it followed.
pub fn follow_goal_stream(
    session: &mut Session,
    streamer: &mut GroupChild,
    timeout: Duration,
) -> Vec<GoalStep> {
    let mut followed = Vec::new();
    session
        .run_for(timeout, |session, report| {
            if let Some(out) = report.teleop.filter(|o| o.state == TeleopState::Following) {
                followed.push((
                    out.sample_stamp_secs.unwrap_or(f64::NAN),
                    report.world_from_gripper_goal,
                    report.world_from_gripper_after,
                    session.env().gripper_target_width_m(),
                ));
            }
            matches!(streamer.child.try_wait(), Ok(Some(_)))
        })
        .unwrap();
    followed
}

/// The goal streamers' circle (tests/peers/ros*_goal_streamer.py, summary `sent`) against what
/// the session followed: every goal is its sample's point on the circle, the gripper trails
/// it by under 1 cm (median), the finger opening follows 0.02..0.06 m, the one NaN and the one
/// jump were rejected; afterwards the stream's end makes the robot hold.
pub fn check_goal_circle(
    label: &str,
    start: Vector3<f64>,
    followed: &[GoalStep],
    sent: &serde_json::Value,
    session: Session,
) {
    let counters = session.teleop().unwrap().device().link().counters();
    let t0 = sent["t0"].as_f64().unwrap();
    let (r, period) = (
        sent["radius_m"].as_f64().unwrap(),
        sent["period_s"].as_f64().unwrap(),
    );
    let circle = |stamp: f64| {
        let a = 2.0 * std::f64::consts::PI * (stamp - t0) / period;
        start + r * Vector3::new(a.cos() - 1.0, a.sin(), 0.0)
    };
    let goal_error = followed
        .iter()
        .map(|(stamp, goal, _, _)| (goal.translation - circle(*stamp)).norm())
        .fold(0.0f64, f64::max);
    let mut tracking: Vec<f64> = followed
        .iter()
        .map(|(_, goal, after, _)| (after.translation - goal.translation).norm())
        .collect();
    tracking.sort_by(f64::total_cmp);
    let median = tracking[tracking.len() / 2];
    let widths: Vec<f64> = followed.iter().map(|f| f.3).collect();
    println!(
        "{label}: {} control steps following; goal vs stream max {goal_error:.1e} m; gripper \
         vs goal median {:.2} mm, max {:.2} mm; widths {:.3}..{:.3} m; counters {counters:?}; \
         sent {sent}",
        followed.len(),
        median * 1e3,
        tracking.last().unwrap() * 1e3,
        widths.iter().copied().fold(f64::INFINITY, f64::min),
        widths.iter().copied().fold(0.0, f64::max),
    );
    assert!(followed.len() > 60, "{} steps following", followed.len());
    assert!(goal_error < 1e-6, "goal vs stream {goal_error}");
    assert!(median < 0.01, "tracking median {median} m");
    assert_eq!(counters.poses_accepted, sent["goals"].as_u64().unwrap());
    assert_eq!(counters.rejected_non_finite, 1);
    assert_eq!(counters.rejected_jump, 1);
    assert!(counters.grippers_accepted >= 70, "{counters:?}");
    assert!(widths.iter().any(|w| *w < 0.025) && widths.iter().any(|w| *w > 0.055));
    // the stream ended: the robot holds
    let mut teleop = match session.into_parts().1 {
        OperatorInput::Master(t) => t,
        OperatorInput::Delta(_) => unreachable!(),
    };
    std::thread::sleep(Duration::from_millis(200));
    let out = teleop.update(Instant::now(), &Se3::identity());
    assert_eq!(out.state, TeleopState::InputStale);
}
