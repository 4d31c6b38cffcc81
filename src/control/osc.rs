//! Operational-space pose control with robosuite OSC_POSE semantics, computed from our own
//! Featherstone quantities (CRBA, RNEA, frame Jacobian): task-space PD decoupled through the
//! task-space inertia, null-space posture PD, gravity and Coriolis compensation, torque limits.

use nalgebra::{Matrix3, Matrix6, SMatrix, SVector, Vector3, Vector6};

use crate::model::algo::{self, ReferenceFrame};
use crate::model::{Data, Model};
use crate::spatial::{Se3, axis_angle_to_matrix, orientation_error};

/// Number of arm joints the controller drives: the model's first `ARM_DOF` DoF. Any further DoF
/// (the Panda's fingers) enter the dynamics at their current q, v but are driven elsewhere.
pub const ARM_DOF: usize = 7;

type ArmVector = SVector<f64, ARM_DOF>;
type ArmMatrix = SMatrix<f64, ARM_DOF, ARM_DOF>;
type ArmJacobian = SMatrix<f64, 6, ARM_DOF>;

/// robosuite's start posture for the Panda (rad).
pub const PANDA_REST_POSTURE: [f64; ARM_DOF] = [
    0.0,
    std::f64::consts::PI / 16.0,
    0.0,
    -std::f64::consts::FRAC_PI_2 - std::f64::consts::FRAC_PI_3,
    0.0,
    std::f64::consts::PI - 0.2,
    std::f64::consts::FRAC_PI_4,
];

/// Which task-space inertia turns the desired ee accelerations into a wrench.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TaskInertia {
    /// The full 6x6 Lambda = (J M^-1 J^T)^-1: position and orientation dynamics decouple exactly,
    /// so each follows its critically damped PD. Near the edge of the workspace Lambda^-1 is
    /// nearly singular and Lambda's largest direction grows without bound: asked for a pose
    /// just out of reach, the arm swings between its torque limits.
    Full,
    /// robosuite's `uncouple_pos_ori=True` (its Panda default, and the default here): separate
    /// 3x3 inverses of Lambda^-1's diagonal blocks. It ignores the position/orientation cross
    /// terms, so a 2 cm step overshoots by 2.8 mm and tilts the gripper by 0.02 rad, but each
    /// block stays well conditioned where the full matrix is not: asked for a pose out of reach,
    /// the arm settles where robosuite's does (within 2 mm) with its torques inside the limits.
    BlockDiagonal,
}

/// Gains and limits; the defaults are robosuite's OSC_POSE defaults (kp 150, critical damping,
/// null-space kp 10, 0.05 m / 0.5 rad per delta step, the block-diagonal task inertia).
#[derive(Clone, Debug, PartialEq)]
pub struct OscConfig {
    /// Task-space stiffness for position (1/s^2: force = Lambda * kp * error).
    pub kp_position: f64,
    /// Task-space stiffness for orientation (1/s^2).
    pub kp_orientation: f64,
    /// Damping ratio: kd = 2 sqrt(kp) * damping_ratio.
    pub damping_ratio: f64,
    /// Null-space posture stiffness (1/s^2) and damping (1/s).
    pub kp_null: f64,
    pub kd_null: f64,
    /// Posture the null-space PD pulls toward (rad).
    pub rest_posture: [f64; ARM_DOF],
    /// How the task-space PD is scaled by the task-space inertia.
    pub task_inertia: TaskInertia,
    /// Largest goal step a delta action of 1 commands: metres and radians per control step.
    pub max_delta_position_m: f64,
    pub max_delta_rotation_rad: f64,
    /// The PD sees at most this much error (m, rad): a far goal is approached at the speed a
    /// goal this far away would give, so the torques stay inside their limits and the dynamics
    /// stay consistent. robosuite's delta actions never exceed it (0.05 m, 0.5 rad per step).
    pub max_position_error_m: f64,
    pub max_orientation_error_rad: f64,
    /// Reflected rotor inertia per arm joint (kg m^2), added to the mass matrix's diagonal so the
    /// controller's dynamics match a simulator (or robot) that models it. Empty: none.
    pub joint_armature: Vec<f64>,
    /// The controlled frame (the gripper's tool centre point).
    pub ee_frame: String,
}

