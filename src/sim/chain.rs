//! A fixed-base kinematic tree as one Rapier multibody (reduced coordinates): the robot, and every
//! articulated object. Maps between ds4d's joint order (joint i moves body i, its DoF is i - 1)
//! and Rapier's links and generalized coordinates, and applies joint efforts as equal-and-opposite
//! pairs on each joint's child and parent bodies.

use nalgebra::Vector3;
use rapier3d::prelude::{
    ColliderBuilder, ColliderHandle, GenericJointBuilder, JointAxesMask, JointAxis, MassProperties,
    MultibodyDofCoupling, MultibodyIndex, PhysicsWorld, RigidBodyBuilder, RigidBodyHandle,
};

use super::SimError;
use super::convert::{pose_to_rapier, vector_from_rapier, vector_to_rapier};
use super::objects::joint_frames;
use crate::model::JointKind;
use crate::spatial::{Inertia, Se3};

/// One joint of a chain and the body it carries.
#[derive(Clone, Debug)]
pub(crate) struct ChainJoint {
    /// Parent body index (0 = the fixed root).
    pub parent: usize,
    pub parent_from_joint: Se3,
    /// Unit axis in the joint frame (= in the child body frame).
    pub axis: Vector3<f64>,
    pub kind: JointKind,
    pub lower: f64,
    pub upper: f64,
    pub damping: f64,
    pub armature: f64,
    pub friction_loss: f64,
    /// (stiffness, rest), stiffness 0 for none.
    pub spring: (f64, f64),
    /// Mass properties in the body frame; `None`: from the colliders' densities.
    pub inertia: Option<Inertia>,
    pub colliders: Vec<ColliderBuilder>,
}

/// A built chain: Rapier handles and the index maps.
#[derive(Clone, Debug)]
pub(crate) struct Chain {
    /// nb = nv + 1: the rigid body of each body index, [0] the fixed root.
    pub bodies: Vec<RigidBodyHandle>,
    /// nb: the colliders attached to each body.
    pub colliders: Vec<Vec<ColliderHandle>>,
    /// `None` when the chain has no joint (a lone fixed base).
    pub multibody: Option<MultibodyIndex>,
    /// nb: Rapier link id of each body (0 for the root).
    pub link_ids: Vec<usize>,
    /// nv: index of each joint's DoF in Rapier's generalized vectors.
    pub dofs: Vec<usize>,
    /// nv: index of each joint's coordinate in the link's 6 joint coordinates (0 = along X,
    /// 3 = about X).
    pub coord_axes: Vec<usize>,
    pub kinds: Vec<JointKind>,
    /// nv: joint axis in the child body frame, single precision.
    pub axes_body: Vec<rapier3d::math::Vector>,
    /// nb: parent body index (`parents[0] = 0`, unused).
    pub parents: Vec<usize>,
    /// nb: centre of mass in the body frame (only for bodies with given inertia; else zero).
    pub coms_body: Vec<rapier3d::math::Vector>,
}

impl Chain {
    pub fn nv(&self) -> usize {
        self.dofs.len()
    }

