//! Simulated operators: STAND-INS FOR PEOPLE, for tests and a reproducible baseline. Nothing
//! they produce is human data, and every table made from them says so.
//!
//! Each model looks at the scene (object and gripper poses, what a person sees on the monitor),
//! follows the task's plan (`TaskPlan`: where to reach, when to close and open the gripper) and
//! produces *device input*, which then goes through the real input paths:
//!
//! - `MasterOperator`: a hand on an absolute-position master (dVRK MTM). Each reach toward the
//!   perceived remaining error is a minimum-jerk movement (Flash & Hogan 1985) whose duration
//!   follows Fitts's law, MT = a + b log2(D/W + 1) (Shannon form, MacKenzie 1992), with b
//!   falling with practice by a power law; the endpoint scatters in proportion to the distance,
//!   so corrective sub-movements follow (Meyer et al. 1988); a physiological tremor of about
//!   9 Hz rides on top. When a reach would leave the hand's comfortable workspace the operator
//!   presses the clutch, brings the hand back toward its home and releases. Output: pose,
//!   gripper-angle and pedal events (`teleop::RawInput`, the `replay` record format) at the
//!   master's stream rate, fed to the teleoperation link and mapping.
//! - `XrDevice`: the same hand holding a phone or a VR controller instead (the `phone` and `vr`
//!   interfaces): its poses at the XR frame rate with the device's tracking jitter (white,
//!   Gaussian), the master's clutch as the hold-to-move button (held while moving, let go to
//!   reposition), and a trigger (VR, about 0.12 s to pull) or a slider (phone, about 0.4 s to
//!   drag) instead of the pinch; as `teleop::web::protocol::XrSample`s converted by
//!   `XrInput`, the web input's own conversion, so they reach the link as a browser's would.
//! - `SpaceMouseOperator`: rate control. Every 0.1 s, after a visual delay, the puck is deflected
//!   in proportion to the perceived error (saturating), with cross-axis leakage; the output is
//!   HID reports parsed by `teleop::delta::spacemouse::SpaceMouseState`.
//! - `KeyboardOperator`: one axis at a time; keys are held (auto-repeat) for long distances and
//!   tapped for corrections; the output is key presses into `teleop::delta::keyboard::Keyboard`.

use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::config::SimulatedOperatorConfig;
use crate::env::Env;
use crate::policy::scripted::{
    CAN_GRASP_ABOVE_ORIGIN_M, NUT_HALF_THICKNESS_M, NUT_PEG_HALF_HEIGHT_M, PICK_PLACE_DROP_XY,
    SQUARE_NUT_GRASP_X_M, square_nut_turn, wrist_center_yaw,
};
use crate::spatial::{Se3, axis_angle_to_matrix, matrix_to_axis_angle, rotation_about_axis};
use crate::teleop::delta::keyboard::Key;
use crate::teleop::web::protocol::{XrInput, XrSample};
use crate::teleop::{Pedal, RawInput, TeleopMapping, WebDevice};

/// Gripper pointing down, its x axis at `yaw` in the world's xy plane (as the scripted expert).
pub fn downward(yaw: f64) -> Matrix3<f64> {
    rotation_about_axis(&Vector3::z(), yaw) * Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))
}

pub fn yaw_of(rotation: &Matrix3<f64>) -> f64 {
    rotation[(1, 0)].atan2(rotation[(0, 0)])
}

