//! Building the scene: static and dynamic objects, articulated objects, and reading and moving
//! objects.

use super::*;

impl World {
    /// Adds a fixed object (table, peg, bin wall) and returns its handle.
    pub fn add_static(
        &mut self,
        name: &str,
        shape: &ObjectShape,
        world_from_object: &Se3,
        material: &Material,
    ) -> Result<ObjectHandle, SimError> {
        let index = self.add(Recipe::Static {
            name: name.to_string(),
            shape: shape.clone(),
            world_from_object: *world_from_object,
            material: *material,
        })?;
        self.refresh_collisions();
        Ok(ObjectHandle(index))
    }

    /// Adds a free rigid object (cube, can, nut) at rest and returns its handle.
    pub fn add_dynamic(
        &mut self,
        name: &str,
        shape: &ObjectShape,
        world_from_object: &Se3,
        mass: &Mass,
        material: &Material,
    ) -> Result<ObjectHandle, SimError> {
        let index = self.add(Recipe::Dynamic {
            name: name.to_string(),
            shape: shape.clone(),
            world_from_object: *world_from_object,
            mass: *mass,
            material: *material,
        })?;
        self.refresh_collisions();
        Ok(ObjectHandle(index))
    }

    pub fn add_static_box(
        &mut self,
        name: &str,
        half_extents_m: Vector3<f64>,
        world_from_object: &Se3,
        friction: f64,
    ) -> Result<ObjectHandle, SimError> {
        self.add_static(
            name,
            &ObjectShape::cuboid(half_extents_m),
            world_from_object,
            &Material::with_friction(friction),
        )
    }

    pub fn add_dynamic_box(
        &mut self,
        name: &str,
        half_extents_m: Vector3<f64>,
        world_from_object: &Se3,
        mass: &Mass,
        friction: f64,
    ) -> Result<ObjectHandle, SimError> {
        self.add_dynamic(
            name,
            &ObjectShape::cuboid(half_extents_m),
            world_from_object,
            mass,
            &Material::with_friction(friction),
        )
    }

    /// A fixed cylinder, axis along the object frame's z.
    pub fn add_static_cylinder(
        &mut self,
        name: &str,
        radius_m: f64,
        half_height_m: f64,
        world_from_object: &Se3,
        friction: f64,
    ) -> Result<ObjectHandle, SimError> {
        self.add_static(
            name,
            &ObjectShape::cylinder(radius_m, half_height_m),
            world_from_object,
            &Material::with_friction(friction),
        )
    }

    /// A free cylinder, axis along the object frame's z.
    pub fn add_dynamic_cylinder(
        &mut self,
        name: &str,
        radius_m: f64,
        half_height_m: f64,
        world_from_object: &Se3,
        mass: &Mass,
        friction: f64,
    ) -> Result<ObjectHandle, SimError> {
        self.add_dynamic(
            name,
            &ObjectShape::cylinder(radius_m, half_height_m),
            world_from_object,
            mass,
            &Material::with_friction(friction),
        )
    }

    /// Adds an articulated object (a door on a hinge, a handle on the door). Its base and each
    /// link get an `ObjectHandle` (see `articulated_object`).
    pub fn add_articulated(
        &mut self,
        spec: &ArticulatedSpec,
    ) -> Result<ArticulatedHandle, SimError> {
        let index = self.add(Recipe::Articulated(spec.clone()))?;
        self.refresh_collisions();
        Ok(ArticulatedHandle(index))
    }

    /// Object handle of body k of an articulated object: 0 = the base, k = link k - 1.
    pub fn articulated_object(
        &self,
        handle: ArticulatedHandle,
        body: usize,
    ) -> Result<ObjectHandle, SimError> {
        self.articulations
            .get(handle.0)
            .and_then(|a| a.objects.get(body).copied())
            .ok_or(SimError::UnknownHandle)
    }

    /// Joint positions (rad or m) of an articulated object, one per link.
    pub fn articulated_q(&self, handle: ArticulatedHandle) -> Result<Vec<f64>, SimError> {
        let chain = &self.articulation(handle)?.chain;
        (0..chain.nv())
            .map(|j| self.articulated_joint(handle, j).map(|(q, _)| q))
            .collect()
    }

    /// Joint velocities of an articulated object.
    pub fn articulated_qd(&self, handle: ArticulatedHandle) -> Result<Vec<f64>, SimError> {
        let chain = &self.articulation(handle)?.chain;
        (0..chain.nv())
            .map(|j| self.articulated_joint(handle, j).map(|(_, qd)| qd))
            .collect()
    }

