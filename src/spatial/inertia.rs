//! `Inertia`: a rigid body's spatial inertia as mass, centre of mass and rotational inertia.

use nalgebra::{Matrix3, Matrix6, Vector3};

use super::{Force, Motion, Se3, skew};

/// Spatial inertia of a rigid body, expressed in some frame f.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertia {
    /// kg
    pub mass: f64,
    /// Centre of mass in frame f, metres.
    pub com: Vector3<f64>,
    /// Rotational inertia about the centre of mass, axes of frame f, kg m^2.
    pub inertia_about_com: Matrix3<f64>,
}

impl Default for Inertia {
    fn default() -> Self {
        Self::zero()
    }
}

impl Inertia {
    pub fn zero() -> Self {
        Self {
            mass: 0.0,
            com: Vector3::zeros(),
            inertia_about_com: Matrix3::zeros(),
        }
    }

    pub fn new(mass: f64, com: Vector3<f64>, inertia_about_com: Matrix3<f64>) -> Self {
        Self {
            mass,
            com,
            inertia_about_com,
        }
    }

    /// Momentum `I * v` of the body moving with twist `v` (both in frame f).
    #[inline]
    pub fn mul_motion(&self, v: &Motion) -> Force {
        // velocity of the centre of mass, then momentum about the frame origin
        let linear = (v.linear - self.com.cross(&v.angular)) * self.mass;
        let angular = self.inertia_about_com * v.angular + self.com.cross(&linear);
        Force { linear, angular }
    }

    /// The same inertia expressed in frame a, given `a_from_f`.
    #[inline]
    pub fn transformed(&self, a_from_f: &Se3) -> Inertia {
        let r = &a_from_f.rotation;
        Inertia {
            mass: self.mass,
            com: r * self.com + a_from_f.translation,
            inertia_about_com: r * self.inertia_about_com * r.transpose(),
        }
    }

    /// Sum of two inertias expressed in the same frame (the bodies rigidly joined).
    pub fn combined(&self, other: &Inertia) -> Inertia {
        let mass = self.mass + other.mass;
        if mass <= 0.0 {
            return Inertia {
                mass: 0.0,
                com: Vector3::zeros(),
                inertia_about_com: self.inertia_about_com + other.inertia_about_com,
            };
        }
        let com = (self.com * self.mass + other.com * other.mass) / mass;
        let d = self.com - other.com;
        let reduced_mass = self.mass * other.mass / mass;
        // parallel-axis term for the two centres about the joint centre
        let shift = (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * reduced_mass;
        Inertia {
            mass,
            com,
            inertia_about_com: self.inertia_about_com + other.inertia_about_com + shift,
        }
    }

    /// Rotational inertia about the frame origin, kg m^2.
    pub fn inertia_about_origin(&self) -> Matrix3<f64> {
        let c = skew(&self.com);
        self.inertia_about_com - c * c * self.mass
    }

    /// 6x6 matrix form (linear rows/cols first): `[[m I, -m [c]x], [m [c]x, Ic - m [c]x^2]]`.
    pub fn to_matrix(&self) -> Matrix6<f64> {
        let c = skew(&self.com) * self.mass;
        let mut out = Matrix6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(Matrix3::identity() * self.mass));
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-c));
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&c);
        out.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&self.inertia_about_origin());
        out
    }
}

/// A rigid body's inertia as mass moments about the frame origin: mass, first moment
/// h = m c and second moment C = sum m x x^T. Sums and frame changes are linear in this form (no
/// centre-of-mass division), which makes it the cheap accumulator for composite inertias.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MassMoments {
    /// kg
    pub mass: f64,
    /// kg m
    pub first_moment: Vector3<f64>,
    /// kg m^2, symmetric
    pub second_moment: Matrix3<f64>,
}

impl MassMoments {
    pub fn zero() -> Self {
        Self {
            mass: 0.0,
            first_moment: Vector3::zeros(),
            second_moment: Matrix3::zeros(),
        }
    }

    /// The same body expressed in frame a, given `a_from_f`:
    /// h' = R h + m p, C' = R C R^T + (R h) p^T + p (R h)^T + m p p^T.
    #[inline]
    pub fn transformed(&self, a_from_f: &Se3) -> MassMoments {
        let r = &a_from_f.rotation;
        let p = &a_from_f.translation;
        let rh = r * self.first_moment;
        let cross_term = rh * p.transpose();
        MassMoments {
            mass: self.mass,
            first_moment: rh + p * self.mass,
            second_moment: r * self.second_moment * r.transpose()
                + cross_term
                + cross_term.transpose()
                + p * p.transpose() * self.mass,
        }
    }

