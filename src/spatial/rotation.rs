//! Rotation helpers: URDF roll-pitch-yaw, axis-angle (exp/log), quaternions (w, x, y, z), and the
//! orientation error robosuite's operational-space controller uses.

use nalgebra::{Matrix3, Vector3};

/// Cross-product matrix: `skew(a) * b == a.cross(&b)`.
#[inline]
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// URDF `rpy`: fixed-axis roll about x, then pitch about y, then yaw about z: `Rz(y) Ry(p) Rx(r)`.
pub fn rpy_to_matrix(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    Matrix3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )
}

/// Rotation by `angle` (rad) about the unit vector `axis` (Rodrigues' formula).
#[inline]
pub fn rotation_about_axis(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    let (x, y, z) = (axis.x, axis.y, axis.z);
    Matrix3::new(
        t * x * x + c,
        t * x * y - s * z,
        t * x * z + s * y,
        t * x * y + s * z,
        t * y * y + c,
        t * y * z - s * x,
        t * x * z - s * y,
        t * y * z + s * x,
        t * z * z + c,
    )
}

/// Exponential map: rotation vector (axis * angle, rad) -> rotation matrix.
pub fn axis_angle_to_matrix(rotation_vector: &Vector3<f64>) -> Matrix3<f64> {
    let angle = rotation_vector.norm();
    if angle < 1e-12 {
        return Matrix3::identity() + skew(rotation_vector);
    }
    rotation_about_axis(&(rotation_vector / angle), angle)
}

/// Logarithm map: rotation matrix -> rotation vector (axis * angle), angle in [0, pi].
pub fn matrix_to_axis_angle(rotation: &Matrix3<f64>) -> Vector3<f64> {
    let q = matrix_to_quaternion_wxyz(rotation);
    let (w, v) = if q[0] < 0.0 {
        (-q[0], -Vector3::new(q[1], q[2], q[3]))
    } else {
        (q[0], Vector3::new(q[1], q[2], q[3]))
    };
    let sin_half = v.norm();
    if sin_half < 1e-12 {
        return v * 2.0;
    }
    let angle = 2.0 * sin_half.atan2(w);
    v * (angle / sin_half)
}

/// Rotation matrix -> unit quaternion `[w, x, y, z]` (Shepperd's method, numerically stable).
pub fn matrix_to_quaternion_wxyz(r: &Matrix3<f64>) -> [f64; 4] {
    let trace = r[(0, 0)] + r[(1, 1)] + r[(2, 2)];
    let q = if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        [
            0.25 * s,
            (r[(2, 1)] - r[(1, 2)]) / s,
            (r[(0, 2)] - r[(2, 0)]) / s,
            (r[(1, 0)] - r[(0, 1)]) / s,
        ]
    } else if r[(0, 0)] > r[(1, 1)] && r[(0, 0)] > r[(2, 2)] {
        let s = (1.0 + r[(0, 0)] - r[(1, 1)] - r[(2, 2)]).sqrt() * 2.0;
        [
            (r[(2, 1)] - r[(1, 2)]) / s,
            0.25 * s,
            (r[(0, 1)] + r[(1, 0)]) / s,
            (r[(0, 2)] + r[(2, 0)]) / s,
        ]
    } else if r[(1, 1)] > r[(2, 2)] {
        let s = (1.0 + r[(1, 1)] - r[(0, 0)] - r[(2, 2)]).sqrt() * 2.0;
        [
            (r[(0, 2)] - r[(2, 0)]) / s,
            (r[(0, 1)] + r[(1, 0)]) / s,
            0.25 * s,
            (r[(1, 2)] + r[(2, 1)]) / s,
        ]
    } else {
        let s = (1.0 + r[(2, 2)] - r[(0, 0)] - r[(1, 1)]).sqrt() * 2.0;
        [
            (r[(1, 0)] - r[(0, 1)]) / s,
            (r[(0, 2)] + r[(2, 0)]) / s,
            (r[(1, 2)] + r[(2, 1)]) / s,
            0.25 * s,
        ]
    };
    let norm = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    [q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm]
}

/// Unit quaternion `[w, x, y, z]` (normalised here) -> rotation matrix.
pub fn quaternion_wxyz_to_matrix(q: [f64; 4]) -> Matrix3<f64> {
    let norm = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let (w, x, y, z) = (q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm);
    Matrix3::new(
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
}

/// robosuite's `orientation_error(desired, current)`: half the sum of the cross products of
/// matching columns, a rotation-vector-like error (rad) in the world frame, exact for small errors.
pub fn orientation_error(desired: &Matrix3<f64>, current: &Matrix3<f64>) -> Vector3<f64> {
    let mut error = Vector3::zeros();
    for k in 0..3 {
        error += current.column(k).cross(&desired.column(k));
    }
    error * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_angle_round_trips() {
        for v in [
            Vector3::new(0.3, -0.2, 0.9),
            Vector3::new(0.0, 3.0, 0.0),
            Vector3::new(1e-9, 0.0, 0.0),
        ] {
            let r = axis_angle_to_matrix(&v);
            assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-14);
            assert!((matrix_to_axis_angle(&r) - v).norm() < 1e-12, "{v:?}");
            let q = matrix_to_quaternion_wxyz(&r);
            assert!((quaternion_wxyz_to_matrix(q) - r).norm() < 1e-14);
        }
    }

    #[test]
    fn rpy_matches_composition() {
        let r = rpy_to_matrix(0.1, 0.2, 0.3);
        let expected = rotation_about_axis(&Vector3::z(), 0.3)
            * rotation_about_axis(&Vector3::y(), 0.2)
            * rotation_about_axis(&Vector3::x(), 0.1);
        assert!((r - expected).norm() < 1e-15);
    }

    #[test]
    fn orientation_error_is_rotation_vector_for_small_errors() {
        let current = rpy_to_matrix(0.4, -0.2, 1.0);
        let delta = Vector3::new(0.001, -0.002, 0.0015);
        let desired = axis_angle_to_matrix(&delta) * current;
        assert!((orientation_error(&desired, &current) - delta).norm() < 1e-8);
    }
}
