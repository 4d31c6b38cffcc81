//! Evaluation against a `TaskScene`: the success check, the staged reward, the `object`
//! observation, and the consecutive-success counter. No allocation on these paths.

use crate::spatial::{Matrix3, Se3, Vector3, matrix_to_quaternion_wxyz};

use super::scene::TaskScene;
use super::spec::{
    Axes, BodyId, BodyKind, Combine, Factor, MAX_STAGES, ObsComponent, Point, Predicate, TaskSpec,
    Term,
};

/// Whether the reward is robosuite's sparse one or its shaped (staged) one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RewardShaping {
    Sparse,
    Shaped,
}

/// The value of each reward stage, in file order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageValues {
    values: [f64; MAX_STAGES],
    len: usize,
}

impl StageValues {
    pub fn as_slice(&self) -> &[f64] {
        &self.values[..self.len]
    }
}

impl TaskSpec {
    /// `world_from_body` for any body: the scene's pose for movable bodies, the file's for the
    /// table (its box centre) and fixtures.
    pub fn world_from_body<S: TaskScene + ?Sized>(&self, scene: &S, body: BodyId) -> Se3 {
        match self.bodies[body.0].kind {
            BodyKind::Table => self
                .table
                .as_ref()
                .map(|t| t.world_from_center())
                .unwrap_or_default(),
            BodyKind::Fixture(i) => self.fixtures[i].world_from_fixture,
            BodyKind::Object(_) | BodyKind::Link { .. } => scene.world_from_body(body),
        }
    }

    /// A point in world coordinates, metres.
    pub fn point_world<S: TaskScene + ?Sized>(&self, scene: &S, point: &Point) -> Vector3<f64> {
        match *point {
            Point::Gripper => scene.world_from_gripper().translation,
            Point::Body(body) => self.world_from_body(scene, body).translation,
            Point::Site {
                body,
                body_from_site_m,
            } => self
                .world_from_body(scene, body)
                .transform_point(&body_from_site_m),
            Point::World(p) => p,
        }
    }

    /// Whether a predicate holds now.
    pub fn holds<S: TaskScene + ?Sized>(&self, scene: &S, predicate: &Predicate) -> bool {
        let z = |body: BodyId| self.world_from_body(scene, body).translation.z;
        let gripper_distance = |point: &Point| {
            (scene.world_from_gripper().translation - self.point_world(scene, point)).norm()
        };
        match predicate {
            Predicate::All(items) => items.iter().all(|p| self.holds(scene, p)),
            Predicate::Any(items) => items.iter().any(|p| self.holds(scene, p)),
            Predicate::Not(inner) => !self.holds(scene, inner),
            Predicate::HeightAbove { body, z_m } => z(*body) > *z_m,
            Predicate::HeightBelow { body, z_m } => z(*body) < *z_m,
            Predicate::InBox { body, min_m, max_m } => {
                let p = self.world_from_body(scene, *body).translation;
                (0..3).all(|i| min_m[i] < p[i] && p[i] < max_m[i])
            }
            Predicate::InContact { a, b } => scene.in_contact(*a, *b),
            Predicate::Grasped { body } => scene.is_grasped(*body),
            Predicate::GripperFarFrom { point, distance_m } => {
                gripper_distance(point) > *distance_m
            }
            Predicate::GripperNear { point, distance_m } => gripper_distance(point) < *distance_m,
            Predicate::JointAbove { joint, angle_rad } => {
                scene.joint_position_rad(*joint) > *angle_rad
            }
            Predicate::JointBelow { joint, angle_rad } => {
                scene.joint_position_rad(*joint) < *angle_rad
            }
        }
    }

    /// The task's success check at this instant.
    pub fn is_success<S: TaskScene + ?Sized>(&self, scene: &S) -> bool {
        self.holds(scene, &self.success)
    }

    /// Every stage's value (un-normalised), in file order.
    pub fn stage_values<S: TaskScene + ?Sized>(&self, scene: &S) -> StageValues {
        let mut out = StageValues {
            values: [0.0; MAX_STAGES],
            len: self.reward.stages.len(),
        };
        for (s, stage) in self.reward.stages.iter().enumerate() {
            out.values[s] = stage
                .terms
                .iter()
                .map(|t| self.term_value(scene, t, &out.values[..s]))
                .sum();
        }
        out
    }

    fn term_value<S: TaskScene + ?Sized>(&self, scene: &S, term: &Term, earlier: &[f64]) -> f64 {
        if let Some(gate) = &term.when
            && !self.holds(scene, gate)
        {
            return 0.0;
        }
        let factor = match term.factor {
            Factor::One => 1.0,
            Factor::TanhDistance {
                from,
                to,
                gain_per_m,
                axes,
            } => {
                let d = self.point_world(scene, &to) - self.point_world(scene, &from);
                let distance = match axes {
                    Axes::Xyz => d.norm(),
                    Axes::Xy => (d.x * d.x + d.y * d.y).sqrt(),
                    Axes::Z => d.z.abs(),
                };
                1.0 - (gain_per_m * distance).tanh()
            }
            Factor::TanhHeightDeficit {
                body,
                target_z_m,
                gain_per_m,
            } => {
                let z = self.world_from_body(scene, body).translation.z;
                1.0 - (gain_per_m * (target_z_m - z).max(0.0)).tanh()
            }
            Factor::JointFraction {
                joint,
                full_scale_rad,
            } => scene.joint_position_rad(joint).abs() / full_scale_rad,
            Factor::Stage(index) => earlier[index],
        };
        let value = term.weight * factor;
        match term.clip {
            Some([lo, hi]) => value.clamp(lo, hi),
            None => value,
        }
    }