fn wrap(angle: f64) -> f64 {
    (angle + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

/// Minimum-jerk position fraction at normalised time s in [0, 1].
pub fn minimum_jerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

/// Fitts's law (Shannon form): movement time for distance `d` to a target of width `w`.
pub fn fitts_time_s(a_s: f64, b_s_per_bit: f64, distance: f64, width: f64) -> f64 {
    a_s + b_s_per_bit * (distance / width.max(1e-6) + 1.0).log2()
}

/// Fitts slope after `trial` practice trials (1 = first): b_inf + (b_1 - b_inf) trial^-alpha.
pub fn practised_slope(config: &SimulatedOperatorConfig, trial: usize) -> f64 {
    let b1 = config.fitts_b_s_per_bit;
    let binf = config.fitts_b_practised_s_per_bit.min(b1);
    binf + (b1 - binf) * (trial.max(1) as f64).powf(-config.practice_exponent)
}

/// Where the gripper should go next and in what state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Goal {
    pub position_m: Vector3<f64>,
    pub yaw_rad: f64,
    pub tolerance_m: f64,
    /// How near `yaw_rad` is there, rad.
    pub yaw_tolerance_rad: f64,
    /// The gripper state to set once there.
    pub gripper_closed: bool,
    /// Wait after setting the gripper, s.
    pub dwell_s: f64,
}

/// The plan a person follows for a task, read from the scene as they see it.
#[derive(Clone, Debug)]
pub struct TaskPlan {
    task: TaskKind,
    phase: usize,
    yaw: f64,
    /// Gripper offset from the grasped object's centre, fixed at the grasp.
    offset: Vector3<f64>,
    /// Retries after a failed grasp.
    pub regrasps: usize,
    /// Square nut: the nut's yaw where it goes down its peg (NaN until the grasp is chosen).
    nut_yaw_goal: f64,
    /// Square nut: times the nut was taken back up over the peg to line it up again.
    pub realignments: usize,
    /// Square nut: the gripper's yaw with the last wrist joint at the middle of its range.
    wrist_center_yaw: f64,
    /// Square nut: the control step the grasp's last descent, or the nut's last descent down
    /// the peg, began.
    phase_started_step: Option<usize>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum TaskKind {
    Lift,
    Stack,
    PickPlaceCan,
    NutAssemblySquare,
}

impl TaskPlan {
    /// The plan for a task name; `None` for tasks without one (simulated operators do lift,
    /// stack, pick-and-place can and the square nut).
    pub fn for_task(task: &str) -> Option<Self> {
        let task = match task {
            "lift" => TaskKind::Lift,
            "stack" => TaskKind::Stack,
            "pick_place_can" => TaskKind::PickPlaceCan,
            "nut_assembly_square" => TaskKind::NutAssemblySquare,
            _ => return None,
        };
        Some(Self {
            task,
            phase: 0,
            yaw: f64::NAN,
            offset: Vector3::zeros(),
            regrasps: 0,
            nut_yaw_goal: f64::NAN,
            realignments: 0,
            phase_started_step: None,
            wrist_center_yaw: f64::NAN,
        })
    }

    pub const TASKS: [&'static str; 4] = ["lift", "stack", "pick_place_can", "nut_assembly_square"];

    fn pose(env: &Env, name: &str) -> Se3 {
        env.spec()
            .body_id(name)
            .map(|b| env.spec().world_from_body(&env.scene(), b))
            .unwrap_or_default()
    }

    fn grasped(env: &Env, name: &str) -> bool {
        use crate::tasks::TaskScene;
        env.spec()
            .body_id(name)
            .is_some_and(|b| env.scene().is_grasped(b))
    }

    pub fn phase(&self) -> usize {
        self.phase
    }

    /// The operator judged the current goal done.
    pub fn advance(&mut self) {
        self.phase += 1;
    }

    /// The current goal (None: nothing left to do but wait).
    pub fn goal(&mut self, env: &Env) -> Option<Goal> {
        let object = match self.task {
            TaskKind::Lift => "cube",
            TaskKind::Stack => "cubeA",
            TaskKind::PickPlaceCan => "can",
            TaskKind::NutAssemblySquare => "square_nut",
        };
        let mut grasp = Self::pose(env, object);
        match self.task {
            // where the scripted expert grips it
            TaskKind::PickPlaceCan => grasp.translation.z += CAN_GRASP_ABOVE_ORIGIN_M,
            // the handle's part outside the ring, as the scripted expert
            TaskKind::NutAssemblySquare => {
                grasp.translation =
                    grasp.transform_point(&Vector3::new(SQUARE_NUT_GRASP_X_M, 0.0, 0.0))
                        + Vector3::new(0.0, 0.0, 0.004);
            }
            _ => {}
        }
        let gripper = env.world_from_gripper();
        if self.yaw.is_nan() && self.task == TaskKind::NutAssemblySquare {
            // the fingers across the handle, either way round: the way that needs the least
            // wrist travel for the grasp and for the turn that lines the nut up with its peg
            // (the scripted expert's rule)
            let handle_yaw = yaw_of(&grasp.rotation);
            let turn = square_nut_turn(env, "peg_square", handle_yaw);
            self.wrist_center_yaw = wrist_center_yaw(env);
            let k =
                ((self.wrist_center_yaw - 0.5 * turn - handle_yaw) / std::f64::consts::PI).round();
            self.yaw = handle_yaw + k * std::f64::consts::PI;
            self.nut_yaw_goal = wrap(handle_yaw + turn);
        }
        if self.yaw.is_nan() {
            let current = yaw_of(&gripper.rotation);
            self.yaw = if self.task == TaskKind::PickPlaceCan {
                // a cylinder: any yaw grips it, so the wrist stays as it is
                current
            } else {
                // the cube face nearest the gripper's current yaw (least wrist turn)
                let cube_yaw = yaw_of(&grasp.rotation);
                let k = ((current - cube_yaw) / std::f64::consts::FRAC_PI_2).round();
                cube_yaw + k * std::f64::consts::FRAC_PI_2
            };
        }
        // a person sees a grasp that did not take: the object stayed behind (not once it has
        // been let go on purpose: the stacked cube, the can dropped into its bin)
        // (the nut's plan has one more approach phase before its grasp)
        let held_from = if self.task == TaskKind::NutAssemblySquare {
            3
        } else {
            2
        };
        if self.phase >= held_from && !Self::grasped(env, object) {
            let above = gripper.translation.z - grasp.translation.z;
            let released = match self.task {
                TaskKind::Lift => false,
                TaskKind::Stack => self.phase >= 5,
                TaskKind::PickPlaceCan => self.phase >= 4,
                TaskKind::NutAssemblySquare => self.phase >= 7,
            };
            if above > 0.03 && !released {
                self.phase = 0;
                self.regrasps += 1;
                self.yaw = f64::NAN;
                return self.goal(env);
            }
        }
        if self.task == TaskKind::NutAssemblySquare {
            return self.nut_goal(env, &gripper, &grasp.translation);
        }
        let goal = |position_m: Vector3<f64>, tolerance_m: f64, closed: bool, dwell_s: f64| Goal {
            position_m,
            yaw_rad: self.yaw,
            tolerance_m,
            yaw_tolerance_rad: DEFAULT_YAW_TOLERANCE_RAD,
            gripper_closed: closed,
            dwell_s,
        };
        let up = |z: f64| Vector3::new(0.0, 0.0, z);
        match (self.task, self.phase) {
            // over the object before going down: a cube has 2 cm of clearance each side of
            // the open fingers, the can 1.5 (a finger landing on its rim tips it over)
            (TaskKind::PickPlaceCan, 0) => {
                Some(goal(grasp.translation + up(0.08), 0.008, false, 0.0))
            }
            (_, 0) => Some(goal(grasp.translation + up(0.08), 0.015, false, 0.0)),
            (_, 1) => {
                self.offset = Vector3::zeros();
                Some(goal(grasp.translation, 0.008, true, 0.5))
            }
            (TaskKind::Lift, 2) => Some(goal(grasp.translation + up(0.10), 0.03, true, 0.0)),
            (TaskKind::Stack, 2) => {
                let b = Self::pose(env, "cubeB");
                self.offset = gripper.translation - grasp.translation;
                Some(goal(
                    Vector3::new(
                        grasp.translation.x,
                        grasp.translation.y,
                        b.translation.z + 0.12,
                    ),
                    0.03,
                    true,
                    0.0,
                ))
            }
            (TaskKind::Stack, 3) => {
                let b = Self::pose(env, "cubeB");
                let over = b.translation + Vector3::new(self.offset.x, self.offset.y, 0.12);
                Some(goal(over, 0.01, true, 0.0))
            }
            (TaskKind::Stack, 4) => {
                // cubeA's bottom just above cubeB's top (cubes 4-4.4 cm)
                let b = Self::pose(env, "cubeB");
                let place = b.translation
                    + Vector3::new(self.offset.x, self.offset.y, 0.048 + self.offset.z);
                Some(goal(place, 0.006, false, 0.4))
            }
            (TaskKind::Stack, 5) => Some(goal(gripper.translation + up(0.05), 0.03, false, 0.0)),
            // the can: up to the carry height (over bin2's walls), across to the point of its
            // compartment the arm reaches with the gripper straight down, down, let go
            (TaskKind::PickPlaceCan, 2) => Some(goal(
                Vector3::new(grasp.translation.x, grasp.translation.y, CAN_CARRY_Z_M),
                0.03,
                true,
                0.0,
            )),
            (TaskKind::PickPlaceCan, 3) => {
                let (x, y) = PICK_PLACE_DROP_XY;
                Some(goal(Vector3::new(x, y, CAN_CARRY_Z_M), 0.015, true, 0.0))
            }
            (TaskKind::PickPlaceCan, 4) => {
                let (x, y) = PICK_PLACE_DROP_XY;
                Some(goal(Vector3::new(x, y, CAN_RELEASE_Z_M), 0.01, false, 0.4))
            }
            (TaskKind::PickPlaceCan, 5) => {
                Some(goal(gripper.translation + up(0.08), 0.03, false, 0.0))
            }
            _ => None,
        }
    }

    /// The square nut. Over the handle, then just above it (a fingertip either side of the
    /// grip point clears the ring by 7.75 mm, and a reach's endpoint scatters by 6-10 % of its
    /// length: the last 2.5 cm are a reach of their own), down and close; a grasp that does
    /// not close in 4 s (a finger caught on the ring or pushing the nut) goes back up to try
    /// again. Once it is held a person watches the nut, not the hand: up and turned until the
    /// nut's hole is square to the peg, across until it hovers centred over the peg, down to
    /// just above the peg's top (6.75 mm of play per side: again a short reach of its own),
    /// down (still held) until the peg is 3 cm into the hole, let go, up. A nut that swung off
    /// the peg's axis before it went down, or stuck part-way down, is taken back up over the
    /// peg and lined up again; one that left the fingers is picked up again where it lies.
    fn nut_goal(&mut self, env: &Env, gripper: &Se3, grasp_m: &Vector3<f64>) -> Option<Goal> {
        let grasped = Self::grasped(env, "square_nut");
        let closed = env.gripper_target_width_m() < 0.03;
        if !matches!(self.phase, 2 | 6) {
            self.phase_started_step = None;
        }
        // closed on the handle: held (the operator waited out the fingers and the dwell)
        if self.phase == 2 && closed && grasped {
            self.phase = 3;
        }
        // closed on nothing, the nut elsewhere (slipped out, or left stuck on the peg)
        if (3..=6).contains(&self.phase)
            && closed
            && !grasped
            && (gripper.translation - grasp_m).norm() > 0.03
            && self.regrasps < 6
        {
            self.regrasps += 1;
            self.phase = 0;
            self.phase_started_step = None;
        }
        if self.phase <= 2 {
            // the wrist turns to the grasp yaw the way its last joint has room for (turning
            // the gripper's yaw by d turns that joint by about -d), at most a third of a turn a
            // reach: a half turn has no one shortest way round, and the hand taken the other
            // way jams the joint at its limit
            let q7_rad = env.observations().joint_pos[6];
            let short = wrap(self.yaw - yaw_of(&gripper.rotation));
            let turn_left = [
                short,
                short - std::f64::consts::TAU,
                short + std::f64::consts::TAU,
            ]
            .into_iter()
            .filter(|turn| (q7_rad - turn).abs() < 2.8)
            .min_by(|a, b| a.abs().total_cmp(&b.abs()))
            .unwrap_or(short);
            let turn = turn_left.clamp(-MAX_WRIST_TURN_RAD, MAX_WRIST_TURN_RAD);
            let yaw_rad = yaw_of(&gripper.rotation) + turn;
            // not there until the whole turn is made
            let reachable = turn_left.abs() <= MAX_WRIST_TURN_RAD;
            let approach = |z_m: f64, tolerance_m: f64, closed: bool, dwell_s: f64| Goal {
                position_m: grasp_m + Vector3::new(0.0, 0.0, z_m),
                yaw_rad,
                tolerance_m: if reachable { tolerance_m } else { 0.0 },
                yaw_tolerance_rad: DEFAULT_YAW_TOLERANCE_RAD,
                gripper_closed: closed,
                dwell_s,
            };
            return Some(match self.phase {
                0 => approach(0.08, 0.01, false, 0.0),
                1 => approach(0.025, 0.004, false, 0.0),
                _ => {
                    let started = *self.phase_started_step.get_or_insert(env.steps());
                    if env.steps() > started + NUT_PATIENCE_STEPS
                        && env.gripper_target_width_m() > 0.06
                        && self.regrasps < 6
                    {
                        self.regrasps += 1;
                        self.phase = 1;
                        self.phase_started_step = None;
                        return self.nut_goal(env, gripper, grasp_m);
                    }
                    approach(0.0, 0.007, true, 0.5)
                }
            });
        }
        let nut = Self::pose(env, "square_nut");
        let peg = env
            .spec()
            .fixture("peg_square")
            .map(|f| f.world_from_fixture.translation)?;
        let peg_top_z = peg.z + NUT_PEG_HALF_HEIGHT_M;
        let nut_carry_z = peg_top_z + 0.045;
        let nut_above_peg_z = peg_top_z + NUT_HALF_THICKNESS_M + 0.006;
        let nut_release_z = peg_top_z - 0.03;
        let nut_yaw_error = wrap(self.nut_yaw_goal - yaw_of(&nut.rotation));
        // the gripper yaw that turns the nut (held at its handle) to its goal
        let yaw_rad = yaw_of(&gripper.rotation) + nut_yaw_error;
        let to_peg = Vector3::new(peg.x - nut.translation.x, peg.y - nut.translation.y, 0.0);
        // the gripper where it puts the nut's centre at `nut_target` (the grasp as it is now)
        let moving_nut_to =
            |nut_target: Vector3<f64>| gripper.translation + (nut_target - nut.translation);
        let goal = |position_m: Vector3<f64>,
                    tolerance_m: f64,
                    yaw_tolerance_rad: f64,
                    closed: bool,
                    dwell_s: f64| Goal {
            position_m,
            yaw_rad,
            tolerance_m,
            yaw_tolerance_rad,
            gripper_closed: closed,
            dwell_s,
        };
        let over_peg = |z: f64| Vector3::new(peg.x, peg.y, z);
        if self.phase == 6 && self.realignments < 6 {
            let nut_bottom_z = nut.translation.z - NUT_HALF_THICKNESS_M;
            let misaligned =
                nut_bottom_z > peg_top_z && (to_peg.norm() > 0.005 || nut_yaw_error.abs() > 0.08);
            let started = *self.phase_started_step.get_or_insert(env.steps());
            let stuck = env.steps() > started + NUT_PATIENCE_STEPS;
            if misaligned || stuck {
                self.phase = 4;
                self.realignments += 1;
                self.phase_started_step = None;
            }
        }
        match self.phase {
            3 => {
                let up = Vector3::new(nut.translation.x, nut.translation.y, nut_carry_z);
                Some(goal(moving_nut_to(up), 0.02, 0.1, true, 0.0))
            }
            4 => Some(goal(
                moving_nut_to(over_peg(nut_carry_z)),
                0.004,
                0.05,
                true,
                0.0,
            )),
            5 => Some(goal(
                moving_nut_to(over_peg(nut_above_peg_z)),
                0.003,
                0.05,
                true,
                0.0,
            )),
            6 => Some(goal(
                moving_nut_to(over_peg(nut_release_z)),
                0.008,
                0.1,
                false,
                0.4,
            )),
            7 => Some(goal(
                gripper.translation + Vector3::new(0.0, 0.0, 0.08),
                0.03,
                DEFAULT_YAW_TOLERANCE_RAD,
                false,
                0.0,
            )),
            _ => None,
        }
    }
}

/// The most a simulated operator turns the wrist in one reach toward a far yaw, rad.
const MAX_WRIST_TURN_RAD: f64 = 1.2;
/// How near a goal's yaw a person judges there (the nut's alignment asks for closer).
const DEFAULT_YAW_TOLERANCE_RAD: f64 = 0.1;
/// Square nut: control steps (20 Hz) a person gives the last 2.5 cm down to the handle, or the
/// nut's last few cm down the peg, before going back up to try again.
const NUT_PATIENCE_STEPS: usize = 80;

/// Pick-and-place can: the gripper's height while carrying the can and where it lets go over
/// the target compartment. A person carries it well clear of the bins' walls (tops at 0.90 m):
/// 1.10 leaves the can's bottom 13 cm above them, so a reach's endpoint scatter (6-10 % of a
/// 0.5 m reach) does not catch it on a wall, as it did at the scripted expert's 1.02 (3 of
/// the 8 failed trials of 70 in the first can-operators dataset; 2 of 70 fail now).
const CAN_CARRY_Z_M: f64 = 1.10;
const CAN_RELEASE_Z_M: f64 = 0.93;

/// What a simulated operator sees at one moment.
#[derive(Clone, Copy, Debug)]
pub struct Percept {
    pub t_s: f64,
    pub world_from_gripper: Se3,
}

/// A short memory of what was seen, for a visual delay.
#[derive(Clone, Debug, Default)]
struct Memory {
    seen: std::collections::VecDeque<Percept>,
}

impl Memory {
    fn push(&mut self, p: Percept) {
        self.seen.push_back(p);
        while self.seen.len() > 200 {
            self.seen.pop_front();
        }
    }

    /// What was seen `delay_s` ago (the oldest remembered if earlier).
    fn at(&self, t_s: f64, delay_s: f64) -> Option<Percept> {
        let wanted = t_s - delay_s;
        self.seen
            .iter()
            .rev()
            .find(|p| p.t_s <= wanted + 1e-9)
            .or(self.seen.front())
            .copied()
    }

    /// Gripper speed over the last 0.1 s, m/s.
    fn speed(&self) -> f64 {
        let (Some(last), Some(before)) = (
            self.seen.back(),
            self.at(self.seen.back().map_or(0.0, |p| p.t_s), 0.1),
        ) else {
            return 0.0;
        };
        let dt = last.t_s - before.t_s;
        if dt <= 0.0 {
            return 0.0;
        }
        (last.world_from_gripper.translation - before.world_from_gripper.translation).norm() / dt
    }
}

/// The robot has (nearly) stopped, as a person would judge it.
const SETTLED_SPEED_M_PER_S: f64 = 0.03;

/// A minimum-jerk movement of the hand (position and orientation).
#[derive(Clone, Copy, Debug)]
struct Movement {
    t0: f64,
    duration: f64,
    from: Vector3<f64>,
    to: Vector3<f64>,
    from_r: Matrix3<f64>,
    rotation: Vector3<f64>,
}

impl Movement {
    fn at(&self, t: f64) -> (Vector3<f64>, Matrix3<f64>) {
        let s = minimum_jerk((t - self.t0) / self.duration);
        (
            self.from + (self.to - self.from) * s,
            self.from_r * axis_angle_to_matrix(&(self.rotation * s)),
        )
    }

    fn end(&self) -> f64 {
        self.t0 + self.duration
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum ClutchPhase {
    Released,
    /// Pressed; the hand returns; released at the movement's end.
    Returning,
}

/// An operator's hand on an absolute master (see the module docs).
#[derive(Debug)]
pub struct MasterOperator {
    config: SimulatedOperatorConfig,
    fitts_b: f64,
    rng: ChaCha8Rng,
    memory: Memory,
    /// Mapping constants: world displacement -> master base displacement.
    base_from_world: Matrix3<f64>,
    scale: f64,
    world_r_camera: Matrix3<f64>,
    operator_from_base: Matrix3<f64>,
    tip_from_gripper: Matrix3<f64>,
    rate_hz: f64,
    home: Vector3<f64>,
    hand: Vector3<f64>,
    hand_r: Matrix3<f64>,
    movement: Option<Movement>,
    gripper_angle: f64,
    gripper_from: f64,
    gripper_to: f64,
    gripper_t0: f64,
    gripper_closed: bool,
    clutch: ClutchPhase,
    present: bool,
    next_decision_s: f64,
    next_sample_s: f64,
    tremor: [(f64, f64, f64); 6],
    /// Clutch presses so far.
    pub clutches: usize,
}

const OPEN_ANGLE_RAD: f64 = 1.0;
const GRIPPER_MOVE_S: f64 = 0.3;

impl MasterOperator {
    /// `trial` is the cell's trial number (practice), `seed` makes the trial reproducible.
    pub fn new(
        config: &SimulatedOperatorConfig,
        mapping: &TeleopMapping,
        rate_hz: f64,
        trial: usize,
        seed: u64,
    ) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let operator_from_base = mapping.operator_from_base();
        let world_r_camera = mapping.world_from_camera().rotation;
        let [r, p, y] = mapping.config().tip_from_gripper_rpy_rad;
        let tip_from_gripper = crate::spatial::rpy_to_matrix(r, p, y);
        let scale = mapping.config().scale;
        let base_from_world = operator_from_base.transpose() * world_r_camera.transpose() / scale;
        let mut tremor = [(0.0, 0.0, 0.0); 6];
        for t in tremor.iter_mut() {
            *t = (
                config.tremor_rms_m,
                rng.random_range(8.0..12.0),
                rng.random_range(0.0..std::f64::consts::TAU),
            );
        }
        Self {
            config: config.clone(),
            fitts_b: practised_slope(config, trial),
            rng,
            memory: Memory::default(),
            base_from_world,
            scale,
            world_r_camera,
            operator_from_base,
            tip_from_gripper,
            rate_hz,
            home: Vector3::new(0.0, 0.0, 0.0),
            hand: Vector3::zeros(),
            hand_r: Matrix3::identity(),
            movement: None,
            gripper_angle: OPEN_ANGLE_RAD,
            gripper_from: OPEN_ANGLE_RAD,
            gripper_to: OPEN_ANGLE_RAD,
            gripper_t0: -1.0,
            gripper_closed: false,
            clutch: ClutchPhase::Released,
            present: false,
            next_decision_s: config.reaction_time_s,
            next_sample_s: 0.0,
            tremor,
            clutches: 0,
        }
    }

    /// `B_R_M` that maps to the gripper orientation `world_r_gripper`.
    fn hand_rotation_for(&self, world_r_gripper: &Matrix3<f64>) -> Matrix3<f64> {
        self.operator_from_base.transpose()
            * self.world_r_camera.transpose()
            * world_r_gripper
            * self.tip_from_gripper.transpose()
    }

    fn tremor_at(&self, t: f64) -> Vector3<f64> {
        let mut v = Vector3::zeros();
        for (axis, (amplitude, f, phase)) in self.tremor.iter().enumerate() {
            v[axis % 3] += amplitude * (std::f64::consts::TAU * f * t + phase).sin();
        }
        // two components per axis of amplitude A: RMS A per axis
        v
    }

    fn hand_at(&self, t: f64) -> (Vector3<f64>, Matrix3<f64>) {
        match &self.movement {
            Some(m) => m.at(t),
            None => (self.hand, self.hand_r),
        }
    }

    fn gripper_at(&self, t: f64) -> f64 {
        let s = minimum_jerk((t - self.gripper_t0) / GRIPPER_MOVE_S);
        self.gripper_from + (self.gripper_to - self.gripper_from) * s
    }

    fn start_movement(&mut self, t: f64, to: Vector3<f64>, to_r: Matrix3<f64>, duration: f64) {
        let (from, from_r) = self.hand_at(t);
        let rotation = matrix_to_axis_angle(&(from_r.transpose() * to_r));
        self.movement = Some(Movement {
            t0: t,
            duration: duration.max(0.05),
            from,
            to,
            from_r,
            rotation,
        });
    }

    /// Decide at `t` what to do next, given the plan and the scene.
    fn decide(
        &mut self,
        t: f64,
        plan: &mut TaskPlan,
        env: &Env,
        events: &mut Vec<(f64, RawInput)>,
    ) {
        if let Some(m) = self.movement {
            if t < m.end() {
                return;
            }
            let (p, r) = m.at(m.end());
            self.hand = p;
            self.hand_r = r;
            self.movement = None;
            if self.clutch == ClutchPhase::Returning {
                self.clutch = ClutchPhase::Released;
                events.push((
                    t,
                    RawInput::Pedal {
                        pedal: Pedal::Clutch,
                        pressed: false,
                    },
                ));
                self.next_decision_s = t + self.config.reaction_time_s;
                return;
            }
            self.next_decision_s = t + self.config.reaction_time_s;
        }
        if t < self.next_decision_s {
            return;
        }
        let Some(seen) = self.memory.at(t, 0.0) else {
            return;
        };
        let Some(goal) = plan.goal(env) else {
            self.next_decision_s = t + 0.2;
            return;
        };
        let gripper = seen.world_from_gripper;
        let error = goal.position_m - gripper.translation;
        let yaw_error = wrap(goal.yaw_rad - yaw_of(&gripper.rotation));
        let settled = self.memory.speed() < SETTLED_SPEED_M_PER_S;
        if error.norm() <= goal.tolerance_m && yaw_error.abs() < goal.yaw_tolerance_rad {
            if !settled {
                self.next_decision_s = t + 0.05;
                return;
            }
            if goal.gripper_closed != self.gripper_closed {
                self.gripper_closed = goal.gripper_closed;
                self.gripper_from = self.gripper_at(t);
                self.gripper_to = if goal.gripper_closed {
                    0.0
                } else {
                    OPEN_ANGLE_RAD
                };
                self.gripper_t0 = t;
                self.next_decision_s = t + GRIPPER_MOVE_S + goal.dwell_s;
                return;
            }
            plan.advance();
            self.next_decision_s = t + self.config.reaction_time_s;
            return;
        }
        if !settled && error.norm() < 4.0 * goal.tolerance_m {
            // close to the target and still moving: watch it arrive before correcting
            self.next_decision_s = t + 0.05;
            return;
        }
        // a reach toward the perceived error, with signal-dependent endpoint scatter
        let noise = Normal::new(0.0, self.config.endpoint_noise_fraction * error.norm())
            .unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("zero std"));
        let aimed = error
            + Vector3::new(
                noise.sample(&mut self.rng),
                noise.sample(&mut self.rng),
                noise.sample(&mut self.rng),
            );
        let hand_target = self.hand + self.base_from_world * aimed;
        let rot_target = self.hand_rotation_for(&downward(goal.yaw_rad));
        let radius = self.config.hand_workspace_radius_m;
        let direction = (self.base_from_world * aimed).normalize();
        // clutch only when the hand is already out toward the reach: just after a clutch it is
        // on the far side of home, and the next reach sweeps across the whole workspace (a
        // reach longer than the workspace used to clutch again and again without moving)
        if (hand_target - self.home).norm() > radius
            && (self.hand - self.home).dot(&direction) > 0.3 * radius
        {
            // clutch: hold the robot, bring the hand back toward home (against the reach)
            let back = self.home - direction * (0.5 * radius);
            let distance = (back - self.hand).norm();
            let duration = fitts_time_s(self.config.fitts_a_s, self.fitts_b, distance, 0.04);
            events.push((
                t,
                RawInput::Pedal {
                    pedal: Pedal::Clutch,
                    pressed: true,
                },
            ));
            self.clutches += 1;
            self.clutch = ClutchPhase::Returning;
            let keep_r = self.hand_r;
            self.start_movement(t, back, keep_r, duration);
            return;
        }
        let hand_target = if (hand_target - self.home).norm() > radius {
            // already near home: reach as far as the workspace allows, clutch next time
            self.home + (hand_target - self.home).normalize() * radius
        } else {
            hand_target
        };
        let world_distance = aimed
            .norm()
            .max((hand_target - self.hand).norm() * self.scale);
        let duration = fitts_time_s(
            self.config.fitts_a_s,
            self.fitts_b,
            world_distance,
            2.0 * goal.tolerance_m,
        ) + 0.3 * yaw_error.abs();
        self.start_movement(t, hand_target, rot_target, duration);
    }

    /// The master's events in (t_from, t_to], after seeing the scene at `t_from`.
    pub fn events(
        &mut self,
        t_from: f64,
        t_to: f64,
        plan: &mut TaskPlan,
        env: &Env,
    ) -> Vec<(f64, RawInput)> {
        let mut events = Vec::new();
        self.memory.push(Percept {
            t_s: t_from,
            world_from_gripper: env.world_from_gripper(),
        });
        if !self.present {
            // sitting down at the console: head in, hand on the master held at the gripper's
            // orientation
            self.present = true;
            self.hand_r = self.hand_rotation_for(&env.world_from_gripper().rotation);
            events.push((
                t_from + 1e-4,
                RawInput::Pedal {
                    pedal: Pedal::OperatorPresent,
                    pressed: true,
                },
            ));
        }
        let period = 1.0 / self.rate_hz;
        while self.next_sample_s <= t_to + 1e-12 {
            let t = self.next_sample_s;
            self.next_sample_s += period;
            if t <= t_from - 1e-12 {
                continue;
            }
            self.decide(t, plan, env, &mut events);
            let (p, r) = self.hand_at(t);
            let tip = Se3::new(r, p + self.tremor_at(t));
            events.push((t, RawInput::pose(&tip, t + 1.0)));
            self.gripper_angle = self.gripper_at(t);
            events.push((
                t,
                RawInput::Gripper {
                    angle_rad: self.gripper_angle,
                    stamp_secs: t + 1.0,
                },
            ));
        }
        events.sort_by(|a, b| a.0.total_cmp(&b.0));
        events
    }
}

/// A phone or VR controller in the simulated operator's hand (see the module docs): turns the
/// hand's master events into the device's samples and those, through the web input's
/// conversion, into raw input.
#[derive(Debug)]
pub struct XrDevice {
    xr: XrInput,
    rng: ChaCha8Rng,
    noise_m: f64,
    noise_rad: f64,
    /// Time to go from open to closed (or back) on the trigger or slider, s.
    trigger_s: f64,
    clutch_pressed: bool,
    /// The gripper the hand wants: true closed.
    closed: bool,
    trigger_from: f64,
    trigger_t0: f64,
    /// The master's gripper angle range (the intent is "closed" below its middle).
    middle_angle_rad: f64,
    seq: u64,
}

impl XrDevice {
    /// `noise_m`, `noise_rad`: the device's tracking jitter (RMS per axis); `mapping` gives the
    /// gripper range.
    pub fn new(
        device: WebDevice,
        mapping: &crate::teleop::MappingConfig,
        noise_m: f64,
        noise_rad: f64,
        seed: u64,
    ) -> Self {
        Self {
            xr: XrInput::new(device, mapping),
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5852_4445_5649_4345),
            noise_m,
            noise_rad,
            trigger_s: match device {
                WebDevice::Vr => 0.12,
                WebDevice::Phone => 0.4,
            },
            clutch_pressed: false,
            closed: false,
            trigger_from: 0.0,
            trigger_t0: f64::NEG_INFINITY,
            middle_angle_rad: 0.5
                * (mapping.gripper_open_angle_rad + mapping.gripper_closed_angle_rad),
            seq: 0,
        }
    }

    fn trigger_at(&self, t: f64) -> f64 {
        let to = if self.closed { 1.0 } else { 0.0 };
        let s = minimum_jerk((t - self.trigger_t0) / self.trigger_s);
        self.trigger_from + (to - self.trigger_from) * s
    }

    fn gaussian(&mut self, rms: f64) -> f64 {
        if rms > 0.0 {
            Normal::new(0.0, rms).map_or(0.0, |n| n.sample(&mut self.rng))
        } else {
            0.0
        }
    }

    /// The device's raw input for the hand's master events (time order kept): each pose
    /// becomes one XR sample (sent at its time, stamped with it).
    pub fn convert(&mut self, events: Vec<(f64, RawInput)>) -> Vec<(f64, RawInput)> {
        let mut out = Vec::with_capacity(events.len() * 2);
        for (t, event) in events {
            match event {
                RawInput::Pedal {
                    pedal: Pedal::Clutch,
                    pressed,
                } => self.clutch_pressed = pressed,
                // presence comes with the first sample (XrInput)
                RawInput::Pedal { .. } | RawInput::Delta { .. } => {}
                RawInput::Gripper { angle_rad, .. } => {
                    let closed = angle_rad < self.middle_angle_rad;
                    if closed != self.closed {
                        self.trigger_from = self.trigger_at(t);
                        self.trigger_t0 = t;
                        self.closed = closed;
                    }
                }
                RawInput::Pose {
                    rotation_rows,
                    translation_m,
                    stamp_secs,
                } => {
                    let trigger = self.trigger_at(t);
                    let rotation = Matrix3::from_fn(|i, j| rotation_rows[i][j]);
                    let jitter = Vector3::new(
                        self.gaussian(self.noise_rad),
                        self.gaussian(self.noise_rad),
                        self.gaussian(self.noise_rad),
                    );
                    let rotation = rotation * axis_angle_to_matrix(&jitter);
                    let [w, x, y, z] = crate::spatial::matrix_to_quaternion_wxyz(&rotation);
                    let position = [
                        translation_m[0] + self.gaussian(self.noise_m),
                        translation_m[1] + self.gaussian(self.noise_m),
                        translation_m[2] + self.gaussian(self.noise_m),
                    ];
                    self.seq += 1;
                    let sample = XrSample {
                        seq: self.seq,
                        sent_unix_ms: stamp_secs * 1e3,
                        position_m: position,
                        orientation_xyzw: [x, y, z, w],
                        trigger,
                        move_held: !self.clutch_pressed,
                    };
                    out.extend(self.xr.sample(&sample).into_iter().map(|input| (t, input)));
                }
            }
        }
        out
    }
}

/// Axis sign conventions of `SpaceMouseState::apply_report` (robosuite's): report 1 carries
/// (y, x, -z) then (roll, pitch, yaw); the action's rotation is (pitch, roll, -yaw).
fn spacemouse_reports(control: [f64; 6], buttons: u8) -> [Vec<u8>; 2] {
    let raw = |x: f64| ((x.clamp(-1.0, 1.0) * 350.0).round() as i16).to_le_bytes();
    let mut axes = vec![1u8];
    for value in [
        control[1],
        control[0],
        -control[2],
        control[3],
        control[4],
        control[5],
    ] {
        axes.extend_from_slice(&raw(value));
    }
    [axes, vec![3u8, buttons]]
}

/// A SpaceMouse in a person's hand (see the module docs).
#[derive(Debug)]
pub struct SpaceMouseOperator {
    config: SimulatedOperatorConfig,
    rng: ChaCha8Rng,
    memory: Memory,
    /// Deflection at which the operator saturates, and the error that asks for it.
    max_deflection: f64,
    full_deflection_error_m: f64,
    leak: f64,
    gripper_closed: bool,
    next_decision_s: f64,
    settle_until_s: f64,
}

impl SpaceMouseOperator {
    pub fn new(config: &SimulatedOperatorConfig, trial: usize, seed: u64) -> Self {
        // practice: a steadier hand (less leakage) and a bolder deflection
        let practice = (trial.max(1) as f64).powf(-config.practice_exponent);
        Self {
            config: config.clone(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            memory: Memory::default(),
            max_deflection: 0.8 - 0.3 * practice,
            full_deflection_error_m: 0.08,
            leak: 0.04 + 0.1 * practice,
            gripper_closed: false,
            next_decision_s: config.reaction_time_s,
            settle_until_s: 0.0,
        }
    }

    /// HID reports in (t_from, t_to], after seeing the scene at `t_from`.
    pub fn reports(
        &mut self,
        t_from: f64,
        t_to: f64,
        plan: &mut TaskPlan,
        env: &Env,
    ) -> Vec<(f64, Vec<u8>)> {
        self.memory.push(Percept {
            t_s: t_from,
            world_from_gripper: env.world_from_gripper(),
        });
        let mut out = Vec::new();
        let t = t_from;
        if t + 1e-12 < self.next_decision_s {
            return out;
        }
        // a person updates the push about ten times a second
        self.next_decision_s = t + 0.1;
        let buttons = |closed: bool| u8::from(closed);
        let Some(goal) = plan.goal(env) else {
            out.extend(
                spacemouse_reports([0.0; 6], buttons(self.gripper_closed)).map(|r| (t_to, r)),
            );
            return out;
        };
        let Some(seen) = self.memory.at(t, self.config.reaction_time_s) else {
            return out;
        };
        let error = goal.position_m - seen.world_from_gripper.translation;
        let yaw_error = wrap(goal.yaw_rad - yaw_of(&seen.world_from_gripper.rotation));
        let mut control = [0.0; 6];
        let now_error = goal.position_m - env.world_from_gripper().translation;
        if now_error.norm() <= goal.tolerance_m
            && error.norm() <= goal.tolerance_m
            && yaw_error.abs() < goal.yaw_tolerance_rad
        {
            // there: let go of the puck, then act on the gripper once the robot is still
            if self.memory.speed() < SETTLED_SPEED_M_PER_S && t >= self.settle_until_s {
                if goal.gripper_closed != self.gripper_closed {
                    self.gripper_closed = goal.gripper_closed;
                    self.settle_until_s = t + GRIPPER_MOVE_S + goal.dwell_s;
                } else {
                    plan.advance();
                    self.settle_until_s = t + self.config.reaction_time_s;
                }
            }
        } else if t >= self.settle_until_s {
            let mut push = error / self.full_deflection_error_m;
            let norm = push.norm();
            if norm > self.max_deflection {
                push *= self.max_deflection / norm;
            }
            let leak = Normal::new(0.0, self.leak * push.norm().max(0.05))
                .unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("zero std"));
            for axis in 0..3 {
                control[axis] = push[axis] + leak.sample(&mut self.rng);
            }
            if yaw_error.abs() > 0.05 {
                // drot z = -yaw x 0.005 x 50: twist the puck against the error's sign
                control[5] = -(yaw_error / 0.4).clamp(-0.6, 0.6);
            }
        }
        let jitter = self.rng.random_range(0.0..0.3) * (t_to - t_from);
        out.extend(
            spacemouse_reports(control, buttons(self.gripper_closed)).map(|r| (t_from + jitter, r)),
        );
        out
    }
}

/// Keys of one axis: (negative, positive) direction.
fn axis_keys(axis: usize) -> (Key, Key) {
    match axis {
        0 => (Key::Up, Key::Down),
        1 => (Key::Left, Key::Right),
        2 => (Key::Period, Key::Semicolon),
        _ => (Key::P, Key::O),
    }
}

/// A keyboard under a person's fingers (see the module docs).
#[derive(Debug)]
pub struct KeyboardOperator {
    config: SimulatedOperatorConfig,
    rng: ChaCha8Rng,
    memory: Memory,
    held: Option<(Key, usize)>,
    /// The last held key and its axis, to notice an overshoot.
    released: Option<(Key, usize)>,
    next_repeat_s: f64,
    gripper_closed: bool,
    next_decision_s: f64,
    /// Position error along an axis below which it is left alone, m (rad for yaw x 0.1).
    hold_threshold_m: f64,
}

/// Auto-repeat: first repeat after this delay, then at this rate.
const REPEAT_DELAY_S: f64 = 0.3;
const REPEAT_RATE_HZ: f64 = 25.0;

impl KeyboardOperator {
    pub fn new(config: &SimulatedOperatorConfig, trial: usize, seed: u64) -> Self {
        let practice = (trial.max(1) as f64).powf(-config.practice_exponent);
        Self {
            config: config.clone(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            memory: Memory::default(),
            held: None,
            released: None,
            next_repeat_s: 0.0,
            gripper_closed: false,
            next_decision_s: config.reaction_time_s + 0.2 * practice,
            hold_threshold_m: 0.04,
        }
    }

    /// Key presses in (t_from, t_to], after seeing the scene at `t_from`.
    pub fn presses(
        &mut self,
        t_from: f64,
        t_to: f64,
        plan: &mut TaskPlan,
        env: &Env,
    ) -> Vec<(f64, Key)> {
        self.memory.push(Percept {
            t_s: t_from,
            world_from_gripper: env.world_from_gripper(),
        });
        let mut out = Vec::new();
        let t = t_from;
        let seen = self.memory.at(t, self.config.reaction_time_s);
        let goal = plan.goal(env);
        // a held key: repeat it until the (delayed) view, extrapolated by how fast the gripper
        // moves, says the axis will be there once the key is up
        if let Some((key, axis)) = self.held {
            let delay = self.config.reaction_time_s;
            let remaining = match (goal, seen, self.memory.at(t, delay + 0.1)) {
                (Some(g), Some(s), Some(before)) => {
                    let velocity = (axis_error(&g, &before, axis) - axis_error(&g, &s, axis))
                        / (s.t_s - before.t_s).max(1e-3);
                    axis_error(&g, &s, axis) - velocity * (delay + 0.15)
                }
                (Some(g), Some(s), None) => axis_error(&g, &s, axis),
                _ => 0.0,
            };
            let (neg, _) = axis_keys(axis);
            let sign_ok = (remaining < 0.0) == (key == neg);
            let limit = if axis == 3 { 0.15 } else { 0.02 };
            if remaining.abs() < limit || !sign_ok {
                self.held = None;
                self.released = Some((key, axis));
                self.next_decision_s = t + self.config.reaction_time_s;
            } else {
                while self.next_repeat_s <= t_to {
                    if self.next_repeat_s > t_from {
                        out.push((self.next_repeat_s, key));
                    }
                    self.next_repeat_s += 1.0 / REPEAT_RATE_HZ;
                }
                return out;
            }
        }
        if t + 1e-12 < self.next_decision_s {
            return out;
        }
        let (Some(goal), Some(seen)) = (goal, seen) else {
            self.next_decision_s = t + 0.2;
            return out;
        };
        let errors: Vec<f64> = (0..4).map(|a| axis_error(&goal, &seen, a)).collect();
        let now = Percept {
            t_s: t,
            world_from_gripper: env.world_from_gripper(),
        };
        let now_error = (goal.position_m - now.world_from_gripper.translation).norm();
        let seen_error = (goal.position_m - seen.world_from_gripper.translation).norm();
        let per_axis = goal.tolerance_m * 0.6;
        if now_error <= goal.tolerance_m
            && seen_error <= goal.tolerance_m
            && errors[3].abs() < goal.yaw_tolerance_rad
        {
            if self.memory.speed() > SETTLED_SPEED_M_PER_S {
                self.next_decision_s = t + 0.05;
                return out;
            }
            if goal.gripper_closed != self.gripper_closed {
                self.gripper_closed = goal.gripper_closed;
                out.push((t + 0.01, Key::Space));
                self.next_decision_s = t + GRIPPER_MOVE_S + goal.dwell_s;
            } else {
                plan.advance();
                self.next_decision_s = t + self.config.reaction_time_s;
            }
            return out;
        }
        // one axis at a time: yaw first, then the larger horizontal error, height last when
        // going down (so the fingers do not sweep into the object)
        let horizontal = errors[0].abs().max(errors[1].abs());
        let axis = if errors[3].abs() >= 0.1 {
            3
        } else if horizontal > per_axis && (errors[2] < 0.0 || errors[2].abs() <= per_axis) {
            if errors[0].abs() >= errors[1].abs() {
                0
            } else {
                1
            }
        } else if errors[2].abs() > per_axis {
            2
        } else if errors[0].abs() >= errors[1].abs() {
            0
        } else {
            1
        };
        let (neg, pos) = axis_keys(axis);
        let key = if errors[axis] < 0.0 { neg } else { pos };
        if let Some((last, last_axis)) = self.released.take()
            && last_axis == axis
            && last != key
        {
            // the last hold overshot: hold only for longer distances from now on
            self.hold_threshold_m = (self.hold_threshold_m * 2.0).min(0.16);
        }
        let big = if axis == 3 {
            0.3
        } else {
            self.hold_threshold_m
        };
        let press_at = t + self.rng.random_range(0.0..(t_to - t_from).max(1e-6));
        out.push((press_at, key));
        if errors[axis].abs() > big {
            self.held = Some((key, axis));
            self.next_repeat_s = press_at + REPEAT_DELAY_S;
        } else {
            // a tap, then look at what it did
            self.next_decision_s = t + self.config.reaction_time_s + 0.1;
        }
        out
    }
}

/// Signed error along an axis (0-2: world x, y, z in m; 3: yaw in rad), goal minus seen.
fn axis_error(goal: &Goal, seen: &Percept, axis: usize) -> f64 {
    if axis == 3 {
        wrap(goal.yaw_rad - yaw_of(&seen.world_from_gripper.rotation))
    } else {
        goal.position_m[axis] - seen.world_from_gripper.translation[axis]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fitts_and_minimum_jerk() {
        // D = 0.15, W = 0.01: log2(16) = 4 bits
        assert!((fitts_time_s(0.2, 0.1, 0.15, 0.01) - 0.6).abs() < 1e-12);
        assert_eq!(minimum_jerk(0.0), 0.0);
        assert_eq!(minimum_jerk(1.0), 1.0);
        assert!((minimum_jerk(0.5) - 0.5).abs() < 1e-12);
        let c = SimulatedOperatorConfig::default();
        assert!((practised_slope(&c, 1) - c.fitts_b_s_per_bit).abs() < 1e-12);
        assert!(practised_slope(&c, 10) < practised_slope(&c, 2));
        assert!(practised_slope(&c, 1000) > c.fitts_b_practised_s_per_bit);
    }

    #[test]
    fn spacemouse_reports_round_trip_through_the_real_parser() {
        use crate::teleop::delta::Sensitivity;
        use crate::teleop::delta::spacemouse::SpaceMouseState;
        let mut state = SpaceMouseState::default();
        let [axes, buttons] = spacemouse_reports([0.5, -0.25, 0.8, 0.0, 0.0, -0.4], 1);
        state.apply_report(&axes);
        state.apply_report(&buttons);
        assert!((state.control[0] - 0.5).abs() < 0.005);
        assert!((state.control[1] + 0.25).abs() < 0.005);
        assert!((state.control[2] - 0.8).abs() < 0.005);
        let action = state.action(Sensitivity::default());
        // x 0.005 x 125 = 0.625 per unit deflection; yaw: -(-0.4) x 0.005 x 50 = 0.1
        assert!((action.arm[0] - 0.3125).abs() < 0.005);
        assert!((action.arm[5] - 0.1).abs() < 0.002);
        assert_eq!(action.gripper, 1.0);
    }
}
