//! The environment: one task in a simulated world, stepped at the policy rate (20 Hz, 25 physics
//! substeps of 2 ms with the operational-space and finger controllers at every substep), with
//! robosuite's actions (normalised delta or absolute pose), robomimic's observations, rewards,
//! success, the full state as a flat vector, and recovery from a diverged simulation. Callers
//! that set a new goal at every substep (teleoperation) drive `begin_control_step`,
//! `set_goal_now`, `physics_substep` and `end_control_step` themselves.

mod build;
pub mod env_args;
mod observation;

use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use crate::control::{
    ARM_DOF, GripperConfig, GripperController, OperationalSpaceController, OscConfig,
    PANDA_REST_POSTURE,
};
use crate::model::Model;
use crate::sim::{BodyId as SimBody, SimConfig, SimError, World};
use crate::spatial::{Se3, axis_angle_to_matrix, matrix_to_axis_angle};
use crate::tasks::{BodyId, JointId, TaskSpec};
use crate::tasks::{Layout, sample_layout};
use crate::tasks::{RewardShaping, SuccessTracker, TaskScene};

pub use build::SceneHandles;
pub use env_args::{env_args, env_version, robosuite_env_name};
pub use observation::{LOW_DIM_KEYS, Observations};

/// Control rate and substeps (robosuite: control_freq 20, timestep 0.002).
pub const CONTROL_RATE_HZ: f64 = 20.0;
pub const SUBSTEPS_PER_CONTROL_STEP: usize = 25;

/// What an action asks for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Action {
    /// robosuite's normalised delta: dx, dy, dz (x 0.05 m), axis-angle (x 0.5 rad), gripper
    /// (-1 open .. +1 closed); each clipped to [-1, 1].
    Delta([f64; 7]),
    /// The gripper frame's goal placement in the world, and the gripper command (-1 .. +1).
    Absolute {
        world_from_gripper_goal: Se3,
        gripper: f64,
    },
}

/// robosuite's Panda arm joints (its compiled model, 1.5.2): reflected rotor inertia 5 / k
/// kg m^2 on joint k, kg m^2.
pub const ROBOSUITE_ARM_ARMATURE: [f64; ARM_DOF] =
    [5.0, 2.5, 5.0 / 3.0, 1.25, 1.0, 5.0 / 6.0, 5.0 / 7.0];
/// robosuite's Panda arm joint damping, N m s/rad (the URDF says 0.003).
pub const ROBOSUITE_ARM_DAMPING: [f64; ARM_DOF] = [0.1, 0.1, 0.1, 0.1, 0.1, 0.01, 0.01];
/// robosuite's Panda arm joint dry friction (`frictionloss`), N m.
pub const ROBOSUITE_ARM_FRICTION_LOSS_NM: f64 = 0.1;

/// The simulator settings of the env's Panda: robosuite's arm joint armature, damping and dry
/// friction; the fingers keep the simulator's defaults (armature 0.1 kg, damping 100 N s/m,
/// no dry friction).
fn robosuite_panda_joints(sim: SimConfig, model: &Model) -> SimConfig {
    let mut armature = sim.armature_for(model);
    let mut damping = sim.damping_for(model);
    let mut friction_loss = sim.friction_loss_for(model);
    armature[..ARM_DOF].copy_from_slice(&ROBOSUITE_ARM_ARMATURE);
    damping[..ARM_DOF].copy_from_slice(&ROBOSUITE_ARM_DAMPING);
    friction_loss[..ARM_DOF].fill(ROBOSUITE_ARM_FRICTION_LOSS_NM);
    SimConfig {
        joint_armature: armature,
        joint_damping: damping,
        joint_friction_loss: friction_loss,
        ..sim
    }
}

#[derive(Clone, Debug)]
pub struct EnvConfig {
    pub osc: OscConfig,
    pub gripper: GripperConfig,
    pub sim: SimConfig,
    /// Standard deviation of the start posture's gaussian noise, rad (robosuite: 0.02).
    pub joint_noise_rad: f64,
    pub reward_shaping: RewardShaping,
    pub reward_scale: f64,
    /// What an action's gripper value means (see [`GripperAction`]).
    pub gripper_action: GripperAction,
}

