//! Scripted experts: a waypoint plan per task, driven only through the environment's delta
//! actions (they read object poses the way a state-based policy would). They prove each task
//! solvable in our physics and give a reproducible baseline for recording.

use nalgebra::{Matrix3, Vector3};

use crate::env::{Action, Env};
use crate::spatial::{Se3, rotation_about_axis};
use crate::tasks::{BodyId, TaskScene};

/// Which plan a task needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Plan {
    /// Grasp `object` and lift it.
    Lift,
    /// Grasp cubeA and put it on cubeB.
    Stack,
    /// Grasp the can and drop it in the target compartment.
    PickPlace,
    /// Grasp the nut's handle and lower it over the peg.
    NutAssembly,
    /// Turn the door's handle to release the latch, then pull the door open.
    Door,
}

impl Plan {
    pub fn for_task(task: &str) -> Option<Plan> {
        Some(match task {
            "lift" => Plan::Lift,
            "stack" => Plan::Stack,
            "pick_place_can" => Plan::PickPlace,
            "nut_assembly_square" | "nut_assembly_round" => Plan::NutAssembly,
            "door" => Plan::Door,
            _ => return None,
        })
    }
}

/// Gripper pointing straight down, fingers opening along world axis (cos yaw, sin yaw, 0) rotated
/// by 90 degrees: the TCP's x axis at `yaw`, z axis down.
fn downward(yaw: f64) -> Matrix3<f64> {
    rotation_about_axis(&Vector3::z(), yaw) * Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))
}

/// Yaw of a downward-pointing gripper frame (its x axis in the world's xy plane).
fn yaw_of(rotation: &Matrix3<f64>) -> f64 {
    rotation[(1, 0)].atan2(rotation[(0, 0)])
}

/// Of `yaw + k * period`, the one closest to `current`.
fn nearest_yaw(yaw: f64, period: f64, current: f64) -> f64 {
    let k = ((current - yaw) / period).round();
    yaw + k * period
}

fn object_yaw(world_from_object: &Se3) -> f64 {
    yaw_of(&world_from_object.rotation)
}

/// A scripted expert for one episode. `act` is called once per control step.
#[derive(Clone, Debug)]
pub struct ScriptedExpert {
    plan: Plan,
    phase: usize,
    phase_steps: usize,
    /// Gripper yaw chosen at grasp time, kept through transport.
    yaw: f64,
    /// Gripper command while open: wide enough for the object plus a margin, no wider, so the
    /// open fingers do not land on a neighbouring object.
    open_command: f64,
    /// Largest normalised step while moving (1 = 5 cm per control step).
    speed: f64,
    /// Gripper yaw with the last wrist joint at the middle of its range (set on the first act).
    wrist_center_yaw: f64,
    /// Nut: the gripper yaw to carry the nut at (handle turned toward the robot).
    carry_yaw: f64,
    /// Nut: times the nut caught on the peg and was lifted to try again.
    retries: usize,
    /// Nut: times the nut was picked up again (dropped, or stuck on the peg when let go).
    regrasps: usize,
    /// Nut: the yaw the nut is carried at (the square nut's hole lined up with its peg).
    nut_yaw_goal: f64,
    /// Nut: the lowest the nut has been in this descent, and the phase step it got there.
    best_nut_z: f64,
    best_nut_z_step: usize,
    /// Nut: the grasp, the nut's pose in the gripper frame (estimated while carrying it).
    gripper_from_nut: Option<Se3>,
    /// The gripper's orientation when it let go (kept while it rises).
    release_rotation: Matrix3<f64>,
}

// A change of what an expert does changes the demonstrations it records: raise its task's
// revision in python/ds4d/experiments/datasets.py (SCRIPTED_EXPERT_REVISION), so that the
// experiment's scripted datasets are made again.

/// Step limits so a stuck phase never hangs the expert.
const MAX_PHASE_STEPS: usize = 150;

