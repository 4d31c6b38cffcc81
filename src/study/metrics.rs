//! Per-trial metrics from a trial's recorded time series (never a stopwatch): completion time
//! from the first input motion to success, success or give-up, clutch count, path lengths of the
//! gripper and of the master, idle time, smoothness (log dimensionless jerk) and collisions.
//!
//! Definitions (`docs/study.md` repeats them):
//! - Control step k covers [k T, (k+1) T) (T = 1/20 s); the gripper position sample k is taken
//!   at k T, the success and contact flags of step k at (k+1) T.
//! - The input moves during a step when a master's tip travels more than
//!   `MASTER_MOTION_THRESHOLD_M` (net) in it, its gripper angle changes by more than
//!   `MASTER_GRIPPER_THRESHOLD_RAD`, or the clutch is pressed; a delta device moves when an arm
//!   entry is not zero or its gripper command changes.
//! - First motion: the start of the first step in which the input moves.
//! - Success: the first step of the first run of `success_hold_steps` successful steps (the
//!   moment the task was done, not the end of the confirmation hold); completion time is its
//!   time minus the first motion. A trial without it is a give-up.
//! - The window from the first motion to success (or to the end) is what path lengths, idle
//!   time and smoothness are measured over. Idle time: steps in the window with no input motion.
//! - Smoothness: the log dimensionless jerk of Balasubramanian, Melendez-Calderon, Roby-Brami
//!   and Burdet (2015), "On the analysis of movement smoothness", J. NeuroEng. Rehabil. 12:112:
//!   `LDLJ = -ln( (t2 - t1)^3 / v_peak^2 * integral |d^2 v/dt^2|^2 dt )`, on the 3-D velocity.
//!   A minimum-jerk reach has -ln(720 / 1.875^2) = -ln(204.8) = -5.322; rougher is more
//!   negative. Derivatives are finite differences of the samples, padded at rest at both ends.
//! - Collisions: rising edges of "a robot link touches a body that is not a target object"
//!   (the table, fixtures, other objects) over the trial up to success; contact time likewise.

use serde::{Deserialize, Serialize};

/// Net tip travel within one control step above which the master counts as moving, m
/// (1 mm in 50 ms, 2 cm/s; physiological tremor is a few tenths of a millimetre).
pub const MASTER_MOTION_THRESHOLD_M: f64 = 0.001;
/// Gripper-angle change within one control step above which the master counts as moving, rad.
pub const MASTER_GRIPPER_THRESHOLD_RAD: f64 = 0.02;

/// What the input device did, as recorded.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum InputRecord {
    /// An absolute master: its samples at the input rate (times from the trial start).
    Master {
        t_s: Vec<f64>,
        tip_position_m: Vec<[f64; 3]>,
        gripper_angle_rad: Vec<f64>,
        /// Times the clutch went down.
        clutch_press_t_s: Vec<f64>,
    },
    /// A delta device: the normalised action of every control step.
    Delta { actions: Vec<[f64; 7]> },
    #[default]
    None,
}

/// One trial's recorded time series.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrialSeries {
    pub control_period_s: f64,
    /// Measured gripper (TCP) position at k T, k = 0..=steps.
    pub gripper_position_m: Vec<[f64; 3]>,
    /// Task success after each step (steps entries).
    pub success: Vec<bool>,
    /// A robot link touched a non-target body after each step (steps entries).
    pub non_target_contact: Vec<bool>,
    pub success_hold_steps: usize,
    pub input: InputRecord,
}

/// The metrics of one trial. Times in s, lengths in m; `None` where a metric does not apply
/// (no success: no completion time; a delta device: no master path).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrialMetrics {
    pub success: bool,
    /// Time of the first input motion from the trial start.
    pub first_motion_s: Option<f64>,
    pub completion_time_s: Option<f64>,
    /// First motion to success, or to the end of a give-up.
    pub active_time_s: f64,
    pub clutch_count: usize,
    pub gripper_path_m: f64,
    pub master_path_m: Option<f64>,
    pub idle_time_s: f64,
    pub gripper_ldlj: Option<f64>,
    pub master_ldlj: Option<f64>,
    pub collisions: usize,
    pub contact_time_s: f64,
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Length of a polyline.
pub fn path_length(points: &[[f64; 3]]) -> f64 {
    points.windows(2).map(|w| dist(&w[0], &w[1])).sum()
}

