//! Builds a `sim::World` for one episode from a `TaskSpec` and its sampled `Layout`: the table,
//! the fixtures, the free objects at their sampled sizes and poses, and articulated objects (the
//! door with its panel and latch), the floor, and keeps the map from task bodies/joints to sim handles.

use crate::model::{JointKind, Model};
use crate::sim::{
    ArticulatedHandle, ArticulatedLinkSpec, ArticulatedSpec, Mass, Material, ObjectHandle,
    ObjectShape, Primitive, ShapePart, SimConfig, SimError, World,
};
use crate::spatial::Se3;
use crate::tasks::Layout;
use crate::tasks::{BaseKind, BodyKind, Geom, Shape, TaskSpec};
use nalgebra::Vector3;

/// Where each task body and joint lives in the world.
#[derive(Clone, Debug)]
pub struct SceneHandles {
    /// `bodies[BodyId.0]`: the sim object of every task body (table, fixtures, objects, links).
    pub bodies: Vec<ObjectHandle>,
    /// `joints[JointId.0]`: (articulated object, joint index within it).
    pub joints: Vec<(ArticulatedHandle, usize)>,
    /// `joint_frame_from_link[BodyId.0]`: for a link, its frame seen from the sim's joint frame
    /// (the hinge anchor offset); identity for every other body.
    pub joint_frame_from_link: Vec<Se3>,
    /// The floor: a static slab whose top face is the plane z = 0.
    pub floor: ObjectHandle,
}

/// The floor's extent from the world origin along x and y, and its half thickness (m): far
/// beyond anything a task can throw, thick enough that nothing falling crosses it in a step.
pub const FLOOR_HALF_EXTENT_M: f64 = 50.0;
pub const FLOOR_HALF_THICKNESS_M: f64 = 0.5;
/// Friction of the floor (robosuite's default geom friction).
pub const FLOOR_FRICTION: f64 = 1.0;

fn primitive(shape: &Shape) -> Primitive {
    match *shape {
        Shape::Box { half_size_m } => Primitive::Box {
            half_extents_m: half_size_m,
        },
        Shape::Cylinder {
            radius_m,
            half_height_m,
        } => Primitive::Cylinder {
            radius_m,
            half_height_m,
        },
    }
}

fn object_shape(geoms: &[Geom], frame_from_body: &Se3) -> ObjectShape {
    ObjectShape {
        parts: geoms
            .iter()
            .map(|g| ShapePart {
                object_from_part: *frame_from_body * g.body_from_geom,
                primitive: primitive(&g.shape),
            })
            .collect(),
    }
}

