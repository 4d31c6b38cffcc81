//! Shared by the real-peer tests: the scripted master trajectory (as tests/peers/trajectory.py
//! computes it), a 2 ms "physics loop" that drives `Teleop::update` with an ideal robot, and
//! the checks and statistics it collects.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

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

impl Drop for GroupChild {
    fn drop(&mut self) {
        self.stop(Duration::from_secs(3));
    }
}