/// What the seventh action value (the gripper, -1 open .. +1 closed) commands.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum GripperAction {
    /// ds4d's: a finger-opening target proportional to the value (-1 fully open, +1 closed),
    /// reached as fast as the finger servo goes; a teleoperated pinch maps onto it directly.
    #[default]
    #[serde(rename = "target")]
    OpeningTarget,
    /// robosuite 1.5's Panda gripper (`PandaGripper.format_action`): only the value's sign
    /// counts; at every 2 ms substep the gripper's command moves
    /// [`ROBOSUITE_GRIPPER_SPEED_PER_SUBSTEP`] of its -1 .. +1 range toward closed (positive)
    /// or open (negative), and a zero holds it. A +0.1 closes fully within 8 control steps,
    /// and one step of a wrong sign moves the fingers' target by a quarter of the range.
    #[serde(rename = "robosuite")]
    Robosuite,
}

impl GripperAction {
    /// `"target"` or `"robosuite"`.
    pub fn from_name(name: &str) -> Option<GripperAction> {
        match name {
            "target" => Some(GripperAction::OpeningTarget),
            "robosuite" => Some(GripperAction::Robosuite),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            GripperAction::OpeningTarget => "target",
            GripperAction::Robosuite => "robosuite",
        }
    }
}

/// robosuite's `PandaGripper.speed`: the share of the command's range moved per substep.
pub const ROBOSUITE_GRIPPER_SPEED_PER_SUBSTEP: f64 = 0.01;

impl Default for EnvConfig {
    fn default() -> Self {
        // two solver substeps per 2 ms step: 34 us instead of 57 us per physics step, at the
        // price of a 0.03 mm stand-off in a 20 N pinch (the sim's measured trade-off). One
        // substep (even with two Gauss-Seidel sweeps) is not enough for 200 Hz contacts at 2 ms:
        // cans and nuts were flung at 50 m/s in 3 of 30 scripted episodes
        let model = Model::panda_full9();
        let sim = robosuite_panda_joints(
            SimConfig {
                solver_iterations: 2,
                ..SimConfig::default()
            },
            &model,
        );
        let armature = sim.armature_for(&model);
        let osc = OscConfig {
            joint_armature: armature[..ARM_DOF].to_vec(),
            ..OscConfig::default()
        };
        Self {
            osc,
            gripper: GripperConfig::default(),
            sim,
            joint_noise_rad: 0.02,
            reward_shaping: RewardShaping::Shaped,
            reward_scale: 1.0,
            gripper_action: GripperAction::OpeningTarget,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("simulation: {0}")]
    Sim(#[from] SimError),
    #[error("placement: {0}")]
    Placement(String),
    #[error("controller: {0}")]
    Control(#[from] crate::control::ControlError),
    #[error("invalid action: {0}")]
    InvalidAction(String),
    #[error("the state vector has {got} values, this task's world has {expected}")]
    StateLength { got: usize, expected: usize },
}

/// What a step produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepInfo {
    pub reward: f64,
    /// The success check holds now.
    pub success: bool,
    /// The success check has held for the task's `success_hold_steps` in a row.
    pub success_held: bool,
    /// The horizon was reached.
    pub horizon_reached: bool,
    /// The simulation diverged during this step; the episode was reset to its seed.
    pub diverged: bool,
}

/// One task's environment.
pub struct Env {
    spec: TaskSpec,
    config: EnvConfig,
    model: Model,
    world: World,
    handles: SceneHandles,
    layout: Layout,
    osc: OperationalSpaceController,
    gripper: GripperController,
    success: SuccessTracker,
    seed: u64,
    steps: usize,
    /// Target finger opening, m.
    gripper_width_m: f64,
    /// `GripperAction::Robosuite`: the sign of the last action's gripper value (np.sign: 0
    /// holds), and the command it integrates (-1 open .. +1 closed; robosuite's
    /// `current_action`).
    gripper_action_sign: f64,
    gripper_integrated: f64,
    last_action_abs: [f64; 7],
    efforts: Vec<f64>,
    obs: Observations,
    /// Physics substeps since `begin_control_step`.
    control_substeps: usize,
    /// The simulation diverged in the current control step.
    control_step_diverged: bool,
    /// Divergences seen since this env was made (each one reset the episode).
    pub divergences: usize,
}

impl std::fmt::Debug for Env {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Env")
            .field("task", &self.spec.name)
            .field("seed", &self.seed)
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

/// Keeps the start-posture noise independent of the placement draws of the same seed.
const START_NOISE_STREAM: u64 = 0x5eed_0f9a_1d00_0001;

/// robosuite's Panda gripper at reset: each finger 20.833 mm from the centre (its `init_qpos`),
/// a 41.7 mm opening.
pub const START_FINGER_Q_M: f64 = 0.020833;

/// The start posture for a seed: robosuite's joints plus gaussian noise, the fingers at
/// robosuite's start opening.
fn start_configuration(seed: u64, noise_rad: f64) -> Vec<f64> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ START_NOISE_STREAM);
    let normal = Normal::new(0.0, noise_rad.max(0.0))
        .unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("zero std is valid"));
    let mut q: Vec<f64> = PANDA_REST_POSTURE
        .iter()
        .map(|q| q + normal.sample(&mut rng))
        .collect();
    q.extend([START_FINGER_Q_M, START_FINGER_Q_M]);
    q
}

