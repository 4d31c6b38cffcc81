//! Raw master input and the link between a device thread and the mapping: every sample is
//! validated (finite, orthonormal, stamped, no jump) and the newest accepted one lands in a
//! one-sample slot with counters, so the consumer always reads the latest state and nothing queues.

use std::collections::VecDeque;
use std::io::Write;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::config::InputLimits;
use super::haptics::{HapticOutlet, HapticStatus, WrenchSink};
use crate::spatial::{Se3, matrix_to_quaternion_wxyz, quaternion_wxyz_to_matrix};

/// Foot pedals (and the head sensor) the mapping listens to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pedal {
    Clutch,
    /// The coag pedal or the console's operator-present (head sensor) signal.
    OperatorPresent,
}

/// serde_json writes NaN and infinities as `null`; a recording must replay bad samples as bad,
/// so `null` reads back as NaN (rejected as non-finite, like the original).
mod null_as_nan {
    use serde::{Deserialize, Deserializer};

    pub fn scalar<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }

    pub fn vector3<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 3], D::Error> {
        Ok(<[Option<f64>; 3]>::deserialize(d)?.map(|x| x.unwrap_or(f64::NAN)))
    }

    pub fn matrix3<'de, D: Deserializer<'de>>(d: D) -> Result<[[f64; 3]; 3], D::Error> {
        Ok(<[[Option<f64>; 3]; 3]>::deserialize(d)?.map(|row| row.map(|x| x.unwrap_or(f64::NAN))))
    }
}

/// One raw input event, as a device delivers it (before validation). This is also the record
/// format of `teleop::replay`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum RawInput {
    /// `B_X_M`: the master tip in the MTM base frame (rotation rows, translation in metres) and
    /// the device's stamp (s; 0 means "invalid" in the dVRK's convention).
    Pose {
        #[serde(deserialize_with = "null_as_nan::matrix3")]
        rotation_rows: [[f64; 3]; 3],
        #[serde(deserialize_with = "null_as_nan::vector3")]
        translation_m: [f64; 3],
        #[serde(deserialize_with = "null_as_nan::scalar")]
        stamp_secs: f64,
    },
    /// The master's gripper angle (rad, about 0 closed .. 1.047 open).
    Gripper {
        #[serde(deserialize_with = "null_as_nan::scalar")]
        angle_rad: f64,
        #[serde(deserialize_with = "null_as_nan::scalar")]
        stamp_secs: f64,
    },
    Pedal {
        pedal: Pedal,
        pressed: bool,
    },
    /// A comparison device's delta action for one control step (see `teleop::delta`); a master
    /// link does not take these (they count as malformed there).
    Delta {
        arm: [f64; 6],
        gripper: f64,
        reset: bool,
    },
}

impl RawInput {
    /// A pose event from a transform.
    pub fn pose(base_from_tip: &Se3, stamp_secs: f64) -> Self {
        let r = &base_from_tip.rotation;
        Self::Pose {
            rotation_rows: [
                [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
                [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
                [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
            ],
            translation_m: base_from_tip.translation.into(),
            stamp_secs,
        }
    }

    /// A pose event from a ROS quaternion (x, y, z, w). A quaternion that is not unit length
    /// gives a non-orthonormal matrix (scaled by |q|^2), so validation rejects it.
    pub fn pose_from_quaternion_xyzw(
        translation_m: [f64; 3],
        quaternion_xyzw: [f64; 4],
        stamp_secs: f64,
    ) -> Self {
        let [x, y, z, w] = quaternion_xyzw;
        let norm_sq = x * x + y * y + z * z + w * w;
        let rotation = if norm_sq.is_finite() && norm_sq > 0.0 {
            quaternion_wxyz_to_matrix([w, x, y, z]) * norm_sq
        } else if norm_sq.is_finite() {
            Matrix3::zeros()
        } else {
            Matrix3::from_element(f64::NAN)
        };
        Self::pose(
            &Se3::new(rotation, Vector3::from(translation_m)),
            stamp_secs,
        )
    }
}

/// Why a sample was not applied.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Rejection {
    /// Not parseable (bad JSON, missing fields, wrong types, wrong ROS message).
    Malformed,
    /// NaN or infinite values.
    NonFinite,
    /// The rotation is not orthonormal with determinant +1 (or the quaternion not unit).
    NotOrthonormal,
    /// Stamp 0 or `Valid: false`: the dVRK's "no data".
    Invalid,
    /// Farther than `limits.max_jump_m` from the previous accepted pose.
    Jump,
}

impl Rejection {
    pub const ALL: [Rejection; 5] = [
        Rejection::Malformed,
        Rejection::NonFinite,
        Rejection::NotOrthonormal,
        Rejection::Invalid,
        Rejection::Jump,
    ];

    pub fn label(self) -> &'static str {
        match self {
            Rejection::Malformed => "malformed",
            Rejection::NonFinite => "non-finite",
            Rejection::NotOrthonormal => "not orthonormal",
            Rejection::Invalid => "invalid (zero stamp)",
            Rejection::Jump => "jump",
        }
    }
}

/// An accepted master pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseSample {
    /// `B_X_M`, re-orthonormalised.
    pub base_from_tip: Se3,
    pub stamp_secs: f64,
    /// Monotonic time the device thread received it.
    pub received_at: Instant,
    /// Counts accepted poses from 1.
    pub sequence: u64,
}

