//! URDF -> `Model`: walks the link tree depth first (joints in file order), merges fixed and
//! locked joints into their parent body, keeps every link as a frame, resolves mesh URIs.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};

use super::{Frame, Geometry, Joint, JointKind, Model, ModelOptions, Shape};
use crate::spatial::{Inertia, MassMoments, Se3, rpy_to_matrix};

/// A URDF that cannot become a model, with what is wrong.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{message}")]
pub struct ModelError {
    pub message: String,
}

impl ModelError {
    pub fn new(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
        }
    }
}

fn pose_to_se3(pose: &urdf_rs::Pose) -> Se3 {
    Se3::new(
        rpy_to_matrix(pose.rpy[0], pose.rpy[1], pose.rpy[2]),
        Vector3::new(pose.xyz[0], pose.xyz[1], pose.xyz[2]),
    )
}

/// Resolves a URDF mesh URI to an existing file. `package://PKG/rest` is tried as every suffix of
/// `rest` (longest first) under `base_dir` and its ancestors (nearest first), so a description
/// copied out of its ROS package still finds its meshes; `file://` and plain paths are taken as
/// written (relative ones against `base_dir`).
pub fn resolve_mesh_uri(uri: &str, base_dir: Option<&Path>) -> Option<PathBuf> {
    if let Some(rest) = uri.strip_prefix("package://") {
        let components: Vec<&str> = rest
            .split('/')
            .filter(|c| !c.is_empty() && *c != "..")
            .collect();
        let mut dir = base_dir;
        while let Some(d) = dir {
            for start in 0..components.len() {
                let candidate = components[start..]
                    .iter()
                    .fold(d.to_path_buf(), |p, c| p.join(c));
                if candidate.is_file() {
                    return Some(candidate);
                }
            }
            dir = d.parent();
        }
        return None;
    }
    let path = PathBuf::from(uri.strip_prefix("file://").unwrap_or(uri));
    let path = match base_dir {
        Some(d) if path.is_relative() => d.join(path),
        _ => path,
    };
    path.is_file().then_some(path)
}

fn shape_from(geometry: &urdf_rs::Geometry, base_dir: Option<&Path>) -> Shape {
    match geometry {
        urdf_rs::Geometry::Box { size } => Shape::Box {
            half_extents: Vector3::new(size[0], size[1], size[2]) * 0.5,
        },
        urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder {
            radius: *radius,
            length: *length,
        },
        urdf_rs::Geometry::Capsule { radius, length } => Shape::Capsule {
            radius: *radius,
            length: *length,
        },
        urdf_rs::Geometry::Sphere { radius } => Shape::Sphere { radius: *radius },
        urdf_rs::Geometry::Mesh { filename, scale } => Shape::Mesh {
            uri: filename.clone(),
            path: resolve_mesh_uri(filename, base_dir),
            scale: scale
                .map(|s| Vector3::new(s[0], s[1], s[2]))
                .unwrap_or_else(|| Vector3::new(1.0, 1.0, 1.0)),
        },
    }
}

fn link_inertia(link: &urdf_rs::Link) -> Result<Inertia, ModelError> {
    let inertial = &link.inertial;
    let i = &inertial.inertia;
    let mass = inertial.mass.value;
    let values = [mass, i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz];
    if values.iter().any(|v| !v.is_finite()) || mass < 0.0 {
        return Err(ModelError::new(format!(
            "link '{}': inertial values must be finite, mass >= 0",
            link.name
        )));
    }
    let tensor = Matrix3::new(
        i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
    );
    let link_from_inertial = pose_to_se3(&inertial.origin);
    let r = link_from_inertial.rotation;
    Ok(Inertia::new(
        mass,
        link_from_inertial.translation,
        r * tensor * r.transpose(),
    ))
}

struct Builder<'a> {
    base_dir: Option<&'a Path>,
    locked: HashMap<&'a str, f64>,
    links: HashMap<&'a str, &'a urdf_rs::Link>,
    child_joints: HashMap<&'a str, Vec<&'a urdf_rs::Joint>>,
    model: Model,
}