impl Env {
    pub fn new(spec: TaskSpec, config: EnvConfig, seed: u64) -> Result<Env, EnvError> {
        let model = Model::panda_full9();
        let layout = sample_layout(&spec, seed).map_err(|e| EnvError::Placement(e.to_string()))?;
        let (world, handles) = build::build_world(&model, &config.sim, &spec, &layout)?;
        let mut osc = OperationalSpaceController::new(model.clone(), config.osc.clone())?;
        osc.set_world_from_base(spec.robot.world_from_base)?;
        let gripper = GripperController::new(config.gripper.clone());
        let success = SuccessTracker::new(&spec);
        let obs = Observations::new(&spec);
        let mut env = Env {
            spec,
            config,
            model,
            world,
            handles,
            layout,
            osc,
            gripper,
            success,
            seed,
            steps: 0,
            gripper_width_m: 0.08,
            gripper_action_sign: 0.0,
            gripper_integrated: 0.0,
            last_action_abs: [0.0; 7],
            efforts: vec![0.0; 9],
            obs,
            control_substeps: 0,
            control_step_diverged: false,
            divergences: 0,
        };
        env.reset(seed)?;
        Ok(env)
    }

    /// Starts a new episode: objects placed for `seed`, the robot at its noisy start posture.
    pub fn reset(&mut self, seed: u64) -> Result<(), EnvError> {
        if seed != self.seed || self.steps > 0 || self.world.divergence().is_some() {
            self.layout =
                sample_layout(&self.spec, seed).map_err(|e| EnvError::Placement(e.to_string()))?;
            let (world, handles) =
                build::build_world(&self.model, &self.config.sim, &self.spec, &self.layout)?;
            self.world = world;
            self.handles = handles;
        }
        self.seed = seed;
        let q = start_configuration(seed, self.config.joint_noise_rad);
        self.world.set_robot_state(&q, &[0.0; 9])?;
        self.osc.clear_goal();
        // robosuite pulls the null space toward the episode's own (noisy) start joints
        let mut start_arm = [0.0; ARM_DOF];
        start_arm.copy_from_slice(&q[..ARM_DOF]);
        self.osc.set_rest_posture(start_arm)?;
        // the fingers hold their start opening until the first action
        self.gripper_width_m = 2.0 * START_FINGER_Q_M;
        self.gripper_action_sign = 0.0;
        self.gripper_integrated = self.gripper.action_from_width(self.gripper_width_m);
        self.success.reset();
        self.steps = 0;
        self.control_substeps = 0;
        self.control_step_diverged = false;
        let world_from_ee = self.osc.ee_pose(&q)?;
        let gripper = self.gripper.action_from_width(self.gripper_width_m);
        self.last_action_abs = absolute_action(&world_from_ee, gripper);
        self.obs.update(&self.world, &self.spec, &self.handles)?;
        Ok(())
    }