/// Pick-and-place: where the can is let go, the point of its compartment of bin2 (x 0.1..0.295,
/// y 0.28..0.525, 1 cm dividers) nearest the robot that keeps the can (radius 0.025) 2 cm
/// from the dividers. The compartment's centre (0.1975, 0.4025) is out of the Panda's reach
/// with the gripper straight down at carry height (robosuite's arm stops 2.6 cm short of it
/// too): aiming there, the expert waited out two phase limits at the edge of its reach,
/// 300 of a demonstration's ~410 steps, a pause no policy can learn to time.
pub const PICK_PLACE_DROP_XY: (f64, f64) = (0.155, 0.335);

/// Pick-and-place: the gripper descends over the drop point toward this height (m, world)...
pub const PICK_PLACE_DESCENT_GOAL_Z_M: f64 = 0.90;

/// ...and lets go as it passes down through this one, still moving (expert revision 3). Until
/// revision 2 it stopped at 0.93 (within 1 cm) and let go there: the last steps of that slowing
/// approach, labelled "close", and the first of the release, labelled "open", were the same
/// state to within a millimetre, and policies stopped 2-3 cm short of the point held the can
/// over its compartment to the end of the episode (21 of scripted Can BC's 31 failures). Here
/// the can's bottom is about level with the walls' tops and 7 cm above the compartment's floor.
pub const PICK_PLACE_RELEASE_Z_M: f64 = 0.955;

/// Where the fingers close on the can, m above its origin: the origin is 6 cm above the can's
/// bottom, so this grips 3 cm below its top (shared with the simulated operators' plan).
pub const CAN_GRASP_ABOVE_ORIGIN_M: f64 = 0.01;

impl ScriptedExpert {
    pub fn new(plan: Plan) -> Self {
        Self {
            plan,
            phase: 0,
            phase_steps: 0,
            yaw: 0.0,
            open_command: -1.0,
            speed: 0.5,
            wrist_center_yaw: f64::NAN,
            carry_yaw: 0.0,
            retries: 0,
            regrasps: 0,
            nut_yaw_goal: 0.0,
            best_nut_z: f64::INFINITY,
            best_nut_z_step: 0,
            gripper_from_nut: None,
            release_rotation: Matrix3::identity(),
        }
    }

    pub fn plan(&self) -> Plan {
        self.plan
    }

    pub fn reset(&mut self) {
        *self = Self::new(self.plan);
    }

    pub fn phase(&self) -> usize {
        self.phase
    }

    /// Starts the plan over (picking the object up again); the retry counts stay.
    fn restart(&mut self) {
        self.phase = 0;
        self.phase_steps = 0;
    }

    fn advance(&mut self) {
        self.phase += 1;
        self.phase_steps = 0;
    }

    /// The next action for `env`.
    pub fn act(&mut self, env: &Env) -> Action {
        if self.wrist_center_yaw.is_nan() {
            self.wrist_center_yaw = wrist_center_yaw(env);
        }
        self.phase_steps += 1;
        if self.phase_steps > MAX_PHASE_STEPS {
            self.advance();
        }
        // full speed while travelling, half speed for the approach and grasp (phases 0-2)
        self.speed = if self.phase <= 2 { 0.5 } else { 1.0 };
        if self.plan == Plan::NutAssembly && self.phase == 5 {
            self.speed = 0.3;
        }
        let (goal, gripper) = match self.plan {
            Plan::Lift => self.lift(env),
            Plan::Stack => self.stack(env),
            Plan::PickPlace => self.pick_place(env),
            Plan::NutAssembly => self.nut(env),
            Plan::Door => self.door(env),
        };
        Action::Delta(toward(env, &goal, gripper, self.speed))
    }

    /// Opens to `width_m` (clamped to the gripper's range) instead of fully.
    fn set_open_width(&mut self, width_m: f64) {
        self.open_command = (1.0 - 2.0 * width_m / 0.08).clamp(-1.0, 1.0);
    }

