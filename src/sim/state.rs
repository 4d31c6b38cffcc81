//! The world's state: the flat `state()` vector and its exact restore, and in-memory snapshots.

use super::*;

/// A complete in-memory copy of a world's simulation state, contact caches included: restoring
/// it continues bit for bit as if the world had never left that step. See `World::snapshot`.
pub struct Snapshot {
    islands: rapier3d::prelude::IslandManager,
    broad_phase: rapier3d::prelude::BroadPhaseBvh,
    narrow_phase: rapier3d::prelude::NarrowPhase,
    bodies: rapier3d::prelude::RigidBodySet,
    colliders: rapier3d::prelude::ColliderSet,
    impulse_joints: rapier3d::prelude::ImpulseJointSet,
    multibody_joints: rapier3d::prelude::MultibodyJointSet,
    soft_bodies: rapier3d::prelude::SoftBodySet,
    time_secs: f64,
    efforts: Vec<f64>,
    q: Vec<f64>,
    qd: Vec<f64>,
    divergence: Option<String>,
    recipes: Vec<Recipe>,
}

impl std::fmt::Debug for Snapshot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Snapshot")
            .field("time_secs", &self.time_secs)
            .field("q", &self.q)
            .finish_non_exhaustive()
    }
}

impl World {
    /// Length of the vector `state` returns.
    pub fn state_len(&self) -> usize {
        let nv = self.model.nv;
        let articulated: usize = self.articulations.iter().map(|a| 8 * a.chain.nv()).sum();
        let free = self
            .objects
            .iter()
            .enumerate()
            .filter(|(k, o)| o.dynamic && !self.is_articulated(ObjectHandle(*k)))
            .count();
        1 + 9 * nv + articulated + 13 * free
    }

    pub(super) fn is_articulated(&self, handle: ObjectHandle) -> bool {
        self.articulations
            .iter()
            .any(|a| a.objects.contains(&handle))
    }