    pub fn spec(&self) -> &TaskSpec {
        &self.spec
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// What this env's actions' gripper value means.
    pub fn gripper_action(&self) -> GripperAction {
        self.config.gripper_action
    }

    pub fn steps(&self) -> usize {
        self.steps
    }

    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    pub fn observations(&self) -> &Observations {
        &self.obs
    }

    /// The sim handles of the task's bodies and joints.
    pub fn handles(&self) -> &SceneHandles {
        &self.handles
    }

    /// Holds an effort (N m for a hinge) on a task joint (the door's hinge or latch) from the
    /// next physics step on, until replaced (0 removes it) or the episode is reset.
    pub fn set_joint_effort(&mut self, joint: JointId, effort: f64) -> Result<(), EnvError> {
        let &(handle, index) = self
            .handles
            .joints
            .get(joint.0)
            .ok_or_else(|| EnvError::InvalidAction(format!("no task joint {}", joint.0)))?;
        Ok(self.world.set_articulated_effort(handle, index, effort)?)
    }

    /// The gripper frame (the controlled point, robosuite's grip site) in the world.
    pub fn world_from_gripper(&self) -> Se3 {
        self.obs.world_from_gripper
    }

    /// The gripper frame in the world now, from the current joint positions (within a control
    /// step `world_from_gripper` is still the observation from the step's start).
    pub fn measured_world_from_gripper(&mut self) -> Result<Se3, EnvError> {
        Ok(self.osc.ee_pose(self.world.robot_q())?)
    }

    /// The force the simulation put on the robot's hand and fingers in the last physics step
    /// (world frame, N), for force feedback: the normal contact forces from everything but a
    /// grasped object, plus the weight of each grasped free object (held between both fingers;
    /// the squeeze itself cancels between them). A door handle in the grasp is a contact like
    /// any other. Friction on the hand is not included (Rapier reports contact impulses along
    /// the normal only).
    pub fn gripper_feedback_force_world(&self) -> nalgebra::Vector3<f64> {
        const HAND_BODY: usize = 7;
        let fingers = [LEFT_FINGER_BODY, RIGHT_FINGER_BODY];
        let touched_by = |finger: usize| {
            self.world
                .touching(SimBody::Robot(finger))
                .unwrap_or_default()
        };
        let (left, right) = (touched_by(fingers[0]), touched_by(fingers[1]));
        let grasped: Vec<crate::sim::ObjectHandle> = left
            .iter()
            .filter(|b| right.contains(b))
            .filter_map(|b| match b {
                SimBody::Object(h) if self.world.object_is_free(*h).unwrap_or(false) => Some(*h),
                _ => None,
            })
            .collect();
        let mut total = nalgebra::Vector3::zeros();
        for body in [HAND_BODY, fingers[0], fingers[1]] {
            for (by, force) in self
                .world
                .contact_forces_on(SimBody::Robot(body))
                .unwrap_or_default()
            {
                match by {
                    SimBody::Robot(_) => {}
                    SimBody::Object(h) if grasped.contains(&h) => {}
                    SimBody::Object(_) => total += force,
                }
            }
        }
        let gravity = self.config.sim.gravity_world_mps2;
        for h in grasped {
            total += gravity * self.world.object_mass_kg(h).unwrap_or(0.0);
        }
        total
    }

    /// The last action as an absolute pose: goal position (3), goal axis-angle (3), gripper.
    pub fn last_action_abs(&self) -> [f64; 7] {
        self.last_action_abs
    }

    /// The normalised delta action that commands `world_from_gripper_goal` from the current
    /// pose (clipped to [-1, 1]: a goal further than one step away is approached step by step),
    /// the gripper opening `gripper` as this env's rule's action (`gripper_action_toward`).
    pub fn delta_action_toward(&self, world_from_gripper_goal: &Se3, gripper: f64) -> [f64; 7] {
        let current = self.obs.world_from_gripper;
        let c = &self.config.osc;
        let dp =
            (world_from_gripper_goal.translation - current.translation) / c.max_delta_position_m;
        let dr = matrix_to_axis_angle(
            &(world_from_gripper_goal.rotation * current.rotation.transpose()),
        ) / c.max_delta_rotation_rad;
        let clip = |x: f64| x.clamp(-1.0, 1.0);
        [
            clip(dp.x),
            clip(dp.y),
            clip(dp.z),
            clip(dr.x),
            clip(dr.y),
            clip(dr.z),
            self.gripper_action_toward(gripper),
        ]
    }

    /// The action's gripper value for the opening `target` (an action value, -1 open .. +1
    /// closed) under this env's rule: the target itself with [`GripperAction::OpeningTarget`];
    /// with [`GripperAction::Robosuite`] robosuite's grasp toggle, the target's sign (+1 closes,
    /// -1 opens fully, 0 holds), as robosuite's keyboard and SpaceMouse record it. A partial
    /// opening becomes a full one: a hold (0) in the data would teach a policy outputs near 0,
    /// whose signs are noise, and every such step moves the fingers a quarter of the range. A
    /// scripted expert written for opening targets acts through this under either rule; a
    /// non-finite target gives 0.
    pub fn gripper_action_toward(&self, target: f64) -> f64 {
        if !target.is_finite() {
            return 0.0;
        }
        let target = target.clamp(-1.0, 1.0);
        match self.config.gripper_action {
            GripperAction::OpeningTarget => target,
            // np.sign
            GripperAction::Robosuite if target == 0.0 => 0.0,
            GripperAction::Robosuite => target.signum(),
        }
    }

    /// The action's gripper value for a finger opening `width_m` (m; a master's pinch) under
    /// this env's rule: the opening as an opening target ([`GripperAction::OpeningTarget`],
    /// clamped to the gripper's range), or robosuite's grasp toggle ([`GripperAction::Robosuite`]:
    /// +1 below half the range, -1 from half open on), as `set_goal_now` applies it. A
    /// non-finite width gives 0 (a hold under robosuite's rule).
    pub fn gripper_action_for_width(&self, width_m: f64) -> f64 {
        if !width_m.is_finite() {
            return 0.0;
        }
        match self.config.gripper_action {
            GripperAction::Robosuite if width_m < 0.5 * self.config.gripper.max_width_m => 1.0,
            GripperAction::Robosuite => -1.0,
            GripperAction::OpeningTarget => self
                .gripper
                .action_from_width(width_m.clamp(0.0, self.config.gripper.max_width_m)),
        }
    }

    /// One control step: the action sets the goal, then 25 physics substeps with the
    /// controllers recomputing torques at each. A diverged simulation resets the episode.
    ///
    /// The same as `begin_control_step(action)`, 25 `physics_substep()` calls and
    /// `end_control_step()`; a caller that sets a new goal at every substep (teleoperation)
    /// uses those directly.
    pub fn step(&mut self, action: &Action) -> Result<StepInfo, EnvError> {
        self.begin_control_step(action)?;
        for _ in 0..SUBSTEPS_PER_CONTROL_STEP {
            if !self.physics_substep() {
                break;
            }
        }
        self.end_control_step()
    }

    /// Starts a control step: the action sets the goal and the gripper target (as `step`
    /// does), and the substep count restarts. The observation stays the one from the start of
    /// the step until `end_control_step`. A refused action changes nothing.
    pub fn begin_control_step(&mut self, action: &Action) -> Result<(), EnvError> {
        let gripper_command = match *action {
            Action::Delta(a) => {
                if a.iter().any(|x| !x.is_finite()) {
                    return Err(EnvError::InvalidAction("delta action is not finite".into()));
                }
                let q = self.world.robot_q();
                let goal = self
                    .osc
                    .set_goal_from_delta_action(q, &[a[0], a[1], a[2], a[3], a[4], a[5]])?;
                self.last_action_abs = absolute_action(&goal, a[6]);
                a[6]
            }
            Action::Absolute {
                world_from_gripper_goal,
                gripper,
            } => {
                if !gripper.is_finite() {
                    return Err(EnvError::InvalidAction(
                        "gripper command is not finite".into(),
                    ));
                }
                self.osc
                    .set_goal(world_from_gripper_goal)
                    .map_err(|e| EnvError::InvalidAction(e.to_string()))?;
                self.last_action_abs = absolute_action(&world_from_gripper_goal, gripper);
                gripper
            }
        };
        match self.config.gripper_action {
            GripperAction::OpeningTarget => {
                self.gripper_width_m = self.gripper.width_from_action(gripper_command);
            }
            // np.sign: a zero holds (f64::signum would give +1)
            GripperAction::Robosuite => {
                self.gripper_action_sign = if gripper_command == 0.0 {
                    0.0
                } else {
                    gripper_command.signum()
                };
            }
        }
        self.control_substeps = 0;
        self.control_step_diverged = false;
        Ok(())
    }

    /// Replaces the goal within a control step (teleoperation: the newest master target at
    /// every physics substep): the gripper frame's world goal and the finger opening (m,
    /// clamped to the gripper's range). The last absolute action follows it. A non-finite goal
    /// or width is refused and the previous goal stays.
    ///
    /// Under [`GripperAction::Robosuite`] the opening is robosuite's grasp toggle instead: an
    /// opening below half the range closes (+1), the rest opens (-1), from this substep on,
    /// integrated as a sign action is; the last absolute action carries the sign.
    pub fn set_goal_now(
        &mut self,
        world_from_gripper_goal: &Se3,
        gripper_width_m: f64,
    ) -> Result<(), EnvError> {
        if !gripper_width_m.is_finite() {
            return Err(EnvError::InvalidAction(
                "gripper width is not finite".into(),
            ));
        }
        self.osc
            .set_goal(*world_from_gripper_goal)
            .map_err(|e| EnvError::InvalidAction(e.to_string()))?;
        if self.config.gripper_action == GripperAction::Robosuite {
            let toggle = self.gripper_action_for_width(gripper_width_m);
            self.gripper_action_sign = toggle;
            self.last_action_abs = absolute_action(world_from_gripper_goal, toggle);
            return Ok(());
        }
        self.gripper_width_m = gripper_width_m.clamp(0.0, self.config.gripper.max_width_m);
        let gripper = self.gripper.action_from_width(self.gripper_width_m);
        // an explicit opening holds; a later action integrates from it
        self.gripper_integrated = gripper;
        self.gripper_action_sign = 0.0;
        self.last_action_abs = absolute_action(world_from_gripper_goal, gripper);
        Ok(())
    }

    /// One 2 ms physics substep with the controllers tracking the current goal. Returns false
    /// (and does nothing) once the simulation diverged in this control step; the divergence is
    /// handled (episode reset, reported) by `end_control_step`.
    pub fn physics_substep(&mut self) -> bool {
        if self.control_step_diverged {
            return false;
        }
        if let Err(error) = self.substep() {
            tracing::warn!(task = %self.spec.name, seed = self.seed, step = self.steps, %error, "simulation diverged; resetting the episode");
            self.control_step_diverged = true;
            return false;
        }
        self.control_substeps += 1;
        true
    }

    /// Physics substeps run since `begin_control_step`.
    pub fn substeps_in_control_step(&self) -> usize {
        self.control_substeps
    }

    /// The gripper target (finger opening, m) the controller tracks now.
    pub fn gripper_target_width_m(&self) -> f64 {
        self.gripper_width_m
    }

    /// Ends the control step (whatever number of substeps ran): observation, reward, success,
    /// horizon. After a divergence the episode is reset to its seed and reported.
    pub fn end_control_step(&mut self) -> Result<StepInfo, EnvError> {
        if self.control_step_diverged {
            self.control_step_diverged = false;
            self.control_substeps = 0;
            self.divergences += 1;
            let seed = self.seed;
            self.steps = 1;
            self.reset(seed)?;
            return Ok(StepInfo {
                reward: 0.0,
                success: false,
                success_held: false,
                horizon_reached: false,
                diverged: true,
            });
        }
        self.control_substeps = 0;
        self.steps += 1;
        self.obs.update(&self.world, &self.spec, &self.handles)?;
        let scene = self.scene();
        let success = self.spec.is_success(&scene);
        let reward = self
            .spec
            .reward(&scene, self.config.reward_shaping, self.config.reward_scale);
        let success_held = self.success.update(success);
        Ok(StepInfo {
            reward,
            success,
            success_held,
            horizon_reached: self.steps >= self.spec.horizon_steps as usize,
            diverged: false,
        })
    }

    fn substep(&mut self) -> Result<(), EnvError> {
        if self.config.gripper_action == GripperAction::Robosuite {
            self.gripper_integrated = (self.gripper_integrated
                + ROBOSUITE_GRIPPER_SPEED_PER_SUBSTEP * self.gripper_action_sign)
                .clamp(-1.0, 1.0);
            self.gripper_width_m = self.gripper.width_from_action(self.gripper_integrated);
        }
        let q = self.world.robot_q();
        let qd = self.world.robot_qd();
        let torques = *self.osc.compute_torques(q, qd)?;
        let fingers = self
            .gripper
            .finger_forces(self.gripper_width_m, [q[7], q[8]]);
        self.efforts[..ARM_DOF].copy_from_slice(&torques);
        self.efforts[7] = fingers[0];
        self.efforts[8] = fingers[1];
        self.world.set_joint_efforts(&self.efforts)?;
        self.world.step()?;
        Ok(())
    }

    /// The full state (the world's physics state) as a flat vector.
    pub fn state(&self) -> Vec<f64> {
        self.world.state()
    }

    /// Restores a state from `state()` of this task and seed exactly.
    pub fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        let expected = self.world.state_len();
        if state.len() != expected {
            return Err(EnvError::StateLength {
                got: state.len(),
                expected,
            });
        }
        self.world.set_state(state)?;
        self.osc.clear_goal();
        self.obs.update(&self.world, &self.spec, &self.handles)?;
        Ok(())
    }

