//! The master -> gripper mapping (pure: master state, robot gripper pose and time in, a gripper
//! pose goal and width out), with the seed paper's equations, alignment at start, clutch
//! re-anchoring, operator presence, stale-input hold, a workspace bound and the gripper ramp.
//!
//! Frames: B MTM base, R operator (constant `R_R_B`), M MTM tip, W sim world, C monitor camera
//! (fixed), G robot gripper. With start positions `W_p_G0`, `B_p_M0`:
//!
//! ```text
//! C_p_G = C_p_W + C_R_W W_p_G0 + lambda R_R_B (B_p_M - B_p_M0)
//! C_R_G = R_R_B B_R_M            (times a constant M_R_G, identity by default)
//! W_X_G = W_X_C [C_R_G, C_p_G]
//! ```

use std::time::{Duration, Instant};

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use super::config::{AlignMode, ConfigError, InputLimits, MappingConfig, OperatorPresence};
use super::input::{InputCounters, MasterSnapshot};
use crate::spatial::{Se3, axis_angle_to_matrix, matrix_to_axis_angle, rpy_to_matrix};

/// What the mapping is doing; every state but `Following` holds the last goal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum TeleopState {
    /// No accepted master pose newer than `limits.input_timeout_secs`.
    InputStale,
    /// Operator presence (coag / head sensor) is not asserted.
    OperatorAbsent,
    /// The clutch is pressed.
    Clutched,
    /// The commanded gripper orientation is turning toward the master's.
    Aligning,
    /// The command matches the master's orientation; waiting for the robot to get within the
    /// start tolerance.
    WaitingForAlignment,
    /// The gripper follows the master.
    Following,
}

impl TeleopState {
    /// A short sentence for the UI: why the robot does (not) move.
    pub fn reason(self) -> &'static str {
        match self {
            TeleopState::InputStale => "holding: no recent master input",
            TeleopState::OperatorAbsent => "holding: operator not present (press coag)",
            TeleopState::Clutched => "holding: clutch pressed",
            TeleopState::Aligning => "aligning the gripper to the master's orientation",
            TeleopState::WaitingForAlignment => {
                "waiting for the gripper to reach the master's orientation"
            }
            TeleopState::Following => "following",
        }
    }
}

impl TeleopOutput {
    /// The state's sentence, with the orientation offset when following kept one ("following,
    /// 40 deg off the master's orientation: turn the master toward the gripper's to remove it"
    /// is what the operator can do about it).
    pub fn reason(&self) -> String {
        let offset_deg = self.orientation_offset_rad.to_degrees();
        if self.state == TeleopState::Aligning && self.master_goal.is_some() {
            "aligning the master's wrist to the gripper's orientation (let it turn)".to_string()
        } else if self.state == TeleopState::Following && offset_deg >= 1.0 {
            format!(
                "following with a {offset_deg:.0} deg orientation offset (the master's orientation was out of the robot's reach; clutch and turn the master to change it)"
            )
        } else {
            self.state.reason().to_string()
        }
    }
}

/// Counters the mapping keeps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct MappingCounters {
    /// Times following began (start, and after each clutch / presence / stale / relocation).
    pub engagements: u64,
    /// Steps whose target was clipped to the workspace box.
    pub workspace_clamped_steps: u64,
    pub steps: u64,
}

/// One step's result: what the sim loop hands to the OSC and the gripper controller.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TeleopOutput {
    pub state: TeleopState,
    /// `W_X_G` goal for `OperationalSpaceController::set_goal`.
    #[serde(skip)]
    pub world_from_gripper_goal: Se3,
    /// Target finger opening (m) for `GripperController::finger_forces`.
    pub gripper_width_m: f64,
    /// Angle between the master's mapped orientation and the robot's measured gripper (rad);
    /// None without a master pose.
    pub orientation_error_rad: Option<f64>,
    /// The target was clipped to the workspace box this step.
    pub workspace_clamped: bool,
    /// The width has caught up with the master's gripper since (re)engaging.
    pub gripper_matched: bool,
    /// While following: the orientation offset kept between the master's mapped orientation and
    /// the gripper's (rad; 0 when following began aligned). Alignment that runs out of time
    /// (`mapping.alignment_timeout_secs`) starts following with the offset it reached.
    pub orientation_offset_rad: f64,
    /// `B_X_M` the master's tip should be driven to (`mapping.align = "master"`, while
    /// aligning): the master's position at the start of the alignment, with the orientation
    /// that maps to the gripper's. `Teleop` sends it as the master's `move_cp`.
    #[serde(skip)]
    pub master_goal: Option<Se3>,
    /// Age of the master pose this step used (s).
    pub sample_age_secs: Option<f64>,
    /// Receive time of that pose (for receive-to-target latency).
    #[serde(skip)]
    pub sample_received_at: Option<Instant>,
    /// Age of the oldest pose that arrived since the previous step (s): the worst
    /// receive-to-target latency of any pose this step applied or superseded.
    pub oldest_unapplied_age_secs: Option<f64>,
    pub sample_sequence: u64,
    /// The device's stamp of that pose (s).
    pub sample_stamp_secs: Option<f64>,
    pub input: InputCounters,
    pub mapping: MappingCounters,
}