    fn body(env: &Env, name: &str) -> Option<BodyId> {
        env.spec().body_id(name)
    }

    fn pose(env: &Env, name: &str) -> Se3 {
        Self::body(env, name)
            .map(|b| env.spec().world_from_body(&env.scene(), b))
            .unwrap_or_default()
    }

    /// Shared grasp sequence: hover above `target` at the chosen yaw, descend, close.
    /// Returns the goal and gripper command while the sequence runs; `None` once it is done.
    fn grasp_phases(
        &mut self,
        env: &Env,
        grasp_point: Vector3<f64>,
        yaw: f64,
        hover_m: f64,
    ) -> Option<(Se3, f64)> {
        self.grasp_phases_with(
            env,
            grasp_point,
            yaw,
            std::f64::consts::FRAC_PI_2,
            self.wrist_center_yaw,
            hover_m,
        )
    }

    /// `grasp_phases` with the grasp yaw chosen among `yaw + k * period` nearest `preferred_yaw`.
    fn grasp_phases_with(
        &mut self,
        env: &Env,
        grasp_point: Vector3<f64>,
        yaw: f64,
        period: f64,
        preferred_yaw: f64,
        hover_m: f64,
    ) -> Option<(Se3, f64)> {
        if self.phase == 0 && self.phase_steps == 1 {
            self.yaw = nearest_yaw(yaw, period, preferred_yaw);
        }
        let rotation = downward(self.yaw);
        let open = self.open_command;
        let above = grasp_point + Vector3::new(0.0, 0.0, hover_m);
        match self.phase {
            0 => Some(self.move_to(env, Se3::new(rotation, above), open, 0.01)),
            1 => Some(self.move_to(env, Se3::new(rotation, grasp_point), open, 0.004)),
            2 => Some(self.hold_for(Se3::new(rotation, grasp_point), 1.0, 8)),
            _ => None,
        }
    }

    // ------------------------------------------------------------ phase building blocks

    /// A phase that moves toward `goal` and ends once the gripper is within `tolerance_m` of it
    /// (and 0.05 rad).
    fn move_to(&mut self, env: &Env, goal: Se3, gripper: f64, tolerance_m: f64) -> (Se3, f64) {
        if reached(&env.world_from_gripper(), &goal, tolerance_m, 0.05) {
            self.advance();
        }
        (goal, gripper)
    }

    /// A phase that holds `goal` for `steps` control steps.
    fn hold_for(&mut self, goal: Se3, gripper: f64, steps: usize) -> (Se3, f64) {
        if self.phase_steps >= steps {
            self.advance();
        }
        (goal, gripper)
    }

    /// A phase that moves toward `goal` (below `through_z_m`) with the fingers closed and ends
    /// as the gripper passes down through `through_z_m`, still moving: the step after it
    /// differs from the steps before it by the height, not by the last millimetres of a
    /// slowing approach.
    fn descend_through(&mut self, env: &Env, goal: Se3, through_z_m: f64) -> (Se3, f64) {
        if env.world_from_gripper().translation.z < through_z_m {
            self.advance();
        }
        (goal, 1.0)
    }

    /// A phase that rises straight up (at the grasp yaw) and ends 2 cm below `z_m`.
    fn rise_to(&mut self, env: &Env, rotation: Matrix3<f64>, z_m: f64, gripper: f64) -> (Se3, f64) {
        let p = env.world_from_gripper().translation;
        if p.z > z_m - 0.02 {
            self.advance();
        }
        (Se3::new(rotation, Vector3::new(p.x, p.y, z_m)), gripper)
    }