impl Default for OscConfig {
    fn default() -> Self {
        Self {
            kp_position: 150.0,
            kp_orientation: 150.0,
            damping_ratio: 1.0,
            kp_null: 10.0,
            kd_null: 2.0 * 10f64.sqrt(),
            rest_posture: PANDA_REST_POSTURE,
            task_inertia: TaskInertia::BlockDiagonal,
            max_delta_position_m: 0.05,
            max_delta_rotation_rad: 0.5,
            max_position_error_m: 0.05,
            max_orientation_error_rad: 0.5,
            joint_armature: Vec::new(),
            ee_frame: crate::model::GRIP_SITE_FRAME.into(),
        }
    }
}

/// Why no torque could be computed. Never a panic: the caller holds or resets.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    #[error("model has {0} DoF; the controller needs at least {ARM_DOF}")]
    TooFewDof(usize),
    #[error("no frame '{0}' in the model")]
    UnknownFrame(String),
    #[error("{what} has {got} entries, expected {expected}")]
    WrongLength {
        what: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("{0} is not finite")]
    NonFinite(&'static str),
    #[error("joint-space inertia is not positive definite")]
    SingularInertia,
}

/// What the controller saw and aimed for at its last torque computation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OscState {
    pub world_from_ee: Se3,
    pub world_from_ee_goal: Se3,
    /// Linear (m/s) and angular (rad/s) velocity of the ee frame, world axes.
    pub ee_linear_velocity: Vector3<f64>,
    pub ee_angular_velocity: Vector3<f64>,
    /// goal - current position, m; orientation error (robosuite's), rad.
    pub position_error: Vector3<f64>,
    pub orientation_error: Vector3<f64>,
}

/// The controller: owns its model copy and scratch, so a call allocates nothing.
#[derive(Clone, Debug)]
pub struct OperationalSpaceController {
    model: Model,
    data: Data,
    ee_frame_id: usize,
    config: OscConfig,
    torque_limits: ArmVector,
    /// Where the model's root (the robot base) stands in the world.
    world_from_base: Se3,
    /// The goal, expressed in the base frame (the frame the algorithms work in).
    base_from_ee_goal: Option<Se3>,
    torques: [f64; ARM_DOF],
    state: Option<OscState>,
}

fn check_finite(values: &[f64], what: &'static str) -> Result<(), ControlError> {
    if values.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(ControlError::NonFinite(what))
    }
}

