//! `Se3`: a rigid transform (rotation + translation) and its action on points, motions and forces.

use nalgebra::{Matrix3, Vector3};

use super::{Force, Motion};

/// A rigid transform `a_from_b`: `p_a = rotation * p_b + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Se3 {
    /// Orientation of frame b in frame a (columns: b's axes in a's coordinates).
    pub rotation: Matrix3<f64>,
    /// Origin of frame b in frame a, metres.
    pub translation: Vector3<f64>,
}

impl Default for Se3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Se3 {
    pub fn identity() -> Self {
        Self {
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        }
    }

    pub fn new(rotation: Matrix3<f64>, translation: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    pub fn from_translation(translation: Vector3<f64>) -> Self {
        Self {
            rotation: Matrix3::identity(),
            translation,
        }
    }

    pub fn from_rotation(rotation: Matrix3<f64>) -> Self {
        Self {
            rotation,
            translation: Vector3::zeros(),
        }
    }

    /// `b_from_a` from `a_from_b`.
    #[inline]
    pub fn inverse(&self) -> Self {
        let rotation_t = self.rotation.transpose();
        Self {
            rotation: rotation_t,
            translation: -(rotation_t * self.translation),
        }
    }

    /// `a_from_c = a_from_b * b_from_c`.
    #[inline]
    pub fn compose(&self, b_from_c: &Se3) -> Se3 {
        Se3 {
            rotation: self.rotation * b_from_c.rotation,
            translation: self.rotation * b_from_c.translation + self.translation,
        }
    }

    /// Point in b -> point in a.
    #[inline]
    pub fn transform_point(&self, p_b: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p_b + self.translation
    }

    /// Point in a -> point in b.
    #[inline]
    pub fn inverse_transform_point(&self, p_a: &Vector3<f64>) -> Vector3<f64> {
        self.rotation.tr_mul(&(p_a - self.translation))
    }

    /// Motion expressed in b -> the same motion expressed in a.
    #[inline]
    pub fn act_motion(&self, m_b: &Motion) -> Motion {
        let angular = self.rotation * m_b.angular;
        let linear = self.rotation * m_b.linear + self.translation.cross(&angular);
        Motion { linear, angular }
    }

    /// Motion expressed in a -> the same motion expressed in b.
    #[inline]
    pub fn act_inv_motion(&self, m_a: &Motion) -> Motion {
        let linear_shifted = m_a.linear - self.translation.cross(&m_a.angular);
        Motion {
            linear: self.rotation.tr_mul(&linear_shifted),
            angular: self.rotation.tr_mul(&m_a.angular),
        }
    }

    /// Force expressed in b -> the same force expressed in a.
    #[inline]
    pub fn act_force(&self, f_b: &Force) -> Force {
        let linear = self.rotation * f_b.linear;
        let angular = self.rotation * f_b.angular + self.translation.cross(&linear);
        Force { linear, angular }
    }

    /// Force expressed in a -> the same force expressed in b.
    #[inline]
    pub fn act_inv_force(&self, f_a: &Force) -> Force {
        let angular_shifted = f_a.angular - self.translation.cross(&f_a.linear);
        Force {
            linear: self.rotation.tr_mul(&f_a.linear),
            angular: self.rotation.tr_mul(&angular_shifted),
        }
    }

    pub fn is_finite(&self) -> bool {
        self.rotation.iter().all(|x| x.is_finite())
            && self.translation.iter().all(|x| x.is_finite())
    }
}

impl std::ops::Mul for Se3 {
    type Output = Se3;
    #[inline]
    fn mul(self, rhs: Se3) -> Se3 {
        self.compose(&rhs)
    }
}

impl std::ops::Mul<&Se3> for &Se3 {
    type Output = Se3;
    #[inline]
    fn mul(self, rhs: &Se3) -> Se3 {
        self.compose(rhs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::rpy_to_matrix;

    fn sample() -> Se3 {
        Se3::new(rpy_to_matrix(0.3, -0.7, 1.1), Vector3::new(0.1, -0.2, 0.5))
    }

    #[test]
    fn inverse_composes_to_identity() {
        let a_from_b = sample();
        let id = a_from_b * a_from_b.inverse();
        assert!((id.rotation - Matrix3::identity()).norm() < 1e-15);
        assert!(id.translation.norm() < 1e-15);
    }

    #[test]
    fn motion_and_force_actions_are_inverse_and_power_preserving() {
        let a_from_b = sample();
        let m = Motion::new(Vector3::new(0.3, 0.1, -0.4), Vector3::new(1.0, -2.0, 0.5));
        let f = Force::new(Vector3::new(-1.0, 0.2, 3.0), Vector3::new(0.7, 0.1, -0.3));
        let back = a_from_b.act_inv_motion(&a_from_b.act_motion(&m));
        assert!((back.to_vector() - m.to_vector()).norm() < 1e-14);
        let back = a_from_b.act_inv_force(&a_from_b.act_force(&f));
        assert!((back.to_vector() - f.to_vector()).norm() < 1e-14);
        // power is frame independent
        let p_b = m.dot_force(&f);
        let p_a = a_from_b.act_motion(&m).dot_force(&a_from_b.act_force(&f));
        assert!((p_a - p_b).abs() < 1e-13);
    }
}
