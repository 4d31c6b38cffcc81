//! Ray casts against boxes and cylinders (the task's table, fixtures, objects and the floor), in
//! f64, without the simulator: the pointing cue's "first surface along the gripper's approach
//! axis".

use crate::spatial::{Se3, Vector3};

/// A primitive in its own frame: boxes centred at the origin, cylinders along z.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RayShape {
    Box { half_extents_m: Vector3<f64> },
    Cylinder { radius_m: f64, half_height_m: f64 },
}

/// Where a ray first meets a primitive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShapeHit {
    /// Distance along the (unit) ray direction, metres.
    pub distance_m: f64,
    /// Outward surface normal at the hit, in the frame the ray was given in.
    pub normal: Vector3<f64>,
}

/// The first intersection with `distance_m` in (0, max_distance_m] of the ray
/// `origin + t * direction` (unit direction, both in frame w) with a primitive placed at
/// `w_from_shape`. A ray starting inside the primitive hits its far side.
pub fn ray_shape(
    w_from_shape: &Se3,
    shape: &RayShape,
    origin_w: &Vector3<f64>,
    direction_w: &Vector3<f64>,
    max_distance_m: f64,
) -> Option<ShapeHit> {
    let origin = w_from_shape.inverse_transform_point(origin_w);
    let direction = w_from_shape.rotation.tr_mul(direction_w);
    let hit = match *shape {
        RayShape::Box { half_extents_m } => ray_box(&origin, &direction, &half_extents_m),
        RayShape::Cylinder {
            radius_m,
            half_height_m,
        } => ray_cylinder(&origin, &direction, radius_m, half_height_m),
    }?;
    (hit.distance_m <= max_distance_m).then(|| ShapeHit {
        distance_m: hit.distance_m,
        normal: w_from_shape.rotation * hit.normal,
    })
}