    /// Rotational inertia about the frame origin: tr(C) I - C.
    #[inline]
    pub fn inertia_about_origin(&self) -> Matrix3<f64> {
        Matrix3::identity() * self.second_moment.trace() - self.second_moment
    }

    /// Momentum of the body moving with twist `v`: (m v + w x h, h x v + I_o w).
    #[inline]
    pub fn mul_motion(&self, v: &Motion) -> Force {
        let w = &v.angular;
        let h = &self.first_moment;
        let second_times_w = self.second_moment * w;
        // I_o w = tr(C) w - C w
        let angular = w * self.second_moment.trace() - second_times_w + h.cross(&v.linear);
        Force {
            linear: v.linear * self.mass + w.cross(h),
            angular,
        }
    }
}

impl From<&Inertia> for MassMoments {
    fn from(inertia: &Inertia) -> Self {
        let h = inertia.com * inertia.mass;
        // about the centre: C_c = tr(I_c)/2 I - I_c; then shift to the origin
        let second_about_com = Matrix3::identity() * (0.5 * inertia.inertia_about_com.trace())
            - inertia.inertia_about_com;
        MassMoments {
            mass: inertia.mass,
            first_moment: h,
            second_moment: second_about_com + h * inertia.com.transpose(),
        }
    }
}

impl std::ops::AddAssign for MassMoments {
    #[inline]
    fn add_assign(&mut self, rhs: MassMoments) {
        self.mass += rhs.mass;
        self.first_moment += rhs.first_moment;
        self.second_moment += rhs.second_moment;
    }
}

impl std::ops::Add for Inertia {
    type Output = Inertia;
    fn add(self, rhs: Inertia) -> Inertia {
        self.combined(&rhs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::rpy_to_matrix;

    fn sample() -> Inertia {
        let r = rpy_to_matrix(0.2, 0.4, -0.3);
        let diag = Matrix3::from_diagonal(&Vector3::new(0.02, 0.03, 0.015));
        Inertia::new(
            1.7,
            Vector3::new(0.05, -0.02, 0.1),
            r * diag * r.transpose(),
        )
    }

    #[test]
    fn matrix_form_matches_product() {
        let inertia = sample();
        let v = Motion::new(Vector3::new(0.4, -0.1, 0.3), Vector3::new(-1.0, 0.5, 2.0));
        let f = inertia.mul_motion(&v);
        let f_matrix = inertia.to_matrix() * v.to_vector();
        assert!((f.to_vector() - f_matrix).norm() < 1e-14);
    }

    #[test]
    fn mass_moments_match_inertia_products_sums_and_transforms() {
        let a = sample();
        let x = Se3::new(rpy_to_matrix(1.0, -0.4, 0.5), Vector3::new(0.3, 0.1, -0.2));
        let b = a.transformed(&x);
        let v = Motion::new(Vector3::new(0.4, -0.1, 0.3), Vector3::new(-1.0, 0.5, 2.0));
        let moments = MassMoments::from(&a);
        assert!((moments.mul_motion(&v).to_vector() - a.mul_motion(&v).to_vector()).norm() < 1e-14);
        assert!((moments.inertia_about_origin() - a.inertia_about_origin()).norm() < 1e-15);
        let moved = moments.transformed(&x);
        assert!((moved.mul_motion(&v).to_vector() - b.mul_motion(&v).to_vector()).norm() < 1e-13);
        let mut sum = MassMoments::from(&a);
        sum += MassMoments::from(&b);
        assert!(
            (sum.mul_motion(&v).to_vector() - (a + b).mul_motion(&v).to_vector()).norm() < 1e-13
        );
    }

    #[test]
    fn sum_matches_matrix_sum_and_transform_matches_congruence() {
        let a = sample();
        let b = a.transformed(&Se3::new(
            rpy_to_matrix(1.0, 0.0, 0.5),
            Vector3::new(0.3, 0.1, -0.2),
        ));
        let sum = a + b;
        assert!((sum.to_matrix() - (a.to_matrix() + b.to_matrix())).norm() < 1e-13);
        // X*^T I X form of the transform
        let a_from_f = Se3::new(rpy_to_matrix(-0.3, 0.8, 0.1), Vector3::new(0.0, 0.4, 0.2));
        let f_from_a = a_from_f.inverse();
        let mut motion_f_from_a = Matrix6::zeros();
        for k in 0..6 {
            let mut e = nalgebra::Vector6::zeros();
            e[k] = 1.0;
            let col = f_from_a.act_motion(&Motion::from_vector(&e)).to_vector();
            motion_f_from_a.set_column(k, &col);
        }
        let expected = motion_f_from_a.transpose() * a.to_matrix() * motion_f_from_a;
        assert!((a.transformed(&a_from_f).to_matrix() - expected).norm() < 1e-13);
    }
}