#[derive(Clone, Copy, Debug)]
struct Anchors {
    world_p_gripper0: Vector3<f64>,
    base_p_tip0: Vector3<f64>,
    world_r_gripper_locked: Matrix3<f64>,
    /// `O` in `W_R_G = desired(B_R_M) O`: identity when following began aligned; otherwise the
    /// rotation that kept the gripper where it was (relative orientation, the dVRK's
    /// `align_mtm` off) when alignment ran out of time.
    gripper_r_offset: Matrix3<f64>,
}

/// The mapping's state between steps. Build it from a checked `MappingConfig`.
#[derive(Clone, Debug)]
pub struct TeleopMapping {
    config: MappingConfig,
    input_timeout: Duration,
    scale: f64,
    operator_from_base: Matrix3<f64>,
    world_from_camera: Se3,
    camera_from_world: Se3,
    tip_from_gripper: Matrix3<f64>,
    state: TeleopState,
    hold_goal: Option<Se3>,
    anchors: Option<Anchors>,
    width_m: f64,
    gripper_matched: bool,
    last_now: Option<Instant>,
    pose_epoch: u64,
    counters: MappingCounters,
    /// When the current alignment began (None while not aligning).
    alignment_started_at: Option<Instant>,
    /// The half turn about the gripper's approach axis chosen for this engagement: the Panda's
    /// gripper looks the same either way round, so the mapping takes the one nearer the robot's.
    half_turn: bool,
    /// The last engagement was relative (an orientation offset kept): after a clutch, following
    /// resumes the same way, at once.
    engaged_relative: bool,
    /// While the master is being aligned (`AlignMode::Master`): where its tip should go.
    master_goal: Option<Se3>,
}

/// A half turn about z (the gripper's approach axis).
fn half_turn_about_z() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0))
}

fn rotation_angle(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    matrix_to_axis_angle(&(a.transpose() * b)).norm()
}

impl TeleopMapping {
    pub fn new(config: MappingConfig, limits: &InputLimits) -> Result<Self, ConfigError> {
        config.validate()?;
        limits.validate()?;
        let operator_from_base = config.operator_frame.operator_from_base()?;
        let world_from_camera = config.world_from_camera.to_se3()?;
        let [roll, pitch, yaw] = config.tip_from_gripper_rpy_rad;
        Ok(Self {
            input_timeout: limits.input_timeout(),
            scale: config.scale,
            operator_from_base,
            world_from_camera,
            camera_from_world: world_from_camera.inverse(),
            tip_from_gripper: rpy_to_matrix(roll, pitch, yaw),
            state: TeleopState::InputStale,
            hold_goal: None,
            anchors: None,
            width_m: config.gripper_max_width_m,
            gripper_matched: false,
            last_now: None,
            pose_epoch: 0,
            counters: MappingCounters::default(),
            alignment_started_at: None,
            half_turn: false,
            engaged_relative: false,
            master_goal: None,
            config,
        })
    }

    pub fn config(&self) -> &MappingConfig {
        &self.config
    }

    pub fn state(&self) -> TeleopState {
        self.state
    }

    /// `R_R_B` in use.
    pub fn operator_from_base(&self) -> Matrix3<f64> {
        self.operator_from_base
    }

    pub fn world_from_camera(&self) -> Se3 {
        self.world_from_camera
    }

