//! Episode layouts: object sizes and start poses sampled from a seed, deterministically
//! (robosuite's `UniformRandomSampler`, with our own generator).
//!
//! Generator: `rand_chacha::ChaCha8Rng::seed_from_u64(seed)`; a uniform draw on [lo, hi) is
//! `lo + (hi - lo) * u` with `u = (next_u64() >> 11) * 2^-53`. Draw order, objects in file
//! order: first every size dimension of every geom (box x, y, z; cylinder radius, then half
//! height; one draw each, fixed sizes included), then per placement attempt x then y, and on
//! the accepted attempt the z rotation. The same seed and file give the same layout on every
//! platform and with any version of `rand`.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};

use crate::spatial::{Se3, Vector3, rotation_about_axis};

use super::PlacementError;
use super::spec::{BodyId, Geom, GeomRange, MassSpec, ObjectSpec, Shape, TaskSpec};

/// Attempts per object before the layout is refused (robosuite's 5000).
pub const MAX_PLACEMENT_ATTEMPTS: u32 = 5000;

/// One episode's objects: sampled sizes and start poses.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    pub seed: u64,
    /// In the order of `TaskSpec::objects`.
    pub objects: Vec<PlacedObject>,
}

impl Layout {
    pub fn object(&self, name: &str) -> Option<&PlacedObject> {
        self.objects.iter().find(|o| o.name == name)
    }
}

/// An object with its sizes fixed and its start pose chosen.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedObject {
    pub name: String,
    pub body: BodyId,
    /// The root body's geoms at their sampled sizes.
    pub geoms: Vec<Geom>,
    /// Mass of the root body (links carry their own).
    pub mass_kg: f64,
    pub bottom_offset_m: f64,
    pub top_offset_m: f64,
    pub horizontal_radius_m: f64,
    pub z_rotation_rad: f64,
    /// Start pose of the root body.
    pub world_from_object: Se3,
}

impl PlacedObject {
    /// The start orientation as w, x, y, z (a rotation about world z).
    pub fn quat_wxyz(&self) -> [f64; 4] {
        let half = 0.5 * self.z_rotation_rad;
        [half.cos(), 0.0, 0.0, half.sin()]
    }
}

/// The seeded uniform source described in the module documentation.
#[derive(Debug, Clone)]
pub struct UniformSource {
    rng: ChaCha8Rng,
}

impl UniformSource {
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// A uniform draw in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A uniform draw in [lo, hi) (exactly `lo` when they are equal).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// Samples sizes and start poses for every object of `spec`.
pub fn sample_layout(spec: &TaskSpec, seed: u64) -> Result<Layout, PlacementError> {
    let mut source = UniformSource::new(seed);

    // sizes first, so a layout's sizes do not depend on how many placement attempts ran
    let sized: Vec<Vec<Geom>> = spec
        .objects
        .iter()
        .map(|o| {
            o.geoms
                .iter()
                .map(|g| sample_geom(g, &mut source))
                .collect()
        })
        .collect();

    let mut placed: Vec<PlacedObject> = Vec::with_capacity(spec.objects.len());
    for (object, geoms) in spec.objects.iter().zip(sized) {
        let placed_object = place(object, geoms, &placed, &mut source)?;
        placed.push(placed_object);
    }
    Ok(Layout {
        seed,
        objects: placed,
    })
}

fn sample_geom(g: &GeomRange, source: &mut UniformSource) -> Geom {
    let shape = match (g.min, g.max) {
        (Shape::Box { half_size_m: lo }, Shape::Box { half_size_m: hi }) => Shape::Box {
            half_size_m: Vector3::new(
                source.uniform(lo.x, hi.x),
                source.uniform(lo.y, hi.y),
                source.uniform(lo.z, hi.z),
            ),
        },
        (
            Shape::Cylinder {
                radius_m: r0,
                half_height_m: h0,
            },
            Shape::Cylinder {
                radius_m: r1,
                half_height_m: h1,
            },
        ) => Shape::Cylinder {
            radius_m: source.uniform(r0, r1),
            half_height_m: source.uniform(h0, h1),
        },
        // compile() builds min and max from one geom, so their kinds always agree
        (min, _) => min,
    };
    Geom {
        shape,
        body_from_geom: g.body_from_geom,
    }
}

fn place(
    object: &ObjectSpec,
    geoms: Vec<Geom>,
    earlier: &[PlacedObject],
    source: &mut UniformSource,
) -> Result<PlacedObject, PlacementError> {
    let (derived_bottom, derived_top) = z_extent_m(&geoms);
    let bottom_offset_m = object.bottom_offset_m.unwrap_or(derived_bottom);
    let top_offset_m = object.top_offset_m.unwrap_or(derived_top);
    let horizontal_radius_m = object
        .horizontal_radius_m
        .unwrap_or_else(|| horizontal_radius_m(&geoms));
    let mass_kg = match object.mass {
        MassSpec::MassKg(m) => m,
        MassSpec::DensityKgM3(d) => d * geoms.iter().map(|g| g.shape.volume_m3()).sum::<f64>(),
    };

    let p = &object.placement;
    let margin = if p.keep_inside {
        horizontal_radius_m
    } else {
        0.0
    };
    let (x_lo, x_hi) = (p.x_range_m[0] + margin, p.x_range_m[1] - margin);
    let (y_lo, y_hi) = (p.y_range_m[0] + margin, p.y_range_m[1] - margin);
    let z = p.reference_m.z + p.z_offset_m - bottom_offset_m;

    for _ in 0..MAX_PLACEMENT_ATTEMPTS {
        let x = p.reference_m.x + source.uniform(x_lo, x_hi);
        let y = p.reference_m.y + source.uniform(y_lo, y_hi);
        let overlaps = p.avoid_overlap
            && earlier.iter().any(|other| {
                let o = other.world_from_object.translation;
                let horizontal = ((x - o.x).powi(2) + (y - o.y).powi(2)).sqrt();
                horizontal <= other.horizontal_radius_m + horizontal_radius_m
                    && z - o.z <= other.top_offset_m - bottom_offset_m
            });
        if overlaps {
            continue;
        }
        let z_rotation_rad = source.uniform(p.z_rotation_rad[0], p.z_rotation_rad[1]);
        let world_from_object = Se3::new(
            rotation_about_axis(&Vector3::z(), z_rotation_rad),
            Vector3::new(x, y, z),
        );
        return Ok(PlacedObject {
            name: object.name.clone(),
            body: object.body,
            geoms,
            mass_kg,
            bottom_offset_m,
            top_offset_m,
            horizontal_radius_m,
            z_rotation_rad,
            world_from_object,
        });
    }
    Err(PlacementError {
        object: object.name.clone(),
        attempts: MAX_PLACEMENT_ATTEMPTS,
    })
}

/// Lowest and highest z of the geoms in the body frame (bottom is usually negative).
pub fn z_extent_m(geoms: &[Geom]) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for g in geoms {
        let r = &g.body_from_geom.rotation;
        let c = g.body_from_geom.translation;
        let half = match g.shape {
            Shape::Box { half_size_m } => {
                r[(2, 0)].abs() * half_size_m.x
                    + r[(2, 1)].abs() * half_size_m.y
                    + r[(2, 2)].abs() * half_size_m.z
            }
            Shape::Cylinder {
                radius_m,
                half_height_m,
            } => {
                let axis_z = r[(2, 2)];
                axis_z.abs() * half_height_m + radius_m * (1.0 - axis_z * axis_z).max(0.0).sqrt()
            }
        };
        lo = lo.min(c.z - half);
        hi = hi.max(c.z + half);
    }
    if lo.is_finite() { (lo, hi) } else { (0.0, 0.0) }
}

