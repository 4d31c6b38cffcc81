//! Conversions at the Rapier boundary: ds4d's f64 nalgebra types to and from Rapier's f32 glam
//! types. Rapier is single precision; everything outside `sim` stays in f64.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rapier3d::math::{Pose, Rotation, Vector};

use crate::spatial::Se3;

#[inline]
pub(crate) fn vector_to_rapier(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

#[inline]
pub(crate) fn vector_from_rapier(v: Vector) -> Vector3<f64> {
    Vector3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z))
}

/// A rotation matrix as a unit quaternion, computed in f64 and rounded once.
pub(crate) fn rotation_to_rapier(r: &Matrix3<f64>) -> Rotation {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize()
}

/// A Rapier quaternion as a rotation matrix, computed in f64.
pub(crate) fn rotation_from_rapier(q: Rotation) -> Matrix3<f64> {
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        f64::from(q.w),
        f64::from(q.x),
        f64::from(q.y),
        f64::from(q.z),
    ));
    *q.to_rotation_matrix().matrix()
}

pub(crate) fn pose_to_rapier(a_from_b: &Se3) -> Pose {
    Pose::from_parts(
        vector_to_rapier(&a_from_b.translation),
        rotation_to_rapier(&a_from_b.rotation),
    )
}

pub(crate) fn pose_from_rapier(a_from_b: &Pose) -> Se3 {
    Se3::new(
        rotation_from_rapier(a_from_b.rotation),
        vector_from_rapier(a_from_b.translation),
    )
}

/// The minimal rotation taking +X onto the unit vector `axis` (Rapier's joints act about or along
/// their frames' X axis).
pub(crate) fn rotation_x_to(axis: &Vector3<f64>) -> Matrix3<f64> {
    let x = Vector3::x();
    match UnitQuaternion::rotation_between(&x, axis) {
        Some(q) => *q.to_rotation_matrix().matrix(),
        // axis = -X: half a turn about Z
        None => Matrix3::new(-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::rpy_to_matrix;

    #[test]
    fn poses_round_trip_to_single_precision() {
        let a_from_b = Se3::new(rpy_to_matrix(0.3, -1.2, 2.9), Vector3::new(0.1, -0.25, 0.8));
        let back = pose_from_rapier(&pose_to_rapier(&a_from_b));
        assert!((back.rotation - a_from_b.rotation).norm() < 1e-6);
        assert!((back.translation - a_from_b.translation).norm() < 1e-7);
    }

    #[test]
    fn x_goes_onto_the_axis() {
        for axis in [
            Vector3::x(),
            -Vector3::x(),
            Vector3::y(),
            -Vector3::y(),
            Vector3::new(0.3, -0.4, 0.866).normalize(),
        ] {
            let r = rotation_x_to(&axis);
            assert!((r * Vector3::x() - axis).norm() < 1e-12);
            assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
        }
    }
}