    /// Builds the chain in `physics`: the root fixed at `world_from_root` with `root_colliders`,
    /// then one dynamic body per joint. `tag(i)` is the `user_data` of body i and its colliders.
    pub fn build(
        physics: &mut PhysicsWorld,
        world_from_root: &Se3,
        root_colliders: Vec<ColliderBuilder>,
        joints: Vec<ChainJoint>,
        tag: &dyn Fn(usize) -> u128,
    ) -> Result<Chain, SimError> {
        let nv = joints.len();
        let nb = nv + 1;
        let mut world_from_body = vec![*world_from_root; nb];
        let mut bodies = Vec::with_capacity(nb);
        let mut colliders = vec![Vec::new(); nb];
        let root = physics.insert_body(
            RigidBodyBuilder::fixed()
                .pose(pose_to_rapier(world_from_root))
                .user_data(tag(0)),
        );
        bodies.push(root);
        for collider in root_colliders {
            colliders[0].push(physics.insert_collider(collider.user_data(tag(0)), Some(root)));
        }
        let mut coms_body = vec![rapier3d::math::Vector::ZERO; nb];
        let mut kinds = Vec::with_capacity(nv);
        let mut axes_body = Vec::with_capacity(nv);
        let mut coord_axes = Vec::with_capacity(nv);
        let mut parents = vec![0; nb];
        let (mut damping, mut armature, mut friction_loss, mut springs) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (j, joint) in joints.into_iter().enumerate() {
            let i = j + 1;
            if joint.parent >= i {
                return Err(SimError::InvalidObject(format!(
                    "joint {i}: parent {} must come before its child",
                    joint.parent
                )));
            }
            parents[i] = joint.parent;
            world_from_body[i] = world_from_body[joint.parent] * joint.parent_from_joint;
            let mut builder = RigidBodyBuilder::dynamic()
                .pose(pose_to_rapier(&world_from_body[i]))
                .can_sleep(false)
                .user_data(tag(i));
            if let Some(inertia) = &joint.inertia {
                coms_body[i] = vector_to_rapier(&inertia.com);
                builder = builder.additional_mass_properties(mass_properties(inertia));
            }
            let body = physics.insert_body(builder);
            bodies.push(body);
            for collider in joint.colliders {
                colliders[i].push(physics.insert_collider(collider.user_data(tag(i)), Some(body)));
            }
            let (frame1, frame2) = joint_frames(&joint.parent_from_joint, &joint.axis);
            let (mask, axis, coord) = match joint.kind {
                JointKind::Revolute => (JointAxesMask::LOCKED_REVOLUTE_AXES, JointAxis::AngX, 3),
                JointKind::Prismatic => (JointAxesMask::LOCKED_PRISMATIC_AXES, JointAxis::LinX, 0),
            };
            let mut rapier_joint = GenericJointBuilder::new(mask)
                .local_frame1(pose_to_rapier(&frame1))
                .local_frame2(pose_to_rapier(&frame2))
                .contacts_enabled(false);
            if joint.lower.is_finite() && joint.upper.is_finite() {
                rapier_joint = rapier_joint.limits(axis, [joint.lower as f32, joint.upper as f32]);
            }
            physics
                .multibody_joints
                .insert(bodies[joint.parent], body, rapier_joint.build(), true)
                .ok_or_else(|| SimError::InvalidObject(format!("joint {i} closes a loop")))?;
            kinds.push(joint.kind);
            axes_body.push(vector_to_rapier(&joint.axis));
            coord_axes.push(coord);
            // per-DoF parameters are written once the multibody is complete
            damping.push(joint.damping);
            armature.push(joint.armature);
            friction_loss.push(joint.friction_loss);
            springs.push(joint.spring);
        }
        let mut chain = Chain {
            bodies,
            colliders,
            multibody: None,
            link_ids: vec![0; nb],
            dofs: vec![0; nv],
            coord_axes,
            kinds,
            axes_body,
            parents,
            coms_body,
        };
        if nv > 0 {
            chain.finish_multibody(physics)?;
            chain.set_joint_parameters(physics, &damping, &armature, &friction_loss, &springs);
        }
        Ok(chain)
    }

    /// Collapses the fixed root to 0 DoF, reads the link ids and DoF indices, and disables
    /// self-contacts.
    fn finish_multibody(&mut self, physics: &mut PhysicsWorld) -> Result<(), SimError> {
        let link = physics
            .multibody_joints
            .rigid_body_link(self.bodies[1])
            .copied()
            .ok_or_else(|| SimError::InvalidObject("multibody was not created".into()))?;
        let index = link.multibody;
        let multibody = physics
            .multibody_joints
            .get_multibody_mut(index)
            .ok_or_else(|| SimError::InvalidObject("multibody was not created".into()))?;
        // the root is a 6-DoF free joint until forward kinematics sees its body is fixed
        multibody.forward_kinematics(&physics.bodies, true);
        multibody.set_self_contacts_enabled(false);
        for i in 1..self.bodies.len() {
            let link = physics
                .multibody_joints
                .rigid_body_link(self.bodies[i])
                .copied()
                .ok_or_else(|| SimError::InvalidObject(format!("body {i} is not linked")))?;
            self.link_ids[i] = link.id;
        }
        let multibody = physics
            .multibody_joints
            .get_multibody(index)
            .ok_or_else(|| SimError::InvalidObject("multibody was not created".into()))?;
        if multibody.ndofs() != self.nv() {
            return Err(SimError::InvalidObject(format!(
                "multibody has {} DoF, expected {}",
                multibody.ndofs(),
                self.nv()
            )));
        }
        for j in 0..self.nv() {
            let link = multibody
                .link(self.link_ids[j + 1])
                .ok_or_else(|| SimError::InvalidObject(format!("link of joint {j} missing")))?;
            self.dofs[j] = link.assembly_id();
        }
        self.multibody = Some(index);
        Ok(())
    }

