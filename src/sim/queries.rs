//! Contact and ray queries on the current world.

use super::*;

impl World {
    pub(super) fn colliders_of(&self, body: BodyId) -> Result<&[ColliderHandle], SimError> {
        match body {
            BodyId::Robot(i) => self
                .robot
                .colliders
                .get(i)
                .map(Vec::as_slice)
                .ok_or(SimError::UnknownHandle),
            BodyId::Object(h) => Ok(&self.object(h)?.colliders),
        }
    }

    /// Contact pairs between a collider of `a` and a collider of `b`, with `a`'s collider first
    /// in the returned flag (true when the pair stores `a`'s collider as collider1).
    pub(super) fn pairs_between(
        &self,
        a: BodyId,
        b: BodyId,
    ) -> Result<Vec<(&ContactPair, bool)>, SimError> {
        let b_tag = b.tag();
        self.colliders_of(b)?;
        let mut pairs = Vec::new();
        for &collider in self.colliders_of(a)? {
            for pair in self.physics.narrow_phase.contact_pairs_with(collider) {
                let a_is_first = pair.collider1 == collider;
                let other = if a_is_first {
                    pair.collider2
                } else {
                    pair.collider1
                };
                if self
                    .physics
                    .colliders
                    .get(other)
                    .is_some_and(|c| c.user_data == b_tag)
                {
                    pairs.push((pair, a_is_first));
                }
            }
        }
        Ok(pairs)
    }

    /// Whether `a` and `b` touch: some contact point between them is closer than
    /// `SimConfig::touch_distance_m` (predictive contacts further apart do not count).
    pub fn in_contact(&self, a: BodyId, b: BodyId) -> Result<bool, SimError> {
        let touch = self.config.touch_distance_m as f32;
        Ok(self.pairs_between(a, b)?.iter().any(|(pair, _)| {
            pair.manifolds()
                .iter()
                .any(|m| m.points.iter().any(|p| p.dist <= touch))
        }))
    }

    /// Bodies that `body` touches (see `in_contact`), without duplicates.
    pub fn touching(&self, body: BodyId) -> Result<Vec<BodyId>, SimError> {
        let touch = self.config.touch_distance_m as f32;
        let tag = body.tag();
        let mut out = Vec::new();
        for &collider in self.colliders_of(body)? {
            for pair in self.physics.narrow_phase.contact_pairs_with(collider) {
                let other = if pair.collider1 == collider {
                    pair.collider2
                } else {
                    pair.collider1
                };
                let Some(other_tag) = self.physics.colliders.get(other).map(|c| c.user_data) else {
                    continue;
                };
                let touching = pair
                    .manifolds()
                    .iter()
                    .any(|m| m.points.iter().any(|p| p.dist <= touch));
                if let Some(id) = BodyId::from_tag(other_tag)
                    && touching
                    && other_tag != tag
                    && !out.contains(&id)
                {
                    out.push(id);
                }
            }
        }
        Ok(out)
    }

    /// Contact points between `on` and `by` (predictive ones, still apart, included).
    pub fn contact_points(&self, on: BodyId, by: BodyId) -> Result<Vec<ContactPoint>, SimError> {
        let dt = self.config.timestep_secs;
        let mut out = Vec::new();
        for (pair, on_is_first) in self.pairs_between(on, by)? {
            let (Some(c1), Some(c2)) = (
                self.physics.colliders.get(pair.collider1),
                self.physics.colliders.get(pair.collider2),
            ) else {
                continue;
            };
            for manifold in pair.manifolds() {
                let normal = vector_from_rapier(manifold.data.normal);
                for point in &manifold.points {
                    let p1 = vector_from_rapier(c1.position().transform_point(point.local_p1));
                    let p2 = vector_from_rapier(c2.position().transform_point(point.local_p2));
                    out.push(ContactPoint {
                        point_world: 0.5 * (p1 + p2),
                        normal_world: if on_is_first { -normal } else { normal },
                        distance_m: f64::from(point.dist),
                        normal_force_n: f64::from(point.data.impulse) / dt,
                    });
                }
            }
        }
        Ok(out)
    }

    /// Normal contact force that `by` exerted on `on` during the last step, world frame, N.
    pub fn contact_force(&self, on: BodyId, by: BodyId) -> Result<Vector3<f64>, SimError> {
        let dt = self.config.timestep_secs;
        let mut impulse = Vector3::zeros();
        for (pair, on_is_first) in self.pairs_between(on, by)? {
            // `total_impulse` is what collider 1 applied on collider 2 (along the normal that
            // points from 1 to 2)
            let on_second = vector_from_rapier(pair.total_impulse());
            impulse += if on_is_first { -on_second } else { on_second };
        }
        Ok(impulse / dt)
    }

    /// Every body that pushed on `on` during the last step, with its normal contact force on
    /// `on` (world frame, N), one entry per body, in the order the pairs were found.
    pub fn contact_forces_on(&self, on: BodyId) -> Result<Vec<(BodyId, Vector3<f64>)>, SimError> {
        let dt = self.config.timestep_secs;
        let tag = on.tag();
        let mut out: Vec<(BodyId, Vector3<f64>)> = Vec::new();
        for &collider in self.colliders_of(on)? {
            for pair in self.physics.narrow_phase.contact_pairs_with(collider) {
                let on_is_first = pair.collider1 == collider;
                let other = if on_is_first {
                    pair.collider2
                } else {
                    pair.collider1
                };
                let Some(other_tag) = self.physics.colliders.get(other).map(|c| c.user_data) else {
                    continue;
                };
                let Some(id) = BodyId::from_tag(other_tag).filter(|_| other_tag != tag) else {
                    continue;
                };
                let on_second = vector_from_rapier(pair.total_impulse());
                let force = if on_is_first { -on_second } else { on_second } / dt;
                if force == Vector3::zeros() {
                    continue;
                }
                match out.iter_mut().find(|(b, _)| *b == id) {
                    Some((_, sum)) => *sum += force,
                    None => out.push((id, force)),
                }
            }
        }
        Ok(out)
    }

    /// First hit of the ray from `origin_world` along `direction_world` (any length) within
    /// `max_distance_m`; the robot's own shapes are skipped unless `include_robot`.
    pub fn cast_ray(
        &self,
        origin_world: &Vector3<f64>,
        direction_world: &Vector3<f64>,
        max_distance_m: f64,
        include_robot: bool,
    ) -> Result<Option<RayHit>, SimError> {
        check_finite(origin_world.as_slice(), "ray origin")?;
        check_finite(direction_world.as_slice(), "ray direction")?;
        let norm = direction_world.norm();
        if norm <= 0.0 || max_distance_m.is_nan() || max_distance_m < 0.0 {
            return Err(SimError::InvalidInput(
                "ray needs a direction and a non-negative length".into(),
            ));
        }
        let ray = Ray::new(
            vector_to_rapier(origin_world),
            vector_to_rapier(&(direction_world / norm)),
        );
        let skip_robot = |_: ColliderHandle, c: &rapier3d::prelude::Collider| {
            include_robot || c.user_data & TAG_MASK != TAG_ROBOT
        };
        let filter = QueryFilter::default().predicate(&skip_robot);
        let max_toi = max_distance_m.min(f64::from(f32::MAX)) as f32;
        Ok(self
            .physics
            .cast_ray(&ray, max_toi, true, filter)
            .and_then(|(collider, toi)| {
                let tag = self.physics.colliders.get(collider)?.user_data;
                Some(RayHit {
                    distance_m: f64::from(toi),
                    body: BodyId::from_tag(tag)?,
                })
            }))
    }
}