impl<'a> Builder<'a> {
    /// Adds `link` (and, recursively, its subtree) to `body`, placed at `body_from_link`.
    fn add_link(
        &mut self,
        link_name: &str,
        body: usize,
        body_from_link: Se3,
        depth: usize,
    ) -> Result<(), ModelError> {
        if depth > 1024 {
            return Err(ModelError::new(
                "kinematic tree deeper than 1024 links (a cycle?)",
            ));
        }
        let link = *self.links.get(link_name).ok_or_else(|| {
            ModelError::new(format!(
                "a joint names link '{link_name}', which is not defined"
            ))
        })?;
        self.model.frames.push(Frame {
            name: link.name.clone(),
            body,
            body_from_frame: body_from_link,
        });
        let inertia = link_inertia(link)?.transformed(&body_from_link);
        self.model.inertias[body] = self.model.inertias[body] + inertia;
        for visual in &link.visual {
            self.model.visuals.push(Geometry {
                link: link.name.clone(),
                body,
                body_from_geometry: body_from_link * pose_to_se3(&visual.origin),
                shape: shape_from(&visual.geometry, self.base_dir),
            });
        }
        for collision in &link.collision {
            self.model.collisions.push(Geometry {
                link: link.name.clone(),
                body,
                body_from_geometry: body_from_link * pose_to_se3(&collision.origin),
                shape: shape_from(&collision.geometry, self.base_dir),
            });
        }
        let children = self
            .child_joints
            .get(link_name)
            .cloned()
            .unwrap_or_default();
        for joint in children {
            let body_from_joint = body_from_link * pose_to_se3(&joint.origin);
            let kind = match joint.joint_type {
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    Some(JointKind::Revolute)
                }
                urdf_rs::JointType::Prismatic => Some(JointKind::Prismatic),
                urdf_rs::JointType::Fixed => None,
                ref other => {
                    return Err(ModelError::new(format!(
                        "joint '{}': type {other:?} is not supported (revolute, continuous, prismatic, fixed)",
                        joint.name
                    )));
                }
            };
            let Some(kind) = kind else {
                self.add_link(&joint.child.link, body, body_from_joint, depth + 1)?;
                continue;
            };
            let axis = Vector3::new(joint.axis.xyz[0], joint.axis.xyz[1], joint.axis.xyz[2]);
            let axis_norm = axis.norm();
            if !axis_norm.is_finite() || axis_norm < 1e-9 {
                return Err(ModelError::new(format!(
                    "joint '{}': axis must be a non-zero vector",
                    joint.name
                )));
            }
            let axis = axis / axis_norm;
            let probe = Joint {
                name: joint.name.clone(),
                kind,
                parent: body,
                parent_from_joint: body_from_joint,
                axis,
                lower: 0.0,
                upper: 0.0,
                velocity_limit: 0.0,
                effort_limit: 0.0,
                damping: 0.0,
                mimic: None,
            };
            if let Some(&q_locked) = self.locked.get(joint.name.as_str()) {
                let welded = body_from_joint * probe.joint_from_body(q_locked);
                self.add_link(&joint.child.link, body, welded, depth + 1)?;
                continue;
            }
            let continuous = joint.joint_type == urdf_rs::JointType::Continuous;
            let limit = &joint.limit;
            let (lower, upper) = if continuous {
                (f64::NEG_INFINITY, f64::INFINITY)
            } else {
                (limit.lower, limit.upper)
            };
            if !continuous && (lower.is_nan() || upper.is_nan() || lower > upper) {
                return Err(ModelError::new(format!(
                    "joint '{}': lower limit {lower} above upper {upper}",
                    joint.name
                )));
            }
            let new_body = self.model.joints.len() + 1;
            self.model.joints.push(Joint {
                lower,
                upper,
                velocity_limit: limit.velocity,
                effort_limit: limit.effort,
                damping: joint.dynamics.as_ref().map_or(0.0, |d| d.damping),
                ..probe
            });
            self.model.parents.push(body);
            self.model.body_names.push(joint.child.link.clone());
            self.model.inertias.push(Inertia::zero());
            self.add_link(&joint.child.link, new_body, Se3::identity(), depth + 1)?;
        }
        Ok(())
    }
}

