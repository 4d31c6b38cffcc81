//! Force feedback: the simulated contact force shaped for the master (scale, low-pass, clamp,
//! rate limit, zero when not following) and the outlet that sends it at the master's rate.
//!
//! Two halves meet in the `InputLink`. The sim thread calls [`ForceFeedback::step`] once per
//! physics step with the world-frame force and hands the result, in the master's base frame
//! (a fixed frame, so filtering there is meaningful), to the link as its haptic target. The
//! device thread, on every accepted master pose, turns the target into the tip's body frame with
//! that very pose and sends it (`body/servo_cf`): the wrench goes out at the master's rate, and
//! a clutch press reaches the master as a zero before the next pose sample is even read.

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use super::config::ForceFeedbackConfig;

/// Where a backend sends a body-frame wrench to its master (UDP datagram, ROS topic).
pub trait WrenchSink: Send + Sync {
    fn send(&self, force_n: Vector3<f64>, torque_nm: Vector3<f64>) -> Result<(), String>;
}

/// The shaping on the sim side: scale, low-pass, clamp and rate limit, in the master base frame.
#[derive(Clone, Debug)]
pub struct ForceFeedback {
    config: ForceFeedbackConfig,
    filtered_base_n: Vector3<f64>,
    output_base_n: Vector3<f64>,
    last_step: Option<Instant>,
    /// Steps whose input force was NaN or infinite (treated as no force).
    pub non_finite_inputs: u64,
    /// The last output was cut to `max_force_n`.
    pub clamped: bool,
}

impl ForceFeedback {
    pub fn new(config: ForceFeedbackConfig) -> Self {
        Self {
            config,
            filtered_base_n: Vector3::zeros(),
            output_base_n: Vector3::zeros(),
            last_step: None,
            non_finite_inputs: 0,
            clamped: false,
        }
    }

    pub fn config(&self) -> &ForceFeedbackConfig {
        &self.config
    }

    /// One physics step. `base_from_world` turns world vectors into the master base frame
    /// (the mapping's rotation); `world_force_n` is the force on the robot's gripper. Returns the
    /// master-base force to render, or None when not following (the filter then starts from
    /// zero again, so the next engagement ramps up at `max_rate_n_per_s`).
    pub fn step(
        &mut self,
        now: Instant,
        base_from_world: &Matrix3<f64>,
        world_force_n: &Vector3<f64>,
        following: bool,
    ) -> Option<Vector3<f64>> {
        if !following {
            self.filtered_base_n = Vector3::zeros();
            self.output_base_n = Vector3::zeros();
            self.clamped = false;
            self.last_step = None;
            return None;
        }
        // the first step of an engagement renders zero; the ramp starts from there
        let dt = self
            .last_step
            .map_or(0.0, |t| now.saturating_duration_since(t).as_secs_f64())
            .min(0.1);
        self.last_step = Some(now);
        let input = if world_force_n.iter().all(|v| v.is_finite()) {
            base_from_world * world_force_n * self.config.scale
        } else {
            self.non_finite_inputs += 1;
            Vector3::zeros()
        };
        let tau = 1.0 / (2.0 * std::f64::consts::PI * self.config.cutoff_hz);
        let alpha = dt / (tau + dt);
        self.filtered_base_n += alpha * (input - self.filtered_base_n);
        let mut target = self.filtered_base_n;
        let norm = target.norm();
        self.clamped = norm > self.config.max_force_n;
        if self.clamped {
            target *= self.config.max_force_n / norm;
        }
        let step = target - self.output_base_n;
        let max_step = self.config.max_rate_n_per_s * dt;
        self.output_base_n += if step.norm() > max_step {
            step * (max_step / step.norm())
        } else {
            step
        };
        Some(self.output_base_n)
    }
}