/// Dimensionless jerk (Balasubramanian et al. 2015) of positions sampled every `dt_s`:
/// `(t2 - t1)^3 / v_peak^2 * integral |d^2 v / dt^2|^2 dt`, the motion taken to be at rest
/// before the first and after the last sample. `None` for fewer than 4 samples or no motion.
pub fn dimensionless_jerk(positions: &[[f64; 3]], dt_s: f64) -> Option<f64> {
    if positions.len() < 4 || dt_s.is_nan() || dt_s <= 0.0 {
        return None;
    }
    let first = positions[0];
    let last = positions[positions.len() - 1];
    let padded: Vec<[f64; 3]> = std::iter::repeat_n(first, 3)
        .chain(positions.iter().copied())
        .chain(std::iter::repeat_n(last, 3))
        .collect();
    let diff = |x: &[[f64; 3]]| -> Vec<[f64; 3]> {
        x.windows(2)
            .map(|w| {
                [
                    (w[1][0] - w[0][0]) / dt_s,
                    (w[1][1] - w[0][1]) / dt_s,
                    (w[1][2] - w[0][2]) / dt_s,
                ]
            })
            .collect()
    };
    let velocity = diff(&padded);
    let jerk = diff(&diff(&velocity));
    let norm = |v: &[f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let v_peak = velocity.iter().map(norm).fold(0.0, f64::max);
    if v_peak.is_nan() || v_peak <= 1e-12 || !v_peak.is_finite() {
        return None;
    }
    let integral: f64 = jerk.iter().map(|j| norm(j).powi(2) * dt_s).sum();
    let duration = (positions.len() - 1) as f64 * dt_s;
    let value = duration.powi(3) / (v_peak * v_peak) * integral;
    value.is_finite().then_some(value)
}

/// `-ln(dimensionless_jerk)`: higher is smoother; a minimum-jerk reach gives -5.322.
pub fn log_dimensionless_jerk(positions: &[[f64; 3]], dt_s: f64) -> Option<f64> {
    dimensionless_jerk(positions, dt_s)
        .filter(|v| *v > 0.0)
        .map(|v| -v.ln())
}

/// Index of the last sample at or before `t` (0 if none).
fn sample_at(t_s: &[f64], t: f64) -> usize {
    t_s.partition_point(|&x| x <= t + 1e-12).saturating_sub(1)
}

impl TrialSeries {
    pub fn steps(&self) -> usize {
        self.success.len()
    }

    /// Whether the input moved during each control step (see the module's definitions).
    pub fn input_moving(&self) -> Vec<bool> {
        let n = self.steps();
        let period = self.control_period_s;
        match &self.input {
            InputRecord::None => vec![false; n],
            InputRecord::Delta { actions } => {
                let mut previous_gripper = -1.0;
                (0..n)
                    .map(|k| {
                        let Some(a) = actions.get(k) else {
                            return false;
                        };
                        let moved = a[..6].iter().any(|x| x.abs() > 1e-9)
                            || (a[6] - previous_gripper).abs() > 1e-9;
                        previous_gripper = a[6];
                        moved
                    })
                    .collect()
            }
            InputRecord::Master {
                t_s,
                tip_position_m,
                gripper_angle_rad,
                clutch_press_t_s,
            } => (0..n)
                .map(|k| {
                    if t_s.is_empty() {
                        return false;
                    }
                    let (t0, t1) = (k as f64 * period, (k + 1) as f64 * period);
                    let (i0, i1) = (sample_at(t_s, t0), sample_at(t_s, t1));
                    let moved = dist(&tip_position_m[i0], &tip_position_m[i1])
                        > MASTER_MOTION_THRESHOLD_M
                        || (gripper_angle_rad[i1] - gripper_angle_rad[i0]).abs()
                            > MASTER_GRIPPER_THRESHOLD_RAD;
                    let clutched = clutch_press_t_s.iter().any(|&t| t >= t0 && t < t1);
                    moved || clutched
                })
                .collect(),
        }
    }

    /// First step of the first run of `success_hold_steps` successes.
    pub fn success_step(&self) -> Option<usize> {
        let hold = self.success_hold_steps.max(1);
        let mut run = 0;
        for (k, &s) in self.success.iter().enumerate() {
            run = if s { run + 1 } else { 0 };
            if run >= hold {
                return Some(k + 1 - hold);
            }
        }
        None
    }

    /// Every metric of the trial.
    pub fn metrics(&self) -> TrialMetrics {
        let period = self.control_period_s;
        let steps = self.steps();
        let moving = self.input_moving();
        let first = moving.iter().position(|&m| m);
        let success_step = self.success_step();
        // the window: gripper samples first..=end (end: the sample after the success step)
        let end = success_step.map_or(steps, |s| s + 1).min(steps);
        let start = first.unwrap_or(end).min(end);
        let success = success_step.is_some();
        let completion = match (first, success_step) {
            (Some(f), Some(s)) => Some(((s + 1) as f64 - f as f64).max(0.0) * period),
            _ => None,
        };
        let window = self
            .gripper_position_m
            .get(start..=end.min(self.gripper_position_m.len().saturating_sub(1)))
            .unwrap_or(&[]);
        let idle_steps = moving[start..end].iter().filter(|m| !**m).count();
        let mut collisions = 0;
        let mut previous = false;
        let mut contact_steps = 0;
        for &c in &self.non_target_contact[..end.min(self.non_target_contact.len())] {
            if c && !previous {
                collisions += 1;
            }
            if c {
                contact_steps += 1;
            }
            previous = c;
        }
        let (t_start, t_end) = (start as f64 * period, end as f64 * period);
        let (clutch_count, master_path, master_ldlj) = match &self.input {
            InputRecord::Master {
                t_s,
                tip_position_m,
                clutch_press_t_s,
                ..
            } => {
                let i0 = t_s.partition_point(|&t| t < t_start - 1e-12);
                let i1 = t_s.partition_point(|&t| t <= t_end + 1e-12);
                let samples = tip_position_m.get(i0..i1).unwrap_or(&[]);
                let dt = if i1 > i0 + 1 {
                    (t_s[i1 - 1] - t_s[i0]) / (i1 - i0 - 1) as f64
                } else {
                    0.0
                };
                (
                    clutch_press_t_s.iter().filter(|&&t| t < t_end).count(),
                    Some(path_length(samples)),
                    log_dimensionless_jerk(samples, dt),
                )
            }
            _ => (0, None, None),
        };
        TrialMetrics {
            success,
            first_motion_s: first.map(|f| f as f64 * period),
            completion_time_s: completion,
            active_time_s: (end - start) as f64 * period,
            clutch_count,
            gripper_path_m: path_length(window),
            master_path_m: master_path,
            idle_time_s: idle_steps as f64 * period,
            gripper_ldlj: log_dimensionless_jerk(window, period),
            master_ldlj,
            collisions,
            contact_time_s: contact_steps as f64 * period,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// x(t) = A (10 s^3 - 15 s^4 + 6 s^5), s = t / T, along `direction`.
    fn minimum_jerk(amplitude_m: f64, duration_s: f64, dt_s: f64) -> Vec<[f64; 3]> {
        let n = (duration_s / dt_s).round() as usize;
        (0..=n)
            .map(|k| {
                let s = k as f64 / n as f64;
                let x = amplitude_m * (10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5));
                [0.6 * x, 0.8 * x, 0.0]
            })
            .collect()
    }

    #[test]
    fn minimum_jerk_reach_has_the_known_dimensionless_jerk() {
        // integral of jerk^2 = 720 A^2 / T^5, v_peak = 1.875 A / T: DLJ = 720 / 1.875^2 = 204.8
        let known = 720.0 / (1.875f64 * 1.875);
        assert!((known - 204.8).abs() < 1e-9);
        // the padded finite differences lose about 2.8 dt / T of the integral at the two ends
        for (amplitude, duration, dt) in [(0.2, 2.0, 0.002), (0.05, 10.0, 0.05), (2.0, 1.0, 0.001)]
        {
            let p = minimum_jerk(amplitude, duration, dt);
            let dlj = dimensionless_jerk(&p, dt).unwrap();
            let expected = known * (1.0 - 2.78 * dt / duration);
            assert!(
                (dlj - expected).abs() / known < 0.01,
                "A {amplitude} T {duration} dt {dt}: {dlj} vs {known}"
            );
        }
        let ldlj = log_dimensionless_jerk(&minimum_jerk(0.1, 4.0, 0.001), 0.001).unwrap();
        assert!((ldlj - (-204.8f64.ln())).abs() < 0.01, "{ldlj}");
        // dimensionless: the same for any amplitude, exactly
        let a = dimensionless_jerk(&minimum_jerk(0.01, 2.0, 0.01), 0.01).unwrap();
        let b = dimensionless_jerk(&minimum_jerk(1.0, 2.0, 0.01), 0.01).unwrap();
        assert!((a - b).abs() < 1e-9 * a);
        // two reaches with a stop between are rougher than one of the same length
        let mut two = minimum_jerk(0.1, 1.0, 0.01);
        let shift = two.last().copied().unwrap();
        two.extend(
            minimum_jerk(0.1, 1.0, 0.01)
                .iter()
                .skip(1)
                .map(|p| [p[0] + shift[0], p[1] + shift[1], p[2]]),
        );
        let one = log_dimensionless_jerk(&minimum_jerk(0.2, 2.0, 0.01), 0.01).unwrap();
        let two = log_dimensionless_jerk(&two, 0.01).unwrap();
        assert!(two < one - 1.0, "two reaches {two}, one {one}");
        assert_eq!(dimensionless_jerk(&[[0.0; 3]; 10], 0.01), None);
        assert_eq!(dimensionless_jerk(&[[0.0; 3]; 3], 0.01), None);
    }

    #[test]
    fn path_length_of_a_square() {
        let square = [
            [0.0, 0.0, 0.0],
            [0.1, 0.0, 0.0],
            [0.1, 0.1, 0.0],
            [0.0, 0.1, 0.0],
            [0.0, 0.0, 0.0],
        ];
        assert!((path_length(&square) - 0.4).abs() < 1e-12);
    }

    /// A delta-device trial: 4 still steps, 10 moving +x at 1 cm per step, 3 still, success
    /// from step 12 on (held 5), a table touch at steps 6-7 and again at 10.
    fn delta_trial() -> TrialSeries {
        let steps = 20;
        let mut actions = vec![[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]; steps];
        let mut positions = vec![[0.0; 3]];
        let mut x = 0.0;
        for (k, action) in actions.iter_mut().enumerate() {
            if (4..14).contains(&k) && k != 9 {
                action[0] = 0.2;
                x += 0.01;
            }
            positions.push([x, 0.0, 0.0]);
        }
        let success = (0..steps).map(|k| k >= 12).collect();
        let non_target_contact = (0..steps).map(|k| k == 6 || k == 7 || k == 10).collect();
        TrialSeries {
            control_period_s: 0.05,
            gripper_position_m: positions,
            success,
            non_target_contact,
            success_hold_steps: 5,
            input: InputRecord::Delta { actions },
        }
    }

    #[test]
    fn delta_trial_metrics_by_hand() {
        let m = delta_trial().metrics();
        assert!(m.success);
        // first motion at step 4 (0.20 s); success at step 12, whose state is at 0.65 s
        assert_eq!(m.first_motion_s, Some(0.2));
        assert!((m.completion_time_s.unwrap() - 0.45).abs() < 1e-12);
        assert!((m.active_time_s - 0.45).abs() < 1e-12);
        // window steps 4..13: moving at 4-8 and 10-12 (8 steps, 8 cm), still at 9
        assert!(
            (m.gripper_path_m - 0.08).abs() < 1e-12,
            "{}",
            m.gripper_path_m
        );
        assert!((m.idle_time_s - 0.05).abs() < 1e-12);
        assert_eq!(m.collisions, 2);
        assert!((m.contact_time_s - 0.15).abs() < 1e-12);
        assert_eq!(m.clutch_count, 0);
        assert_eq!(m.master_path_m, None);
        assert!(m.gripper_ldlj.unwrap() < -5.322);
        // never held long enough: a give-up over the whole trial
        let mut give_up = delta_trial();
        give_up.success_hold_steps = 9;
        let g = give_up.metrics();
        assert!(!g.success);
        assert_eq!(g.completion_time_s, None);
        assert!((g.active_time_s - 0.8).abs() < 1e-12);
        assert!((g.gripper_path_m - 0.09).abs() < 1e-12);
        // a gripper toggle alone is input motion
        let mut toggle = delta_trial();
        if let InputRecord::Delta { actions } = &mut toggle.input {
            actions[1][6] = 1.0;
        }
        assert_eq!(toggle.metrics().first_motion_s, Some(0.05));
    }

    #[test]
    fn master_trial_metrics_by_hand() {
        // 200 Hz for 2 s: still for 0.5 s (tremor below the threshold), a 0.1 m reach over 1 s,
        // a clutch press at 1.2 s, success from step 30 (1.50-1.55 s) on
        let dt = 0.005;
        let mut t_s = Vec::new();
        let mut tip = Vec::new();
        let reach = minimum_jerk(0.1, 1.0, dt);
        for k in 0..=400 {
            let t = k as f64 * dt;
            let base = if t < 0.5 {
                [0.0; 3]
            } else {
                reach[((t - 0.5) / dt).round().min(200.0) as usize]
            };
            let tremor = 0.0001 * (2.0 * std::f64::consts::PI * 9.0 * t).sin();
            t_s.push(t);
            tip.push([base[0] + tremor, base[1], base[2]]);
        }
        let steps = 40;
        let series = TrialSeries {
            control_period_s: 0.05,
            gripper_position_m: (0..=steps).map(|k| [k as f64 * 0.001, 0.0, 0.0]).collect(),
            success: (0..steps).map(|k| k >= 30).collect(),
            non_target_contact: vec![false; steps],
            success_hold_steps: 10,
            input: InputRecord::Master {
                gripper_angle_rad: vec![0.8; t_s.len()],
                t_s,
                tip_position_m: tip,
                clutch_press_t_s: vec![1.2],
            },
        };
        let m = series.metrics();
        // a minimum-jerk reach covers 0.12 mm in its first 50 ms and 0.74 mm in the second
        // (below 1 mm even with the tremor), 1.8 mm in the third: first motion at 0.60 s
        assert!((m.first_motion_s.unwrap() - 0.6).abs() < 1e-12);
        assert!((m.completion_time_s.unwrap() - (1.55 - 0.6)).abs() < 1e-12);
        assert_eq!(m.clutch_count, 1);
        // the hand travelled the reach from 0.86 mm on (plus tremor) inside 0.60 .. 1.55 s
        let path = m.master_path_m.unwrap();
        assert!(path > 0.098 && path < 0.106, "{path}");
        // symmetric at the end: 1.40-1.50 s move less than 1 mm per step, 1.50-1.55 is still
        assert!((m.idle_time_s - 0.15).abs() < 1e-12, "{}", m.idle_time_s);
        assert!((m.gripper_path_m - 0.019).abs() < 1e-12);
        assert!(m.master_ldlj.is_some());
    }
}