/// An accepted gripper angle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GripperSample {
    pub angle_rad: f64,
    pub received_at: Instant,
}

/// Counts since the link was made.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct InputCounters {
    pub poses_accepted: u64,
    pub grippers_accepted: u64,
    pub pedal_events: u64,
    pub rejected_malformed: u64,
    pub rejected_non_finite: u64,
    pub rejected_not_orthonormal: u64,
    pub rejected_invalid: u64,
    pub rejected_jump: u64,
    /// Jumps confirmed by later samples: accepted as a relocation, the mapping re-anchors.
    pub relocations: u64,
    /// Samples a transport queue of ours dropped (e.g. a ROS subscriber queue that overflowed).
    pub lost_in_queue: u64,
    /// Times the backend (re)connected.
    pub connects: u64,
}

impl InputCounters {
    pub fn rejected_total(&self) -> u64 {
        self.rejected_malformed
            + self.rejected_non_finite
            + self.rejected_not_orthonormal
            + self.rejected_invalid
            + self.rejected_jump
    }

    pub fn rejected(&self, why: Rejection) -> u64 {
        match why {
            Rejection::Malformed => self.rejected_malformed,
            Rejection::NonFinite => self.rejected_non_finite,
            Rejection::NotOrthonormal => self.rejected_not_orthonormal,
            Rejection::Invalid => self.rejected_invalid,
            Rejection::Jump => self.rejected_jump,
        }
    }
}

/// The newest accepted master state, copied out for the mapping (no heap).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MasterSnapshot {
    pub pose: Option<PoseSample>,
    /// Bumped when the pose stream jumped and the jump was confirmed (relocation): the mapping
    /// must re-anchor instead of following across it.
    pub pose_epoch: u64,
    pub gripper: Option<GripperSample>,
    pub clutch_pressed: bool,
    pub operator_present: bool,
    /// Receive time of the oldest pose accepted since the previous `take_for_step` (only
    /// filled by `take_for_step`): every pose's receive-to-target latency is at most its age.
    pub oldest_unapplied_received_at: Option<Instant>,
    pub counters: InputCounters,
}

/// A backend's health, for the UI.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LinkStatus {
    pub connected: bool,
    /// Accepted poses per second over the last full second.
    pub message_rate_hz: f64,
    /// Age of the newest accepted pose (s); None before the first.
    pub last_message_age_secs: Option<f64>,
    /// Sender stamp -> receive, for wall-clock stamps (ROS headers): mean over the last second (s).
    pub transport_latency_secs: Option<f64>,
    /// A short note from the backend ("waiting for the ROS master at ...", "bound 127.0.0.1:...").
    pub detail: String,
    pub counters: InputCounters,
    /// Connections and messages the transport refused before validation, by reason (the web
    /// input's "token", "origin", "host", "busy", "oversized", "rate", "binary"); empty for the others.
    pub refused: std::collections::BTreeMap<&'static str, u64>,
}

struct JumpCandidate {
    translation: Vector3<f64>,
    agreeing: u32,
}