/// A new world for this episode: robot at the task's base pose, every task body added.
pub fn build_world(
    model: &Model,
    sim_config: &SimConfig,
    spec: &TaskSpec,
    layout: &Layout,
) -> Result<(World, SceneHandles), SimError> {
    let mut config = sim_config.clone();
    config.world_from_robot_base = spec.robot.world_from_base;
    let mut world = World::new(model, &config)?;
    let mut bodies: Vec<Option<ObjectHandle>> = vec![None; spec.bodies.len()];
    let mut joint_frame_from_link = vec![Se3::identity(); spec.bodies.len()];
    let mut joints = vec![None; spec.joints.len()];
    if let Some(table) = &spec.table {
        let handle = world.add_static_box(
            "table",
            table.full_size_m * 0.5,
            &table.world_from_center(),
            table.friction,
        )?;
        if let Some(id) = spec.bodies.iter().position(|b| b.kind == BodyKind::Table) {
            bodies[id] = Some(handle);
        }
    }
    for fixture in &spec.fixtures {
        let shape = object_shape(&fixture.geoms, &Se3::identity());
        let handle = world.add_static(
            &fixture.name,
            &shape,
            &fixture.world_from_fixture,
            &Material::with_friction(fixture.friction),
        )?;
        bodies[fixture.body.0] = Some(handle);
    }
    for (object, placed) in spec.objects.iter().zip(&layout.objects) {
        let shape = object_shape(&placed.geoms, &Se3::identity());
        let material = Material {
            linear_damping_n_s_per_m: object.linear_damping_n_s_per_m,
            angular_damping_n_m_s_per_rad: object.angular_damping_n_m_s_per_rad,
            ..Material::with_friction(object.friction)
        };
        if object.links.is_empty() {
            let handle = match object.base {
                BaseKind::Free => world.add_dynamic(
                    &object.name,
                    &shape,
                    &placed.world_from_object,
                    &Mass::TotalKg(placed.mass_kg),
                    &material,
                )?,
                BaseKind::Fixed => {
                    world.add_static(&object.name, &shape, &placed.world_from_object, &material)?
                }
            };
            bodies[object.body.0] = Some(handle);
            continue;
        }
        // an articulated object: its base (fixed where placed) and hinged links
        let mut links = Vec::new();
        for link in &object.links {
            let parent_index = object.links.iter().position(|l| l.body == link.parent);
            // the sim's joint frame sits at the hinge anchor; the link frame is offset from it
            let link_from_joint = Se3::from_translation(link.hinge.anchor_m);
            let joint_from_link = link_from_joint.inverse();
            let parent_joint_from_parent_link = match parent_index {
                Some(p) => Se3::from_translation(object.links[p].hinge.anchor_m).inverse(),
                None => Se3::identity(),
            };
            let parent_from_joint =
                parent_joint_from_parent_link * link.parent_from_link * link_from_joint;
            joint_frame_from_link[link.body.0] = joint_from_link;
            links.push(ArticulatedLinkSpec {
                name: link.name.clone(),
                parent: parent_index,
                parent_from_joint,
                kind: JointKind::Revolute,
                axis: link.hinge.axis,
                lower: link.hinge.lower_rad,
                upper: link.hinge.upper_rad,
                damping: link.hinge.damping_n_m_s_per_rad,
                friction_loss: link.hinge.friction_loss_n_m,
                armature: 0.0,
                spring_stiffness: link.hinge.stiffness_n_m_per_rad,
                spring_rest: link.hinge.spring_ref_rad,
                shape: object_shape(&link.geoms, &joint_from_link),
                mass: Mass::TotalKg(link.mass_kg),
                inertia: link.inertia.map(|i| i.transformed(&joint_from_link)),
                material: Material::with_friction(link.friction),
            });
        }
        let articulated = ArticulatedSpec {
            name: object.name.clone(),
            world_from_base: placed.world_from_object,
            base_shape: if shape.parts.is_empty() {
                None
            } else {
                Some(shape)
            },
            base_material: material,
            links,
        };
        let handle = world.add_articulated(&articulated)?;
        bodies[object.body.0] = Some(world.articulated_object(handle, 0)?);
        for (k, link) in object.links.iter().enumerate() {
            bodies[link.body.0] = Some(world.articulated_object(handle, k + 1)?);
            joints[link.hinge.joint.0] = Some((handle, k));
        }
    }
    // robosuite's arenas all have a floor plane at z = 0: what falls off the table or out of a
    // bin lands on it (without one it fell until the speed check called it a divergence)
    let floor = world.add_static_box(
        "floor",
        Vector3::new(
            FLOOR_HALF_EXTENT_M,
            FLOOR_HALF_EXTENT_M,
            FLOOR_HALF_THICKNESS_M,
        ),
        &Se3::from_translation(Vector3::new(0.0, 0.0, -FLOOR_HALF_THICKNESS_M)),
        FLOOR_FRICTION,
    )?;
    let joints = joints
        .into_iter()
        .enumerate()
        .map(|(j, h)| {
            h.ok_or_else(|| {
                SimError::InvalidObject(format!("task joint {} has no hinge", spec.joints[j].name))
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let bodies = bodies
        .into_iter()
        .enumerate()
        .map(|(b, h)| {
            h.ok_or_else(|| {
                SimError::InvalidObject(format!("task body {} was not built", spec.bodies[b].name))
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok((
        world,
        SceneHandles {
            bodies,
            joints,
            joint_frame_from_link,
            floor,
        },
    ))
}