    /// Replaces the monitor camera `W_X_C` (e.g. with the task's camera the operator watches)
    /// and starts over like `reset`, so the goal cannot jump. A non-finite pose is refused.
    pub fn set_world_from_camera(&mut self, world_from_camera: &Se3) -> Result<(), ConfigError> {
        if !world_from_camera.is_finite() {
            return Err(ConfigError::Invalid(
                "world_from_camera is not finite".into(),
            ));
        }
        let rotation = crate::spatial::quaternion_wxyz_to_matrix(
            crate::spatial::matrix_to_quaternion_wxyz(&world_from_camera.rotation),
        );
        self.world_from_camera = Se3::new(rotation, world_from_camera.translation);
        self.camera_from_world = self.world_from_camera.inverse();
        self.config.world_from_camera = super::config::PoseConfig {
            position_m: world_from_camera.translation.into(),
            quaternion_wxyz: crate::spatial::matrix_to_quaternion_wxyz(&rotation),
        };
        self.reset();
        Ok(())
    }

    /// Seeds the held width (m) with the robot's actual opening (default: fully open).
    pub fn set_gripper_width_m(&mut self, width_m: f64) {
        if width_m.is_finite() {
            self.width_m = width_m.clamp(0.0, self.config.gripper_max_width_m);
        }
    }

    /// Forgets the held goal and anchors: the next step holds the robot where it is and starts
    /// over (alignment first).
    pub fn reset(&mut self) {
        self.hold_goal = None;
        self.anchors = None;
        self.state = TeleopState::InputStale;
        self.gripper_matched = false;
        self.last_now = None;
        self.alignment_started_at = None;
        self.engaged_relative = false;
    }

    /// `W_R_G` the master asks for: `W_R_C R_R_B B_R_M M_R_G` (times the half turn about the
    /// approach axis when this engagement chose it).
    pub fn desired_world_r_gripper(&self, base_r_tip: &Matrix3<f64>) -> Matrix3<f64> {
        let r = self.world_from_camera.rotation
            * self.operator_from_base
            * base_r_tip
            * self.tip_from_gripper;
        if self.half_turn {
            r * half_turn_about_z()
        } else {
            r
        }
    }

    /// `B_R_M` whose mapped orientation is `world_r_gripper` (the inverse of
    /// `desired_world_r_gripper`, with this engagement's half turn).
    pub fn base_r_tip_for(&self, world_r_gripper: &Matrix3<f64>) -> Matrix3<f64> {
        let r = if self.half_turn {
            world_r_gripper * half_turn_about_z()
        } else {
            *world_r_gripper
        };
        (self.world_from_camera.rotation * self.operator_from_base).transpose()
            * r
            * self.tip_from_gripper.transpose()
    }

    /// Picks, for a new alignment, the half turn about the approach axis that brings the master's
    /// orientation nearer `robot_world_r_gripper`.
    fn choose_half_turn(
        &mut self,
        base_r_tip: &Matrix3<f64>,
        robot_world_r_gripper: &Matrix3<f64>,
    ) {
        self.half_turn = false;
        let plain = rotation_angle(
            robot_world_r_gripper,
            &self.desired_world_r_gripper(base_r_tip),
        );
        self.half_turn = true;
        let turned = rotation_angle(
            robot_world_r_gripper,
            &self.desired_world_r_gripper(base_r_tip),
        );
        self.half_turn = turned < plain;
    }

    /// The paper's position map, literally in the camera frame, then to the world:
    /// `W_p_G = W_X_C (C_p_W + C_R_W W_p_G0 + lambda R_R_B (B_p_M - B_p_M0))`.
    pub fn mapped_world_p_gripper(
        &self,
        world_p_gripper0: &Vector3<f64>,
        base_p_tip0: &Vector3<f64>,
        base_p_tip: &Vector3<f64>,
    ) -> Vector3<f64> {
        let camera_p_gripper = self.camera_from_world.translation
            + self.camera_from_world.rotation * world_p_gripper0
            + self.scale * (self.operator_from_base * (base_p_tip - base_p_tip0));
        self.world_from_camera.transform_point(&camera_p_gripper)
    }

    /// `B_R_W`: world vectors (a force on the gripper) in the master's base frame,
    /// `(W_R_C R_R_B)^T`.
    pub fn base_from_world_rotation(&self) -> Matrix3<f64> {
        (self.world_from_camera.rotation * self.operator_from_base).transpose()
    }

    /// Force feedback: a force on the robot gripper in the world frame (N) as the force on the
    /// master tip in its own (body) frame, `F_M = (W_R_C R_R_B B_R_M)^T F_W`, times `scale`.
    pub fn tip_force_from_world_force(
        &self,
        base_r_tip: &Matrix3<f64>,
        world_force_n: &Vector3<f64>,
        scale: f64,
    ) -> Vector3<f64> {
        (self.world_from_camera.rotation * self.operator_from_base * base_r_tip).transpose()
            * world_force_n
            * scale
    }

