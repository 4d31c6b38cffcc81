//! The physical world: the Panda as a Rapier multibody (reduced coordinates) built from the same
//! `model::Model` the controllers use, plus static and dynamic objects and articulated fixtures;
//! contact and ray queries; exact state save/restore. This is the only module that names Rapier:
//! its f32 glam types stay inside, everything crossing the boundary is f64 nalgebra / `Se3`.
//!
//! One `World::step` advances `SimConfig::timestep_secs` (2 ms by default) with the joint efforts
//! last given to `set_joint_efforts` (held until changed, like MuJoCo's `ctrl`).

mod chain;
mod config;
mod convert;
mod mesh;
mod objects;
#[cfg(test)]
mod pitfall_tests;
mod queries;
mod scene;
mod state;

use nalgebra::Vector3;
use rapier3d::prelude::{
    CCDSolver, CoefficientCombineRule, ColliderBuilder, ColliderHandle, ContactPair, Group,
    InteractionGroups, InteractionTestMode, PhysicsPipeline, PhysicsWorld, QueryFilter, Ray,
    RigidBodyBuilder, RigidBodyHandle, SharedShape, SpringCoefficients,
};

use crate::model::{JointKind, Model, Shape};
use crate::spatial::Se3;
use chain::{Chain, ChainJoint};
use convert::{pose_from_rapier, pose_to_rapier, vector_from_rapier, vector_to_rapier};

pub use config::SimConfig;
pub use objects::{
    ArticulatedHandle, ArticulatedLinkSpec, ArticulatedSpec, Mass, Material, ObjectHandle,
    ObjectShape, Primitive, ShapePart,
};
pub use state::Snapshot;

/// What can go wrong in the simulator. None of these is a panic.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("invalid input: {0}")]
    InvalidInput(String),
    #[error("{what} has {got} entries, expected {expected}")]
    WrongLength {
        what: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("the simulation diverged: {0} (restore a state to continue)")]
    Diverged(String),
    #[error("collision mesh: {0}")]
    Mesh(String),
    #[error("invalid object: {0}")]
    InvalidObject(String),
    #[error("no such object or articulated object in this world")]
    UnknownHandle,
    #[error("snapshot belongs to a world with a different set of objects")]
    SnapshotMismatch,
}

/// A body in the world: a robot body by its model index (0 = the fixed base, i = the body moved
/// by joint i), or an object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BodyId {
    Robot(usize),
    Object(ObjectHandle),
}

/// The collision group of the robot's colliders (see `World::build`).
const ROBOT_COLLISION_GROUP: Group = Group::GROUP_32;

const TAG_ROBOT: u128 = 1 << 64;
const TAG_OBJECT: u128 = 2 << 64;
const TAG_MASK: u128 = !((1u128 << 64) - 1);

impl BodyId {
    fn tag(self) -> u128 {
        match self {
            BodyId::Robot(i) => TAG_ROBOT | i as u128,
            BodyId::Object(h) => TAG_OBJECT | h.0 as u128,
        }
    }

    fn from_tag(tag: u128) -> Option<BodyId> {
        let index = (tag & !TAG_MASK) as usize;
        match tag & TAG_MASK {
            TAG_ROBOT => Some(BodyId::Robot(index)),
            TAG_OBJECT => Some(BodyId::Object(ObjectHandle(index))),
            _ => None,
        }
    }
}

/// Velocity of an object, world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectVelocity {
    /// Velocity of the object frame's origin, m/s.
    pub linear_world_mps: Vector3<f64>,
    pub angular_world_radps: Vector3<f64>,
}

/// One contact point between two bodies, as the narrow phase found it at the last step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactPoint {
    /// Midpoint of the two surface points, world frame, m.
    pub point_world: Vector3<f64>,
    /// Unit normal pointing from the other body into the body asked about (the direction in
    /// which the contact pushes it).
    pub normal_world: Vector3<f64>,
    /// Signed separation, m (negative: penetration).
    pub distance_m: f64,
    /// Normal force the contact carried during the last step, N.
    pub normal_force_n: f64,
}

/// First hit of a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayHit {
    pub distance_m: f64,
    pub body: BodyId,
}