/// Slab test against [-h, h] (shape frame).
fn ray_box(
    origin: &Vector3<f64>,
    direction: &Vector3<f64>,
    half: &Vector3<f64>,
) -> Option<ShapeHit> {
    let mut t_near = f64::NEG_INFINITY;
    let mut t_far = f64::INFINITY;
    let mut near_axis = (0, 0.0);
    let mut far_axis = (0, 0.0);
    for k in 0..3 {
        if direction[k].abs() < 1e-15 {
            if origin[k].abs() > half[k] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / direction[k];
        let (mut t0, mut t1) = ((-half[k] - origin[k]) * inv, (half[k] - origin[k]) * inv);
        // the face entered first has its normal against the direction
        let (mut s0, mut s1) = (-1.0, 1.0);
        if t0 > t1 {
            std::mem::swap(&mut t0, &mut t1);
            std::mem::swap(&mut s0, &mut s1);
        }
        if t0 > t_near {
            t_near = t0;
            near_axis = (k, s0);
        }
        if t1 < t_far {
            t_far = t1;
            far_axis = (k, s1);
        }
        if t_near > t_far {
            return None;
        }
    }
    let ((axis, sign), t) = if t_near > 0.0 {
        (near_axis, t_near)
    } else if t_far > 0.0 {
        (far_axis, t_far)
    } else {
        return None;
    };
    let mut normal = Vector3::zeros();
    normal[axis] = sign;
    Some(ShapeHit {
        distance_m: t,
        normal,
    })
}

/// A closed cylinder of radius r along z in [-h, h] (shape frame).
fn ray_cylinder(
    origin: &Vector3<f64>,
    direction: &Vector3<f64>,
    r: f64,
    h: f64,
) -> Option<ShapeHit> {
    let mut best: Option<ShapeHit> = None;
    let mut consider = |t: f64, normal: Vector3<f64>| {
        if t > 0.0 && best.is_none_or(|b| t < b.distance_m) {
            best = Some(ShapeHit {
                distance_m: t,
                normal,
            });
        }
    };
    // side: |o_xy + t d_xy| = r
    let a = direction.x * direction.x + direction.y * direction.y;
    if a > 1e-15 {
        let b = origin.x * direction.x + origin.y * direction.y;
        let c = origin.x * origin.x + origin.y * origin.y - r * r;
        let disc = b * b - a * c;
        if disc >= 0.0 {
            let root = disc.sqrt();
            for t in [(-b - root) / a, (-b + root) / a] {
                let p = origin + direction * t;
                if p.z.abs() <= h {
                    consider(t, Vector3::new(p.x / r, p.y / r, 0.0));
                }
            }
        }
    }
    // caps: z = +-h inside the radius
    if direction.z.abs() > 1e-15 {
        for sign in [-1.0, 1.0] {
            let t = (sign * h - origin.z) / direction.z;
            let p = origin + direction * t;
            if p.x * p.x + p.y * p.y <= r * r {
                consider(t, Vector3::new(0.0, 0.0, sign));
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::rotation_about_axis;

    #[test]
    fn box_hits_near_face_and_far_face_from_inside() {
        let world_from_box = Se3::new(
            rotation_about_axis(&Vector3::z(), 0.5),
            Vector3::new(0.0, 0.0, 0.8),
        );
        let shape = RayShape::Box {
            half_extents_m: Vector3::new(0.02, 0.02, 0.02),
        };
        // straight down from 0.3 m above the top face (z = 0.82)
        let hit = ray_shape(
            &world_from_box,
            &shape,
            &Vector3::new(0.005, -0.003, 1.12),
            &-Vector3::z(),
            2.0,
        )
        .unwrap();
        assert!((hit.distance_m - 0.3).abs() < 1e-12);
        assert!((hit.normal - Vector3::z()).norm() < 1e-12);
        // from the centre, upwards: the top face at 0.02
        let hit = ray_shape(
            &world_from_box,
            &shape,
            &Vector3::new(0.0, 0.0, 0.8),
            &Vector3::z(),
            2.0,
        )
        .unwrap();
        assert!((hit.distance_m - 0.02).abs() < 1e-12);
        // beyond max distance, or pointing away
        assert!(
            ray_shape(
                &world_from_box,
                &shape,
                &Vector3::new(0.0, 0.0, 1.12),
                &-Vector3::z(),
                0.29
            )
            .is_none()
        );
        assert!(
            ray_shape(
                &world_from_box,
                &shape,
                &Vector3::new(0.0, 0.0, 1.12),
                &Vector3::z(),
                2.0
            )
            .is_none()
        );
        // a miss to the side
        assert!(
            ray_shape(
                &world_from_box,
                &shape,
                &Vector3::new(0.1, 0.0, 1.12),
                &-Vector3::z(),
                2.0
            )
            .is_none()
        );
    }

    #[test]
    fn cylinder_hits_side_and_caps() {
        let shape = RayShape::Cylinder {
            radius_m: 0.02,
            half_height_m: 0.1,
        };
        let world_from_peg = Se3::from_translation(Vector3::new(0.23, -0.1, 0.85));
        // horizontally along +x at the peg's height: its side at x = 0.21
        let hit = ray_shape(
            &world_from_peg,
            &shape,
            &Vector3::new(0.0, -0.1, 0.9),
            &Vector3::x(),
            1.0,
        )
        .unwrap();
        assert!((hit.distance_m - 0.21).abs() < 1e-12);
        assert!((hit.normal + Vector3::x()).norm() < 1e-12);
        // down onto the top cap at z = 0.95
        let hit = ray_shape(
            &world_from_peg,
            &shape,
            &Vector3::new(0.235, -0.1, 1.2),
            &-Vector3::z(),
            1.0,
        )
        .unwrap();
        assert!((hit.distance_m - 0.25).abs() < 1e-12);
        assert!((hit.normal - Vector3::z()).norm() < 1e-12);
        // a diagonal ray through the side: distance from the quadratic
        let d = Vector3::new(1.0, 1.0, 0.0).normalize();
        let hit = ray_shape(
            &world_from_peg,
            &shape,
            &Vector3::new(0.13, -0.2, 0.85),
            &d,
            1.0,
        )
        .unwrap();
        let centre_distance = (0.1f64 * 0.1 * 2.0).sqrt();
        assert!((hit.distance_m - (centre_distance - 0.02)).abs() < 1e-12);
    }
}