impl OperationalSpaceController {
    /// A controller for `model`'s first seven DoF (torque limits from the URDF).
    pub fn new(model: Model, config: OscConfig) -> Result<Self, ControlError> {
        if model.nv < ARM_DOF {
            return Err(ControlError::TooFewDof(model.nv));
        }
        let ee_frame_id = model
            .frame_index(&config.ee_frame)
            .ok_or_else(|| ControlError::UnknownFrame(config.ee_frame.clone()))?;
        if config
            .joint_armature
            .iter()
            .any(|a| !a.is_finite() || *a < 0.0)
        {
            return Err(ControlError::NonFinite(
                "joint_armature (must be finite and >= 0)",
            ));
        }
        let torque_limits = ArmVector::from_fn(|i, _| model.joints[i].effort_limit);
        let data = Data::new(&model);
        Ok(Self {
            model,
            data,
            ee_frame_id,
            config,
            torque_limits,
            world_from_base: Se3::identity(),
            base_from_ee_goal: None,
            torques: [0.0; ARM_DOF],
            state: None,
        })
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    pub fn config(&self) -> &OscConfig {
        &self.config
    }

    /// The goal in the world frame.
    pub fn goal(&self) -> Option<Se3> {
        self.base_from_ee_goal.map(|g| self.world_from_base * g)
    }

    /// Places the robot base in the world (identity by default). Goals and reported poses are in
    /// the world frame; a goal already set keeps its world placement.
    pub fn set_world_from_base(&mut self, world_from_base: Se3) -> Result<(), ControlError> {
        if !world_from_base.is_finite() {
            return Err(ControlError::NonFinite("world_from_base"));
        }
        let goal = self.goal();
        self.world_from_base = world_from_base;
        if let Some(goal) = goal {
            self.base_from_ee_goal = Some(world_from_base.inverse() * goal);
        }
        Ok(())
    }

    pub fn world_from_base(&self) -> Se3 {
        self.world_from_base
    }

    /// Sets the posture the null-space PD pulls toward (robosuite: the episode's start joints,
    /// its `initial_joint`, noise included). Non-finite values are refused.
    pub fn set_rest_posture(&mut self, rest_posture: [f64; ARM_DOF]) -> Result<(), ControlError> {
        if rest_posture.iter().any(|q| !q.is_finite()) {
            return Err(ControlError::NonFinite("rest_posture"));
        }
        self.config.rest_posture = rest_posture;
        Ok(())
    }

    /// Forgets the goal: the next `compute_torques` holds the pose it finds.
    pub fn clear_goal(&mut self) {
        self.base_from_ee_goal = None;
    }

    /// State at the last `compute_torques` call.
    pub fn last_state(&self) -> Option<OscState> {
        self.state
    }

    fn check_q(&self, q: &[f64]) -> Result<(), ControlError> {
        if q.len() != self.model.nv {
            return Err(ControlError::WrongLength {
                what: "q",
                got: q.len(),
                expected: self.model.nv,
            });
        }
        check_finite(q, "q")
    }

    /// Placement of the ee frame in the world for configuration `q`.
    pub fn ee_pose(&mut self, q: &[f64]) -> Result<Se3, ControlError> {
        self.check_q(q)?;
        algo::forward_kinematics(&self.model, &mut self.data, q);
        let frame = &self.model.frames[self.ee_frame_id];
        Ok(self.world_from_base * self.data.world_from_body[frame.body] * frame.body_from_frame)
    }

    /// Absolute goal: the ee frame's desired placement in the world.
    pub fn set_goal(&mut self, world_from_ee_goal: Se3) -> Result<(), ControlError> {
        if !world_from_ee_goal.is_finite() {
            return Err(ControlError::NonFinite("goal pose"));
        }
        self.base_from_ee_goal = Some(self.world_from_base.inverse() * world_from_ee_goal);
        Ok(())
    }

    /// The world-frame goal a robosuite delta action commands from configuration `q`: each entry
    /// clipped to [-1, 1], then scaled to at most `max_delta_position_m` / `max_delta_rotation_rad`
    /// (world axes); goal position = current + dp, goal orientation = exp(dr) * current.
    pub fn goal_from_delta_action(
        &mut self,
        q: &[f64],
        action: &[f64; 6],
    ) -> Result<Se3, ControlError> {
        check_finite(action, "delta action")?;
        let current = self.ee_pose(q)?;
        let a = action.map(|x| x.clamp(-1.0, 1.0));
        let dp = Vector3::new(a[0], a[1], a[2]) * self.config.max_delta_position_m;
        let dr = Vector3::new(a[3], a[4], a[5]) * self.config.max_delta_rotation_rad;
        Ok(Se3::new(
            axis_angle_to_matrix(&dr) * current.rotation,
            current.translation + dp,
        ))
    }

    /// `goal_from_delta_action` and make it the goal.
    pub fn set_goal_from_delta_action(
        &mut self,
        q: &[f64],
        action: &[f64; 6],
    ) -> Result<Se3, ControlError> {
        let goal = self.goal_from_delta_action(q, action)?;
        self.set_goal(goal)?;
        Ok(goal)
    }

    /// Arm joint torques (N m) toward the goal for state (q, v) of all nv DoF. Without a goal the
    /// controller holds the current pose.
    pub fn compute_torques(
        &mut self,
        q: &[f64],
        v: &[f64],
    ) -> Result<&[f64; ARM_DOF], ControlError> {
        self.check_q(q)?;
        if v.len() != self.model.nv {
            return Err(ControlError::WrongLength {
                what: "v",
                got: v.len(),
                expected: self.model.nv,
            });
        }
        check_finite(v, "v")?;
        let model = &self.model;
        let data = &mut self.data;
        // model quantities: M, C v + g, the ee frame's Jacobian (world axes at the ee origin)
        algo::crba(model, data, q);
        algo::nonlinear_effects(model, data, q, v);
        algo::compute_frame_jacobian(
            model,
            data,
            q,
            self.ee_frame_id,
            ReferenceFrame::LocalWorldAligned,
        );
        // the algorithms work in the base frame (the model's root)
        let base_from_ee = data.world_from_frame[self.ee_frame_id];
        let goal = *self.base_from_ee_goal.get_or_insert(base_from_ee);
        let mut mass = ArmMatrix::from_fn(|r, c| data.mass_matrix[(r, c)]);
        for (i, armature) in self.config.joint_armature.iter().take(ARM_DOF).enumerate() {
            mass[(i, i)] += armature;
        }
        let jacobian = ArmJacobian::from_fn(|r, c| data.jacobian[(r, c)]);
        let v_arm = ArmVector::from_fn(|r, _| v[r]);
        let q_arm = ArmVector::from_fn(|r, _| q[r]);
        let ee_twist: Vector6<f64> = jacobian * v_arm;
        // task-space inertia: Lambda^-1 = J M^-1 J^T
        let cholesky = mass.cholesky().ok_or(ControlError::SingularInertia)?;
        let m_inv_jt: SMatrix<f64, ARM_DOF, 6> = cholesky.solve(&jacobian.transpose());
        let lambda_inv: Matrix6<f64> = jacobian * m_inv_jt;
        let lambda_full = invert_spd6(&lambda_inv);
        // task-space PD
        let c = &self.config;
        let kd_position = 2.0 * c.kp_position.sqrt() * c.damping_ratio;
        let kd_orientation = 2.0 * c.kp_orientation.sqrt() * c.damping_ratio;
        let position_error = goal.translation - base_from_ee.translation;
        let rotation_error = orientation_error(&goal.rotation, &base_from_ee.rotation);
        let linear_velocity = Vector3::new(ee_twist[0], ee_twist[1], ee_twist[2]);
        let angular_velocity = Vector3::new(ee_twist[3], ee_twist[4], ee_twist[5]);
        let clamped_position_error = clamp_norm(position_error, c.max_position_error_m);
        let clamped_rotation_error = clamp_norm(rotation_error, c.max_orientation_error_rad);
        let desired_force = clamped_position_error * c.kp_position - linear_velocity * kd_position;
        let desired_torque =
            clamped_rotation_error * c.kp_orientation - angular_velocity * kd_orientation;
        let wrench: Vector6<f64> = if c.task_inertia == TaskInertia::BlockDiagonal {
            let lambda_position = invert_spd3(&lambda_inv.fixed_view::<3, 3>(0, 0).into_owned());
            let lambda_orientation = invert_spd3(&lambda_inv.fixed_view::<3, 3>(3, 3).into_owned());
            let f = lambda_position * desired_force;
            let t = lambda_orientation * desired_torque;
            Vector6::new(f.x, f.y, f.z, t.x, t.y, t.z)
        } else {
            lambda_full
                * Vector6::new(
                    desired_force.x,
                    desired_force.y,
                    desired_force.z,
                    desired_torque.x,
                    desired_torque.y,
                    desired_torque.z,
                )
        };
        // null space (Khatib): tau0 - J^T Jbar^T tau0 with the dynamically consistent inverse
        // Jbar = M^-1 J^T Lambda, so the posture torque accelerates no task coordinate
        let rest = ArmVector::from_column_slice(&c.rest_posture);
        let posture_torque = mass * ((rest - q_arm) * c.kp_null - v_arm * c.kd_null);
        let jbar: SMatrix<f64, ARM_DOF, 6> = m_inv_jt * lambda_full;
        let null_torque =
            posture_torque - jacobian.transpose() * (jbar.transpose() * posture_torque);
        let bias = ArmVector::from_fn(|r, _| data.nonlinear_effects[r]);
        let torque = jacobian.transpose() * wrench + null_torque + bias;
        for i in 0..ARM_DOF {
            let limit = self.torque_limits[i];
            self.torques[i] = torque[i].clamp(-limit, limit);
        }
        let world_from_base = &self.world_from_base;
        let to_world = &world_from_base.rotation;
        self.state = Some(OscState {
            world_from_ee: *world_from_base * base_from_ee,
            world_from_ee_goal: *world_from_base * goal,
            ee_linear_velocity: to_world * linear_velocity,
            ee_angular_velocity: to_world * angular_velocity,
            position_error: to_world * position_error,
            orientation_error: to_world * rotation_error,
        });
        Ok(&self.torques)
    }
}

fn clamp_norm(v: Vector3<f64>, max_norm: f64) -> Vector3<f64> {
    let norm = v.norm();
    if norm > max_norm {
        v * (max_norm / norm)
    } else {
        v
    }
}

/// Inverse of a symmetric positive-definite 3x3; near-singular blocks fall back to a damped
/// inverse (robosuite uses a pseudo-inverse there), so a singular arm pose gives bounded forces.
fn invert_spd3(m: &Matrix3<f64>) -> Matrix3<f64> {
    match m.cholesky() {
        Some(ch) if ch.l_dirty().diagonal().min() > 1e-6 => ch.inverse(),
        _ => (m + Matrix3::identity() * 1e-6)
            .try_inverse()
            .unwrap_or_else(Matrix3::zeros),
    }
}

fn invert_spd6(m: &Matrix6<f64>) -> Matrix6<f64> {
    match m.cholesky() {
        Some(ch) if ch.l_dirty().diagonal().min() > 1e-6 => ch.inverse(),
        _ => (m + Matrix6::identity() * 1e-6)
            .try_inverse()
            .unwrap_or_else(Matrix6::zeros),
    }
}