    /// Position (rad or m) and velocity of joint `joint` of an articulated object, without
    /// allocating (the task's success and reward read it at every step).
    pub fn articulated_joint(
        &self,
        handle: ArticulatedHandle,
        joint: usize,
    ) -> Result<(f64, f64), SimError> {
        self.articulation(handle)?
            .chain
            .joint_state(&self.physics, joint)
            .ok_or(SimError::UnknownHandle)
    }

    fn articulation(&self, handle: ArticulatedHandle) -> Result<&Articulation, SimError> {
        self.articulations
            .get(handle.0)
            .ok_or(SimError::UnknownHandle)
    }

    /// Teleports an articulated object's joints to positions `q` and velocities `qd` (one per
    /// link).
    pub fn set_articulated_state(
        &mut self,
        handle: ArticulatedHandle,
        q: &[f64],
        qd: &[f64],
    ) -> Result<(), SimError> {
        let chain = self
            .articulations
            .get(handle.0)
            .ok_or(SimError::UnknownHandle)?
            .chain
            .clone();
        check_len(q, "articulated q", chain.nv())?;
        check_len(qd, "articulated qd", chain.nv())?;
        check_finite(q, "articulated q")?;
        check_finite(qd, "articulated qd")?;
        chain.write_state(&mut self.physics, q, qd);
        self.refresh_collisions();
        Ok(())
    }

    /// Holds an effort (N m or N; e.g. a torque that pushes a door open) on joint `joint` of an
    /// articulated object: applied at every step until replaced (0 removes it). A setting, like
    /// the joint limits: not part of `state()`, kept by `set_state`.
    pub fn set_articulated_effort(
        &mut self,
        handle: ArticulatedHandle,
        joint: usize,
        effort: f64,
    ) -> Result<(), SimError> {
        if !effort.is_finite() {
            return Err(SimError::InvalidObject(format!(
                "joint effort {effort} is not finite"
            )));
        }
        let articulation = self
            .articulations
            .get_mut(handle.0)
            .ok_or(SimError::UnknownHandle)?;
        let nv = articulation.chain.nv();
        if joint >= nv {
            return Err(SimError::UnknownHandle);
        }
        if articulation.efforts.is_empty() {
            articulation.efforts = vec![0.0; nv];
        }
        articulation.efforts[joint] = effort;
        if articulation.efforts.iter().all(|&e| e == 0.0) {
            // clear the forces the last efforts left on the bodies
            articulation
                .chain
                .apply_efforts(&mut self.physics, &articulation.efforts);
            articulation.efforts.clear();
        }
        Ok(())
    }

    /// Sets the position limits of one joint of an articulated object (a latch: keep the hinge
    /// at [0, 0] until the handle turns). Infinite bounds remove the limit.
    pub fn set_articulated_limits(
        &mut self,
        handle: ArticulatedHandle,
        link: usize,
        lower: f64,
        upper: f64,
    ) -> Result<(), SimError> {
        if lower.is_nan() || upper.is_nan() || lower > upper {
            return Err(SimError::InvalidObject(format!(
                "limits [{lower}, {upper}]"
            )));
        }
        let articulation = self
            .articulations
            .get(handle.0)
            .ok_or(SimError::UnknownHandle)?;
        if link >= articulation.chain.nv() {
            return Err(SimError::UnknownHandle);
        }
        let (link_id, kind) = (
            articulation.chain.link_ids[link + 1],
            articulation.chain.kinds[link],
        );
        let Some(index) = articulation.chain.multibody else {
            return Err(SimError::UnknownHandle);
        };
        if let Recipe::Articulated(spec) = &mut self.recipes[articulation.recipe] {
            spec.links[link].lower = lower;
            spec.links[link].upper = upper;
        }
        let axis = match kind {
            JointKind::Revolute => rapier3d::prelude::JointAxis::AngX,
            JointKind::Prismatic => rapier3d::prelude::JointAxis::LinX,
        };
        if let Some(rapier_link) = self
            .physics
            .multibody_joints
            .get_multibody_mut(index)
            .and_then(|mb| mb.link_mut(link_id))
        {
            let data = &mut rapier_link.joint.data;
            if lower.is_finite() && upper.is_finite() {
                data.set_limits(axis, [lower as f32, upper as f32]);
            } else {
                data.limit_axes.remove(axis.into());
            }
        }
        Ok(())
    }

