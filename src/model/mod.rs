//! The robot model: a kinematic tree of bodies and 1-DoF joints built from a URDF (`Model`, fixed),
//! the per-call scratch and results (`Data`, mutable), and the rigid-body algorithms in `algo`,
//! with Pinocchio's shapes: `algo(&model, &mut data, q, v, ...)`.
//!
//! Bodies are indexed 0..=nv: body 0 is the fixed universe (the URDF root and everything welded to
//! it), body i (i >= 1) moves with joint i, whose velocity index is i - 1. Fixed joints are merged
//! into their parent body; every URDF link stays available as a named `Frame`.

pub mod algo;
mod data;
pub mod reference;
mod urdf;

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};

use crate::spatial::{Inertia, MassMoments, Motion, Se3, rotation_about_axis};

pub use data::Data;
pub use urdf::{ModelError, resolve_mesh_uri};

/// The kind of a 1-DoF joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about `axis`; q in radians.
    Revolute,
    /// Translation along `axis`; q in metres.
    Prismatic,
}

/// A movable joint i: it connects body `parent` to body i.
#[derive(Clone, Debug)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    /// Body index of the parent (0 = universe).
    pub parent: usize,
    /// Placement of the joint frame (= the child body frame at q = 0) in the parent body frame.
    pub parent_from_joint: Se3,
    /// Unit axis in the joint frame.
    pub axis: Vector3<f64>,
    /// Position limits (rad or m); +-inf for continuous joints.
    pub lower: f64,
    pub upper: f64,
    /// Velocity limit (rad/s or m/s) and effort limit (N m or N).
    pub velocity_limit: f64,
    pub effort_limit: f64,
    /// Viscous damping from the URDF `<dynamics damping>` (N m s/rad or N s/m); not used by the
    /// dynamics algorithms, which model the rigid bodies only.
    pub damping: f64,
    /// `<mimic>`: (leader velocity index, multiplier, offset). The algorithms treat every joint as
    /// an independent DoF; the simulator couples mimic joints.
    pub mimic: Option<(usize, f64, f64)>,
}

impl Joint {
    /// Transform across the joint: `joint_from_body(q)`.
    #[inline]
    pub fn joint_from_body(&self, q: f64) -> Se3 {
        match self.kind {
            JointKind::Revolute => Se3::from_rotation(rotation_about_axis(&self.axis, q)),
            JointKind::Prismatic => Se3::from_translation(self.axis * q),
        }
    }

    /// `parent_from_body(q) = parent_from_joint * joint_from_body(q)`.
    #[inline]
    pub fn parent_from_body(&self, q: f64) -> Se3 {
        let p = &self.parent_from_joint;
        match self.kind {
            // most URDF joints turn about +z: then R Rz(q) mixes two columns (12 products, not 27)
            JointKind::Revolute if self.axis == Vector3::z() => {
                let (s, c) = q.sin_cos();
                let r = &p.rotation;
                let x = r.column(0) * c + r.column(1) * s;
                let y = r.column(1) * c - r.column(0) * s;
                Se3 {
                    rotation: Matrix3::from_columns(&[x, y, r.column(2).into_owned()]),
                    translation: p.translation,
                }
            }
            JointKind::Revolute => Se3 {
                rotation: p.rotation * rotation_about_axis(&self.axis, q),
                translation: p.translation,
            },
            JointKind::Prismatic => Se3 {
                rotation: p.rotation,
                translation: p.translation + p.rotation * (self.axis * q),
            },
        }
    }

    /// The joint's motion subspace S (a unit twist in the body frame); joint velocity = S * qdot.
    #[inline]
    pub fn motion_subspace(&self) -> Motion {
        match self.kind {
            JointKind::Revolute => Motion {
                linear: Vector3::zeros(),
                angular: self.axis,
            },
            JointKind::Prismatic => Motion {
                linear: self.axis,
                angular: Vector3::zeros(),
            },
        }
    }
}

/// A named frame rigidly attached to a body (every URDF link becomes one).
#[derive(Clone, Debug)]
pub struct Frame {
    pub name: String,
    /// Body index (0 = universe).
    pub body: usize,
    pub body_from_frame: Se3,
}

/// A geometric primitive or mesh from the URDF, in metres.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    Box {
        half_extents: Vector3<f64>,
    },
    /// Axis along the geometry frame's z.
    Cylinder {
        radius: f64,
        length: f64,
    },
    /// Axis along the geometry frame's z.
    Capsule {
        radius: f64,
        length: f64,
    },
    Sphere {
        radius: f64,
    },
    /// `uri` as written in the URDF; `path` where it resolved to an existing file.
    Mesh {
        uri: String,
        path: Option<PathBuf>,
        scale: Vector3<f64>,
    },
}