/// What the master was last sent, for the UI.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct HapticStatus {
    /// A backend that can send wrenches is attached.
    pub outlet: bool,
    /// The sim is rendering a force (following); false: zero is held.
    pub active: bool,
    /// The force last sent, in the master tip's body frame, N.
    pub last_sent_tip_n: [f64; 3],
    pub sent: u64,
    pub send_failures: u64,
}

/// The link's half: the target from the sim and the backend's sink.
#[derive(Default)]
pub(crate) struct HapticOutlet {
    sink: Option<Arc<dyn WrenchSink>>,
    /// Master-base force to render; None: zero.
    target_base_n: Option<Vector3<f64>>,
    last_sent_tip_n: Vector3<f64>,
    sent: u64,
    send_failures: u64,
}

impl HapticOutlet {
    pub(crate) fn set_sink(&mut self, sink: Option<Arc<dyn WrenchSink>>) {
        self.sink = sink;
    }

    /// A new target from the sim. Going to None with a force still applied sends the zero now
    /// (no further pose sample may come: a stale or vanished master).
    pub(crate) fn set_target(&mut self, target_base_n: Option<Vector3<f64>>) {
        let target = target_base_n.filter(|f| f.iter().all(|v| v.is_finite()));
        self.target_base_n = target;
        if target.is_none() && self.last_sent_tip_n != Vector3::zeros() {
            self.send(Vector3::zeros());
        }
    }

    /// An accepted pose sample with rotation `base_r_tip`: sends the target in the tip frame
    /// (zero while the clutch is pressed). Nothing is sent while there is nothing to render and
    /// nothing to undo, so a master is not switched to effort control before feedback starts.
    pub(crate) fn on_pose(&mut self, base_r_tip: &Matrix3<f64>, clutch_pressed: bool) {
        let tip = match self.target_base_n {
            Some(base) if !clutch_pressed => base_r_tip.transpose() * base,
            _ => Vector3::zeros(),
        };
        if self.target_base_n.is_some() || self.last_sent_tip_n != Vector3::zeros() {
            self.send(tip);
        }
    }

    /// A clutch press: zero now, without waiting for the next pose sample.
    pub(crate) fn on_clutch_pressed(&mut self) {
        if self.last_sent_tip_n != Vector3::zeros() {
            self.send(Vector3::zeros());
        }
    }

    fn send(&mut self, tip_n: Vector3<f64>) {
        let Some(sink) = &self.sink else {
            return;
        };
        // a NaN never reaches the master: the target is checked when set, this is the last guard
        let tip_n = if tip_n.iter().all(|v| v.is_finite()) {
            tip_n
        } else {
            Vector3::zeros()
        };
        match sink.send(tip_n, Vector3::zeros()) {
            Ok(()) => {
                self.last_sent_tip_n = tip_n;
                self.sent += 1;
            }
            Err(why) => {
                self.send_failures += 1;
                tracing::debug!("force feedback not sent: {why}");
            }
        }
    }