    /// The state as a flat vector: time (s); the held joint efforts (nv); the robot's q, qd
    /// (nv each) and the linear and angular velocity of each moving robot body (6 nv, world
    /// frame, centre of mass); for each articulated object the same without efforts (8 per
    /// joint); for each free dynamic object its position (3), quaternion x y z w (4),
    /// centre-of-mass velocity (3) and angular velocity (3). Rapier's single-precision values
    /// are stored exactly. Contact caches are not included (see `set_state`, `snapshot`).
    pub fn state(&self) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.state_len());
        out.push(self.time_secs);
        out.extend(&self.efforts);
        self.push_chain_state(&self.robot, &mut out);
        for articulation in &self.articulations {
            self.push_chain_state(&articulation.chain, &mut out);
        }
        for (k, object) in self.objects.iter().enumerate() {
            if !object.dynamic || self.is_articulated(ObjectHandle(k)) {
                continue;
            }
            if let Some(rb) = self.physics.bodies.get(object.body) {
                let pose = rb.position();
                let r = pose.rotation;
                let (v, w) = (rb.linvel(), rb.angvel());
                let values = [
                    pose.translation.x,
                    pose.translation.y,
                    pose.translation.z,
                    r.x,
                    r.y,
                    r.z,
                    r.w,
                    v.x,
                    v.y,
                    v.z,
                    w.x,
                    w.y,
                    w.z,
                ];
                out.extend(values.iter().map(|&x| f64::from(x)));
            }
        }
        out
    }

    pub(super) fn push_chain_state(&self, chain: &Chain, out: &mut Vec<f64>) {
        let nv = chain.nv();
        let (mut q, mut qd) = (vec![0.0; nv], vec![0.0; nv]);
        chain.read_state(&self.physics, &mut q, &mut qd);
        out.extend(&q);
        out.extend(&qd);
        for i in 1..=nv {
            let (v, w) = chain
                .body_velocity(&self.physics, i)
                .unwrap_or((Vector3::zeros(), Vector3::zeros()));
            out.extend(v.iter().chain(w.iter()));
        }
    }

    /// Restores a vector from `state` (efforts included). The world is rebuilt from its objects
    /// first, so the result depends on the vector alone, not on what this world did before;
    /// `state()` right after returns the same vector bit for bit, and every restore of the same
    /// vector continues bit for bit the same way. The contact solver's warm start is rebuilt by
    /// one hidden step from the state, so a restored run departs slightly from the run the state
    /// was taken from; for exact continuation within a process use `snapshot` / `restore`.
    pub fn set_state(&mut self, state: &[f64]) -> Result<(), SimError> {
        check_len(state, "state", self.state_len())?;
        check_finite(state, "state")?;
        let mut fresh = World::build(
            &self.model,
            &self.config,
            self.robot_shapes.clone(),
            &self.recipes,
        )?;
        fresh.apply_state(state);
        // held efforts on articulated objects (like their joint limits) are settings, not state
        for (to, from) in fresh.articulations.iter_mut().zip(&self.articulations) {
            to.efforts.clone_from(&from.efforts);
        }
        // warm the contact solver: one step from the state with its efforts, then back to the
        // exact state; the contacts keep the impulses that step found as their warm start (a
        // cold start twists a cube held at 20 N by ~0.2 rad/s in the first step, a warm one by
        // ~0.03 rad/s)
        fresh
            .robot
            .apply_efforts(&mut fresh.physics, &fresh.efforts);
        fresh.physics.step();
        fresh.apply_state(state);
        *self = fresh;
        Ok(())
    }

    /// Writes a vector from `state` into this world (same objects), exactly.
    pub(super) fn apply_state(&mut self, state: &[f64]) {
        let nv = self.model.nv;
        self.time_secs = state[0];
        self.efforts.copy_from_slice(&state[1..1 + nv]);
        let mut at = 1 + nv;
        let robot = self.robot.clone();
        at = self.apply_chain_state(&robot, state, at);
        let chains: Vec<Chain> = self.articulations.iter().map(|a| a.chain.clone()).collect();
        for chain in &chains {
            at = self.apply_chain_state(chain, state, at);
        }
        for k in 0..self.objects.len() {
            if !self.objects[k].dynamic || self.is_articulated(ObjectHandle(k)) {
                continue;
            }
            let s = &state[at..at + 13];
            at += 13;
            if let Some(rb) = self.physics.bodies.get_mut(self.objects[k].body) {
                let translation =
                    rapier3d::math::Vector::new(s[0] as f32, s[1] as f32, s[2] as f32);
                let rotation = rapier3d::math::Rotation::from_xyzw(
                    s[3] as f32,
                    s[4] as f32,
                    s[5] as f32,
                    s[6] as f32,
                );
                rb.set_position(
                    rapier3d::math::Pose::from_parts(translation, rotation),
                    true,
                );
                rb.set_linvel(
                    rapier3d::math::Vector::new(s[7] as f32, s[8] as f32, s[9] as f32),
                    true,
                );
                rb.set_angvel(
                    rapier3d::math::Vector::new(s[10] as f32, s[11] as f32, s[12] as f32),
                    true,
                );
            }
        }
        self.divergence = None;
        self.refresh_robot_state();
        self.refresh_collisions();
    }

    pub(super) fn apply_chain_state(&mut self, chain: &Chain, state: &[f64], at: usize) -> usize {
        let nv = chain.nv();
        let q = &state[at..at + nv];
        let qd = &state[at + nv..at + 2 * nv];
        chain.write_state(&mut self.physics, q, qd);
        let mut k = at + 2 * nv;
        for i in 1..=nv {
            let s = &state[k..k + 6];
            k += 6;
            if let Some(rb) = self.physics.bodies.get_mut(chain.bodies[i]) {
                rb.set_linvel(
                    rapier3d::math::Vector::new(s[0] as f32, s[1] as f32, s[2] as f32),
                    false,
                );
                rb.set_angvel(
                    rapier3d::math::Vector::new(s[3] as f32, s[4] as f32, s[5] as f32),
                    false,
                );
            }
        }
        k
    }

    /// A complete copy of the simulation, contact caches included (see `Snapshot`).
    pub fn snapshot(&self) -> Snapshot {
        let p = &self.physics;
        Snapshot {
            islands: p.islands.clone(),
            broad_phase: p.broad_phase.clone(),
            narrow_phase: p.narrow_phase.clone(),
            bodies: p.bodies.clone(),
            colliders: p.colliders.clone(),
            impulse_joints: p.impulse_joints.clone(),
            multibody_joints: p.multibody_joints.clone(),
            soft_bodies: p.soft_bodies.clone(),
            time_secs: self.time_secs,
            efforts: self.efforts.clone(),
            q: self.q.clone(),
            qd: self.qd.clone(),
            divergence: self.divergence.clone(),
            recipes: self.recipes.clone(),
        }
    }

    /// Returns to a snapshot of this world (taken with the same objects, else
    /// `SimError::SnapshotMismatch`). The world then continues bit for bit as it did from that
    /// step.
    pub fn restore(&mut self, snapshot: &Snapshot) -> Result<(), SimError> {
        let same_objects = snapshot.recipes.len() == self.recipes.len()
            && snapshot
                .recipes
                .iter()
                .zip(&self.recipes)
                .all(|(a, b)| a.signature() == b.signature());
        if !same_objects {
            return Err(SimError::SnapshotMismatch);
        }
        let p = &mut self.physics;
        p.islands.clone_from(&snapshot.islands);
        p.broad_phase.clone_from(&snapshot.broad_phase);
        p.narrow_phase.clone_from(&snapshot.narrow_phase);
        p.bodies.clone_from(&snapshot.bodies);
        p.colliders.clone_from(&snapshot.colliders);
        p.impulse_joints.clone_from(&snapshot.impulse_joints);
        p.multibody_joints.clone_from(&snapshot.multibody_joints);
        p.soft_bodies.clone_from(&snapshot.soft_bodies);
        // the pipeline and CCD solver only hold scratch buffers
        p.physics_pipeline = PhysicsPipeline::new();
        p.ccd_solver = CCDSolver::new();
        self.time_secs = snapshot.time_secs;
        self.efforts.clone_from(&snapshot.efforts);
        self.q.clone_from(&snapshot.q);
        self.qd.clone_from(&snapshot.qd);
        self.divergence.clone_from(&snapshot.divergence);
        // articulated joint limits may have changed since; the snapshot's are in force again
        self.recipes.clone_from(&snapshot.recipes);
        Ok(())
    }
}