    /// The last two phases of a place: at `release_phase`, open where the gripper is for 6
    /// steps; after it, rise to `xy` (default: straight up) at `z_m` with the fingers open.
    fn release_and_rise(
        &mut self,
        env: &Env,
        release_phase: usize,
        rotation: Matrix3<f64>,
        xy: Option<(f64, f64)>,
        z_m: f64,
    ) -> (Se3, f64) {
        let p = env.world_from_gripper().translation;
        if self.phase == release_phase {
            return self.hold_for(Se3::new(rotation, p), -1.0, 6);
        }
        let (x, y) = xy.unwrap_or((p.x, p.y));
        (Se3::new(rotation, Vector3::new(x, y, z_m)), -1.0)
    }

    // ------------------------------------------------------------ plans

    fn lift(&mut self, env: &Env) -> (Se3, f64) {
        let cube = Self::pose(env, "cube");
        self.set_open_width(0.07);
        if let Some(step) = self.grasp_phases(env, cube.translation, object_yaw(&cube), 0.08) {
            return step;
        }
        let rotation = downward(self.yaw);
        let p = env.world_from_gripper().translation;
        (Se3::new(rotation, Vector3::new(p.x, p.y, 1.0)), 1.0)
    }

    fn stack(&mut self, env: &Env) -> (Se3, f64) {
        let a = Self::pose(env, "cubeA");
        let b = Self::pose(env, "cubeB");
        self.set_open_width(0.065);
        // the fingers open along the gripper's y axis: keep that axis across the line to cubeB,
        // so an open finger cannot land on it
        let to_b = b.translation - a.translation;
        let across_b = to_b.y.atan2(to_b.x);
        let yaw_a = object_yaw(&a);
        let face_yaw = (0..4)
            .map(|k| yaw_a + k as f64 * std::f64::consts::FRAC_PI_2)
            .max_by(|y1, y2| {
                let along = |y: f64| (y - across_b).cos().abs();
                along(*y1).total_cmp(&along(*y2))
            })
            .unwrap_or(yaw_a);
        if let Some(step) = self.grasp_phases(env, a.translation, face_yaw, 0.08) {
            return step;
        }
        let rotation = downward(self.yaw);
        let current = env.world_from_gripper();
        let b_top = b.translation.z + 0.025;
        // the gripper's offset from cubeA's centre: cubeA's centre goes over cubeB's
        let offset = current.translation - a.translation;
        let over_b =
            |z: f64| Vector3::new(b.translation.x + offset.x, b.translation.y + offset.y, z);
        match self.phase {
            3 => self.rise_to(env, rotation, b_top + 0.08, 1.0),
            4 => self.move_to(env, Se3::new(rotation, over_b(b_top + 0.08)), 1.0, 0.006),
            5 => {
                let down = over_b(b_top + 0.02 + offset.z + 0.004);
                self.move_to(env, Se3::new(rotation, down), 1.0, 0.004)
            }
            _ => self.release_and_rise(env, 6, rotation, None, b_top + 0.15),
        }
    }

    fn pick_place(&mut self, env: &Env) -> (Se3, f64) {
        let can = Self::pose(env, "can");
        self.set_open_width(0.08);
        let grasp = can.translation + Vector3::new(0.0, 0.0, CAN_GRASP_ABOVE_ORIGIN_M);
        if let Some(step) =
            self.grasp_phases(env, grasp, yaw_of(&env.world_from_gripper().rotation), 0.1)
        {
            return step;
        }
        let rotation = downward(self.yaw);
        let (target_x, target_y) = PICK_PLACE_DROP_XY;
        let carry_z = 1.02;
        let over_target = |z: f64| Se3::new(rotation, Vector3::new(target_x, target_y, z));
        match self.phase {
            3 => self.rise_to(env, rotation, carry_z, 1.0),
            4 => self.move_to(env, over_target(carry_z), 1.0, 0.01),
            5 => self.descend_through(
                env,
                over_target(PICK_PLACE_DESCENT_GOAL_Z_M),
                PICK_PLACE_RELEASE_Z_M,
            ),
            _ => self.release_and_rise(env, 6, rotation, Some((target_x, target_y)), 1.05),
        }
    }