/// How an object was added, kept so that `set_state` can rebuild the world exactly.
#[derive(Clone, Debug)]
enum Recipe {
    Static {
        name: String,
        shape: ObjectShape,
        world_from_object: Se3,
        material: Material,
    },
    Dynamic {
        name: String,
        shape: ObjectShape,
        world_from_object: Se3,
        mass: Mass,
        material: Material,
    },
    Articulated(ArticulatedSpec),
}

impl Recipe {
    /// What must match for a snapshot to fit a world: the kind and name of each addition.
    fn signature(&self) -> (u8, &str) {
        match self {
            Recipe::Static { name, .. } => (0, name),
            Recipe::Dynamic { name, .. } => (1, name),
            Recipe::Articulated(spec) => (2, &spec.name),
        }
    }
}

#[derive(Clone, Debug)]
struct Object {
    name: String,
    body: RigidBodyHandle,
    colliders: Vec<ColliderHandle>,
    dynamic: bool,
}

#[derive(Clone, Debug)]
struct Articulation {
    chain: Chain,
    /// Object handle of each body of the chain (0 = the base).
    objects: Vec<ObjectHandle>,
    /// Index into `World::recipes` (its spec holds the current joint limits).
    recipe: usize,
    /// Held joint efforts (N m or N per joint), applied at every step; empty: none.
    efforts: Vec<f64>,
}

/// The robot's collision shapes, computed once (convex hulls of the URDF meshes).
#[derive(Clone)]
struct RobotShape {
    body: usize,
    body_from_shape: Se3,
    shape: SharedShape,
    /// The grasping surface of a finger (`SimConfig::finger_pad_friction`).
    finger_pad: bool,
}

/// Marks each finger's pad: on a body moved by a prismatic joint, the collision shape furthest
/// out along the finger (the URDF's "rubber tip").
fn mark_finger_pads(model: &Model, shapes: &mut [RobotShape]) {
    for (j, joint) in model.joints.iter().enumerate() {
        if joint.kind != crate::model::JointKind::Prismatic {
            continue;
        }
        let body = j + 1;
        let tip = shapes
            .iter()
            .enumerate()
            .filter(|(_, s)| s.body == body)
            .max_by(|(_, a), (_, b)| {
                a.body_from_shape
                    .translation
                    .z
                    .total_cmp(&b.body_from_shape.translation.z)
            })
            .map(|(i, _)| i);
        if let Some(i) = tip {
            shapes[i].finger_pad = true;
        }
    }
}

/// The simulated world. See the module docs.
pub struct World {
    physics: PhysicsWorld,
    model: Model,
    config: SimConfig,
    robot_shapes: Vec<RobotShape>,
    robot: Chain,
    effort_limits: Vec<f64>,
    objects: Vec<Object>,
    articulations: Vec<Articulation>,
    recipes: Vec<Recipe>,
    time_secs: f64,
    /// nv: joint efforts held for the following steps.
    efforts: Vec<f64>,
    /// nv: joint positions and velocities after the last step or state change.
    q: Vec<f64>,
    qd: Vec<f64>,
    divergence: Option<String>,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("model", &self.model.name)
            .field("time_secs", &self.time_secs)
            .field("q", &self.q)
            .field("objects", &self.objects.len())
            .field("articulations", &self.articulations.len())
            .field("divergence", &self.divergence)
            .finish_non_exhaustive()
    }
}

fn check_finite(values: &[f64], what: &str) -> Result<(), SimError> {
    match values.iter().position(|x| !x.is_finite()) {
        Some(k) => Err(SimError::InvalidInput(format!(
            "{what}[{k}] = {}",
            values[k]
        ))),
        None => Ok(()),
    }
}

fn check_len(values: &[f64], what: &'static str, expected: usize) -> Result<(), SimError> {
    if values.len() == expected {
        Ok(())
    } else {
        Err(SimError::WrongLength {
            what,
            got: values.len(),
            expected,
        })
    }
}