    /// Applies pending changes (new bodies, teleports) and refreshes contacts without advancing
    /// time: a zero-length step. (`PhysicsWorld::detect_collisions` would consume the changes
    /// without registering new bodies with the island manager, and they would never move.)
    pub(super) fn refresh_collisions(&mut self) {
        let dt = self.physics.integration_parameters.dt;
        self.physics.integration_parameters.dt = 0.0;
        self.physics.step();
        self.physics.integration_parameters.dt = dt;
    }

    pub(super) fn object(&self, handle: ObjectHandle) -> Result<&Object, SimError> {
        self.objects.get(handle.0).ok_or(SimError::UnknownHandle)
    }

    /// The rigid body behind an object.
    fn object_body(&self, handle: ObjectHandle) -> Result<&rapier3d::prelude::RigidBody, SimError> {
        let object = self.object(handle)?;
        self.physics
            .bodies
            .get(object.body)
            .ok_or(SimError::UnknownHandle)
    }

    pub fn object_name(&self, handle: ObjectHandle) -> Result<&str, SimError> {
        Ok(&self.object(handle)?.name)
    }

    /// World placement of an object's frame.
    pub fn object_pose(&self, handle: ObjectHandle) -> Result<Se3, SimError> {
        let rb = self.object_body(handle)?;
        Ok(pose_from_rapier(rb.position()))
    }

    /// World velocity of an object's frame origin and its angular velocity.
    pub fn object_velocity(&self, handle: ObjectHandle) -> Result<ObjectVelocity, SimError> {
        let rb = self.object_body(handle)?;
        let origin = rb.position().translation;
        Ok(ObjectVelocity {
            linear_world_mps: vector_from_rapier(rb.velocity_at_point(origin)),
            angular_world_radps: vector_from_rapier(rb.angvel()),
        })
    }

    /// Rapier's (linear, angular) damping rates of an object's body, 1/s.
    pub fn object_damping_rates(&self, handle: ObjectHandle) -> Result<(f64, f64), SimError> {
        let rb = self.object_body(handle)?;
        Ok((
            f64::from(rb.linear_damping()),
            f64::from(rb.angular_damping()),
        ))
    }

    /// Mass of a dynamic object, kg (0 for static ones).
    pub fn object_mass_kg(&self, handle: ObjectHandle) -> Result<f64, SimError> {
        let object = self.object(handle)?;
        Ok(self
            .physics
            .bodies
            .get(object.body)
            .map(|rb| f64::from(rb.mass()))
            .unwrap_or(0.0))
    }

    /// Whether an object moves freely (a dynamic body, not a link of an articulated object):
    /// held in a grasp, its weight is the grasp's load.
    pub fn object_is_free(&self, handle: ObjectHandle) -> Result<bool, SimError> {
        let object = self.object(handle)?;
        let dynamic = self
            .physics
            .bodies
            .get(object.body)
            .is_some_and(|rb| rb.is_dynamic());
        Ok(dynamic
            && self
                .physics
                .multibody_joints
                .rigid_body_link(object.body)
                .is_none())
    }

    /// Teleports a dynamic object and sets its velocity (of the frame origin, world frame).
    pub fn set_object_state(
        &mut self,
        handle: ObjectHandle,
        world_from_object: &Se3,
        velocity: &ObjectVelocity,
    ) -> Result<(), SimError> {
        if !world_from_object.is_finite()
            || !velocity.linear_world_mps.iter().all(|x| x.is_finite())
            || !velocity.angular_world_radps.iter().all(|x| x.is_finite())
        {
            return Err(SimError::InvalidInput("object state".into()));
        }
        let object = self.object(handle)?;
        if !object.dynamic {
            return Err(SimError::InvalidObject(format!(
                "{} is not a free dynamic object",
                object.name
            )));
        }
        let body = object.body;
        if self
            .articulations
            .iter()
            .any(|a| a.chain.bodies.contains(&body))
        {
            return Err(SimError::InvalidObject(
                "articulated links move with their joints".into(),
            ));
        }
        let rb = self
            .physics
            .bodies
            .get_mut(body)
            .ok_or(SimError::UnknownHandle)?;
        rb.set_position(pose_to_rapier(world_from_object), true);
        let angular = vector_to_rapier(&velocity.angular_world_radps);
        let com = rb.center_of_mass();
        let origin = rb.position().translation;
        let linear_com = vector_to_rapier(&velocity.linear_world_mps) + angular.cross(com - origin);
        rb.set_linvel(linear_com, true);
        rb.set_angvel(angular, true);
        self.refresh_collisions();
        Ok(())
    }
}