    fn nut(&mut self, env: &Env) -> (Se3, f64) {
        let square = env.spec().object("square_nut").is_some();
        let (nut_name, peg_name, handle_m) = if square {
            ("square_nut", "peg_square", SQUARE_NUT_GRASP_X_M)
        } else {
            ("round_nut", "peg_round", 0.06)
        };
        let nut = Self::pose(env, nut_name);
        let handle = nut.transform_point(&Vector3::new(handle_m, 0.0, 0.0));
        self.set_open_width(0.065);
        // the pegs are near the edge of the arm's reach: the nut is carried with its handle
        // turned toward the robot, so the gripper stays on the near side of the peg. The grasp
        // yaw (fingers across the handle, either way round) is the one that needs the least
        // wrist travel for the grasp and the turn together.
        if self.phase == 0 && self.phase_steps <= 1 {
            let handle_angle = object_yaw(&nut);
            let turn = if square {
                square_nut_turn(env, peg_name, handle_angle)
            } else if handle_angle.cos() > -0.2 {
                // the round nut's handle goes a little past +-pi/2
                let target = if handle_angle.sin() >= 0.0 {
                    1.85
                } else {
                    -1.85
                };
                wrap_angle(target - handle_angle)
            } else {
                0.0
            };
            let grasp_yaw = nearest_yaw(
                handle_angle,
                std::f64::consts::PI,
                self.wrist_center_yaw - 0.5 * turn,
            );
            self.carry_yaw = grasp_yaw + turn;
            self.nut_yaw_goal = wrap_angle(handle_angle + turn);
        }
        if let Some(step) = self.grasp_phases_with(
            env,
            handle + Vector3::new(0.0, 0.0, 0.004),
            object_yaw(&nut),
            std::f64::consts::PI,
            self.carry_yaw,
            0.08,
        ) {
            return step;
        }
        let current = env.world_from_gripper();
        let peg_fixture = env.spec().fixture(peg_name);
        let peg = peg_fixture
            .map(|f| f.world_from_fixture.translation)
            .unwrap_or_default();
        let peg_top_z = peg.z + NUT_PEG_HALF_HEIGHT_M;
        let table_top_z = env
            .spec()
            .table
            .as_ref()
            .map_or(peg.z, |t| t.top_height_m());
        // the peg 3 cm into the hole when the nut is let go
        let nut_z_release = peg_top_z - 0.03;
        let nut_carry_z = peg_top_z + 0.045;
        let to_peg_xy = (nut.translation.xy() - peg.xy()).norm();
        let held = (handle - current.translation).norm() < 0.03;
        // a nut that fell out of the grasp, or was let go and did not go down the peg, is
        // picked up again from wherever it lies
        let dropped = (3..=5).contains(&self.phase) && !held;
        let stuck_after_release =
            self.phase == 7 && self.phase_steps > 30 && nut.translation.z > table_top_z + 0.05;
        if (dropped || stuck_after_release) && self.regrasps < 3 {
            self.regrasps += 1;
            self.restart();
            return (current, self.open_command);
        }
        // the nut's pose is what is placed: level, at its target yaw (the square nut's hole
        // lined up with the peg), the gripper where the grasp puts it for that. The grasp (the
        // nut may have tilted or turned in the fingers) is estimated from the poses seen and
        // followed slowly, so that a nut swinging in the fingers is not chased.
        let measured_gripper_from_nut = current.inverse() * nut;
        let gripper_from_nut = match (self.phase, self.gripper_from_nut) {
            (4 | 5, Some(estimate)) => blend(&estimate, &measured_gripper_from_nut, 0.1),
            _ => measured_gripper_from_nut,
        };
        self.gripper_from_nut = Some(gripper_from_nut);
        let nut_goal_rotation = rotation_about_axis(&Vector3::z(), self.nut_yaw_goal);
        let nut_angle_error =
            crate::spatial::matrix_to_axis_angle(&(nut_goal_rotation * nut.rotation.transpose()))
                .norm();
        let nut_from_gripper = gripper_from_nut.inverse();
        let move_nut_to =
            |target: Vector3<f64>| Se3::new(nut_goal_rotation, target) * nut_from_gripper;
        match self.phase {
            3 => self.rise_to(env, downward(self.yaw), 1.0, 1.0),
            // turn while travelling
            4 => {
                let goal = move_nut_to(Vector3::new(peg.x, peg.y, nut_carry_z));
                if to_peg_xy < 0.003
                    && (nut.translation.z - nut_carry_z).abs() < 0.01
                    && nut_angle_error < 0.05
                {
                    self.advance();
                    self.best_nut_z = nut.translation.z;
                    self.best_nut_z_step = 0;
                }
                (goal, 1.0)
            }
            5 => {
                // lower the nut, still held, once it hovers centred and lined up over the peg
                // (6.75 mm clearance per side for the square nut, 11 mm for the round one),
                // slowly where it enters the hole; a nut that stops going down (caught on the
                // peg top or jammed part-way) is lifted, re-centred and lowered again
                let nut_bottom_z = nut.translation.z - NUT_HALF_THICKNESS_M;
                let entering = nut_bottom_z < peg_top_z + 0.012;
                let lined_up = to_peg_xy < 0.004 && nut_angle_error < 0.05;
                let target_z = if lined_up || nut_bottom_z < peg_top_z - 0.005 {
                    nut_z_release - 0.01
                } else {
                    // hover just above the peg top until it is lined up
                    peg_top_z + NUT_HALF_THICKNESS_M + 0.008
                };
                // gently: the nut hangs from the fingertips and swings when jerked
                self.speed = if entering { 0.1 } else { 0.3 };
                let goal = move_nut_to(Vector3::new(peg.x, peg.y, target_z));
                if nut.translation.z < self.best_nut_z - 0.001 {
                    self.best_nut_z = nut.translation.z;
                    self.best_nut_z_step = self.phase_steps;
                }
                if nut.translation.z < nut_z_release + 0.005 {
                    self.advance();
                } else if self.phase_steps > self.best_nut_z_step + 25 && self.retries < 4 {
                    self.retries += 1;
                    self.phase = 4;
                    self.phase_steps = 0;
                }
                (goal, 1.0)
            }
            _ => {
                if self.phase == 6 && self.phase_steps == 1 {
                    self.release_rotation = current.rotation;
                }
                let rotation = self.release_rotation;
                self.release_and_rise(env, 6, rotation, None, 1.0)
            }
        }
    }