struct LinkState {
    snapshot: MasterSnapshot,
    last_accepted_translation: Option<Vector3<f64>>,
    jump_candidate: Option<JumpCandidate>,
    rate_window_start: Option<Instant>,
    rate_window_count: u64,
    rate_hz: f64,
    latency_window_sum: f64,
    latency_window_count: u64,
    latency_secs: Option<f64>,
    detail: String,
    recorder: Option<Recorder>,
    oldest_unapplied: Option<Instant>,
    receipt_log: Option<Vec<(u64, Instant)>>,
    trace: Option<InputTrace>,
    refused: std::collections::BTreeMap<&'static str, u64>,
}

/// One accepted master input (pose, gripper or pedal) and when the device thread got it.
#[derive(Clone, Debug, PartialEq)]
pub struct TracedInput {
    pub received_at: Instant,
    pub input: RawInput,
}

/// The accepted inputs since the consumer last took them (bounded: a consumer that stops
/// taking them loses the oldest, counted, never the link's memory).
struct InputTrace {
    inputs: VecDeque<TracedInput>,
    capacity: usize,
    dropped: u64,
}

/// Writes raw input as JSON lines, `{"t_secs": <since the first>, "input": <RawInput>}`.
pub struct Recorder {
    out: Box<dyn Write + Send>,
    started: Option<Instant>,
    failed: bool,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("failed", &self.failed)
            .finish()
    }
}

impl Recorder {
    pub fn new(out: Box<dyn Write + Send>) -> Self {
        Self {
            out,
            started: None,
            failed: false,
        }
    }

    /// Appends one event received at `received_at` (times are relative to the first).
    pub fn write(&mut self, input: &RawInput, received_at: Instant) {
        if self.failed {
            return;
        }
        let started = *self.started.get_or_insert(received_at);
        let line = RecordLine {
            t_secs: received_at.saturating_duration_since(started).as_secs_f64(),
            input: input.clone(),
        };
        let ok = serde_json::to_writer(&mut self.out, &line).is_ok()
            && self.out.write_all(b"\n").is_ok();
        if !ok {
            self.failed = true;
            tracing::warn!("input recording stopped: write failed");
        }
    }

    pub fn flush(&mut self) {
        if self.out.flush().is_err() {
            self.failed = true;
        }
    }
}

/// One line of a raw input recording (`Recorder` writes them, the `replay` backend plays them): time since the first event (s) and the raw event.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecordLine {
    pub t_secs: f64,
    pub input: RawInput,
}

/// A CRTK `gripper/measured_js` JointState (ROS 1 or ROS 2) as an input: the position of the
/// joint named `gripper`, else the first; None when there is none (the caller counts it as
/// malformed).
pub fn gripper_from_joint_state(
    names: &[String],
    positions: &[f64],
    stamp_secs: f64,
) -> Option<RawInput> {
    let index = names.iter().position(|n| n == "gripper").unwrap_or(0);
    let angle_rad = *positions.get(index)?;
    Some(RawInput::Gripper {
        angle_rad,
        stamp_secs,
    })
}

/// A dVRK foot-pedal Joy (ROS 1 or ROS 2): `buttons[0]` 1 pressed, 0 released; 2 (a quick tap)
/// and an empty message change nothing.
pub fn pedal_from_joy_buttons(pedal: Pedal, buttons: &[i32]) -> Option<RawInput> {
    let pressed = match buttons.first()? {
        1 => true,
        0 => false,
        _ => return None,
    };
    Some(RawInput::Pedal { pedal, pressed })
}

/// The one-sample slot between a device thread (`push`) and the mapping (`snapshot`).
///
/// A `Mutex` guards a few hundred bytes for well under a microsecond per access; there is no
/// queue, so a slow consumer never makes samples pile up, and a sample the consumer did not read
/// before the next one arrived is superseded (the newest always wins), not lost.
pub struct InputLink {
    limits: InputLimits,
    state: Mutex<LinkState>,
    connected: AtomicBool,
    lost_in_queue: AtomicU64,
    /// The mapping has read the link (`take_for_step`) at least once.
    consumer_started: AtomicBool,
    /// Force feedback: held while a wrench is sent, so a zero from the sim thread and a force
    /// from the device thread can never cross.
    haptics: Mutex<HapticOutlet>,
}