/// Radius about the body's z axis that holds every geom: exact for boxes, a tight upper bound
/// for tilted cylinders.
pub fn horizontal_radius_m(geoms: &[Geom]) -> f64 {
    let mut radius: f64 = 0.0;
    for g in geoms {
        let r = &g.body_from_geom.rotation;
        let c = g.body_from_geom.translation;
        match g.shape {
            Shape::Box { half_size_m } => {
                for corner in 0..8 {
                    let sign = |bit: usize| if corner & (1 << bit) == 0 { -1.0 } else { 1.0 };
                    let local = Vector3::new(
                        sign(0) * half_size_m.x,
                        sign(1) * half_size_m.y,
                        sign(2) * half_size_m.z,
                    );
                    let p = r * local + c;
                    radius = radius.max((p.x * p.x + p.y * p.y).sqrt());
                }
            }
            Shape::Cylinder {
                radius_m,
                half_height_m,
            } => {
                let axis = r.column(2);
                let axis_xy = (axis.x * axis.x + axis.y * axis.y).sqrt();
                let centre_xy = (c.x * c.x + c.y * c.y).sqrt();
                radius = radius.max(centre_xy + half_height_m * axis_xy + radius_m);
            }
        }
    }
    radius
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::rpy_to_matrix;

    #[test]
    fn uniform_source_is_reproducible_and_in_range() {
        let mut a = UniformSource::new(7);
        let mut b = UniformSource::new(7);
        for _ in 0..1000 {
            let x = a.uniform(-0.03, 0.03);
            assert_eq!(x, b.uniform(-0.03, 0.03));
            assert!((-0.03..0.03).contains(&x));
        }
        assert_eq!(UniformSource::new(3).uniform(0.5, 0.5), 0.5);
    }

    #[test]
    fn extents_of_a_cube_and_a_tilted_cylinder() {
        let cube = Geom {
            shape: Shape::Box {
                half_size_m: Vector3::new(0.02, 0.02, 0.02),
            },
            body_from_geom: Se3::identity(),
        };
        assert_eq!(z_extent_m(&[cube]), (-0.02, 0.02));
        // robosuite's BoxObject: horizontal radius = |(hx, hy)|
        assert!((horizontal_radius_m(&[cube]) - 0.02 * 2f64.sqrt()).abs() < 1e-15);

        // a cylinder lying along x (rotated 90 degrees about y): z half extent = radius
        let lying = Geom {
            shape: Shape::Cylinder {
                radius_m: 0.03,
                half_height_m: 0.1,
            },
            body_from_geom: Se3::new(
                rpy_to_matrix(0.0, std::f64::consts::FRAC_PI_2, 0.0),
                Vector3::new(0.0, 0.0, 0.5),
            ),
        };
        let (lo, hi) = z_extent_m(&[lying]);
        assert!((lo - 0.47).abs() < 1e-12 && (hi - 0.53).abs() < 1e-12);
        assert!((horizontal_radius_m(&[lying]) - 0.13).abs() < 1e-12);
    }
}