    /// Door: pinch the handle's lever from the front (the gripper pointing at the door, the
    /// fingers closing across the lever's height), roll the wrist to turn the lever down about
    /// the latch axis until the latch tip clears the frame's post, then pull the grip along the
    /// door's arc about the hinge, the lever still turned.
    fn door(&mut self, env: &Env) -> (Se3, f64) {
        let spec = env.spec();
        let scene = env.scene();
        let (Some(latch_body), Some(panel_body), Some(latch_joint), Some(hinge_joint)) = (
            spec.body_id("door_latch"),
            spec.body_id("door_panel"),
            spec.joint_id("door_latch_joint"),
            spec.joint_id("door_hinge"),
        ) else {
            return (env.world_from_gripper(), -1.0);
        };
        let world_from_latch = spec.world_from_body(&scene, latch_body);
        let world_from_panel = spec.world_from_body(&scene, panel_body);
        let hinge_anchor = spec
            .objects
            .iter()
            .flat_map(|o| o.links.iter())
            .find(|l| l.body == panel_body)
            .map_or(Vector3::zeros(), |l| l.hinge.anchor_m);
        let latch_angle = scene.joint_position_rad(latch_joint);
        let hinge_angle = scene.joint_position_rad(hinge_joint);
        // the grasp in the latch frame: the lever runs along the latch's x, 0.1 in front of the
        // panel (latch -y); the gripper's z (approach) along latch +y, its fingers along latch z
        // (the roll the arm reaches from its start without a wrist flip)
        let latch_from_grasp = |stand_off_m: f64| {
            Se3::new(
                Matrix3::from_columns(&[-Vector3::x(), Vector3::z(), Vector3::y()]),
                Vector3::new(DOOR_GRIP_ON_LEVER_M, -0.1 - stand_off_m, 0.0),
            )
        };
        let latch_axis = world_from_latch.rotation * Vector3::y();
        // the lever is turned up (a negative latch angle): with this grasp the wrist's last
        // joint starts near 2.0 rad and turning down would meet its 2.9 rad limit first
        let turn = |angle: f64| about_axis(&world_from_latch.translation, &latch_axis, angle);
        self.set_open_width(0.06);
        let open = self.open_command;
        let grasp = world_from_latch * latch_from_grasp(0.0);
        match self.phase {
            0 => self.move_to(env, world_from_latch * latch_from_grasp(0.08), open, 0.01),
            1 => self.move_to(env, grasp, open, 0.004),
            2 => self.hold_for(grasp, 1.0, 8),
            3 => {
                if -latch_angle > DOOR_LATCH_RELEASE_RAD {
                    self.advance();
                }
                (turn(-0.3) * grasp, 1.0)
            }
            _ => {
                // pull round the hinge (opening is a positive hinge angle), holding the lever
                // down until the latch tip is well past the post
                let world_from_hinge = world_from_panel.transform_point(&hinge_anchor);
                let hinge_axis = world_from_panel.rotation * Vector3::z();
                let hold = if hinge_angle < 0.25 {
                    -(DOOR_LATCH_RELEASE_RAD + 0.05 + latch_angle).max(0.0)
                } else {
                    0.0
                };
                let swing = about_axis(&world_from_hinge, &hinge_axis, 0.15);
                (swing * turn(hold) * grasp, 1.0)
            }
        }
    }
}