    /// The task's view of the world (success, reward, `object` observation).
    pub fn scene(&self) -> EnvScene<'_> {
        EnvScene {
            world: &self.world,
            handles: &self.handles,
            world_from_gripper: self.obs.world_from_gripper,
        }
    }

    pub fn is_success(&self) -> bool {
        self.spec.is_success(&self.scene())
    }
}

fn absolute_action(world_from_gripper: &Se3, gripper: f64) -> [f64; 7] {
    let p = world_from_gripper.translation;
    let r = matrix_to_axis_angle(&world_from_gripper.rotation);
    [p.x, p.y, p.z, r.x, r.y, r.z, gripper.clamp(-1.0, 1.0)]
}

/// The goal pose an absolute action vector (`actions_abs` row) commands.
pub fn pose_from_absolute_action(action_abs: &[f64; 7]) -> Se3 {
    let r = nalgebra::Vector3::new(action_abs[3], action_abs[4], action_abs[5]);
    Se3::new(
        axis_angle_to_matrix(&r),
        nalgebra::Vector3::new(action_abs[0], action_abs[1], action_abs[2]),
    )
}

/// `TaskScene` over a world: index lookups into the handles built with it.
#[derive(Debug)]
pub struct EnvScene<'a> {
    world: &'a World,
    handles: &'a SceneHandles,
    world_from_gripper: Se3,
}