    /// Gripper angle (rad) -> finger width (m), linear and clamped.
    pub fn width_from_angle(&self, angle_rad: f64) -> f64 {
        let c = &self.config;
        let fraction = (angle_rad - c.gripper_closed_angle_rad)
            / (c.gripper_open_angle_rad - c.gripper_closed_angle_rad);
        (fraction.clamp(0.0, 1.0)) * c.gripper_max_width_m
    }

    fn clamp_to_workspace(&self, p: &Vector3<f64>) -> (Vector3<f64>, bool) {
        let lo = Vector3::from(self.config.workspace_min_m);
        let hi = Vector3::from(self.config.workspace_max_m);
        let clamped = Vector3::new(
            p.x.clamp(lo.x, hi.x),
            p.y.clamp(lo.y, hi.y),
            p.z.clamp(lo.z, hi.z),
        );
        (clamped, clamped != *p)
    }

    fn disengage(&mut self, state: TeleopState) {
        self.state = state;
        self.anchors = None;
        self.master_goal = None;
        self.gripper_matched = false;
        self.alignment_started_at = None;
        // stale input or an absent operator start over; a clutch keeps how it was engaged
        if state != TeleopState::Clutched {
            self.engaged_relative = false;
        }
    }

    /// One step at time `now`, given the newest master state and the robot's measured gripper
    /// pose `W_X_G`. Never panics; a non-finite robot pose holds the previous goal.
    pub fn step(
        &mut self,
        now: Instant,
        master: &MasterSnapshot,
        robot_world_from_gripper: &Se3,
    ) -> TeleopOutput {
        self.counters.steps += 1;
        let dt_secs = self
            .last_now
            .map(|t| now.saturating_duration_since(t).as_secs_f64().min(0.1))
            .unwrap_or(0.0);
        self.last_now = Some(now);
        let robot_ok = robot_world_from_gripper.is_finite();
        let hold = match self.hold_goal {
            Some(goal) => goal,
            None if robot_ok => *robot_world_from_gripper,
            None => Se3::identity(),
        };
        self.hold_goal = Some(hold);

        let fresh_pose = master
            .pose
            .filter(|p| now.saturating_duration_since(p.received_at) <= self.input_timeout);
        let mut orientation_error_rad = None;
        let mut workspace_clamped = false;
        let mut goal = hold;

        let next_state = match fresh_pose {
            None => TeleopState::InputStale,
            Some(_)
                if self.config.operator_presence == OperatorPresence::Pedal
                    && !master.operator_present =>
            {
                TeleopState::OperatorAbsent
            }
            Some(_) if master.clutch_pressed => TeleopState::Clutched,
            Some(pose) => {
                let base_from_tip = &pose.base_from_tip;
                let aligning_or_following = matches!(
                    self.state,
                    TeleopState::Aligning
                        | TeleopState::WaitingForAlignment
                        | TeleopState::Following
                );
                if !aligning_or_following {
                    // a new engagement: the nearer of the two equivalent gripper orientations
                    self.choose_half_turn(&base_from_tip.rotation, &hold.rotation);
                }
                let desired_r = self.desired_world_r_gripper(&base_from_tip.rotation);
                if robot_ok {
                    orientation_error_rad = Some(rotation_angle(
                        &robot_world_from_gripper.rotation,
                        &desired_r,
                    ));
                }
                // a confirmed relocation of the master: re-anchor like a clutch release
                if master.pose_epoch != self.pose_epoch {
                    self.pose_epoch = master.pose_epoch;
                    self.anchors = None;
                }
                if self.state == TeleopState::Following && self.anchors.is_some() {
                    TeleopState::Following
                } else if self.config.rotation_locked {
                    self.engage(&hold, &base_from_tip.translation, Matrix3::identity());
                    TeleopState::Following
                } else if self.engaged_relative && !aligning_or_following {
                    // after a clutch of a relative engagement: resume at once, keeping the
                    // gripper's orientation (a new offset from the master's current one)
                    self.engage(
                        &hold,
                        &base_from_tip.translation,
                        desired_r.transpose() * hold.rotation,
                    );
                    TeleopState::Following
                } else if self.config.align == AlignMode::Master {
                    // the dVRK's way: the robot holds and the master's wrist is driven to the
                    // orientation that maps to the gripper's; follow once it is there
                    let base_p_tip = self
                        .master_goal
                        .map_or(base_from_tip.translation, |g| g.translation);
                    self.master_goal =
                        Some(Se3::new(self.base_r_tip_for(&hold.rotation), base_p_tip));
                    let within = orientation_error_rad
                        .is_some_and(|e| e <= self.config.start_orientation_tolerance_rad);
                    let started = *self.alignment_started_at.get_or_insert(now);
                    let out_of_time = now.saturating_duration_since(started).as_secs_f64()
                        >= self.config.alignment_timeout_secs;
                    if within {
                        self.engage(&hold, &base_from_tip.translation, Matrix3::identity());
                        TeleopState::Following
                    } else if out_of_time {
                        // the operator holds the wrist elsewhere: follow from here, relative
                        self.engage(
                            &hold,
                            &base_from_tip.translation,
                            desired_r.transpose() * hold.rotation,
                        );
                        TeleopState::Following
                    } else {
                        TeleopState::Aligning
                    }
                } else {
                    // turn the commanded orientation toward the master's, rate-limited
                    let remaining = matrix_to_axis_angle(&(hold.rotation.transpose() * desired_r));
                    let max_step = self.config.alignment_rate_rad_per_s * dt_secs;
                    let reached = remaining.norm() <= max_step.max(1e-9);
                    let commanded_r = if reached {
                        desired_r
                    } else {
                        hold.rotation
                            * axis_angle_to_matrix(&(remaining * (max_step / remaining.norm())))
                    };
                    goal = Se3::new(commanded_r, hold.translation);
                    let within = orientation_error_rad
                        .is_some_and(|e| e <= self.config.start_orientation_tolerance_rad);
                    let started = *self.alignment_started_at.get_or_insert(now);
                    let out_of_time = now.saturating_duration_since(started).as_secs_f64()
                        >= self.config.alignment_timeout_secs;
                    if reached && within {
                        self.engage(&goal, &base_from_tip.translation, Matrix3::identity());
                        TeleopState::Following
                    } else if out_of_time {
                        // the robot cannot (or does not yet) reach the master's orientation:
                        // follow from here, keeping the offset, rather than wait forever
                        self.engage(
                            &goal,
                            &base_from_tip.translation,
                            desired_r.transpose() * goal.rotation,
                        );
                        TeleopState::Following
                    } else if reached {
                        TeleopState::WaitingForAlignment
                    } else {
                        TeleopState::Aligning
                    }
                }
            }
        };

        match next_state {
            TeleopState::Following => {
                let (pose, anchors) = match (fresh_pose, self.anchors) {
                    (Some(p), Some(a)) => (p, a),
                    _ => {
                        // unreachable by construction; hold rather than panic
                        return self.output(TeleopState::InputStale, hold, None, false, master);
                    }
                };
                let world_p = self.mapped_world_p_gripper(
                    &anchors.world_p_gripper0,
                    &anchors.base_p_tip0,
                    &pose.base_from_tip.translation,
                );
                let (world_p, clamped) = self.clamp_to_workspace(&world_p);
                workspace_clamped = clamped;
                if clamped {
                    self.counters.workspace_clamped_steps += 1;
                }
                let world_r = if self.config.rotation_locked {
                    anchors.world_r_gripper_locked
                } else {
                    self.desired_world_r_gripper(&pose.base_from_tip.rotation)
                        * anchors.gripper_r_offset
                };
                // the error against what following asks for (offset included)
                if robot_ok {
                    orientation_error_rad =
                        Some(rotation_angle(&robot_world_from_gripper.rotation, &world_r));
                }
                goal = Se3::new(world_r, world_p);
                self.state = TeleopState::Following;
                self.update_gripper(master, now, dt_secs);
            }
            TeleopState::Aligning | TeleopState::WaitingForAlignment => {
                self.state = next_state;
                self.gripper_matched = false;
            }
            other => self.disengage(other),
        }
        if goal.is_finite() {
            self.hold_goal = Some(goal);
        } else {
            goal = hold;
        }
        self.output(
            self.state,
            goal,
            orientation_error_rad,
            workspace_clamped,
            master,
        )
    }