    /// The un-normalised reward: `success_reward` on success, else (shaped) the stages
    /// combined, else 0.
    pub fn raw_reward<S: TaskScene + ?Sized>(&self, scene: &S, shaping: RewardShaping) -> f64 {
        if self.is_success(scene) {
            return self.reward.success_reward;
        }
        match shaping {
            RewardShaping::Sparse => 0.0,
            RewardShaping::Shaped => {
                let stages = self.stage_values(scene);
                let values = stages.as_slice();
                match self.reward.combine {
                    Combine::Sum => values.iter().sum(),
                    Combine::Max => values.iter().copied().reduce(f64::max).unwrap_or(0.0),
                }
            }
        }
    }

    /// robosuite's reward: `raw_reward * reward_scale / normaliser` (so a success gives
    /// `reward_scale`).
    pub fn reward<S: TaskScene + ?Sized>(
        &self,
        scene: &S,
        shaping: RewardShaping,
        reward_scale: f64,
    ) -> f64 {
        self.raw_reward(scene, shaping) * reward_scale / self.reward.normaliser
    }

    /// The `object` observation vector, written into `out` (cleared first; its capacity is
    /// kept, so reuse one buffer to avoid allocating).
    pub fn object_observation<S: TaskScene + ?Sized>(&self, scene: &S, out: &mut Vec<f64>) {
        out.clear();
        let world_from_gripper = scene.world_from_gripper();
        let eef = world_from_gripper.translation;
        for component in &self.observation.components {
            match *component {
                ObsComponent::Position(p) => push3(out, self.point_world(scene, &p)),
                ObsComponent::QuatXyzw(body) => {
                    push_quat_xyzw(out, &self.world_from_body(scene, body).rotation)
                }
                ObsComponent::PointMinusEef(p) => push3(out, self.point_world(scene, &p) - eef),
                ObsComponent::EefMinusPoint(p) => push3(out, eef - self.point_world(scene, &p)),
                ObsComponent::Difference { from, to } => push3(
                    out,
                    self.point_world(scene, &to) - self.point_world(scene, &from),
                ),
                ObsComponent::PositionInEef(body) => {
                    let p = self.world_from_body(scene, body).translation;
                    push3(out, world_from_gripper.inverse_transform_point(&p));
                }
                ObsComponent::QuatInEefXyzw(body) => {
                    let world_from_object = self.world_from_body(scene, body).rotation;
                    let gripper_from_object =
                        world_from_gripper.rotation.transpose() * world_from_object;
                    push_quat_xyzw(out, &gripper_from_object);
                }
                ObsComponent::JointPosition(joint) => out.push(scene.joint_position_rad(joint)),
            }
        }
    }
}

fn push3(out: &mut Vec<f64>, v: Vector3<f64>) {
    out.extend_from_slice(&[v.x, v.y, v.z]);
}

/// Quaternion x, y, z, w of a rotation, in the w >= 0 hemisphere.
fn push_quat_xyzw(out: &mut Vec<f64>, rotation: &Matrix3<f64>) {
    let [w, x, y, z] = matrix_to_quaternion_wxyz(rotation);
    let s = if w < 0.0 { -1.0 } else { 1.0 };
    out.extend_from_slice(&[s * x, s * y, s * z, s * w]);
}

/// Counts consecutive successful control steps: an episode succeeds once the success check
/// has held for `success_hold_steps` steps in a row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SuccessTracker {
    hold_steps: u32,
    streak: u32,
}

impl SuccessTracker {
    pub fn new(spec: &TaskSpec) -> Self {
        Self {
            hold_steps: spec.success_hold_steps,
            streak: 0,
        }
    }

    /// Records one control step's success check; returns whether the episode has succeeded.
    pub fn update(&mut self, success_now: bool) -> bool {
        self.streak = if success_now {
            self.streak.saturating_add(1)
        } else {
            0
        };
        self.is_done()
    }

    pub fn is_done(&self) -> bool {
        self.streak >= self.hold_steps
    }

    /// Consecutive successful steps so far.
    pub fn streak(&self) -> u32 {
        self.streak
    }

    pub fn reset(&mut self) {
        self.streak = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::rotation_about_axis;

    #[test]
    fn quaternions_are_reported_xyzw_in_the_w_positive_hemisphere() {
        let mut out = Vec::new();
        // 3 rad about z: w = cos(1.5) > 0
        push_quat_xyzw(&mut out, &rotation_about_axis(&Vector3::z(), 3.0));
        assert!((out[2] - 1.5f64.sin()).abs() < 1e-12 && (out[3] - 1.5f64.cos()).abs() < 1e-12);
        // 4 rad about z is -2.28 rad: the same rotation, reported with w >= 0
        out.clear();
        push_quat_xyzw(&mut out, &rotation_about_axis(&Vector3::z(), 4.0));
        let half = (4.0 - 2.0 * std::f64::consts::PI) / 2.0;
        assert!(out[3] > 0.0);
        assert!((out[2] - half.sin()).abs() < 1e-12 && (out[3] - half.cos()).abs() < 1e-12);
    }
}