/// A visual or collision geometry attached to a body.
#[derive(Clone, Debug)]
pub struct Geometry {
    /// The URDF link it was declared in.
    pub link: String,
    pub body: usize,
    pub body_from_geometry: Se3,
    pub shape: Shape,
}

/// Which joints of a URDF become degrees of freedom.
#[derive(Clone, Debug, Default)]
pub struct ModelOptions {
    /// Joints welded at the given position (rad or m): their child bodies merge into the parent.
    pub locked_joints: Vec<(String, f64)>,
}

/// A kinematic tree of rigid bodies connected by 1-DoF joints. Constant after construction.
#[derive(Clone, Debug)]
pub struct Model {
    pub name: String,
    /// Number of degrees of freedom (= configuration size; every joint has one DoF).
    pub nv: usize,
    /// `joints[i - 1]` is joint i, moving body i.
    pub joints: Vec<Joint>,
    /// `parents[i]`: parent body of body i; `parents[0] = 0` (unused).
    pub parents: Vec<usize>,
    /// `body_names[i]`: the URDF link that starts body i (`body_names[0]` is the root link).
    pub body_names: Vec<String>,
    /// `inertias[i]`: spatial inertia of body i (merged links included) in the body frame.
    pub inertias: Vec<Inertia>,
    /// `mass_moments[i]`: the same inertias as mass moments (the composite-inertia accumulator).
    pub mass_moments: Vec<MassMoments>,
    pub frames: Vec<Frame>,
    pub visuals: Vec<Geometry>,
    pub collisions: Vec<Geometry>,
    /// Gravity acceleration in the world frame, m/s^2.
    pub gravity: Vector3<f64>,
}

/// The Panda URDF shipped with ds4d (mesh paths resolve against [`assets_dir`]).
pub const PANDA_URDF: &str = include_str!("../../assets/panda_urdf/urdf/panda.urdf");

/// The frame the gripper is controlled and observed at: robosuite's Panda `grip_site`, on the
/// approach axis [`GRIP_SITE_FROM_HAND_M`] below the hand (0.2035 m from link 7), with the
/// URDF TCP's orientation. The URDF's own `panda_hand_tcp` sits 6.9 mm further out (0.1034 m
/// below the hand).
pub const GRIP_SITE_FRAME: &str = "grip_site";

/// robosuite's `grip_site` below the Panda hand along its approach axis, m.
pub const GRIP_SITE_FROM_HAND_M: f64 = 0.0965;

/// The URDF's TCP below the hand, m (franka_description's `panda_hand_tcp_joint`).
const URDF_TCP_FROM_HAND_M: f64 = 0.1034;

/// The Panda's finger joints, locked at 0 in the 7-DoF arm model.
pub const PANDA_FINGER_JOINTS: [&str; 2] = ["panda_finger_joint1", "panda_finger_joint2"];

/// Where ds4d's assets live: `$DS4D_ASSETS` if set, else the `assets/` folder of this source tree.
pub fn assets_dir() -> PathBuf {
    match std::env::var_os("DS4D_ASSETS") {
        Some(dir) => PathBuf::from(dir),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("assets"),
    }
}

/// Path of the shipped Panda URDF.
pub fn panda_urdf_path() -> PathBuf {
    assets_dir().join("panda_urdf/urdf/panda.urdf")
}

