//! robomimic's low-dimensional observations of the Panda and the task, computed from the world
//! after each control step with our own model (kinematics, Jacobian), in robosuite's conventions.

use std::collections::BTreeMap;

use nalgebra::{Matrix3, Quaternion, Vector3};

use super::build::SceneHandles;
use super::{EnvError, EnvScene};
use crate::model::algo::{self, ReferenceFrame};
use crate::model::{Data, JointKind, Model};
use crate::record::ObsValue;
use crate::sim::World;
use crate::spatial::{Se3, matrix_to_quaternion_wxyz};
use crate::tasks::TaskSpec;

/// The low-dim keys every task has, in robomimic's names, with `object` last.
pub const LOW_DIM_KEYS: [&str; 11] = [
    "robot0_joint_pos",
    "robot0_joint_pos_cos",
    "robot0_joint_pos_sin",
    "robot0_joint_vel",
    "robot0_eef_pos",
    "robot0_eef_quat",
    "robot0_eef_vel_lin",
    "robot0_eef_vel_ang",
    "robot0_gripper_qpos",
    "robot0_gripper_qvel",
    "object",
];

/// The observation after the last step or reset.
#[derive(Clone, Debug)]
pub struct Observations {
    model: Model,
    data: Data,
    tcp_frame: usize,
    world_from_base: Se3,
    pub world_from_gripper: Se3,
    pub joint_pos: [f64; 7],
    pub joint_vel: [f64; 7],
    pub eef_vel_lin: Vector3<f64>,
    pub eef_vel_ang: Vector3<f64>,
    /// robosuite's finger convention: [left, -right] (open ~ [0.04, -0.04]).
    pub gripper_qpos: [f64; 2],
    pub gripper_qvel: [f64; 2],
    pub object: Vec<f64>,
    /// `robot0_eef_quat` [w, x, y, z], on the hemisphere of the kinematic chain's quaternion.
    eef_quat_wxyz: [f64; 4],
}

/// The quaternion `[w, x, y, z]` of a constant rotation (either sign; used as a constant).
fn quaternion_of(rotation: &Matrix3<f64>) -> Quaternion<f64> {
    let [w, x, y, z] = matrix_to_quaternion_wxyz(rotation);
    Quaternion::new(w, x, y, z)
}

/// `world_from_frame`'s rotation as MuJoCo composes body orientations (robosuite's
/// `robot0_eef_quat` is MuJoCo's `xquat`): the product of the constant placements' quaternions
/// and each revolute joint's `[cos(q/2), axis sin(q/2)]` from the root to the frame. It is a
/// continuous function of q, so it never flips sign while the arm moves; the quaternion of the
/// rotation matrix is defined only up to sign, and a rule like w >= 0 flips it (x, y, z, w to
/// -x, -y, -z, -w) whenever w crosses 0, which for a gripper pointing down (a half turn about a
/// horizontal axis, w = 0) happens all through a grasp.
fn chain_quaternion(
    model: &Model,
    q: &[f64],
    frame: usize,
    world_from_base: &Matrix3<f64>,
) -> Quaternion<f64> {
    let mut chain = [0usize; 32];
    let mut depth = 0;
    let mut body = model.frames[frame].body;
    while body != 0 && depth < chain.len() {
        chain[depth] = body;
        depth += 1;
        body = model.parents[body];
    }
    let mut orientation = quaternion_of(world_from_base);
    for &body in chain[..depth].iter().rev() {
        let joint = &model.joints[body - 1];
        orientation *= quaternion_of(&joint.parent_from_joint.rotation);
        if joint.kind == JointKind::Revolute {
            let half = 0.5 * q[body - 1];
            let axis = joint.axis * half.sin();
            orientation *= Quaternion::new(half.cos(), axis.x, axis.y, axis.z);
        }
    }
    orientation * quaternion_of(&model.frames[frame].body_from_frame.rotation)
}