/// Rapier shape and its placement in the body frame for a URDF collision geometry.
fn robot_shape(geometry: &crate::model::Geometry) -> Result<RobotShape, SimError> {
    let (shape, geometry_from_shape) = match &geometry.shape {
        Shape::Box { half_extents } => (
            objects::primitive_shape(&Primitive::Box {
                half_extents_m: *half_extents,
            })?
            .0,
            Se3::identity(),
        ),
        Shape::Cylinder { radius, length } => objects::primitive_shape(&Primitive::Cylinder {
            radius_m: *radius,
            half_height_m: 0.5 * length,
        })?,
        Shape::Capsule { radius, length } => (
            SharedShape::capsule_z(0.5 * *length as f32, *radius as f32),
            Se3::identity(),
        ),
        Shape::Sphere { radius } => (SharedShape::ball(*radius as f32), Se3::identity()),
        Shape::Mesh { uri, path, scale } => {
            let path = path
                .as_ref()
                .ok_or_else(|| SimError::Mesh(format!("{uri} did not resolve to a file")))?;
            let vertices = mesh::load_stl_vertices(path, [scale.x, scale.y, scale.z])?;
            let points: Vec<_> = vertices
                .iter()
                .map(|v| vector_to_rapier(&Vector3::new(v[0], v[1], v[2])))
                .collect();
            let shape = SharedShape::convex_hull(&points)
                .ok_or_else(|| SimError::Mesh(format!("{uri}: no convex hull")))?;
            (shape, Se3::identity())
        }
    };
    Ok(RobotShape {
        body: geometry.body,
        body_from_shape: geometry.body_from_geometry * geometry_from_shape,
        shape,
        finger_pad: false,
    })
}

impl World {
    /// A world with the robot of `model` standing at `config.world_from_robot_base`, at q = 0
    /// (clamped into the joint limits) and at rest. Mimic joints are coupled to their leaders.
    pub fn new(model: &Model, config: &SimConfig) -> Result<World, SimError> {
        let mut robot_shapes = model
            .collisions
            .iter()
            .map(robot_shape)
            .collect::<Result<Vec<_>, _>>()?;
        mark_finger_pads(model, &mut robot_shapes);
        Self::build(model, config, robot_shapes, &[])
    }