impl Model {
    /// Parses a URDF file; mesh URIs resolve against the file's folder and its ancestors.
    pub fn from_urdf_file(path: &Path, options: &ModelOptions) -> Result<Model, ModelError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ModelError::new(format!("cannot read URDF {}: {e}", path.display())))?;
        urdf::model_from_urdf_str(&text, path.parent(), options)
            .map_err(|e| ModelError::new(format!("{}: {}", path.display(), e.message)))
    }

    /// Parses URDF text; `base_dir` is the folder mesh URIs resolve against, if any.
    pub fn from_urdf_str(
        text: &str,
        base_dir: Option<&Path>,
        options: &ModelOptions,
    ) -> Result<Model, ModelError> {
        urdf::model_from_urdf_str(text, base_dir, options)
    }

    /// The 9-DoF Panda: 7 arm joints and the two finger joints as independent prismatic DoF.
    pub fn panda_full9() -> Model {
        Self::panda_with(&ModelOptions::default())
    }

    /// The 7-DoF Panda arm, fingers locked at 0 (their mass merged into the hand).
    pub fn panda_arm7() -> Model {
        let locked_joints = PANDA_FINGER_JOINTS
            .iter()
            .map(|name| (name.to_string(), 0.0))
            .collect();
        Self::panda_with(&ModelOptions { locked_joints })
    }

    fn panda_with(options: &ModelOptions) -> Model {
        let urdf_dir = panda_urdf_path().parent().map(Path::to_path_buf);
        // The shipped URDF is compiled in and covered by tests, so parsing cannot fail at run time.
        let mut model = urdf::model_from_urdf_str(PANDA_URDF, urdf_dir.as_deref(), options)
            .expect("shipped Panda URDF parses");
        // robosuite's grip site: the URDF TCP moved back along its own z (the approach axis)
        let tcp = model
            .frame_index("panda_hand_tcp")
            .map(|f| model.frames[f].clone())
            .expect("shipped Panda URDF has panda_hand_tcp");
        let tcp_from_grip_site = Se3::new(
            Matrix3::identity(),
            Vector3::new(0.0, 0.0, GRIP_SITE_FROM_HAND_M - URDF_TCP_FROM_HAND_M),
        );
        model.frames.push(Frame {
            name: GRIP_SITE_FRAME.into(),
            body: tcp.body,
            body_from_frame: tcp.body_from_frame * tcp_from_grip_site,
        });
        model
    }

    /// Velocity index of the joint with this name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Index of the frame with this name.
    pub fn frame_index(&self, name: &str) -> Option<usize> {
        self.frames.iter().position(|f| f.name == name)
    }

    /// Total mass of all bodies, the universe body excluded, kg.
    pub fn moving_mass(&self) -> f64 {
        self.inertias.iter().skip(1).map(|i| i.mass).sum()
    }

    /// Mass of the universe body (the root link and everything welded to it), kg.
    pub fn fixed_mass(&self) -> f64 {
        self.inertias[0].mass
    }

    pub fn lower_limits(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.lower).collect()
    }

    pub fn upper_limits(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.upper).collect()
    }

    pub fn effort_limits(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.effort_limit).collect()
    }

    /// A configuration at the middle of every finite range (0 for unbounded joints).
    pub fn neutral_configuration(&self) -> Vec<f64> {
        self.joints
            .iter()
            .map(|j| {
                if j.lower.is_finite() && j.upper.is_finite() {
                    0.5 * (j.lower + j.upper)
                } else {
                    0.0
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panda_models_have_expected_structure() {
        let full = Model::panda_full9();
        assert_eq!(full.nv, 9);
        assert_eq!(full.joints[7].name, "panda_finger_joint1");
        assert_eq!(full.joints[7].kind, JointKind::Prismatic);
        assert_eq!(full.joints[8].mimic, Some((7, 1.0, 0.0)));
        // both fingers hang from the hand body, which moves with joint 7
        assert_eq!(full.parents[8], 7);
        assert_eq!(full.parents[9], 7);
        let arm = Model::panda_arm7();
        assert_eq!(arm.nv, 7);
        // locking the fingers merges their 2 x 15 g into the hand body
        assert!((arm.inertias[7].mass - full.inertias[7].mass - 0.03).abs() < 1e-12);
        assert!((arm.moving_mass() - full.moving_mass()).abs() < 1e-12);
        for name in [
            "panda_link8",
            "panda_hand",
            "panda_hand_tcp",
            "panda_leftfinger",
        ] {
            assert!(arm.frame_index(name).is_some(), "{name}");
        }
        let tcp = &arm.frames[arm.frame_index("panda_hand_tcp").unwrap()];
        assert_eq!(tcp.body, 7);
        // link8 is 0.107 above link7, the TCP 0.1034 below the hand, rotated -45 deg about z
        assert!((tcp.body_from_frame.translation - Vector3::new(0.0, 0.0, 0.2104)).norm() < 1e-12);
        // robosuite's grip_site: 0.2035 m from link 7 on the same axis, the same orientation
        let grip = &arm.frames[arm.frame_index(GRIP_SITE_FRAME).unwrap()];
        assert_eq!(grip.body, 7);
        assert!((grip.body_from_frame.translation - Vector3::new(0.0, 0.0, 0.2035)).norm() < 1e-12);
        assert!((grip.body_from_frame.rotation - tcp.body_from_frame.rotation).norm() < 1e-12);
        assert_eq!(
            arm.effort_limits(),
            vec![87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
        );
    }

    #[test]
    fn panda_meshes_resolve_into_the_asset_folder() {
        let model = Model::panda_full9();
        let meshes: Vec<_> = model
            .visuals
            .iter()
            .chain(&model.collisions)
            .filter_map(|g| match &g.shape {
                Shape::Mesh { uri, path, .. } => Some((uri.clone(), path.clone())),
                _ => None,
            })
            .collect();
        // 11 visual meshes (.dae: links 0-7, hand, two fingers) and 9 collision meshes (.stl: links
        // 0-7, hand); the fingers collide through boxes
        assert_eq!(meshes.len(), 20);
        for (uri, path) in meshes {
            let path = path.unwrap_or_else(|| panic!("{uri} did not resolve"));
            assert!(path.is_file(), "{}", path.display());
            assert!(
                path.starts_with(assets_dir().join("panda_urdf/meshes")),
                "{}",
                path.display()
            );
        }
    }
}
