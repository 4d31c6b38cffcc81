//! What can be put in the world besides the robot: shapes (primitives and compounds of them),
//! materials, masses, and articulated objects (bodies on revolute or prismatic joints, e.g. a door
//! on a hinge with a latch handle).

use nalgebra::Vector3;
use rapier3d::prelude::{ColliderBuilder, SharedShape};

use super::SimError;
use super::convert::{pose_to_rapier, vector_to_rapier};
use crate::model::JointKind;
use crate::spatial::{Se3, rotation_about_axis};

/// A convex primitive, in metres, in its part frame.
#[derive(Clone, Debug, PartialEq)]
pub enum Primitive {
    Box {
        half_extents_m: Vector3<f64>,
    },
    /// Axis along the part frame's z (as in URDF and MuJoCo).
    Cylinder {
        radius_m: f64,
        half_height_m: f64,
    },
    Sphere {
        radius_m: f64,
    },
    /// The convex hull of these points (at least four, not coplanar).
    ConvexHull {
        points_m: Vec<Vector3<f64>>,
    },
}

/// One primitive placed in the object frame.
#[derive(Clone, Debug, PartialEq)]
pub struct ShapePart {
    pub object_from_part: Se3,
    pub primitive: Primitive,
}

/// An object's collision shape: one primitive or a rigid compound of several (a nut is a ring of
/// boxes; a bin is a floor and four walls).
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectShape {
    pub parts: Vec<ShapePart>,
}

impl ObjectShape {
    /// A box centred on the object frame.
    pub fn cuboid(half_extents_m: Vector3<f64>) -> ObjectShape {
        Self::single(Primitive::Box { half_extents_m })
    }

    /// A cylinder centred on the object frame, axis along its z.
    pub fn cylinder(radius_m: f64, half_height_m: f64) -> ObjectShape {
        Self::single(Primitive::Cylinder {
            radius_m,
            half_height_m,
        })
    }

    pub fn sphere(radius_m: f64) -> ObjectShape {
        Self::single(Primitive::Sphere { radius_m })
    }

    /// A rigid compound of boxes, each given as (object_from_box, half extents).
    pub fn boxes(boxes: &[(Se3, Vector3<f64>)]) -> ObjectShape {
        ObjectShape {
            parts: boxes
                .iter()
                .map(|(object_from_part, half_extents_m)| ShapePart {
                    object_from_part: *object_from_part,
                    primitive: Primitive::Box {
                        half_extents_m: *half_extents_m,
                    },
                })
                .collect(),
        }
    }

    fn single(primitive: Primitive) -> ObjectShape {
        ObjectShape {
            parts: vec![ShapePart {
                object_from_part: Se3::identity(),
                primitive,
            }],
        }
    }
}

/// Surface properties. Rapier combines two colliders' friction with the larger of the two (set
/// here to match MuJoCo's rule; Rapier's own default is the average).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Coulomb friction coefficient (dimensionless).
    pub friction: f64,
    /// Restitution in [0, 1]; 0 = no bounce.
    pub restitution: f64,
    /// Viscous damping of a dynamic body's translation, N s/m, and rotation, N m s/rad
    /// (MuJoCo's free-joint `damping`). Rapier damps by rates (1/s): the linear one is divided
    /// by the mass, the angular one by the mean principal moment of inertia (Rapier's angular
    /// damping is isotropic).
    pub linear_damping_n_s_per_m: f64,
    pub angular_damping_n_m_s_per_rad: f64,
}

impl Default for Material {
    fn default() -> Self {
        Material {
            friction: 1.0,
            restitution: 0.0,
            linear_damping_n_s_per_m: 0.0,
            angular_damping_n_m_s_per_rad: 0.0,
        }
    }
}

impl Material {
    pub fn with_friction(friction: f64) -> Material {
        Material {
            friction,
            ..Material::default()
        }
    }
}

/// How much a dynamic body weighs. Inertia follows from the shape with uniform density.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Mass {
    DensityKgPerM3(f64),
    TotalKg(f64),
}

/// Handle of an object (static, dynamic, or one link of an articulated object).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ObjectHandle(pub(crate) usize);

/// Handle of an articulated object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ArticulatedHandle(pub(crate) usize);

/// One moving link of an articulated object and the joint that carries it.
#[derive(Clone, Debug, PartialEq)]
pub struct ArticulatedLinkSpec {
    pub name: String,
    /// Index of the parent link in `ArticulatedSpec::links`, or `None` for the fixed base.
    pub parent: Option<usize>,
    /// Joint frame (= this link's frame at q = 0) in the parent's frame.
    pub parent_from_joint: Se3,
    pub kind: JointKind,
    /// Unit axis in the joint frame.
    pub axis: Vector3<f64>,
    /// Position limits (rad or m); `f64::NEG_INFINITY` / `f64::INFINITY` for none.
    pub lower: f64,
    pub upper: f64,
    /// Viscous damping, N m s/rad or N s/m (implicit).
    pub damping: f64,
    /// Dry friction, N m or N (MuJoCo's `frictionloss`).
    pub friction_loss: f64,
    /// Reflected rotor inertia, kg m^2 or kg.
    pub armature: f64,
    /// Passive spring toward `spring_rest`, N m/rad or N/m (implicit); 0 for none.
    pub spring_stiffness: f64,
    pub spring_rest: f64,
    pub shape: ObjectShape,
    pub mass: Mass,
    /// The mass distribution in the joint frame, given outright (then `mass` is ignored and the
    /// colliders carry no mass); `None`: `mass` spread uniformly over `shape`.
    pub inertia: Option<crate::spatial::Inertia>,
    pub material: Material,
}