    /// Writes per-DoF damping, armature, dry friction and springs (overriding Rapier's default
    /// damping of 0.1 on every angular DoF).
    pub fn set_joint_parameters(
        &self,
        physics: &mut PhysicsWorld,
        damping: &[f64],
        armature: &[f64],
        friction_loss: &[f64],
        springs: &[(f64, f64)],
    ) {
        let Some(multibody) = self
            .multibody
            .and_then(|index| physics.multibody_joints.get_multibody_mut(index))
        else {
            return;
        };
        for j in 0..self.dofs.len() {
            let dof = self.dofs[j];
            multibody.damping_mut()[dof] = damping[j] as f32;
            multibody.armature_mut()[dof] = armature[j] as f32;
            multibody.frictions_mut()[dof] = friction_loss[j] as f32;
            let (stiffness, rest) = springs[j];
            if let Some(link) = multibody.link_mut(self.link_ids[j + 1]) {
                link.joint
                    .set_spring(self.coord_axes[j], stiffness as f32, rest as f32);
            }
        }
    }

    /// Couples joint `follower` to joint `leader`: q_follower = coeff q_leader + offset.
    pub fn couple(
        &self,
        physics: &mut PhysicsWorld,
        leader: usize,
        follower: usize,
        coeff: f64,
        offset: f64,
    ) {
        if let Some(multibody) = self
            .multibody
            .and_then(|index| physics.multibody_joints.get_multibody_mut(index))
        {
            multibody.add_dof_coupling(MultibodyDofCoupling {
                link1: self.link_ids[leader + 1],
                dof1: 0,
                axis1: self.coord_axes[leader],
                link2: self.link_ids[follower + 1],
                dof2: 0,
                axis2: self.coord_axes[follower],
                coeff: coeff as f32,
                offset: offset as f32,
            });
        }
    }

    /// Joint positions and velocities into `q` and `qd` (nv each).
    pub fn read_state(&self, physics: &PhysicsWorld, q: &mut [f64], qd: &mut [f64]) {
        let Some(multibody) = self
            .multibody
            .and_then(|index| physics.multibody_joints.get_multibody(index))
        else {
            return;
        };
        let velocity = multibody.generalized_velocity();
        for j in 0..self.dofs.len() {
            if let Some(link) = multibody.link(self.link_ids[j + 1]) {
                q[j] = f64::from(link.joint.coords()[self.coord_axes[j]]);
            }
            qd[j] = f64::from(velocity[self.dofs[j]]);
        }
    }

    /// Position and velocity of joint `j`; `None` for no such joint.
    pub fn joint_state(&self, physics: &PhysicsWorld, j: usize) -> Option<(f64, f64)> {
        let multibody = physics.multibody_joints.get_multibody(self.multibody?)?;
        let q = multibody.link(*self.link_ids.get(j + 1)?)?.joint.coords()[self.coord_axes[j]];
        let qd = multibody.generalized_velocity()[self.dofs[j]];
        Some((f64::from(q), f64::from(qd)))
    }

    /// Sets joint positions and velocities exactly (to single precision), then runs forward
    /// kinematics and moves the rigid bodies (Rapier only takes displacements, so the coordinates
    /// are corrected until they hold the requested values bit for bit).
    pub fn write_state(&self, physics: &mut PhysicsWorld, q: &[f64], qd: &[f64]) {
        let Some(index) = self.multibody else {
            return;
        };
        let PhysicsWorld {
            multibody_joints,
            bodies,
            ..
        } = physics;
        let Some(multibody) = multibody_joints.get_multibody_mut(index) else {
            return;
        };
        let ndofs = multibody.ndofs();
        let mut displacement = vec![0.0f32; ndofs];
        for _ in 0..4 {
            let mut exact = true;
            for j in 0..self.dofs.len() {
                let target = q[j] as f32;
                let current = multibody
                    .link(self.link_ids[j + 1])
                    .map(|link| link.joint.coords()[self.coord_axes[j]])
                    .unwrap_or(target);
                displacement[self.dofs[j]] = target - current;
                exact &= target.to_bits() == current.to_bits();
            }
            if exact {
                break;
            }
            multibody.apply_displacements(&displacement);
        }
        {
            let mut velocity = multibody.generalized_velocity_mut();
            for j in 0..self.dofs.len() {
                velocity[self.dofs[j]] = qd[j] as f32;
            }
        }
        multibody.forward_kinematics(bodies, true);
        // `Multibody::update_rigid_bodies` moves the bodies but not their colliders (the next
        // zero-length step would keep contacts and ray casts at the old pose); `set_position`
        // flags the move so that the colliders follow
        for link in multibody.links() {
            if let Some(rb) = bodies.get_mut(link.rigid_body_handle()) {
                rb.set_position(*link.local_to_world(), true);
            }
        }
    }