    /// One step for an input whose poses are world-frame gripper goals (an external node's:
    /// `MasterDevice::world_goals`): a fresh pose is the goal itself (inside the workspace box),
    /// the gripper sample is the finger opening in metres (clamped to the gripper's range, no
    /// ramp); stale input holds, as with a master. No clutch, presence or alignment.
    pub fn step_world_goal(
        &mut self,
        now: Instant,
        master: &MasterSnapshot,
        robot_world_from_gripper: &Se3,
    ) -> TeleopOutput {
        self.counters.steps += 1;
        self.last_now = Some(now);
        let hold = match self.hold_goal {
            Some(goal) => goal,
            None if robot_world_from_gripper.is_finite() => *robot_world_from_gripper,
            None => Se3::identity(),
        };
        let fresh =
            |received_at: Instant| now.saturating_duration_since(received_at) <= self.input_timeout;
        let Some(pose) = master.pose.filter(|p| fresh(p.received_at)) else {
            self.hold_goal = Some(hold);
            self.disengage(TeleopState::InputStale);
            return self.output(TeleopState::InputStale, hold, None, false, master);
        };
        let (world_p, clamped) = self.clamp_to_workspace(&pose.base_from_tip.translation);
        if clamped {
            self.counters.workspace_clamped_steps += 1;
        }
        let goal = Se3::new(pose.base_from_tip.rotation, world_p);
        if self.state != TeleopState::Following {
            self.counters.engagements += 1;
        }
        self.state = TeleopState::Following;
        if let Some(g) = master.gripper.filter(|g| fresh(g.received_at)) {
            self.width_m = g.angle_rad.clamp(0.0, self.config.gripper_max_width_m);
            self.gripper_matched = true;
        }
        self.hold_goal = Some(goal);
        let error = robot_world_from_gripper
            .is_finite()
            .then(|| rotation_angle(&robot_world_from_gripper.rotation, &goal.rotation));
        self.output(TeleopState::Following, goal, error, clamped, master)
    }