impl std::fmt::Debug for InputLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InputLink")
            .field("limits", &self.limits)
            .finish()
    }
}

/// Seconds since the Unix epoch now (for comparing with ROS header stamps).
pub fn wall_clock_secs() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

impl InputLink {
    pub fn new(limits: InputLimits) -> Arc<Self> {
        Arc::new(Self {
            limits,
            state: Mutex::new(LinkState {
                snapshot: MasterSnapshot::default(),
                last_accepted_translation: None,
                jump_candidate: None,
                rate_window_start: None,
                rate_window_count: 0,
                rate_hz: 0.0,
                latency_window_sum: 0.0,
                latency_window_count: 0,
                latency_secs: None,
                detail: String::new(),
                recorder: None,
                oldest_unapplied: None,
                receipt_log: None,
                trace: None,
                refused: std::collections::BTreeMap::new(),
            }),
            connected: AtomicBool::new(false),
            lost_in_queue: AtomicU64::new(0),
            consumer_started: AtomicBool::new(false),
            haptics: Mutex::new(HapticOutlet::default()),
        })
    }

    pub fn limits(&self) -> &InputLimits {
        &self.limits
    }

    fn lock(&self) -> MutexGuard<'_, LinkState> {
        // a panic elsewhere while holding the lock leaves plain data: keep using it
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Starts (or stops, with None) recording every raw input pushed from now on.
    pub fn set_recorder(&self, recorder: Option<Recorder>) {
        let mut state = self.lock();
        if let Some(old) = state.recorder.as_mut() {
            old.flush();
        }
        state.recorder = recorder;
    }

    pub fn flush_recorder(&self) {
        if let Some(r) = self.lock().recorder.as_mut() {
            r.flush();
        }
    }

    pub fn set_connected(&self, connected: bool) {
        let was = self.connected.swap(connected, Ordering::Relaxed);
        if connected && !was {
            self.lock().snapshot.counters.connects += 1;
        }
    }

    pub fn set_detail(&self, detail: impl Into<String>) {
        self.lock().detail = detail.into();
    }

    /// A transport queue of ours dropped `count` samples.
    pub fn note_lost(&self, count: u64) {
        self.lost_in_queue.fetch_add(count, Ordering::Relaxed);
    }

    /// The transport refused a connection or a message before it reached validation (a wrong
    /// pairing token, an oversized message, ...): counted under `reason`.
    pub fn note_refused(&self, reason: &'static str) {
        *self.lock().refused.entry(reason).or_insert(0) += 1;
    }

    /// A datagram or message that could not be parsed at all.
    pub fn reject_malformed(&self) {
        self.lock().snapshot.counters.rejected_malformed += 1;
    }

    /// Validates one raw input and, if good, makes it the newest state. `received_at` is when
    /// the device thread got it.
    pub fn push(&self, input: RawInput, received_at: Instant) -> Result<(), Rejection> {
        let is_pose = matches!(input, RawInput::Pose { .. });
        let clutch_press = matches!(
            input,
            RawInput::Pedal {
                pedal: Pedal::Clutch,
                pressed: true
            }
        );
        let result = self.push_locked(input, received_at);
        if result.is_ok() && (is_pose || clutch_press) {
            let (pose, clutch_pressed) = {
                let state = self.lock();
                (state.snapshot.pose, state.snapshot.clutch_pressed)
            };
            let mut haptics = self.lock_haptics();
            if clutch_press {
                haptics.on_clutch_pressed();
            } else if let Some(pose) = pose {
                haptics.on_pose(&pose.base_from_tip.rotation, clutch_pressed);
            }
        }
        result
    }