/// The rigid motion that turns by `angle_rad` about the world axis `axis` through `point`.
fn about_axis(point: &Vector3<f64>, axis: &Vector3<f64>, angle_rad: f64) -> Se3 {
    let rotation = rotation_about_axis(axis, angle_rad);
    Se3::new(rotation, point - rotation * point)
}

/// The square nut: the turn about the vertical (rad) from the handle's yaw `handle_angle` to
/// where the nut goes down its peg `peg_name`. The nut's hole lines up with the peg (6.75 mm of
/// play per side when square, 1.7 mm at 0.4 rad, none at 45 degrees) at every quarter turn of
/// the handle; this is the nearest one that keeps the handle off the far side of the peg, the
/// pegs being near the edge of the arm's reach (shared with the simulated operators' plan).
pub fn square_nut_turn(env: &Env, peg_name: &str, handle_angle: f64) -> f64 {
    let peg_yaw = env
        .spec()
        .fixture(peg_name)
        .map_or(0.0, |f| yaw_of(&f.world_from_fixture.rotation));
    (0..4)
        .map(|k| wrap_angle(peg_yaw + k as f64 * std::f64::consts::FRAC_PI_2))
        .filter(|yaw| yaw.cos() < 0.5)
        .map(|yaw| wrap_angle(yaw - handle_angle))
        .min_by(|a, b| a.abs().total_cmp(&b.abs()))
        .unwrap_or(0.0)
}