const LEFT_FINGER_BODY: usize = 8;
const RIGHT_FINGER_BODY: usize = 9;

impl TaskScene for EnvScene<'_> {
    fn world_from_body(&self, body: BodyId) -> Se3 {
        let handle = self.handles.bodies[body.0];
        let world_from_frame = self.world.object_pose(handle).unwrap_or_default();
        world_from_frame * self.handles.joint_frame_from_link[body.0]
    }

    fn world_from_gripper(&self) -> Se3 {
        self.world_from_gripper
    }

    fn in_contact(&self, a: BodyId, b: BodyId) -> bool {
        let (a, b) = (
            SimBody::Object(self.handles.bodies[a.0]),
            SimBody::Object(self.handles.bodies[b.0]),
        );
        self.world.in_contact(a, b).unwrap_or(false)
    }

    fn is_grasped(&self, body: BodyId) -> bool {
        let object = SimBody::Object(self.handles.bodies[body.0]);
        let left = self
            .world
            .in_contact(SimBody::Robot(LEFT_FINGER_BODY), object)
            .unwrap_or(false);
        let right = self
            .world
            .in_contact(SimBody::Robot(RIGHT_FINGER_BODY), object)
            .unwrap_or(false);
        left && right
    }

    fn joint_position_rad(&self, joint: JointId) -> f64 {
        let (handle, index) = self.handles.joints[joint.0];
        self.world
            .articulated_joint(handle, index)
            .map_or(0.0, |(q, _)| q)
    }
}