pub(super) fn model_from_urdf_str(
    text: &str,
    base_dir: Option<&Path>,
    options: &ModelOptions,
) -> Result<Model, ModelError> {
    let robot = urdf_rs::read_from_string(text)
        .map_err(|e| ModelError::new(format!("not a valid URDF: {e}")))?;
    let mut links = HashMap::new();
    for link in &robot.links {
        if links.insert(link.name.as_str(), link).is_some() {
            return Err(ModelError::new(format!(
                "link '{}' is defined twice",
                link.name
            )));
        }
    }
    let mut child_joints: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
    let mut children = std::collections::HashSet::new();
    for joint in &robot.joints {
        if !children.insert(joint.child.link.as_str()) {
            return Err(ModelError::new(format!(
                "link '{}' has two parent joints",
                joint.child.link
            )));
        }
        child_joints
            .entry(joint.parent.link.as_str())
            .or_default()
            .push(joint);
    }
    let roots: Vec<&str> = robot
        .links
        .iter()
        .map(|l| l.name.as_str())
        .filter(|n| !children.contains(n))
        .collect();
    let root = match roots.as_slice() {
        [root] => *root,
        [] => {
            return Err(ModelError::new(
                "no root link (every link has a parent joint)",
            ));
        }
        many => {
            return Err(ModelError::new(format!(
                "several root links: {}",
                many.join(", ")
            )));
        }
    };
    for (name, q) in &options.locked_joints {
        if !robot.joints.iter().any(|j| &j.name == name) {
            return Err(ModelError::new(format!(
                "locked joint '{name}' is not in the URDF"
            )));
        }
        if !q.is_finite() {
            return Err(ModelError::new(format!(
                "locked joint '{name}': position must be finite"
            )));
        }
    }
    let model = Model {
        name: robot.name.clone(),
        nv: 0,
        joints: Vec::new(),
        parents: vec![0],
        body_names: vec![root.to_string()],
        inertias: vec![Inertia::zero()],
        mass_moments: Vec::new(),
        frames: Vec::new(),
        visuals: Vec::new(),
        collisions: Vec::new(),
        gravity: Vector3::new(0.0, 0.0, -9.81),
    };
    let locked = options
        .locked_joints
        .iter()
        .map(|(n, q)| (n.as_str(), *q))
        .collect();
    let mut builder = Builder {
        base_dir,
        locked,
        links,
        child_joints,
        model,
    };
    builder.add_link(root, 0, Se3::identity(), 0)?;
    let mut model = builder.model;
    model.nv = model.joints.len();
    model.mass_moments = model.inertias.iter().map(MassMoments::from).collect();
    // mimic: resolve the leader's velocity index once every joint is known
    for urdf_joint in &robot.joints {
        let (Some(mimic), Some(follower)) =
            (&urdf_joint.mimic, model.joint_index(&urdf_joint.name))
        else {
            continue;
        };
        if let Some(leader) = model.joint_index(&mimic.joint) {
            model.joints[follower].mimic = Some((
                leader,
                mimic.multiplier.unwrap_or(1.0),
                mimic.offset.unwrap_or(0.0),
            ));
        }
    }
    Ok(model)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn malformed_urdfs_are_refused_with_the_reason() {
        let two_roots = r#"<robot name="r"><link name="a"/><link name="b"/></robot>"#;
        let err = model_from_urdf_str(two_roots, None, &ModelOptions::default()).unwrap_err();
        assert!(err.message.contains("several root links: a, b"), "{err}");
        let floating = r#"<robot name="r"><link name="a"/><link name="b"/>
            <joint name="j" type="floating"><parent link="a"/><child link="b"/></joint></robot>"#;
        let err = model_from_urdf_str(floating, None, &ModelOptions::default()).unwrap_err();
        assert!(
            err.message.contains("joint 'j'") && err.message.contains("not supported"),
            "{err}"
        );
        let missing = r#"<robot name="r"><link name="a"/>
            <joint name="j" type="fixed"><parent link="a"/><child link="ghost"/></joint></robot>"#;
        let err = model_from_urdf_str(missing, None, &ModelOptions::default()).unwrap_err();
        assert!(err.message.contains("'ghost'"), "{err}");
        let err = model_from_urdf_str("<robot", None, &ModelOptions::default()).unwrap_err();
        assert!(err.message.contains("not a valid URDF"), "{err}");
        let options = ModelOptions {
            locked_joints: vec![("nope".into(), 0.0)],
        };
        let err = model_from_urdf_str(super::super::PANDA_URDF, None, &options).unwrap_err();
        assert!(err.message.contains("locked joint 'nope'"), "{err}");
    }
}