impl Observations {
    pub fn new(spec: &TaskSpec) -> Self {
        let model = Model::panda_full9();
        let data = Data::new(&model);
        let tcp_frame = model
            .frame_index(crate::model::GRIP_SITE_FRAME)
            .expect("the Panda has a grip site frame");
        Self {
            model,
            data,
            tcp_frame,
            world_from_base: spec.robot.world_from_base,
            world_from_gripper: Se3::identity(),
            joint_pos: [0.0; 7],
            joint_vel: [0.0; 7],
            eef_vel_lin: Vector3::zeros(),
            eef_vel_ang: Vector3::zeros(),
            gripper_qpos: [0.0; 2],
            gripper_qvel: [0.0; 2],
            object: Vec::with_capacity(spec.object_observation_size()),
            eef_quat_wxyz: [1.0, 0.0, 0.0, 0.0],
        }
    }

    pub(super) fn update(
        &mut self,
        world: &World,
        spec: &TaskSpec,
        handles: &SceneHandles,
    ) -> Result<(), EnvError> {
        let q = world.robot_q();
        let qd = world.robot_qd();
        algo::compute_frame_jacobian(
            &self.model,
            &mut self.data,
            q,
            self.tcp_frame,
            ReferenceFrame::LocalWorldAligned,
        );
        let base_from_tcp = self.data.world_from_frame[self.tcp_frame];
        self.world_from_gripper = self.world_from_base * base_from_tcp;
        // the accurate quaternion of the rotation, on the chain quaternion's hemisphere
        let reference = chain_quaternion(
            &self.model,
            q,
            self.tcp_frame,
            &self.world_from_base.rotation,
        );
        let [w, x, y, z] = matrix_to_quaternion_wxyz(&self.world_from_gripper.rotation);
        let dot = w * reference.w + x * reference.i + y * reference.j + z * reference.k;
        let sign = if dot < 0.0 { -1.0 } else { 1.0 };
        self.eef_quat_wxyz = [sign * w, sign * x, sign * y, sign * z];
        let rotation = self.world_from_base.rotation;
        let mut lin = Vector3::zeros();
        let mut ang = Vector3::zeros();
        for (j, v) in qd.iter().enumerate() {
            for r in 0..3 {
                lin[r] += self.data.jacobian[(r, j)] * v;
                ang[r] += self.data.jacobian[(r + 3, j)] * v;
            }
        }
        self.eef_vel_lin = rotation * lin;
        self.eef_vel_ang = rotation * ang;
        self.joint_pos.copy_from_slice(&q[..7]);
        self.joint_vel.copy_from_slice(&qd[..7]);
        self.gripper_qpos = [q[7], -q[8]];
        self.gripper_qvel = [qd[7], -qd[8]];
        let scene = EnvScene {
            world,
            handles,
            world_from_gripper: self.world_from_gripper,
        };
        spec.object_observation(&scene, &mut self.object);
        Ok(())
    }

    /// `robot0_eef_quat`: x, y, z, w, continuous in the joint angles as robosuite's (MuJoCo's
    /// `xquat`), not canonicalised to w >= 0 (see `chain_quaternion`).
    pub fn eef_quat_xyzw(&self) -> [f64; 4] {
        let [w, x, y, z] = self.eef_quat_wxyz;
        [x, y, z, w]
    }

    /// The observation as robomimic keys -> values (for recording).
    pub fn to_map(&self) -> BTreeMap<String, ObsValue> {
        let p = self.world_from_gripper.translation;
        let v3 = |v: Vector3<f64>| vec![v.x, v.y, v.z];
        let entries: [(&str, Vec<f64>); 11] = [
            ("robot0_joint_pos", self.joint_pos.to_vec()),
            (
                "robot0_joint_pos_cos",
                self.joint_pos.iter().map(|q| q.cos()).collect(),
            ),
            (
                "robot0_joint_pos_sin",
                self.joint_pos.iter().map(|q| q.sin()).collect(),
            ),
            ("robot0_joint_vel", self.joint_vel.to_vec()),
            ("robot0_eef_pos", v3(p)),
            ("robot0_eef_quat", self.eef_quat_xyzw().to_vec()),
            ("robot0_eef_vel_lin", v3(self.eef_vel_lin)),
            ("robot0_eef_vel_ang", v3(self.eef_vel_ang)),
            ("robot0_gripper_qpos", self.gripper_qpos.to_vec()),
            ("robot0_gripper_qvel", self.gripper_qvel.to_vec()),
            ("object", self.object.clone()),
        ];
        entries
            .into_iter()
            .map(|(k, v)| (k.to_string(), ObsValue::LowDim(v)))
            .collect()
    }
}