    fn build(
        model: &Model,
        config: &SimConfig,
        robot_shapes: Vec<RobotShape>,
        recipes: &[Recipe],
    ) -> Result<World, SimError> {
        let nv = model.nv;
        let armature = config.armature_for(model);
        let damping = config.damping_for(model);
        let friction_loss = config.friction_loss_for(model);
        check_len(&armature, "joint_armature", nv)?;
        check_len(&damping, "joint_damping", nv)?;
        check_len(&friction_loss, "joint_friction_loss", nv)?;
        for (values, what) in [
            (&armature, "joint_armature"),
            (&damping, "joint_damping"),
            (&friction_loss, "joint_friction_loss"),
        ] {
            check_finite(values, what)?;
        }
        let dt = config.timestep_secs;
        for (value, what) in [
            (dt, "timestep_secs"),
            (
                config.contact_natural_frequency_hz,
                "contact_natural_frequency_hz",
            ),
            (config.contact_damping_ratio, "contact_damping_ratio"),
            (config.max_joint_speed, "max_joint_speed"),
            (config.max_object_speed_mps, "max_object_speed_mps"),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(SimError::InvalidInput(format!(
                    "{what} = {value} (must be positive)"
                )));
            }
        }
        for (value, what) in [
            (
                config.contact_prediction_distance_m,
                "contact_prediction_distance_m",
            ),
            (config.touch_distance_m, "touch_distance_m"),
            (config.robot_friction, "robot_friction"),
            (config.finger_pad_friction, "finger_pad_friction"),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(SimError::InvalidInput(format!(
                    "{what} = {value} (must be non-negative)"
                )));
            }
        }
        check_finite(config.gravity_world_mps2.as_slice(), "gravity_world_mps2")?;
        if !config.world_from_robot_base.is_finite() {
            return Err(SimError::InvalidInput("world_from_robot_base".into()));
        }
        let mut physics = PhysicsWorld {
            gravity: vector_to_rapier(&config.gravity_world_mps2),
            ..PhysicsWorld::default()
        };
        let parameters = &mut physics.integration_parameters;
        parameters.dt = dt as f32;
        parameters.num_solver_iterations = config.solver_iterations.max(1);
        parameters.num_internal_pgs_iterations = config.pgs_iterations_per_substep.max(1);
        let softness = SpringCoefficients::new(
            config.contact_natural_frequency_hz as f32,
            config.contact_damping_ratio as f32,
        );
        parameters.contact_softness = softness;
        parameters.static_contact_softness = softness;
        parameters.normalized_prediction_distance = config.contact_prediction_distance_m as f32;
        parameters.contact_recycling = config.contact_recycling;

        let robot_friction = config.robot_friction as f32;
        let finger_pad_friction = config.finger_pad_friction as f32;
        // the robot's links do not touch each other (the multibody's self-contacts are off, as
        // they would make overlapping neighbour links explode): a collision group of their own
        // keeps their pairs out of the broad phase altogether, instead of the narrow phase
        // finding and dropping about 36 of them at every step
        let robot_groups = InteractionGroups::new(
            ROBOT_COLLISION_GROUP,
            Group::ALL.difference(ROBOT_COLLISION_GROUP),
            InteractionTestMode::And,
        );
        let collider_for = |shape: &RobotShape| {
            ColliderBuilder::new(shape.shape.clone())
                .position(pose_to_rapier(&shape.body_from_shape))
                .density(0.0)
                .friction(if shape.finger_pad {
                    finger_pad_friction
                } else {
                    robot_friction
                })
                .friction_combine_rule(CoefficientCombineRule::Max)
                .collision_groups(robot_groups)
        };
        let root_colliders = robot_shapes
            .iter()
            .filter(|s| s.body == 0)
            .map(collider_for)
            .collect();
        let joints = model
            .joints
            .iter()
            .enumerate()
            .map(|(j, joint)| ChainJoint {
                parent: model.parents[j + 1],
                parent_from_joint: joint.parent_from_joint,
                axis: joint.axis,
                kind: joint.kind,
                lower: joint.lower,
                upper: joint.upper,
                damping: damping[j],
                armature: armature[j],
                friction_loss: friction_loss[j],
                spring: (0.0, 0.0),
                inertia: Some(model.inertias[j + 1]),
                colliders: robot_shapes
                    .iter()
                    .filter(|s| s.body == j + 1)
                    .map(collider_for)
                    .collect(),
            })
            .collect();
        let robot = Chain::build(
            &mut physics,
            &config.world_from_robot_base,
            root_colliders,
            joints,
            &|i| BodyId::Robot(i).tag(),
        )?;
        for (j, joint) in model.joints.iter().enumerate() {
            if let Some((leader, coeff, offset)) = joint.mimic
                && config.couple_mimic_joints
                && leader < nv
                && leader != j
            {
                robot.couple(&mut physics, leader, j, coeff, offset);
            }
        }
        let mut world = World {
            physics,
            model: model.clone(),
            config: config.clone(),
            robot_shapes,
            robot,
            effort_limits: model.effort_limits(),
            objects: Vec::new(),
            articulations: Vec::new(),
            recipes: Vec::new(),
            time_secs: 0.0,
            efforts: vec![0.0; nv],
            q: vec![0.0; nv],
            qd: vec![0.0; nv],
            divergence: None,
        };
        for recipe in recipes {
            world.add(recipe.clone())?;
        }
        // start inside the joint limits (the Panda's joint 4 range excludes 0)
        let q0: Vec<f64> = model
            .joints
            .iter()
            .map(|j| 0.0f64.clamp(j.lower.min(j.upper), j.upper.max(j.lower)))
            .collect();
        world
            .robot
            .write_state(&mut world.physics, &q0, &vec![0.0; nv]);
        // a zero-length step applies the mass properties (they read zero until a step) and runs
        // collision detection
        world.refresh_collisions();
        world.refresh_robot_state();
        Ok(world)
    }

    fn add(&mut self, recipe: Recipe) -> Result<usize, SimError> {
        let index = match &recipe {
            Recipe::Static {
                name,
                shape,
                world_from_object,
                material,
            } => self.insert_rigid(name, shape, world_from_object, None, material)?,
            Recipe::Dynamic {
                name,
                shape,
                world_from_object,
                mass,
                material,
            } => self.insert_rigid(name, shape, world_from_object, Some(mass), material)?,
            Recipe::Articulated(spec) => self.insert_articulated(spec, self.recipes.len())?,
        };
        self.recipes.push(recipe);
        Ok(index)
    }

    fn colliders_with_material(
        shape: &ObjectShape,
        material: &Material,
        density: f32,
        tag: u128,
    ) -> Result<Vec<ColliderBuilder>, SimError> {
        let (friction, restitution) = objects::material_coefficients(material)?;
        Ok(objects::shape_colliders(shape)?
            .into_iter()
            .map(|c| {
                c.friction(friction)
                    .friction_combine_rule(CoefficientCombineRule::Max)
                    .restitution(restitution)
                    .density(density)
                    .user_data(tag)
            })
            .collect())
    }

    fn total_volume(shape: &ObjectShape) -> Result<f64, SimError> {
        let mut volume = 0.0;
        for collider in objects::shape_colliders(shape)? {
            volume += f64::from(collider.shape.mass_properties(1.0).mass());
        }
        Ok(volume)
    }

    fn insert_rigid(
        &mut self,
        name: &str,
        shape: &ObjectShape,
        world_from_object: &Se3,
        mass: Option<&Mass>,
        material: &Material,
    ) -> Result<usize, SimError> {
        if !world_from_object.is_finite() {
            return Err(SimError::InvalidInput(format!("pose of {name}")));
        }
        let handle = ObjectHandle(self.objects.len());
        let tag = BodyId::Object(handle).tag();
        let (builder, density) = match mass {
            Some(mass) => (
                RigidBodyBuilder::dynamic().can_sleep(false),
                objects::density_for(mass, Self::total_volume(shape)?)?,
            ),
            None => (RigidBodyBuilder::fixed(), 0.0),
        };
        let colliders = Self::colliders_with_material(shape, material, density, tag)?;
        let body = self.physics.insert_body(
            builder
                .pose(pose_to_rapier(world_from_object))
                .user_data(tag),
        );
        let colliders: Vec<ColliderHandle> = colliders
            .into_iter()
            .map(|c| self.physics.insert_collider(c, Some(body)))
            .collect();
        if mass.is_some()
            && (material.linear_damping_n_s_per_m > 0.0
                || material.angular_damping_n_m_s_per_rad > 0.0)
        {
            self.set_damping_from_si(body, material);
        }
        self.objects.push(Object {
            name: name.to_string(),
            body,
            colliders,
            dynamic: mass.is_some(),
        });
        Ok(handle.0)
    }

    /// Rapier's damping rates for a body from MuJoCo-style viscous damping (see `Material`).
    fn set_damping_from_si(&mut self, body: RigidBodyHandle, material: &Material) {
        let Some(rb) = self.physics.bodies.get_mut(body) else {
            return;
        };
        rb.recompute_mass_properties_from_colliders(&self.physics.colliders);
        let props = rb.mass_properties().local_mprops;
        let mass = f64::from(props.mass());
        let inertia = props.principal_inertia();
        let mean_inertia = f64::from(inertia.x + inertia.y + inertia.z) / 3.0;
        if mass > 0.0 {
            rb.set_linear_damping((material.linear_damping_n_s_per_m / mass) as f32);
        }
        if mean_inertia > 0.0 {
            rb.set_angular_damping((material.angular_damping_n_m_s_per_rad / mean_inertia) as f32);
        }
    }

    fn insert_articulated(
        &mut self,
        spec: &ArticulatedSpec,
        recipe: usize,
    ) -> Result<usize, SimError> {
        if !spec.world_from_base.is_finite() {
            return Err(SimError::InvalidInput(format!("pose of {}", spec.name)));
        }
        let first = self.objects.len();
        let handles: Vec<ObjectHandle> = (0..=spec.links.len())
            .map(|k| ObjectHandle(first + k))
            .collect();
        let root_colliders = match &spec.base_shape {
            Some(shape) => Self::colliders_with_material(
                shape,
                &spec.base_material,
                0.0,
                BodyId::Object(handles[0]).tag(),
            )?,
            None => Vec::new(),
        };
        let mut joints = Vec::with_capacity(spec.links.len());
        for (k, link) in spec.links.iter().enumerate() {
            let parent = match link.parent {
                None => 0,
                Some(p) if p < k => p + 1,
                Some(p) => {
                    return Err(SimError::InvalidObject(format!(
                        "{}: link {k} has parent {p}, which does not come before it",
                        spec.name
                    )));
                }
            };
            if !link.parent_from_joint.is_finite() {
                return Err(SimError::InvalidInput(format!(
                    "{}: joint frame of link {k}",
                    spec.name
                )));
            }
            check_finite(
                &[
                    link.damping,
                    link.friction_loss,
                    link.armature,
                    link.spring_stiffness,
                    link.spring_rest,
                ],
                "articulated joint parameters",
            )?;
            if link.lower.is_nan() || link.upper.is_nan() || link.lower > link.upper {
                return Err(SimError::InvalidObject(format!(
                    "{}: limits of link {k} are [{}, {}]",
                    spec.name, link.lower, link.upper
                )));
            }
            let density = match &link.inertia {
                Some(inertia) => {
                    if !(inertia.mass.is_finite()
                        && inertia.mass > 0.0
                        && inertia.com.iter().all(|c| c.is_finite())
                        && inertia.inertia_about_com.iter().all(|c| c.is_finite()))
                    {
                        return Err(SimError::InvalidObject(format!(
                            "{}: inertia of link {k} is not a finite positive mass",
                            spec.name
                        )));
                    }
                    0.0
                }
                None => objects::density_for(&link.mass, Self::total_volume(&link.shape)?)?,
            };
            joints.push(ChainJoint {
                parent,
                parent_from_joint: link.parent_from_joint,
                axis: objects::unit_axis(&link.axis)?,
                kind: link.kind,
                lower: link.lower,
                upper: link.upper,
                damping: link.damping,
                armature: link.armature,
                friction_loss: link.friction_loss,
                spring: (link.spring_stiffness, link.spring_rest),
                inertia: link.inertia,
                colliders: Self::colliders_with_material(
                    &link.shape,
                    &link.material,
                    density,
                    BodyId::Object(handles[k + 1]).tag(),
                )?,
            });
        }
        let chain = Chain::build(
            &mut self.physics,
            &spec.world_from_base,
            root_colliders,
            joints,
            &|i| BodyId::Object(handles[i]).tag(),
        )?;
        // links of an articulated object that are not parent and child collide (MuJoCo's rule):
        // the door's latch tip meets the frame's post, which holds the door shut until the
        // handle turns. Parent-child pairs stay filtered by their joints.
        if let Some(multibody) = chain
            .multibody
            .and_then(|index| self.physics.multibody_joints.get_multibody_mut(index))
        {
            multibody.set_self_contacts_enabled(true);
        }
        for (k, handle) in handles.iter().enumerate() {
            let name = if k == 0 {
                spec.name.clone()
            } else {
                format!("{}/{}", spec.name, spec.links[k - 1].name)
            };
            self.objects.push(Object {
                name,
                body: chain.bodies[k],
                colliders: chain.colliders[k].clone(),
                dynamic: k > 0,
            });
            debug_assert_eq!(handle.0, self.objects.len() - 1);
        }
        self.articulations.push(Articulation {
            chain,
            objects: handles,
            recipe,
            efforts: Vec::new(),
        });
        Ok(self.articulations.len() - 1)
    }

    // ---------------------------------------------------------------- robot

    /// The model the robot was built from.
    pub fn model(&self) -> &Model {
        &self.model
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// Simulated time since the world was built, seconds.
    pub fn time_secs(&self) -> f64 {
        self.time_secs
    }

    /// Joint positions (nv; rad or m) after the last step or state change.
    pub fn robot_q(&self) -> &[f64] {
        &self.q
    }

    /// Joint velocities (nv; rad/s or m/s).
    pub fn robot_qd(&self) -> &[f64] {
        &self.qd
    }

    /// The joint efforts (N m or N) applied at each following step, after clamping.
    pub fn joint_efforts(&self) -> &[f64] {
        &self.efforts
    }

    /// Holds these joint efforts (nv, N m or N) for the following steps (until the next call or
    /// a state restore). A non-finite or wrongly sized input is refused and the previous
    /// efforts stay.
    pub fn set_joint_efforts(&mut self, efforts: &[f64]) -> Result<(), SimError> {
        check_len(efforts, "joint efforts", self.model.nv)?;
        check_finite(efforts, "joint efforts")?;
        for (j, (held, &effort)) in self.efforts.iter_mut().zip(efforts).enumerate() {
            let limit = self.effort_limits[j];
            *held = if self.config.clamp_efforts_to_limits && limit > 0.0 {
                effort.clamp(-limit, limit)
            } else {
                effort
            };
        }
        Ok(())
    }

    /// Teleports the robot to joint positions `q` and velocities `qd` (nv each): sets the
    /// coordinates, runs forward kinematics and moves the rigid bodies and their colliders.
    pub fn set_robot_state(&mut self, q: &[f64], qd: &[f64]) -> Result<(), SimError> {
        let nv = self.model.nv;
        check_len(q, "q", nv)?;
        check_len(qd, "qd", nv)?;
        check_finite(q, "q")?;
        check_finite(qd, "qd")?;
        self.robot.write_state(&mut self.physics, q, qd);
        self.refresh_robot_state();
        self.refresh_collisions();
        Ok(())
    }

    /// World placement of robot body i (0 = base), as Rapier has it.
    /// The friction coefficients of the colliders on robot body `body` (empty for an unknown
    /// body), in the order the URDF lists its collision shapes.
    pub fn robot_body_frictions(&self, body: usize) -> Vec<f64> {
        self.robot
            .colliders
            .get(body)
            .map(|handles| {
                handles
                    .iter()
                    .filter_map(|h| self.physics.colliders.get(*h))
                    .map(|c| f64::from(c.friction()))
                    .collect()
            })
            .unwrap_or_default()
    }

    pub fn robot_body_pose(&self, body: usize) -> Result<Se3, SimError> {
        self.robot
            .body_pose(&self.physics, body)
            .ok_or(SimError::UnknownHandle)
    }

    fn refresh_robot_state(&mut self) {
        self.robot
            .read_state(&self.physics, &mut self.q, &mut self.qd);
    }

    // ---------------------------------------------------------------- stepping

    /// Advances one time step. An exploded or non-finite state is reported as
    /// `SimError::Diverged` (and every later step refuses until a state is restored).
    pub fn step(&mut self) -> Result<(), SimError> {
        if let Some(reason) = &self.divergence {
            return Err(SimError::Diverged(reason.clone()));
        }
        self.robot.apply_efforts(&mut self.physics, &self.efforts);
        for articulation in self.articulations.iter().filter(|a| !a.efforts.is_empty()) {
            articulation
                .chain
                .apply_efforts(&mut self.physics, &articulation.efforts);
        }
        self.physics.step();
        self.time_secs += self.config.timestep_secs;
        self.refresh_robot_state();
        if let Some(reason) = self.find_divergence() {
            self.divergence = Some(reason.clone());
            return Err(SimError::Diverged(reason));
        }
        Ok(())
    }

    fn find_divergence(&self) -> Option<String> {
        if !self.physics.quarantine().bodies().is_empty() {
            return Some("Rapier quarantined a body with a non-finite pose or velocity".into());
        }
        for (j, (&q, &qd)) in self.q.iter().zip(&self.qd).enumerate() {
            if !q.is_finite() || !qd.is_finite() || qd.abs() > self.config.max_joint_speed {
                let name = &self.model.joints[j].name;
                return Some(format!("robot joint {name}: q = {q}, qd = {qd}"));
            }
        }
        for object in self.objects.iter().filter(|o| o.dynamic) {
            if let Some(rb) = self.physics.bodies.get(object.body) {
                let speed = rb.linvel().length();
                let finite = rb.position().is_finite() && rb.angvel().is_finite();
                if !finite
                    || !speed.is_finite()
                    || f64::from(speed) > self.config.max_object_speed_mps
                {
                    return Some(format!("object {}: speed {speed} m/s", object.name));
                }
            }
        }
        None
    }

    /// The divergence that stopped stepping, if any.
    pub fn divergence(&self) -> Option<&str> {
        self.divergence.as_deref()
    }
}