    /// Clears the forces on every body, then applies `efforts` (N m or N per joint) as
    /// equal-and-opposite pairs: a torque about the joint axis on child and parent (revolute),
    /// or a force along the axis on the child at its centre of mass and the opposite force on
    /// the parent at that same point (prismatic), so that each pair is exactly the joint's
    /// generalized force and nothing leaks into other joints.
    pub fn apply_efforts(&self, physics: &mut PhysicsWorld, efforts: &[f64]) {
        for &body in &self.bodies {
            if let Some(rb) = physics.bodies.get_mut(body) {
                rb.reset_forces(false);
                rb.reset_torques(false);
            }
        }
        for j in 0..self.dofs.len() {
            let effort = efforts[j] as f32;
            if effort == 0.0 {
                continue;
            }
            let child = j + 1;
            let parent = self.parents[child];
            let Some(child_pose) = physics
                .bodies
                .get(self.bodies[child])
                .map(|rb| *rb.position())
            else {
                continue;
            };
            let axis_world = child_pose.rotation * self.axes_body[j];
            match self.kinds[j] {
                JointKind::Revolute => {
                    let torque = axis_world * effort;
                    if let Some(rb) = physics.bodies.get_mut(self.bodies[child]) {
                        rb.add_torque(torque, true);
                    }
                    if parent > 0
                        && let Some(rb) = physics.bodies.get_mut(self.bodies[parent])
                    {
                        rb.add_torque(-torque, true);
                    }
                }
                JointKind::Prismatic => {
                    let force = axis_world * effort;
                    let child_com_world = child_pose.transform_point(self.coms_body[child]);
                    if let Some(rb) = physics.bodies.get_mut(self.bodies[child]) {
                        rb.add_force(force, true);
                    }
                    if parent > 0
                        && let Some(rb) = physics.bodies.get_mut(self.bodies[parent])
                    {
                        // the reaction acts at the child's centre of mass: a force at the
                        // parent's centre plus the moment of the offset
                        let parent_com_world =
                            rb.position().transform_point(self.coms_body[parent]);
                        rb.add_force(-force, true);
                        rb.add_torque((child_com_world - parent_com_world).cross(-force), true);
                    }
                }
            }
        }
    }

    /// World placement of body i (the root's is fixed).
    pub fn body_pose(&self, physics: &PhysicsWorld, i: usize) -> Option<Se3> {
        let rb = physics.bodies.get(*self.bodies.get(i)?)?;
        Some(super::convert::pose_from_rapier(rb.position()))
    }

    /// (linear velocity of the centre of mass, angular velocity) of body i, world frame.
    pub fn body_velocity(
        &self,
        physics: &PhysicsWorld,
        i: usize,
    ) -> Option<(Vector3<f64>, Vector3<f64>)> {
        let rb = physics.bodies.get(*self.bodies.get(i)?)?;
        Some((
            vector_from_rapier(rb.linvel()),
            vector_from_rapier(rb.angvel()),
        ))
    }
}

/// Rapier mass properties of a ds4d inertia (body frame); Rapier diagonalises the inertia.
fn mass_properties(inertia: &Inertia) -> MassProperties {
    let i = &inertia.inertia_about_com;
    let matrix = rapier3d::math::Matrix::from_cols(
        vector_to_rapier(&i.column(0).into_owned()),
        vector_to_rapier(&i.column(1).into_owned()),
        vector_to_rapier(&i.column(2).into_owned()),
    );
    MassProperties::with_inertia_matrix(vector_to_rapier(&inertia.com), inertia.mass as f32, matrix)
}
