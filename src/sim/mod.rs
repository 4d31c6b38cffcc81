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

use nalgebra::Vector3;
use rapier3d::prelude::{
    CCDSolver, CoefficientCombineRule, ColliderBuilder, ColliderHandle, ContactPair,
    PhysicsPipeline, PhysicsWorld, QueryFilter, Ray, RigidBodyBuilder, RigidBodyHandle,
    SharedShape, SpringCoefficients,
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

/// What can go wrong in the simulator. None of these is a panic.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("non-finite input: {0}")]
    NonFiniteInput(String),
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
}

/// The robot's collision shapes, computed once (convex hulls of the URDF meshes).
#[derive(Clone)]
struct RobotShape {
    body: usize,
    body_from_shape: Se3,
    shape: SharedShape,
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
    num_recipes: usize,
}

impl std::fmt::Debug for Snapshot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Snapshot")
            .field("time_secs", &self.time_secs)
            .field("q", &self.q)
            .finish_non_exhaustive()
    }
}

fn check_finite(values: &[f64], what: &str) -> Result<(), SimError> {
    match values.iter().position(|x| !x.is_finite()) {
        Some(k) => Err(SimError::NonFiniteInput(format!(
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
    })
}

impl World {
    /// A world with the robot of `model` standing at `config.world_from_robot_base`, at q = 0
    /// (clamped into the joint limits) and at rest. Mimic joints are coupled to their leaders.
    pub fn new(model: &Model, config: &SimConfig) -> Result<World, SimError> {
        let robot_shapes = model
            .collisions
            .iter()
            .map(robot_shape)
            .collect::<Result<Vec<_>, _>>()?;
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
        if !(dt.is_finite() && dt > 0.0) {
            return Err(SimError::NonFiniteInput(format!("timestep_secs = {dt}")));
        }
        check_finite(config.gravity_world_mps2.as_slice(), "gravity_world_mps2")?;
        if !config.world_from_robot_base.is_finite() {
            return Err(SimError::NonFiniteInput("world_from_robot_base".into()));
        }
        let mut physics = PhysicsWorld {
            gravity: vector_to_rapier(&config.gravity_world_mps2),
            ..PhysicsWorld::default()
        };
        let parameters = &mut physics.integration_parameters;
        parameters.dt = dt as f32;
        parameters.num_solver_iterations = config.solver_iterations.max(1);
        let softness = SpringCoefficients::new(
            config.contact_natural_frequency_hz as f32,
            config.contact_damping_ratio as f32,
        );
        parameters.contact_softness = softness;
        parameters.static_contact_softness = softness;
        parameters.normalized_prediction_distance = config.contact_prediction_distance_m as f32;
        parameters.contact_recycling = config.contact_recycling;

        let robot_friction = config.robot_friction as f32;
        let collider_for = |shape: &RobotShape| {
            ColliderBuilder::new(shape.shape.clone())
                .position(pose_to_rapier(&shape.body_from_shape))
                .density(0.0)
                .friction(robot_friction)
                .friction_combine_rule(CoefficientCombineRule::Max)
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
            return Err(SimError::NonFiniteInput(format!("pose of {name}")));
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
        let colliders = colliders
            .into_iter()
            .map(|c| self.physics.insert_collider(c, Some(body)))
            .collect();
        self.objects.push(Object {
            name: name.to_string(),
            body,
            colliders,
            dynamic: mass.is_some(),
        });
        Ok(handle.0)
    }

    fn insert_articulated(
        &mut self,
        spec: &ArticulatedSpec,
        recipe: usize,
    ) -> Result<usize, SimError> {
        if !spec.world_from_base.is_finite() {
            return Err(SimError::NonFiniteInput(format!("pose of {}", spec.name)));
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
                return Err(SimError::NonFiniteInput(format!(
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
            let density = objects::density_for(&link.mass, Self::total_volume(&link.shape)?)?;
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
                inertia: None,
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
        });
        Ok(self.articulations.len() - 1)
    }

    // ---------------------------------------------------------------- scene building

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
        let articulation = self
            .articulations
            .get(handle.0)
            .ok_or(SimError::UnknownHandle)?;
        let nv = articulation.chain.nv();
        let (mut q, mut qd) = (vec![0.0; nv], vec![0.0; nv]);
        articulation
            .chain
            .read_state(&self.physics, &mut q, &mut qd);
        Ok(q)
    }

    /// Joint velocities of an articulated object.
    pub fn articulated_qd(&self, handle: ArticulatedHandle) -> Result<Vec<f64>, SimError> {
        let articulation = self
            .articulations
            .get(handle.0)
            .ok_or(SimError::UnknownHandle)?;
        let nv = articulation.chain.nv();
        let (mut q, mut qd) = (vec![0.0; nv], vec![0.0; nv]);
        articulation
            .chain
            .read_state(&self.physics, &mut q, &mut qd);
        Ok(qd)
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
    fn refresh_collisions(&mut self) {
        let dt = self.physics.integration_parameters.dt;
        self.physics.integration_parameters.dt = 0.0;
        self.physics.step();
        self.physics.integration_parameters.dt = dt;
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

    /// Holds these joint efforts (nv, N m or N) for the following steps. A non-finite or
    /// wrongly sized input is refused and the previous efforts stay.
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

    // ---------------------------------------------------------------- objects

    fn object(&self, handle: ObjectHandle) -> Result<&Object, SimError> {
        self.objects.get(handle.0).ok_or(SimError::UnknownHandle)
    }

    pub fn object_name(&self, handle: ObjectHandle) -> Result<&str, SimError> {
        Ok(&self.object(handle)?.name)
    }

    /// World placement of an object's frame.
    pub fn object_pose(&self, handle: ObjectHandle) -> Result<Se3, SimError> {
        let object = self.object(handle)?;
        let rb = self
            .physics
            .bodies
            .get(object.body)
            .ok_or(SimError::UnknownHandle)?;
        Ok(pose_from_rapier(rb.position()))
    }

    /// World velocity of an object's frame origin and its angular velocity.
    pub fn object_velocity(&self, handle: ObjectHandle) -> Result<ObjectVelocity, SimError> {
        let object = self.object(handle)?;
        let rb = self
            .physics
            .bodies
            .get(object.body)
            .ok_or(SimError::UnknownHandle)?;
        let origin = rb.position().translation;
        Ok(ObjectVelocity {
            linear_world_mps: vector_from_rapier(rb.velocity_at_point(origin)),
            angular_world_radps: vector_from_rapier(rb.angvel()),
        })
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
            return Err(SimError::NonFiniteInput("object state".into()));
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

    // ---------------------------------------------------------------- queries

    fn colliders_of(&self, body: BodyId) -> Result<&[ColliderHandle], SimError> {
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
    fn pairs_between(&self, a: BodyId, b: BodyId) -> Result<Vec<(&ContactPair, bool)>, SimError> {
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
            return Err(SimError::NonFiniteInput(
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

    // ---------------------------------------------------------------- state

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

    fn is_articulated(&self, handle: ObjectHandle) -> bool {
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

    fn push_chain_state(&self, chain: &Chain, out: &mut Vec<f64>) {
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
    fn apply_state(&mut self, state: &[f64]) {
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

    fn apply_chain_state(&mut self, chain: &Chain, state: &[f64], at: usize) -> usize {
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
            num_recipes: self.recipes.len(),
        }
    }

    /// Returns to a snapshot of this world (taken with the same objects). The world then
    /// continues bit for bit as it did from that step.
    pub fn restore(&mut self, snapshot: &Snapshot) -> Result<(), SimError> {
        if snapshot.num_recipes != self.recipes.len() {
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
        Ok(())
    }
}