    pub(crate) fn status(&self) -> HapticStatus {
        HapticStatus {
            outlet: self.sink.is_some(),
            active: self.target_base_n.is_some(),
            last_sent_tip_n: self.last_sent_tip_n.into(),
            sent: self.sent,
            send_failures: self.send_failures,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;
    use std::time::Duration;

    fn steps(ff: &mut ForceFeedback, force: Vector3<f64>, n: usize, t0: Instant) -> Vector3<f64> {
        let mut out = Vector3::zeros();
        for k in 0..n {
            let t = t0 + Duration::from_millis(2 * k as u64);
            out = ff.step(t, &Matrix3::identity(), &force, true).unwrap();
        }
        out
    }

    #[test]
    fn a_steady_force_is_scaled_and_a_large_one_clamped() {
        let mut ff = ForceFeedback::new(ForceFeedbackConfig::default());
        // 5 N on the gripper: 1 N at the master after the filter settles (1 s)
        let out = steps(&mut ff, Vector3::new(0.0, 0.0, 5.0), 500, Instant::now());
        assert!((out.z - 1.0).abs() < 1e-3, "{out:?}");
        assert!(!ff.clamped);
        // 100 N: clamped to 3 N
        let out = steps(&mut ff, Vector3::new(100.0, 0.0, 0.0), 500, Instant::now());
        assert!((out.norm() - 3.0).abs() < 1e-9 && ff.clamped, "{out:?}");
    }

    #[test]
    fn the_output_ramps_at_the_rate_limit_and_a_nan_counts_as_no_force() {
        let config = ForceFeedbackConfig {
            cutoff_hz: 1e6,
            ..ForceFeedbackConfig::default()
        };
        let mut ff = ForceFeedback::new(config);
        let t0 = Instant::now();
        // a 10 N step (2 N at the master): 100 N/s lets it rise 0.2 N per 2 ms step
        let out = steps(&mut ff, Vector3::new(0.0, 10.0, 0.0), 3, t0);
        assert!((out.y - 0.4).abs() < 1e-6, "{out:?}");
        let nan = Vector3::new(f64::NAN, 0.0, 0.0);
        let out = ff
            .step(
                t0 + Duration::from_millis(6),
                &Matrix3::identity(),
                &nan,
                true,
            )
            .unwrap();
        assert!(out.iter().all(|v| v.is_finite()) && ff.non_finite_inputs == 1);
        // not following: nothing, and the next engagement starts from zero
        assert!(ff.step(t0, &Matrix3::identity(), &nan, false).is_none());
        let out = steps(
            &mut ff,
            Vector3::new(0.0, 10.0, 0.0),
            2,
            t0 + Duration::from_secs(1),
        );
        assert!((out.y - 0.2).abs() < 1e-6, "{out:?}");
    }

    struct Sink(Mutex<Vec<Vector3<f64>>>);
    impl WrenchSink for Sink {
        fn send(&self, force_n: Vector3<f64>, _torque_nm: Vector3<f64>) -> Result<(), String> {
            self.0.lock().unwrap().push(force_n);
            Ok(())
        }
    }

    #[test]
    fn the_outlet_turns_the_target_into_the_tip_frame_and_zeroes_it_on_clutch_and_release() {
        let sink = Arc::new(Sink(Mutex::new(Vec::new())));
        let mut outlet = HapticOutlet::default();
        outlet.set_sink(Some(sink.clone()));
        // nothing to render yet: nothing sent
        outlet.on_pose(&Matrix3::identity(), false);
        assert!(sink.0.lock().unwrap().is_empty());
        // up in the base frame, the tip turned 90 deg about x: along the tip's y axis
        outlet.set_target(Some(Vector3::new(0.0, 0.0, 1.0)));
        let base_r_tip = crate::spatial::rpy_to_matrix(std::f64::consts::FRAC_PI_2, 0.0, 0.0);
        outlet.on_pose(&base_r_tip, false);
        let sent = *sink.0.lock().unwrap().last().unwrap();
        assert!(
            (sent - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12,
            "{sent:?}"
        );
        // a clutch press: zero at once
        outlet.on_clutch_pressed();
        assert_eq!(*sink.0.lock().unwrap().last().unwrap(), Vector3::zeros());
        // while the clutch is held, poses send zero; a NaN target is refused as no target
        outlet.on_pose(&base_r_tip, true);
        assert_eq!(*sink.0.lock().unwrap().last().unwrap(), Vector3::zeros());
        outlet.on_pose(&base_r_tip, false);
        outlet.set_target(Some(Vector3::new(f64::NAN, 0.0, 0.0)));
        assert_eq!(*sink.0.lock().unwrap().last().unwrap(), Vector3::zeros());
        assert!(!outlet.status().active);
        let count = sink.0.lock().unwrap().len();
        // zero already sent and no target: quiet again
        outlet.on_pose(&base_r_tip, false);
        assert_eq!(sink.0.lock().unwrap().len(), count);
    }
}