/// Where the expert grips the square nut's handle, m along it from the nut's centre: the middle
/// of the part that sticks out of the ring (the ring's outer edge is at 0.04375, the handle's
/// end at 0.07925). At the handle box's centre (0.054, robosuite's handle site) a fingertip,
/// ~1 cm either side of the grip point, cleared the ring by under a millimetre: a few mm of
/// tracking error toward the ring put the fingers on the ring's bar and the hand stalled 2 cm
/// above the handle, at every regrasp (15 of the 16 failed attempts of the scripted Square
/// dataset, 200 of 216 succeeded; gripping here, 215 of the same 216 seeds succeed).
pub const SQUARE_NUT_GRASP_X_M: f64 = 0.0615;
/// Half the height of the nut assembly pegs, m.
pub const NUT_PEG_HALF_HEIGHT_M: f64 = 0.1;
/// Half the thickness of the nuts, m.
pub const NUT_HALF_THICKNESS_M: f64 = 0.01;

/// Where the door expert pinches the handle's lever, m along it from the latch axis (the lever
/// reaches 0.15).
const DOOR_GRIP_ON_LEVER_M: f64 = 0.11;
/// How far the expert turns the handle before it pulls, rad: the latch tip clears the frame's
/// post at 1.23 rad (measured, the same as robosuite's; tests/env_robosuite_fidelity.rs), and
/// the margin covers the lever slipping back while the door starts to move.
const DOOR_LATCH_RELEASE_RAD: f64 = 1.4;

/// `from` moved by `fraction` of the way to `to` (translation and rotation).
fn blend(from: &Se3, to: &Se3, fraction: f64) -> Se3 {
    let turn = crate::spatial::matrix_to_axis_angle(&(from.rotation.transpose() * to.rotation));
    Se3::new(
        from.rotation * crate::spatial::axis_angle_to_matrix(&(turn * fraction)),
        from.translation + (to.translation - from.translation) * fraction,
    )
}

fn wrap_angle(angle: f64) -> f64 {
    (angle + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

/// Yaw of the downward gripper at robosuite's start posture with the last wrist joint at 0, the
/// middle of its range: grasps near this yaw leave the most wrist travel either way.
pub fn wrist_center_yaw(env: &Env) -> f64 {
    let model = crate::model::Model::panda_arm7();
    let mut data = crate::model::Data::new(&model);
    let mut q = crate::control::PANDA_REST_POSTURE;
    q[6] = 0.0;
    crate::model::algo::frames_forward_kinematics(&model, &mut data, &q);
    let tcp = model
        .frame_index(crate::model::GRIP_SITE_FRAME)
        .map_or(Se3::identity(), |f| data.world_from_frame[f]);
    yaw_of(&(env.spec().robot.world_from_base * tcp).rotation)
}

fn reached(
    current: &Se3,
    goal: &Se3,
    position_tolerance_m: f64,
    rotation_tolerance_rad: f64,
) -> bool {
    let dp = (goal.translation - current.translation).norm();
    let dr = crate::spatial::matrix_to_axis_angle(&(goal.rotation * current.rotation.transpose()))
        .norm();
    dp < position_tolerance_m && dr < rotation_tolerance_rad
}

/// A delta action toward `goal`: proportional (0.6 of the remaining error per step), capped at
/// `speed` (normalised), so the gripper arrives without overshoot.
/// The gripper value is an opening target (`Env::delta_action_toward` turns it into the env's
/// rule's action).
fn toward(env: &Env, goal: &Se3, gripper: f64, speed: f64) -> [f64; 7] {
    let mut a = env.delta_action_toward(goal, gripper);
    for x in a.iter_mut().take(6) {
        *x = (*x * 0.6).clamp(-speed, speed);
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_helpers() {
        assert!((yaw_of(&downward(0.3)) - 0.3).abs() < 1e-12);
        assert!(
            (nearest_yaw(0.1, std::f64::consts::FRAC_PI_2, 1.5)
                - (0.1 + std::f64::consts::FRAC_PI_2))
                .abs()
                < 1e-12
        );
        let down = downward(0.0);
        assert!((down * Vector3::z() + Vector3::z()).norm() < 1e-12);
    }
}