    fn lock_haptics(&self) -> MutexGuard<'_, HapticOutlet> {
        self.haptics.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Where force feedback goes (a backend's `body/servo_cf`); None detaches it.
    pub fn set_wrench_sink(&self, sink: Option<Arc<dyn WrenchSink>>) {
        self.lock_haptics().set_sink(sink);
    }

    /// The force to render, in the master's base frame (N), sent in the tip frame with every
    /// accepted pose from now on; None renders zero (and sends it now if a force was applied).
    pub fn set_haptic_target(&self, target_base_n: Option<Vector3<f64>>) {
        self.lock_haptics().set_target(target_base_n);
    }

    pub fn haptic_status(&self) -> HapticStatus {
        self.lock_haptics().status()
    }

    fn push_locked(&self, input: RawInput, received_at: Instant) -> Result<(), Rejection> {
        let mut state = self.lock();
        if let Some(recorder) = state.recorder.as_mut() {
            recorder.write(&input, received_at);
        }
        let traced = state.trace.is_some().then(|| input.clone());
        let result = match input {
            RawInput::Pose {
                rotation_rows,
                translation_m,
                stamp_secs,
            } => self.accept_pose(
                &mut state,
                rotation_rows,
                translation_m,
                stamp_secs,
                received_at,
            ),
            RawInput::Gripper {
                angle_rad,
                stamp_secs,
            } => {
                if !angle_rad.is_finite() || !stamp_secs.is_finite() {
                    Err(Rejection::NonFinite)
                } else if stamp_secs == 0.0 {
                    Err(Rejection::Invalid)
                } else {
                    state.snapshot.gripper = Some(GripperSample {
                        angle_rad,
                        received_at,
                    });
                    state.snapshot.counters.grippers_accepted += 1;
                    Ok(())
                }
            }
            RawInput::Delta { .. } => Err(Rejection::Malformed),
            RawInput::Pedal { pedal, pressed } => {
                match pedal {
                    Pedal::Clutch => state.snapshot.clutch_pressed = pressed,
                    Pedal::OperatorPresent => state.snapshot.operator_present = pressed,
                }
                state.snapshot.counters.pedal_events += 1;
                Ok(())
            }
        };
        if let (Ok(()), Some(input), Some(trace)) = (&result, traced, state.trace.as_mut()) {
            if trace.inputs.len() >= trace.capacity {
                trace.inputs.pop_front();
                trace.dropped += 1;
            }
            trace.inputs.push_back(TracedInput { received_at, input });
        }
        if let Err(why) = result {
            let c = &mut state.snapshot.counters;
            match why {
                Rejection::Malformed => c.rejected_malformed += 1,
                Rejection::NonFinite => c.rejected_non_finite += 1,
                Rejection::NotOrthonormal => c.rejected_not_orthonormal += 1,
                Rejection::Invalid => c.rejected_invalid += 1,
                Rejection::Jump => c.rejected_jump += 1,
            }
        }
        result
    }

    fn accept_pose(
        &self,
        state: &mut LinkState,
        rows: [[f64; 3]; 3],
        translation_m: [f64; 3],
        stamp_secs: f64,
        received_at: Instant,
    ) -> Result<(), Rejection> {
        let rotation = Matrix3::from_fn(|i, j| rows[i][j]);
        let translation = Vector3::from(translation_m);
        if !rotation.iter().all(|x| x.is_finite())
            || !translation.iter().all(|x| x.is_finite())
            || !stamp_secs.is_finite()
        {
            return Err(Rejection::NonFinite);
        }
        if super::config::check_rotation(&rotation, self.limits.orthonormal_tolerance).is_err() {
            return Err(Rejection::NotOrthonormal);
        }
        if stamp_secs == 0.0 {
            return Err(Rejection::Invalid);
        }
        // a pose far from the last accepted one is a jump, unless the stream stays there
        let mut relocated = false;
        if let Some(last) = state.last_accepted_translation {
            let stale = state.snapshot.pose.is_none_or(|p| {
                received_at.saturating_duration_since(p.received_at) > self.limits.input_timeout()
            });
            if !stale && (translation - last).norm() > self.limits.max_jump_m {
                let agreeing = match &state.jump_candidate {
                    Some(c) if (translation - c.translation).norm() <= self.limits.max_jump_m => {
                        c.agreeing + 1
                    }
                    _ => 1,
                };
                if agreeing < self.limits.jump_confirm_samples {
                    state.jump_candidate = Some(JumpCandidate {
                        translation,
                        agreeing,
                    });
                    return Err(Rejection::Jump);
                }
                relocated = true;
            } else if stale && (translation - last).norm() > self.limits.max_jump_m {
                // after a gap the master may be anywhere: take it, and re-anchor
                relocated = true;
            }
        }
        state.jump_candidate = None;
        if relocated {
            state.snapshot.pose_epoch += 1;
            state.snapshot.counters.relocations += 1;
        }
        // project onto the rotations (the check allowed a small error)
        let rotation = quaternion_wxyz_to_matrix(matrix_to_quaternion_wxyz(&rotation));
        let previous_received_at = state.snapshot.pose.map(|p| p.received_at);
        let sequence = state.snapshot.counters.poses_accepted + 1;
        state.snapshot.counters.poses_accepted = sequence;
        state.snapshot.pose = Some(PoseSample {
            base_from_tip: Se3::new(rotation, translation),
            stamp_secs,
            received_at,
            sequence,
        });
        state.last_accepted_translation = Some(translation);
        state.oldest_unapplied.get_or_insert(received_at);
        if let Some(log) = state.receipt_log.as_mut() {
            // allocated once; a full log stops growing
            if log.len() < log.capacity() {
                log.push((sequence, received_at));
            }
        }
        // rate and transport latency over one-second windows (a pause starts a new window)
        if previous_received_at
            .is_none_or(|t| received_at.saturating_duration_since(t) > Duration::from_secs(1))
        {
            state.rate_window_start = None;
            state.rate_window_count = 0;
            state.latency_window_sum = 0.0;
            state.latency_window_count = 0;
        }
        let start = *state.rate_window_start.get_or_insert(received_at);
        state.rate_window_count += 1;
        // stamps within a day of the wall clock are wall-clock stamps (ROS headers)
        let latency = wall_clock_secs() - stamp_secs;
        if (0.0..86_400.0).contains(&latency) {
            state.latency_window_sum += latency;
            state.latency_window_count += 1;
        }
        let window = received_at.saturating_duration_since(start).as_secs_f64();
        if window >= 1.0 {
            state.rate_hz = (state.rate_window_count - 1) as f64 / window;
            state.rate_window_start = Some(received_at);
            state.rate_window_count = 1;
            state.latency_secs = (state.latency_window_count > 0)
                .then(|| state.latency_window_sum / state.latency_window_count as f64);
            state.latency_window_sum = 0.0;
            state.latency_window_count = 0;
        }
        Ok(())
    }

    /// The newest accepted state and the counters.
    pub fn snapshot(&self) -> MasterSnapshot {
        let mut snapshot = self.lock().snapshot;
        snapshot.counters.lost_in_queue = self.lost_in_queue.load(Ordering::Relaxed);
        snapshot
    }

    /// Instrumentation: from now on log (sequence, receive time) of up to `capacity` accepted
    /// poses, for measuring each sample's receive-to-target latency.
    pub fn enable_receipt_log(&self, capacity: usize) {
        self.lock().receipt_log = Some(Vec::with_capacity(capacity));
    }

    /// The receipt log so far (and a fresh one of the same capacity).
    pub fn take_receipt_log(&self) -> Vec<(u64, Instant)> {
        let mut state = self.lock();
        let capacity = state.receipt_log.as_ref().map_or(0, Vec::capacity);
        state
            .receipt_log
            .replace(Vec::with_capacity(capacity))
            .unwrap_or_default()
    }

    /// From now on keep every accepted input (pose, gripper, pedal) with its receive time, up
    /// to `capacity` between two `take_trace` calls, for recording the master's own stream
    /// (a study's master path and clutch count, a demonstration's `input_stream`). None stops.
    pub fn set_trace(&self, capacity: Option<usize>) {
        self.lock().trace = capacity.map(|capacity| InputTrace {
            inputs: VecDeque::with_capacity(capacity.min(4096)),
            capacity: capacity.max(1),
            dropped: 0,
        });
    }

    /// The accepted inputs since the last call, oldest first, and how many older ones were
    /// dropped because the trace was full (empty when no trace is kept).
    pub fn take_trace(&self) -> (Vec<TracedInput>, u64) {
        let mut state = self.lock();
        match state.trace.as_mut() {
            Some(trace) => (
                trace.inputs.drain(..).collect(),
                std::mem::take(&mut trace.dropped),
            ),
            None => (Vec::new(), 0),
        }
    }

    /// The newest state for one control step: like `snapshot`, plus the receive time of the
    /// oldest pose that arrived since the previous step (then forgotten).
    pub fn take_for_step(&self) -> MasterSnapshot {
        self.consumer_started.store(true, Ordering::Release);
        let mut state = self.lock();
        let mut snapshot = state.snapshot;
        snapshot.oldest_unapplied_received_at = state.oldest_unapplied.take();
        drop(state);
        snapshot.counters.lost_in_queue = self.lost_in_queue.load(Ordering::Relaxed);
        snapshot
    }

    /// Whether the mapping has started reading the link (its first `take_for_step`).
    pub fn consumer_started(&self) -> bool {
        self.consumer_started.load(Ordering::Acquire)
    }

    pub fn counters(&self) -> InputCounters {
        self.snapshot().counters
    }

    /// Connection state, rate, age and latency, as of `now`.
    pub fn status(&self, now: Instant) -> LinkStatus {
        let state = self.lock();
        let mut counters = state.snapshot.counters;
        counters.lost_in_queue = self.lost_in_queue.load(Ordering::Relaxed);
        let age = state
            .snapshot
            .pose
            .map(|p| now.saturating_duration_since(p.received_at).as_secs_f64());
        // a stream that stopped has no rate
        let rate = if age.is_some_and(|a| a < 1.0) {
            state.rate_hz
        } else {
            0.0
        };
        LinkStatus {
            connected: self.connected.load(Ordering::Relaxed),
            message_rate_hz: rate,
            last_message_age_secs: age,
            transport_latency_secs: state.latency_secs,
            detail: state.detail.clone(),
            counters,
            refused: state.refused.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::rpy_to_matrix;

    fn pose(x: f64, stamp: f64) -> RawInput {
        RawInput::pose(
            &Se3::new(rpy_to_matrix(0.1, 0.2, 0.3), Vector3::new(x, 0.0, 0.0)),
            stamp,
        )
    }

    #[test]
    fn the_trace_keeps_accepted_inputs_in_order_bounded_and_only_while_on() {
        let link = InputLink::new(InputLimits::default());
        let t0 = Instant::now();
        let ms = |k: u64| t0 + Duration::from_millis(k);
        link.push(pose(0.10, 1.0), ms(0)).unwrap();
        assert_eq!(link.take_trace(), (Vec::new(), 0), "no trace until asked");
        link.set_trace(Some(3));
        link.push(pose(0.101, 1.0), ms(1)).unwrap();
        let gripper = RawInput::Gripper {
            angle_rad: 0.5,
            stamp_secs: 1.0,
        };
        link.push(gripper.clone(), ms(2)).unwrap();
        // rejected inputs are not traced
        assert!(link.push(pose(0.10, 0.0), ms(3)).is_err());
        let clutch = RawInput::Pedal {
            pedal: Pedal::Clutch,
            pressed: true,
        };
        link.push(clutch.clone(), ms(4)).unwrap();
        let (trace, dropped) = link.take_trace();
        assert_eq!(dropped, 0);
        let got: Vec<(Instant, &RawInput)> =
            trace.iter().map(|t| (t.received_at, &t.input)).collect();
        assert_eq!(
            got,
            vec![
                (ms(1), &pose(0.101, 1.0)),
                (ms(2), &gripper),
                (ms(4), &clutch)
            ]
        );
        assert_eq!(link.take_trace(), (Vec::new(), 0), "taken once");
        // full: the oldest go, counted
        for k in 0..5 {
            link.push(pose(0.10 + 0.001 * k as f64, 1.0), ms(10 + k))
                .unwrap();
        }
        let (trace, dropped) = link.take_trace();
        assert_eq!((trace.len(), dropped), (3, 2));
        assert_eq!(trace[0].received_at, ms(12));
        link.set_trace(None);
        link.push(pose(0.10, 1.0), ms(20)).unwrap();
        assert_eq!(link.take_trace(), (Vec::new(), 0));
    }

    #[test]
    fn bad_samples_are_rejected_counted_and_never_applied() {
        let link = InputLink::new(InputLimits::default());
        let t0 = Instant::now();
        let ms = |k: u64| t0 + Duration::from_millis(k);
        link.push(pose(0.10, 1.0), ms(0)).unwrap();
        let mut nan = pose(0.10, 1.0);
        if let RawInput::Pose { translation_m, .. } = &mut nan {
            translation_m[1] = f64::NAN;
        }
        assert_eq!(link.push(nan, ms(1)), Err(Rejection::NonFinite));
        let mut inf = pose(0.10, 1.0);
        if let RawInput::Pose { rotation_rows, .. } = &mut inf {
            rotation_rows[0][0] = f64::INFINITY;
        }
        assert_eq!(link.push(inf, ms(1)), Err(Rejection::NonFinite));
        let mut skew = pose(0.10, 1.0);
        if let RawInput::Pose { rotation_rows, .. } = &mut skew {
            rotation_rows[0][1] += 0.1;
        }
        assert_eq!(link.push(skew, ms(2)), Err(Rejection::NotOrthonormal));
        let unit_quat_scaled =
            RawInput::pose_from_quaternion_xyzw([0.1, 0.0, 0.0], [0.0, 0.0, 0.0, 2.0], 1.0);
        assert_eq!(
            link.push(unit_quat_scaled, ms(2)),
            Err(Rejection::NotOrthonormal)
        );
        assert_eq!(link.push(pose(0.10, 0.0), ms(3)), Err(Rejection::Invalid));
        assert_eq!(link.push(pose(0.30, 1.0), ms(4)), Err(Rejection::Jump));
        let snapshot = link.snapshot();
        let applied = snapshot.pose.unwrap();
        assert_eq!(applied.base_from_tip.translation.x, 0.10);
        assert_eq!(applied.received_at, ms(0));
        let c = snapshot.counters;
        assert_eq!(
            (
                c.poses_accepted,
                c.rejected_non_finite,
                c.rejected_not_orthonormal,
                c.rejected_invalid,
                c.rejected_jump
            ),
            (1, 2, 2, 1, 1)
        );
        assert_eq!(c.rejected_total(), 6);
    }

    #[test]
    fn a_single_spike_is_rejected_but_a_confirmed_relocation_is_accepted_with_a_new_epoch() {
        let limits = InputLimits {
            jump_confirm_samples: 3,
            ..InputLimits::default()
        };
        let link = InputLink::new(limits);
        let t0 = Instant::now();
        let ms = |k: u64| t0 + Duration::from_millis(k);
        link.push(pose(0.0, 1.0), ms(0)).unwrap();
        // spike and back
        assert_eq!(link.push(pose(0.5, 1.0), ms(1)), Err(Rejection::Jump));
        link.push(pose(0.001, 1.0), ms(2)).unwrap();
        assert_eq!(link.snapshot().pose_epoch, 0);
        // a real relocation: three samples agree
        assert_eq!(link.push(pose(0.3, 1.0), ms(3)), Err(Rejection::Jump));
        assert_eq!(link.push(pose(0.301, 1.0), ms(4)), Err(Rejection::Jump));
        link.push(pose(0.302, 1.0), ms(5)).unwrap();
        let s = link.snapshot();
        assert_eq!(s.pose_epoch, 1);
        assert_eq!(s.counters.relocations, 1);
        assert_eq!(s.counters.rejected_jump, 3);
        assert!((s.pose.unwrap().base_from_tip.translation.x - 0.302).abs() < 1e-15);
        // after a gap longer than the input timeout a far pose is taken and re-anchored
        link.push(pose(0.0, 1.0), ms(500)).unwrap();
        assert_eq!(link.snapshot().pose_epoch, 2);
    }

    #[test]
    fn recorder_writes_every_raw_input_as_json_lines() {
        let link = InputLink::new(InputLimits::default());
        let buffer = Arc::new(Mutex::new(Vec::<u8>::new()));
        struct Shared(Arc<Mutex<Vec<u8>>>);
        impl Write for Shared {
            fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(b);
                Ok(b.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        link.set_recorder(Some(Recorder::new(Box::new(Shared(buffer.clone())))));
        let t0 = Instant::now();
        link.push(pose(0.0, 1.0), t0).unwrap();
        link.push(
            RawInput::Pedal {
                pedal: Pedal::Clutch,
                pressed: true,
            },
            t0 + Duration::from_millis(250),
        )
        .unwrap();
        let text = String::from_utf8(buffer.lock().unwrap().clone()).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2);
        assert!(lines[0].contains("\"kind\":\"pose\""), "{}", lines[0]);
        assert!(lines[1].starts_with("{\"t_secs\":0.25,"), "{}", lines[1]);
    }
}