/// An articulated object: a fixed base (with an optional shape, e.g. a door frame) and a tree of
/// links on 1-DoF joints (a door panel on a hinge, a handle on the panel).
#[derive(Clone, Debug, PartialEq)]
pub struct ArticulatedSpec {
    pub name: String,
    pub world_from_base: Se3,
    pub base_shape: Option<ObjectShape>,
    pub base_material: Material,
    /// Parents come before their children.
    pub links: Vec<ArticulatedLinkSpec>,
}

fn positive_finite(value: f64, what: &str) -> Result<f32, SimError> {
    if value.is_finite() && value > 0.0 {
        Ok(value as f32)
    } else {
        Err(SimError::InvalidObject(format!(
            "{what} must be positive and finite, got {value}"
        )))
    }
}

/// Rapier shape of one primitive, posed in its part frame (cylinders turned from Rapier's y axis
/// to the part's z axis).
pub(crate) fn primitive_shape(primitive: &Primitive) -> Result<(SharedShape, Se3), SimError> {
    match primitive {
        Primitive::Box { half_extents_m: h } => {
            let (x, y, z) = (
                positive_finite(h.x, "box half extent")?,
                positive_finite(h.y, "box half extent")?,
                positive_finite(h.z, "box half extent")?,
            );
            Ok((SharedShape::cuboid(x, y, z), Se3::identity()))
        }
        Primitive::Cylinder {
            radius_m,
            half_height_m,
        } => {
            let r = positive_finite(*radius_m, "cylinder radius")?;
            let hh = positive_finite(*half_height_m, "cylinder half height")?;
            let y_to_z = rotation_about_axis(&Vector3::x(), std::f64::consts::FRAC_PI_2);
            Ok((SharedShape::cylinder(hh, r), Se3::from_rotation(y_to_z)))
        }
        Primitive::Sphere { radius_m } => Ok((
            SharedShape::ball(positive_finite(*radius_m, "sphere radius")?),
            Se3::identity(),
        )),
        Primitive::ConvexHull { points_m } => {
            if points_m.iter().any(|p| !p.iter().all(|x| x.is_finite())) {
                return Err(SimError::InvalidObject(
                    "convex hull point is not finite".into(),
                ));
            }
            let points: Vec<_> = points_m.iter().map(vector_to_rapier).collect();
            let shape = SharedShape::convex_hull(&points).ok_or_else(|| {
                SimError::InvalidObject(format!(
                    "no convex hull from {} points (degenerate?)",
                    points.len()
                ))
            })?;
            Ok((shape, Se3::identity()))
        }
    }
}

/// Collider builders for every part of `shape`, in the body (object) frame.
pub(crate) fn shape_colliders(shape: &ObjectShape) -> Result<Vec<ColliderBuilder>, SimError> {
    if shape.parts.is_empty() {
        return Err(SimError::InvalidObject("shape has no parts".into()));
    }
    shape
        .parts
        .iter()
        .map(|part| {
            if !part.object_from_part.is_finite() {
                return Err(SimError::InvalidObject("part pose is not finite".into()));
            }
            let (shape, part_from_shape) = primitive_shape(&part.primitive)?;
            let object_from_shape = part.object_from_part * part_from_shape;
            Ok(ColliderBuilder::new(shape).position(pose_to_rapier(&object_from_shape)))
        })
        .collect()
}

/// Validates a material and returns (friction, restitution) in single precision.
pub(crate) fn material_coefficients(material: &Material) -> Result<(f32, f32), SimError> {
    let ok = material.friction.is_finite()
        && material.friction >= 0.0
        && material.linear_damping_n_s_per_m.is_finite()
        && material.linear_damping_n_s_per_m >= 0.0
        && material.angular_damping_n_m_s_per_rad.is_finite()
        && material.angular_damping_n_m_s_per_rad >= 0.0
        && material.restitution.is_finite()
        && (0.0..=1.0).contains(&material.restitution);
    if ok {
        Ok((material.friction as f32, material.restitution as f32))
    } else {
        Err(SimError::InvalidObject(format!(
            "material out of range: {material:?}"
        )))
    }
}

/// Density (kg/m^3) that gives `mass` to a body whose colliders have `volume_m3` in total.
pub(crate) fn density_for(mass: &Mass, volume_m3: f64) -> Result<f32, SimError> {
    match *mass {
        Mass::DensityKgPerM3(density) => positive_finite(density, "density"),
        Mass::TotalKg(kg) => {
            let kg = positive_finite(kg, "mass")?;
            if volume_m3 > 0.0 {
                Ok((f64::from(kg) / volume_m3) as f32)
            } else {
                Err(SimError::InvalidObject("shape has no volume".into()))
            }
        }
    }
}

/// Rapier's rotation of the joint frame: X onto the axis (Rapier joints act along/about X).
pub(crate) fn joint_frames(parent_from_joint: &Se3, axis: &Vector3<f64>) -> (Se3, Se3) {
    let x_to_axis = super::convert::rotation_x_to(axis);
    let frame1 = *parent_from_joint * Se3::from_rotation(x_to_axis);
    let frame2 = Se3::from_rotation(x_to_axis);
    (frame1, frame2)
}

/// Sanity of a joint axis given by a user: finite and of unit length (normalized here).
pub(crate) fn unit_axis(axis: &Vector3<f64>) -> Result<Vector3<f64>, SimError> {
    let norm = axis.norm();
    if norm.is_finite() && norm > 1e-9 {
        Ok(axis / norm)
    } else {
        Err(SimError::InvalidObject(format!(
            "joint axis {axis:?} has no direction"
        )))
    }
}