    fn engage(&mut self, goal: &Se3, base_p_tip: &Vector3<f64>, gripper_r_offset: Matrix3<f64>) {
        self.alignment_started_at = None;
        self.master_goal = None;
        self.engaged_relative = rotation_angle(&Matrix3::identity(), &gripper_r_offset) > 1e-9;
        self.anchors = Some(Anchors {
            world_p_gripper0: goal.translation,
            base_p_tip0: *base_p_tip,
            world_r_gripper_locked: goal.rotation,
            gripper_r_offset,
        });
        self.gripper_matched = false;
        self.counters.engagements += 1;
    }

    fn update_gripper(&mut self, master: &MasterSnapshot, now: Instant, dt_secs: f64) {
        let Some(gripper) = master
            .gripper
            .filter(|g| now.saturating_duration_since(g.received_at) <= self.input_timeout)
        else {
            return;
        };
        let target = self.width_from_angle(gripper.angle_rad);
        if self.gripper_matched {
            self.width_m = target;
            return;
        }
        let max_step = self.config.gripper_rate_limit_m_per_s * dt_secs;
        let error = target - self.width_m;
        self.width_m += error.clamp(-max_step, max_step);
        if (target - self.width_m).abs() <= self.config.gripper_match_tolerance_m {
            self.gripper_matched = true;
        }
    }

    fn output(
        &self,
        state: TeleopState,
        goal: Se3,
        orientation_error_rad: Option<f64>,
        workspace_clamped: bool,
        master: &MasterSnapshot,
    ) -> TeleopOutput {
        let now = self.last_now;
        TeleopOutput {
            state,
            world_from_gripper_goal: goal,
            gripper_width_m: self.width_m,
            orientation_error_rad,
            workspace_clamped,
            gripper_matched: self.gripper_matched,
            master_goal: self.master_goal.filter(|_| state == TeleopState::Aligning),
            orientation_offset_rad: match (state, &self.anchors) {
                (TeleopState::Following, Some(a)) if !self.config.rotation_locked => {
                    rotation_angle(&Matrix3::identity(), &a.gripper_r_offset)
                }
                _ => 0.0,
            },
            sample_age_secs: master.pose.and_then(|p| {
                now.map(|n| n.saturating_duration_since(p.received_at).as_secs_f64())
            }),
            sample_received_at: master.pose.map(|p| p.received_at),
            oldest_unapplied_age_secs: master
                .oldest_unapplied_received_at
                .and_then(|t| now.map(|n| n.saturating_duration_since(t).as_secs_f64())),
            sample_sequence: master.pose.map_or(0, |p| p.sequence),
            sample_stamp_secs: master.pose.map(|p| p.stamp_secs),
            input: master.counters,
            mapping: self.counters,
        }
    }
}
