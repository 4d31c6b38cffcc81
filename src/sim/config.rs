//! `SimConfig`: the physics settings of a `World` (time step, solver, contact stiffness, joint
//! armature/damping/friction, where the robot stands).

use nalgebra::Vector3;

use crate::model::{Joint, JointKind, Model};
use crate::spatial::Se3;

/// Settings for [`super::World::new`]. `Default` gives the values the tests were tuned with.
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    /// Physics step, seconds (robosuite: 0.002).
    pub timestep_secs: f64,
    /// Gravity in the world frame, m/s^2 (z up).
    pub gravity_world_mps2: Vector3<f64>,
    /// Placement of the robot's root link (`panda_link0`) in the world.
    pub world_from_robot_base: Se3,
    /// Per-DoF reflected rotor inertia (kg m^2 or kg), added to the mass-matrix diagonal.
    /// Empty: [`SimConfig::DEFAULT_ARM_ARMATURE`] on revolute joints and
    /// [`SimConfig::DEFAULT_FINGER_ARMATURE`] on prismatic ones.
    pub joint_armature: Vec<f64>,
    /// Per-DoF viscous damping (N m s/rad or N s/m), applied implicitly. Empty: the URDF's on
    /// revolute joints, [`SimConfig::DEFAULT_FINGER_DAMPING`] on prismatic ones.
    pub joint_damping: Vec<f64>,
    /// Per-DoF dry friction (N m or N). Empty: none.
    pub joint_friction_loss: Vec<f64>,
    /// Couple each `<mimic>` joint to its leader (the Panda's second finger follows the first,
    /// like the real gripper's rack).
    pub couple_mimic_joints: bool,
    /// Clip joint efforts to the model's effort limits (as robosuite does).
    pub clamp_efforts_to_limits: bool,
    /// Solver substeps per step (Rapier's `num_solver_iterations`). Each one rebuilds the
    /// multibodies' dense mass matrices and the contact constraints.
    pub solver_iterations: usize,
    /// Gauss-Seidel sweeps over the constraints inside each solver substep (Rapier's
    /// `num_internal_pgs_iterations`, default 1): convergence without another mass-matrix
    /// rebuild.
    pub pgs_iterations_per_substep: usize,
    /// Contact stiffness as a natural frequency, Hz, and its damping ratio (Rapier's soft
    /// contacts; its defaults are 30 Hz / 60 Hz against fixed bodies, with ratio 10).
    pub contact_natural_frequency_hz: f64,
    pub contact_damping_ratio: f64,
    /// Contacts are generated up to this separation, metres (Rapier's default 0.02). 1 cm is
    /// still five times the furthest a finger or object moves in a 2 ms step at 1 m/s, and it
    /// keeps the finger pads' speculative pairs with every part of a nut from costing more than
    /// a fifth of the step; at 5 mm nuts and cans were flung in 2 of 150 scripted episodes, at
    /// 7.5 mm a can in 1 of 300, at 1 cm none in 300.
    pub contact_prediction_distance_m: f64,
    /// Rapier's contact recycling: a pair whose relative pose moved less than 5 cm since its
    /// last full update keeps its old contact points. Faster (~20%), but the points go stale: a
    /// finger-cube pair first seen during the approach then carries the grasp on points from
    /// that moment (wrong grasp geometry, reported distances ~2 cm off). Keep it off for
    /// manipulation.
    pub contact_recycling: bool,
    /// Friction coefficient of the robot's collision shapes (finger pads excepted).
    pub robot_friction: f64,
    /// Friction coefficient of the finger pads (robosuite's Panda pads: 2.0; pairs take the
    /// larger coefficient, as in MuJoCo).
    pub finger_pad_friction: f64,
    /// Two bodies count as touching when some contact point is closer than this, metres.
    pub touch_distance_m: f64,
    /// A joint speed above this (rad/s or m/s), or an object speed above
    /// `max_object_speed_mps`, is reported as an exploded simulation.
    pub max_joint_speed: f64,
    pub max_object_speed_mps: f64,
}

impl SimConfig {
    /// Default armature of revolute (arm) joints, kg m^2: keeps the light wrist links stable with
    /// explicit PD at a 2 ms step.
    pub const DEFAULT_ARM_ARMATURE: f64 = 0.1;
    /// Default armature of prismatic (finger) joints, kg: with the bare 15 g fingers, Rapier's
    /// mass-scaled soft contacts let a 20 N pinch sink four times deeper.
    pub const DEFAULT_FINGER_ARMATURE: f64 = 0.1;
    /// Default damping of prismatic (finger) joints, N s/m: robosuite's Panda gripper's (its
    /// finger joints' `damping="100"`). The URDF's 0.3 leaves the P-controlled fingers (20 N
    /// limit, kp 2000 N/m, 0.115 kg with armature) at a damping ratio of 0.01: a half-open
    /// command swung them over the whole 0-40 mm range at 21 Hz without decaying. At 100 the
    /// fingers settle without overshoot (time constant kp / damping = 50 ms) and close at
    /// most 20 N / 100 N s/m = 0.2 m/s, robosuite's closing speed.
    pub const DEFAULT_FINGER_DAMPING: f64 = 100.0;

    /// Armature per DoF of `model`, resolving the empty default.
    pub fn armature_for(&self, model: &Model) -> Vec<f64> {
        per_dof_or_default(&self.joint_armature, model, |j| match j.kind {
            JointKind::Revolute => Self::DEFAULT_ARM_ARMATURE,
            JointKind::Prismatic => Self::DEFAULT_FINGER_ARMATURE,
        })
    }

    /// Damping per DoF of `model`, resolving the empty default (the URDF's on revolute joints,
    /// robosuite's finger damping on prismatic ones).
    pub fn damping_for(&self, model: &Model) -> Vec<f64> {
        per_dof_or_default(&self.joint_damping, model, |j| match j.kind {
            JointKind::Revolute => j.damping,
            JointKind::Prismatic => Self::DEFAULT_FINGER_DAMPING,
        })
    }

    /// Dry friction per DoF of `model`, resolving the empty default (none).
    pub fn friction_loss_for(&self, model: &Model) -> Vec<f64> {
        if self.joint_friction_loss.is_empty() {
            vec![0.0; model.nv]
        } else {
            self.joint_friction_loss.clone()
        }
    }
}

/// A per-DoF setting: `explicit` when given, else `default` of each joint (one DoF each).
fn per_dof_or_default(
    explicit: &[f64],
    model: &Model,
    default: impl Fn(&Joint) -> f64,
) -> Vec<f64> {
    if explicit.is_empty() {
        model.joints.iter().map(default).collect()
    } else {
        explicit.to_vec()
    }
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            timestep_secs: 0.002,
            gravity_world_mps2: Vector3::new(0.0, 0.0, -9.81),
            world_from_robot_base: Se3::identity(),
            joint_armature: Vec::new(),
            joint_damping: Vec::new(),
            joint_friction_loss: Vec::new(),
            couple_mimic_joints: true,
            clamp_efforts_to_limits: true,
            solver_iterations: 4,
            pgs_iterations_per_substep: 1,
            contact_natural_frequency_hz: 200.0,
            contact_damping_ratio: 10.0,
            contact_prediction_distance_m: 0.01,
            contact_recycling: false,
            robot_friction: 1.0,
            finger_pad_friction: 2.0,
            touch_distance_m: 0.001,
            max_joint_speed: 100.0,
            max_object_speed_mps: 50.0,
        }
    }
}
