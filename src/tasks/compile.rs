//! Validation: `TaskFile` (as written) -> `TaskSpec` (every name resolved, every number
//! checked). Each refusal names the file, the field path and the problem.

use std::collections::HashSet;
use std::f64::consts::PI;

use crate::spatial::{Inertia, Matrix3, Se3, Vector3, quaternion_wxyz_to_matrix};

use super::TaskError;
use super::file::{
    self, GeomDef, GeomKind, InertiaDef, ObsComponentDef, PointDef, PredicateDef, TaskFile, TermDef,
};
use super::spec::{
    BodyId, BodyInfo, BodyKind, Camera, Factor, Fixture, Geom, GeomRange, Hinge, JointId,
    JointInfo, LinkSpec, MAX_STAGES, MassSpec, ObjectObservation, ObjectSpec, ObsComponent,
    Placement, Point, Predicate, Reward, RobotBase, Shape, Site, Stage, Table, TaskSpec, Term,
};

/// Names that refer to something other than a body and so cannot name one.
const RESERVED_NAMES: [&str; 2] = ["gripper", "world"];

/// Turns a parsed file into a spec, or the first problem found.
pub(crate) fn compile(source: &str, file: TaskFile) -> Result<TaskSpec> {
    Compiler {
        source: source.to_string(),
        bodies: Vec::new(),
        joints: Vec::new(),
        sites: Vec::new(),
        table: None,
        fixtures: Vec::new(),
    }
    .run(file)
}

struct Compiler {
    source: String,
    bodies: Vec<BodyInfo>,
    joints: Vec<JointInfo>,
    sites: Vec<Site>,
    table: Option<Table>,
    fixtures: Vec<Fixture>,
}

type Result<T> = std::result::Result<T, TaskError>;

impl Compiler {
    fn err(&self, field: impl Into<String>, message: impl Into<String>) -> TaskError {
        TaskError::Invalid {
            file: self.source.clone(),
            field: field.into(),
            message: message.into(),
        }
    }

    // ---------- numbers ----------

    fn finite(&self, field: &str, v: f64) -> Result<f64> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(field, format!("must be a finite number, got {v}")))
        }
    }

    fn positive(&self, field: &str, v: f64) -> Result<f64> {
        self.finite(field, v)?;
        if v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, format!("must be positive, got {v}")))
        }
    }

    fn non_negative(&self, field: &str, v: f64) -> Result<f64> {
        self.finite(field, v)?;
        if v >= 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, format!("must not be negative, got {v}")))
        }
    }

    fn vec3(&self, field: &str, v: [f64; 3]) -> Result<Vector3<f64>> {
        for (i, c) in v.iter().enumerate() {
            self.finite(&format!("{field}[{i}]"), *c)?;
        }
        Ok(Vector3::new(v[0], v[1], v[2]))
    }

    fn positive3(&self, field: &str, v: [f64; 3]) -> Result<Vector3<f64>> {
        for (i, c) in v.iter().enumerate() {
            self.positive(&format!("{field}[{i}]"), *c)?;
        }
        Ok(Vector3::new(v[0], v[1], v[2]))
    }

    fn range(&self, field: &str, r: [f64; 2]) -> Result<[f64; 2]> {
        self.finite(&format!("{field}[0]"), r[0])?;
        self.finite(&format!("{field}[1]"), r[1])?;
        if r[0] > r[1] {
            return Err(self.err(
                field,
                format!("range min {} is greater than max {}", r[0], r[1]),
            ));
        }
        Ok(r)
    }

    fn quat(&self, field: &str, q: [f64; 4]) -> Result<[f64; 4]> {
        for (i, c) in q.iter().enumerate() {
            self.finite(&format!("{field}[{i}]"), *c)?;
        }
        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        if norm < 1e-9 {
            return Err(self.err(
                field,
                "quaternion has zero norm (expected w, x, y, z of a rotation)",
            ));
        }
        Ok([q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm])
    }

    fn pose(&self, field: &str, pos: [f64; 3], quat: [f64; 4]) -> Result<Se3> {
        let translation = self.vec3(&format!("{field}.pos_m"), pos)?;
        let q = self.quat(&format!("{field}.quat_wxyz"), quat)?;
        Ok(Se3::new(quaternion_wxyz_to_matrix(q), translation))
    }

    /// A given inertia: positive principal moments satisfying the triangle inequality.
    fn inertia(&self, field: &str, mass_kg: f64, def: &InertiaDef) -> Result<Inertia> {
        let com = self.vec3(&format!("{field}.com_m"), def.com_m)?;
        let q = self.quat(&format!("{field}.quat_wxyz"), def.quat_wxyz)?;
        let p = def.principal_kg_m2;
        for (i, v) in p.iter().enumerate() {
            self.positive(&format!("{field}.principal_kg_m2[{i}]"), *v)?;
        }
        if p[0] + p[1] < p[2] || p[1] + p[2] < p[0] || p[0] + p[2] < p[1] {
            return Err(self.err(
                format!("{field}.principal_kg_m2"),
                format!("{p:?} break the triangle inequality: no rigid body has them"),
            ));
        }
        let rotation = quaternion_wxyz_to_matrix(q);
        let about_com = rotation
            * Matrix3::from_diagonal(&Vector3::new(p[0], p[1], p[2]))
            * rotation.transpose();
        Ok(Inertia::new(mass_kg, com, about_com))
    }

    fn rgba(&self, field: &str, c: [f64; 4]) -> Result<[f64; 4]> {
        for (i, v) in c.iter().enumerate() {
            if !(0.0..=1.0).contains(v) {
                return Err(self.err(
                    format!("{field}[{i}]"),
                    format!("colour components must lie in [0, 1], got {v}"),
                ));
            }
        }
        Ok(c)
    }

    // ---------- names ----------

    fn check_name(&self, field: &str, name: &str) -> Result<()> {
        if name.is_empty() {
            return Err(self.err(field, "name must not be empty"));
        }
        if !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err(self.err(
                field,
                format!("name `{name}` may use only letters, digits, `_` and `-`"),
            ));
        }
        if RESERVED_NAMES.contains(&name) {
            return Err(self.err(field, format!("`{name}` is reserved")));
        }
        Ok(())
    }

    /// Registers a body or site name, refusing duplicates across both.
    fn claim(&self, field: &str, name: &str, taken: &mut HashSet<String>) -> Result<()> {
        self.check_name(field, name)?;
        if !taken.insert(name.to_string()) {
            return Err(self.err(
                field,
                format!("duplicate name `{name}`: bodies and sites need distinct names"),
            ));
        }
        Ok(())
    }

    fn body_names(&self) -> String {
        self.bodies
            .iter()
            .map(|b| b.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    }

    fn body(&self, field: &str, name: &str) -> Result<BodyId> {
        self.bodies
            .iter()
            .position(|b| b.name == name)
            .map(BodyId)
            .ok_or_else(|| {
                self.err(
                    field,
                    format!("unknown body `{name}` (known: {})", self.body_names()),
                )
            })
    }

    fn movable_body(&self, field: &str, name: &str) -> Result<BodyId> {
        let id = self.body(field, name)?;
        if !self.bodies[id.0].kind.is_movable() {
            return Err(self.err(
                field,
                format!("`{name}` is part of the arena; this needs an object or a link"),
            ));
        }
        Ok(id)
    }

    fn joint(&self, field: &str, name: &str) -> Result<JointId> {
        self.joints
            .iter()
            .position(|j| j.name == name)
            .map(JointId)
            .ok_or_else(|| {
                let known: Vec<&str> = self.joints.iter().map(|j| j.name.as_str()).collect();
                self.err(
                    field,
                    format!("unknown joint `{name}` (known: {})", known.join(", ")),
                )
            })
    }

    fn point(&self, field: &str, p: &PointDef) -> Result<Point> {
        match p {
            PointDef::World(v) => Ok(Point::World(self.vec3(field, *v)?)),
            PointDef::Named(name) if name == "gripper" => Ok(Point::Gripper),
            PointDef::Named(name) => {
                if let Some(i) = self.bodies.iter().position(|b| &b.name == name) {
                    return Ok(Point::Body(BodyId(i)));
                }
                if let Some(site) = self.sites.iter().find(|s| &s.name == name) {
                    return Ok(Point::Site {
                        body: site.body,
                        body_from_site_m: site.body_from_site_m,
                    });
                }
                let sites: Vec<&str> = self.sites.iter().map(|s| s.name.as_str()).collect();
                Err(self.err(
                    field,
                    format!(
                        "unknown point `{name}`: expected `gripper`, a body ({}) or a site ({})",
                        self.body_names(),
                        sites.join(", ")
                    ),
                ))
            }
        }
    }

    /// The fixed reference point named by `above` / `relative_to`: the table top centre or a
    /// fixture origin.
    fn static_reference(&self, field: &str, name: &str) -> Result<Vector3<f64>> {
        if name == "table" {
            if let Some(table) = &self.table {
                return Ok(table.top_center_m);
            }
            return Err(self.err(field, "`table` named, but the arena has no table"));
        }
        if let Some(f) = self.fixtures.iter().find(|f| f.name == name) {
            return Ok(f.world_from_fixture.translation);
        }
        Err(self.err(
            field,
            format!("`{name}` must be `table` or a fixture of the arena"),
        ))
    }

    fn height_reference_z(&self, field: &str, above: &Option<String>) -> Result<f64> {
        match above {
            None => Ok(0.0),
            Some(name) => Ok(self.static_reference(field, name)?.z),
        }
    }

    // ---------- geometry ----------

    fn geom_range(&self, field: &str, g: &GeomDef, allow_ranges: bool) -> Result<GeomRange> {
        let body_from_geom = self.pose(field, g.pos_m, g.quat_wxyz)?;
        let has_range = g.half_size_max_m.is_some()
            || g.radius_max_m.is_some()
            || g.half_height_max_m.is_some();
        if has_range && !allow_ranges {
            return Err(self.err(
                field,
                "size ranges (`*_max_*`) are only allowed on an object's own geoms",
            ));
        }
        let (min, max) = match g.kind {
            GeomKind::Box => {
                for (name, present) in [
                    ("radius_m", g.radius_m.is_some()),
                    ("radius_max_m", g.radius_max_m.is_some()),
                    ("half_height_m", g.half_height_m.is_some()),
                    ("half_height_max_m", g.half_height_max_m.is_some()),
                ] {
                    if present {
                        return Err(self.err(
                            format!("{field}.{name}"),
                            "not a box dimension (a box takes `half_size_m`)",
                        ));
                    }
                }
                let hs = g.half_size_m.ok_or_else(|| {
                    self.err(format!("{field}.half_size_m"), "a box needs `half_size_m`")
                })?;
                let lo = self.positive3(&format!("{field}.half_size_m"), hs)?;
                let hi = match g.half_size_max_m {
                    Some(m) => {
                        let hi = self.positive3(&format!("{field}.half_size_max_m"), m)?;
                        for i in 0..3 {
                            if lo[i] > hi[i] {
                                return Err(self.err(
                                    format!("{field}.half_size_max_m[{i}]"),
                                    format!("range min {} is greater than max {}", lo[i], hi[i]),
                                ));
                            }
                        }
                        hi
                    }
                    None => lo,
                };
                (
                    Shape::Box { half_size_m: lo },
                    Shape::Box { half_size_m: hi },
                )
            }
            GeomKind::Cylinder => {
                for (name, present) in [
                    ("half_size_m", g.half_size_m.is_some()),
                    ("half_size_max_m", g.half_size_max_m.is_some()),
                ] {
                    if present {
                        return Err(self.err(
                            format!("{field}.{name}"),
                            "not a cylinder dimension (a cylinder takes `radius_m` and `half_height_m`)",
                        ));
                    }
                }
                let r = g.radius_m.ok_or_else(|| {
                    self.err(format!("{field}.radius_m"), "a cylinder needs `radius_m`")
                })?;
                let h = g.half_height_m.ok_or_else(|| {
                    self.err(
                        format!("{field}.half_height_m"),
                        "a cylinder needs `half_height_m`",
                    )
                })?;
                let r = self.positive(&format!("{field}.radius_m"), r)?;
                let h = self.positive(&format!("{field}.half_height_m"), h)?;
                let r_max = match g.radius_max_m {
                    Some(m) => self.at_least(&format!("{field}.radius_max_m"), m, r)?,
                    None => r,
                };
                let h_max = match g.half_height_max_m {
                    Some(m) => self.at_least(&format!("{field}.half_height_max_m"), m, h)?,
                    None => h,
                };
                (
                    Shape::Cylinder {
                        radius_m: r,
                        half_height_m: h,
                    },
                    Shape::Cylinder {
                        radius_m: r_max,
                        half_height_m: h_max,
                    },
                )
            }
        };
        Ok(GeomRange {
            min,
            max,
            body_from_geom,
        })
    }

    fn at_least(&self, field: &str, max: f64, min: f64) -> Result<f64> {
        self.positive(field, max)?;
        if min > max {
            return Err(self.err(field, format!("range min {min} is greater than max {max}")));
        }
        Ok(max)
    }

    fn fixed_geoms(&self, field: &str, geoms: &[GeomDef]) -> Result<Vec<Geom>> {
        if geoms.is_empty() {
            return Err(self.err(field, "a body needs at least one geom"));
        }
        geoms
            .iter()
            .enumerate()
            .map(|(i, g)| {
                let r = self.geom_range(&format!("{field}[{i}]"), g, false)?;
                Ok(Geom {
                    shape: r.min,
                    body_from_geom: r.body_from_geom,
                })
            })
            .collect()
    }

    fn add_sites(
        &mut self,
        field: &str,
        body: BodyId,
        sites: &[file::SiteDef],
        taken: &mut HashSet<String>,
    ) -> Result<()> {
        for (i, s) in sites.iter().enumerate() {
            let f = format!("{field}[{i}]");
            self.claim(&format!("{f}.name"), &s.name, taken)?;
            let p = self.vec3(&format!("{f}.pos_m"), s.pos_m)?;
            self.sites.push(Site {
                name: s.name.clone(),
                body,
                body_from_site_m: p,
            });
        }
        Ok(())
    }

    // ---------- the file ----------

    fn run(mut self, f: TaskFile) -> Result<TaskSpec> {
        let mut taken: HashSet<String> = HashSet::new();

        // task
        self.check_task_name(&f.task.name)?;
        if f.task.horizon_steps == 0 {
            return Err(self.err("task.horizon_steps", "must be at least 1"));
        }
        if f.task.success_hold_steps == 0 || f.task.success_hold_steps > f.task.horizon_steps {
            return Err(self.err(
                "task.success_hold_steps",
                format!(
                    "must lie in [1, horizon_steps = {}], got {}",
                    f.task.horizon_steps, f.task.success_hold_steps
                ),
            ));
        }

        // table
        if let Some(t) = &f.arena.table {
            let full_size_m = self.positive3("arena.table.full_size_m", t.full_size_m)?;
            let top_center_m = self.vec3("arena.table.top_center_m", t.top_center_m)?;
            let friction = self.non_negative("arena.table.friction", t.friction)?;
            let rgba = self.rgba("arena.table.rgba", t.rgba)?;
            self.table = Some(Table {
                full_size_m,
                top_center_m,
                friction,
                rgba,
            });
            taken.insert("table".to_string());
            self.bodies.push(BodyInfo {
                name: "table".to_string(),
                kind: BodyKind::Table,
            });
        }

        // fixtures
        for (i, fx) in f.arena.fixtures.iter().enumerate() {
            let field = format!("arena.fixtures[{i}]");
            self.claim(&format!("{field}.name"), &fx.name, &mut taken)?;
            let world_from_fixture = self.pose(&field, fx.pos_m, fx.quat_wxyz)?;
            let friction = self.non_negative(&format!("{field}.friction"), fx.friction)?;
            let rgba = self.rgba(&format!("{field}.rgba"), fx.rgba)?;
            let geoms = self.fixed_geoms(&format!("{field}.geoms"), &fx.geoms)?;
            let support_half_extent_m = match fx.support_half_extent_m {
                Some(e) => {
                    let sf = format!("{field}.support_half_extent_m");
                    self.positive(&format!("{sf}[0]"), e[0])?;
                    self.positive(&format!("{sf}[1]"), e[1])?;
                    Some(e)
                }
                None => None,
            };
            let body = BodyId(self.bodies.len());
            self.bodies.push(BodyInfo {
                name: fx.name.clone(),
                kind: BodyKind::Fixture(i),
            });
            self.fixtures.push(Fixture {
                name: fx.name.clone(),
                body,
                world_from_fixture,
                friction,
                rgba,
                geoms,
                support_half_extent_m,
            });
            self.add_sites(&format!("{field}.sites"), body, &fx.sites, &mut taken)?;
        }

        // objects: register every body first so links may name any earlier body
        let mut objects = Vec::with_capacity(f.objects.len());
        let mut joint_names: HashSet<String> = HashSet::new();
        for (i, o) in f.objects.iter().enumerate() {
            let field = format!("objects[{i}]");
            self.claim(&format!("{field}.name"), &o.name, &mut taken)?;
            let body = BodyId(self.bodies.len());
            self.bodies.push(BodyInfo {
                name: o.name.clone(),
                kind: BodyKind::Object(i),
            });
            let mass = match (o.density_kg_m3, o.mass_kg) {
                (Some(d), None) => {
                    MassSpec::DensityKgM3(self.positive(&format!("{field}.density_kg_m3"), d)?)
                }
                (None, Some(m)) => MassSpec::MassKg(self.positive(&format!("{field}.mass_kg"), m)?),
                (Some(_), Some(_)) => {
                    return Err(self.err(
                        format!("{field}.mass_kg"),
                        "give either `density_kg_m3` or `mass_kg`, not both",
                    ));
                }
                (None, None) => {
                    return Err(self.err(
                        format!("{field}.density_kg_m3"),
                        "an object needs `density_kg_m3` or `mass_kg`",
                    ));
                }
            };
            let friction = self.non_negative(&format!("{field}.friction"), o.friction)?;
            let rgba = self.rgba(&format!("{field}.rgba"), o.rgba)?;
            if o.geoms.is_empty() {
                return Err(self.err(format!("{field}.geoms"), "a body needs at least one geom"));
            }
            let geoms = o
                .geoms
                .iter()
                .enumerate()
                .map(|(g, def)| self.geom_range(&format!("{field}.geoms[{g}]"), def, true))
                .collect::<Result<Vec<_>>>()?;
            self.add_sites(&format!("{field}.sites"), body, &o.sites, &mut taken)?;

            let mut links = Vec::with_capacity(o.links.len());
            let mut family = vec![o.name.clone()];
            for (l, ld) in o.links.iter().enumerate() {
                let lf = format!("{field}.links[{l}]");
                self.claim(&format!("{lf}.name"), &ld.name, &mut taken)?;
                if !family.contains(&ld.parent) {
                    return Err(self.err(
                        format!("{lf}.parent"),
                        format!(
                            "parent `{}` must be the object `{}` or one of its earlier links ({})",
                            ld.parent,
                            o.name,
                            family.join(", ")
                        ),
                    ));
                }
                let parent = self.body(&format!("{lf}.parent"), &ld.parent)?;
                let parent_from_link = self.pose(&lf, ld.pos_m, ld.quat_wxyz)?;
                let mass_kg = self.positive(&format!("{lf}.mass_kg"), ld.mass_kg)?;
                let inertia = ld
                    .inertia
                    .as_ref()
                    .map(|def| self.inertia(&format!("{lf}.inertia"), mass_kg, def))
                    .transpose()?;
                let lfriction = self.non_negative(&format!("{lf}.friction"), ld.friction)?;
                let lrgba = self.rgba(&format!("{lf}.rgba"), ld.rgba)?;
                let lgeoms = self.fixed_geoms(&format!("{lf}.geoms"), &ld.geoms)?;
                let link_body = BodyId(self.bodies.len());
                self.bodies.push(BodyInfo {
                    name: ld.name.clone(),
                    kind: BodyKind::Link { object: i, link: l },
                });
                self.add_sites(&format!("{lf}.sites"), link_body, &ld.sites, &mut taken)?;

                let hf = format!("{lf}.hinge");
                let h = &ld.hinge;
                self.check_name(&format!("{hf}.name"), &h.name)?;
                if !joint_names.insert(h.name.clone()) {
                    return Err(self.err(
                        format!("{hf}.name"),
                        format!("duplicate joint name `{}`", h.name),
                    ));
                }
                let axis = self.vec3(&format!("{hf}.axis"), h.axis)?;
                if axis.norm() < 1e-9 {
                    return Err(self.err(format!("{hf}.axis"), "axis has zero length"));
                }
                let [lower_rad, upper_rad] = self.range(&format!("{hf}.range_rad"), h.range_rad)?;
                let joint = JointId(self.joints.len());
                self.joints.push(JointInfo {
                    name: h.name.clone(),
                    object: i,
                    link: l,
                });
                let hinge = Hinge {
                    name: h.name.clone(),
                    joint,
                    axis: axis.normalize(),
                    anchor_m: self.vec3(&format!("{hf}.anchor_m"), h.anchor_m)?,
                    lower_rad,
                    upper_rad,
                    damping_n_m_s_per_rad: self.non_negative(
                        &format!("{hf}.damping_n_m_s_per_rad"),
                        h.damping_n_m_s_per_rad,
                    )?,
                    friction_loss_n_m: self
                        .non_negative(&format!("{hf}.friction_loss_n_m"), h.friction_loss_n_m)?,
                    stiffness_n_m_per_rad: self.non_negative(
                        &format!("{hf}.stiffness_n_m_per_rad"),
                        h.stiffness_n_m_per_rad,
                    )?,
                    spring_ref_rad: self
                        .finite(&format!("{hf}.spring_ref_rad"), h.spring_ref_rad)?,
                };
                family.push(ld.name.clone());
                links.push(LinkSpec {
                    name: ld.name.clone(),
                    body: link_body,
                    parent,
                    parent_from_link,
                    mass_kg,
                    inertia,
                    friction: lfriction,
                    rgba: lrgba,
                    geoms: lgeoms,
                    hinge,
                });
            }

            let bottom_offset_m = o
                .bottom_offset_m
                .map(|v| self.finite(&format!("{field}.bottom_offset_m"), v))
                .transpose()?;
            let top_offset_m = o
                .top_offset_m
                .map(|v| self.finite(&format!("{field}.top_offset_m"), v))
                .transpose()?;
            let horizontal_radius_m = o
                .horizontal_radius_m
                .map(|v| self.positive(&format!("{field}.horizontal_radius_m"), v))
                .transpose()?;
            let largest: Vec<Geom> = geoms
                .iter()
                .map(|g| Geom {
                    shape: g.max,
                    body_from_geom: g.body_from_geom,
                })
                .collect();
            let radius = horizontal_radius_m
                .unwrap_or_else(|| super::placement::horizontal_radius_m(&largest));
            let placement = self.placement(&format!("{field}.placement"), &o.placement, radius)?;
            let linear_damping_n_s_per_m = self.non_negative(
                &format!("{field}.linear_damping_n_s_per_m"),
                o.linear_damping_n_s_per_m,
            )?;
            let angular_damping_n_m_s_per_rad = self.non_negative(
                &format!("{field}.angular_damping_n_m_s_per_rad"),
                o.angular_damping_n_m_s_per_rad,
            )?;
            objects.push(ObjectSpec {
                name: o.name.clone(),
                body,
                base: o.base,
                mass,
                friction,
                linear_damping_n_s_per_m,
                angular_damping_n_m_s_per_rad,
                rgba,
                geoms,
                links,
                bottom_offset_m,
                top_offset_m,
                horizontal_radius_m,
                placement,
            });
        }

        // robot
        let world_from_base = self.pose_named(
            "robot",
            "base_pos_m",
            "base_quat_wxyz",
            f.robot.base_pos_m,
            f.robot.base_quat_wxyz,
        )?;

        // cameras
        let mut camera_names = HashSet::new();
        let mut cameras = Vec::with_capacity(f.cameras.len());
        for (i, c) in f.cameras.iter().enumerate() {
            let field = format!("cameras[{i}]");
            if c.name.is_empty() {
                return Err(self.err(format!("{field}.name"), "name must not be empty"));
            }
            if !camera_names.insert(c.name.clone()) {
                return Err(self.err(
                    format!("{field}.name"),
                    format!("duplicate camera name `{}`", c.name),
                ));
            }
            if c.attached_to.is_empty() {
                return Err(self.err(
                    format!("{field}.attached_to"),
                    "must be `world` or a robot link name",
                ));
            }
            let pos_m = self.vec3(&format!("{field}.pos_m"), c.pos_m)?;
            let quat_wxyz = self.quat(&format!("{field}.quat_wxyz"), c.quat_wxyz)?;
            let fovy_deg = self.finite(&format!("{field}.fovy_deg"), c.fovy_deg)?;
            if fovy_deg <= 0.0 || fovy_deg >= 180.0 {
                return Err(self.err(
                    format!("{field}.fovy_deg"),
                    format!("vertical field of view must lie in (0, 180) degrees, got {fovy_deg}"),
                ));
            }
            cameras.push(Camera {
                name: c.name.clone(),
                attached_to: c.attached_to.clone(),
                pos_m,
                quat_wxyz,
                fovy_deg,
            });
        }

        // success, reward, observation
        let success = self.predicate("success", &f.success)?;
        let reward = self.reward(&f.reward)?;
        let observation = self.observation(&f.observation)?;

        Ok(TaskSpec {
            source: self.source,
            name: f.task.name,
            description: f.task.description,
            horizon_steps: f.task.horizon_steps,
            success_hold_steps: f.task.success_hold_steps,
            table: self.table,
            fixtures: self.fixtures,
            objects,
            bodies: self.bodies,
            joints: self.joints,
            sites: self.sites,
            robot: RobotBase { world_from_base },
            cameras,
            success,
            reward,
            observation,
        })
    }

    fn check_task_name(&self, name: &str) -> Result<()> {
        if name.is_empty() {
            return Err(self.err("task.name", "name must not be empty"));
        }
        if !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err(self.err(
                "task.name",
                format!("name `{name}` may use only letters, digits, `_` and `-`"),
            ));
        }
        Ok(())
    }

    fn pose_named(
        &self,
        section: &str,
        pos_name: &str,
        quat_name: &str,
        pos: [f64; 3],
        quat: [f64; 4],
    ) -> Result<Se3> {
        let translation = self.vec3(&format!("{section}.{pos_name}"), pos)?;
        let q = self.quat(&format!("{section}.{quat_name}"), quat)?;
        Ok(Se3::new(quaternion_wxyz_to_matrix(q), translation))
    }

    fn placement(
        &self,
        field: &str,
        p: &file::PlacementDef,
        horizontal_radius_m: f64,
    ) -> Result<Placement> {
        let rf = format!("{field}.reference");
        let (reference_m, support_center_xy_m, support_half_extent_m) = if p.reference == "table" {
            let table = self
                .table
                .as_ref()
                .ok_or_else(|| self.err(&rf, "`table` named, but the arena has no table"))?;
            (
                table.top_center_m,
                [table.top_center_m.x, table.top_center_m.y],
                [table.full_size_m.x / 2.0, table.full_size_m.y / 2.0],
            )
        } else if let Some(fx) = self.fixtures.iter().find(|f| f.name == p.reference) {
            let extent = fx.support_half_extent_m.ok_or_else(|| {
                self.err(
                    &rf,
                    format!(
                        "fixture `{}` has no `support_half_extent_m`, so nothing can be placed on it",
                        fx.name
                    ),
                )
            })?;
            let origin = fx.world_from_fixture.translation;
            (origin, [origin.x, origin.y], extent)
        } else {
            return Err(self.err(
                &rf,
                format!(
                    "unknown placement surface `{}`: expected `table` or a fixture with `support_half_extent_m`",
                    p.reference
                ),
            ));
        };
        let x_range_m = self.range(&format!("{field}.x_range_m"), p.x_range_m)?;
        let y_range_m = self.range(&format!("{field}.y_range_m"), p.y_range_m)?;
        let z_rotation_rad = match p.z_rotation_rad {
            Some(r) => self.range(&format!("{field}.z_rotation_rad"), r)?,
            None => [0.0, 2.0 * PI],
        };
        let z_offset_m = self.finite(&format!("{field}.z_offset_m"), p.z_offset_m)?;

        // can the object's centre range, shrunk when keep_inside, sit on the support surface?
        let margin = if p.keep_inside {
            horizontal_radius_m
        } else {
            0.0
        };
        for (name, range, reference, center, half) in [
            (
                "x_range_m",
                x_range_m,
                reference_m.x,
                support_center_xy_m[0],
                support_half_extent_m[0],
            ),
            (
                "y_range_m",
                y_range_m,
                reference_m.y,
                support_center_xy_m[1],
                support_half_extent_m[1],
            ),
        ] {
            if range[0] + margin > range[1] - margin {
                return Err(self.err(
                    format!("{field}.{name}"),
                    format!(
                        "cannot fit the object: the range is {:.4} m wide but keep_inside needs at least twice its horizontal radius ({:.4} m)",
                        range[1] - range[0],
                        2.0 * horizontal_radius_m
                    ),
                ));
            }
            // with keep_inside the whole object stays in the range, else only its centre does
            let (world_lo, world_hi) = (reference + range[0], reference + range[1]);
            let (surface_lo, surface_hi) = (center - half, center + half);
            let tolerance = 1e-9;
            if world_lo < surface_lo - tolerance || world_hi > surface_hi + tolerance {
                return Err(self.err(
                    format!("{field}.{name}"),
                    format!(
                        "cannot fit the object on `{}`: {} spans [{:.4}, {:.4}] m in the world but the surface spans [{:.4}, {:.4}] m",
                        p.reference,
                        if p.keep_inside { "the object" } else { "its centre" },
                        world_lo,
                        world_hi,
                        surface_lo,
                        surface_hi
                    ),
                ));
            }
        }

        Ok(Placement {
            reference_m,
            support_center_xy_m,
            support_half_extent_m,
            x_range_m,
            y_range_m,
            z_rotation_rad,
            z_offset_m,
            keep_inside: p.keep_inside,
            avoid_overlap: p.avoid_overlap,
        })
    }

    // ---------- predicates, rewards, observations ----------

    fn predicate(&self, field: &str, p: &PredicateDef) -> Result<Predicate> {
        Ok(match p {
            PredicateDef::All(items) | PredicateDef::Any(items) => {
                let key = if matches!(p, PredicateDef::All(_)) {
                    "all"
                } else {
                    "any"
                };
                if items.is_empty() {
                    return Err(self.err(format!("{field}.{key}"), "needs at least one predicate"));
                }
                let compiled = items
                    .iter()
                    .enumerate()
                    .map(|(i, q)| self.predicate(&format!("{field}.{key}[{i}]"), q))
                    .collect::<Result<Vec<_>>>()?;
                if key == "all" {
                    Predicate::All(compiled)
                } else {
                    Predicate::Any(compiled)
                }
            }
            PredicateDef::Not(inner) => {
                Predicate::Not(Box::new(self.predicate(&format!("{field}.not"), inner)?))
            }
            PredicateDef::ObjectHeightAbove(h) | PredicateDef::ObjectHeightBelow(h) => {
                let key = if matches!(p, PredicateDef::ObjectHeightAbove(_)) {
                    "object_height_above"
                } else {
                    "object_height_below"
                };
                let f = format!("{field}.{key}");
                let body = self.body(&format!("{f}.object"), &h.object)?;
                let height = self.finite(&format!("{f}.height_m"), h.height_m)?;
                let z_m = self.height_reference_z(&format!("{f}.above"), &h.above)? + height;
                if key == "object_height_above" {
                    Predicate::HeightAbove { body, z_m }
                } else {
                    Predicate::HeightBelow { body, z_m }
                }
            }
            PredicateDef::ObjectInBox(b) => {
                let f = format!("{field}.object_in_box");
                let body = self.body(&format!("{f}.object"), &b.object)?;
                let offset = match &b.relative_to {
                    Some(name) => self.static_reference(&format!("{f}.relative_to"), name)?,
                    None => Vector3::zeros(),
                };
                let mut min_m = Vector3::zeros();
                let mut max_m = Vector3::zeros();
                for i in 0..3 {
                    let (lo, hi) = (b.min_m[i], b.max_m[i]);
                    if lo.is_nan() {
                        return Err(
                            self.err(format!("{f}.min_m[{i}]"), "must be a number, got nan")
                        );
                    }
                    if hi.is_nan() {
                        return Err(
                            self.err(format!("{f}.max_m[{i}]"), "must be a number, got nan")
                        );
                    }
                    if lo >= hi {
                        return Err(self.err(
                            format!("{f}.max_m[{i}]"),
                            format!("box min {lo} must be less than max {hi}"),
                        ));
                    }
                    min_m[i] = lo + offset[i];
                    max_m[i] = hi + offset[i];
                }
                Predicate::InBox { body, min_m, max_m }
            }
            PredicateDef::InContact(c) => {
                let f = format!("{field}.in_contact");
                let a = self.body(&format!("{f}.a"), &c.a)?;
                let b = self.body(&format!("{f}.b"), &c.b)?;
                if a == b {
                    return Err(
                        self.err(format!("{f}.b"), "a body cannot be in contact with itself")
                    );
                }
                Predicate::InContact { a, b }
            }
            PredicateDef::Grasped(o) => Predicate::Grasped {
                body: self.movable_body(&format!("{field}.grasped.object"), &o.object)?,
            },
            PredicateDef::GripperFarFrom(d) | PredicateDef::GripperNear(d) => {
                let far = matches!(p, PredicateDef::GripperFarFrom(_));
                let key = if far {
                    "gripper_far_from"
                } else {
                    "gripper_near"
                };
                let f = format!("{field}.{key}");
                let point = self.point(&format!("{f}.point"), &d.point)?;
                if point == Point::Gripper {
                    return Err(self.err(
                        format!("{f}.point"),
                        "the gripper's distance to itself is always 0",
                    ));
                }
                let distance_m = self.non_negative(&format!("{f}.distance_m"), d.distance_m)?;
                if far {
                    Predicate::GripperFarFrom { point, distance_m }
                } else {
                    Predicate::GripperNear { point, distance_m }
                }
            }
            PredicateDef::JointAbove(j) | PredicateDef::JointBelow(j) => {
                let above = matches!(p, PredicateDef::JointAbove(_));
                let key = if above { "joint_above" } else { "joint_below" };
                let f = format!("{field}.{key}");
                let joint = self.joint(&format!("{f}.joint"), &j.joint)?;
                let angle_rad = self.finite(&format!("{f}.angle_rad"), j.angle_rad)?;
                if above {
                    Predicate::JointAbove { joint, angle_rad }
                } else {
                    Predicate::JointBelow { joint, angle_rad }
                }
            }
        })
    }

    fn reward(&self, r: &file::RewardDef) -> Result<Reward> {
        let success_reward = self.finite("reward.success_reward", r.success_reward)?;
        let normaliser = self.positive("reward.normaliser", r.normaliser)?;
        if r.stages.len() > MAX_STAGES {
            return Err(self.err(
                "reward.stages",
                format!("at most {MAX_STAGES} stages, got {}", r.stages.len()),
            ));
        }
        let mut stages: Vec<Stage> = Vec::with_capacity(r.stages.len());
        for (s, sd) in r.stages.iter().enumerate() {
            let field = format!("reward.stages[{s}]");
            if sd.name.is_empty() {
                return Err(self.err(format!("{field}.name"), "name must not be empty"));
            }
            if stages.iter().any(|st| st.name == sd.name) {
                return Err(self.err(
                    format!("{field}.name"),
                    format!("duplicate stage name `{}`", sd.name),
                ));
            }
            if sd.terms.is_empty() {
                return Err(self.err(format!("{field}.terms"), "a stage needs at least one term"));
            }
            let terms = sd
                .terms
                .iter()
                .enumerate()
                .map(|(t, td)| self.term(&format!("{field}.terms[{t}]"), td, &stages))
                .collect::<Result<Vec<_>>>()?;
            stages.push(Stage {
                name: sd.name.clone(),
                terms,
            });
        }
        Ok(Reward {
            success_reward,
            normaliser,
            combine: r.combine,
            stages,
        })
    }

    fn term(&self, field: &str, t: &TermDef, earlier: &[Stage]) -> Result<Term> {
        let weight = self.finite(&format!("{field}.weight"), t.weight)?;
        let given = [
            t.tanh_distance.is_some(),
            t.tanh_height_deficit.is_some(),
            t.joint_fraction.is_some(),
            t.stage.is_some(),
        ];
        if given.iter().filter(|g| **g).count() > 1 {
            return Err(self.err(
                field,
                "give at most one of `tanh_distance`, `tanh_height_deficit`, `joint_fraction`, `stage`",
            ));
        }
        let factor = if let Some(d) = &t.tanh_distance {
            let f = format!("{field}.tanh_distance");
            Factor::TanhDistance {
                from: self.point(&format!("{f}.from"), &d.from)?,
                to: self.point(&format!("{f}.to"), &d.to)?,
                gain_per_m: self.positive(&format!("{f}.gain_per_m"), d.gain_per_m)?,
                axes: d.axes,
            }
        } else if let Some(h) = &t.tanh_height_deficit {
            let f = format!("{field}.tanh_height_deficit");
            let body = self.body(&format!("{f}.object"), &h.object)?;
            let height = self.finite(&format!("{f}.height_m"), h.height_m)?;
            Factor::TanhHeightDeficit {
                body,
                target_z_m: self.height_reference_z(&format!("{f}.above"), &h.above)? + height,
                gain_per_m: self.positive(&format!("{f}.gain_per_m"), h.gain_per_m)?,
            }
        } else if let Some(j) = &t.joint_fraction {
            let f = format!("{field}.joint_fraction");
            Factor::JointFraction {
                joint: self.joint(&format!("{f}.joint"), &j.joint)?,
                full_scale_rad: self.positive(&format!("{f}.full_scale_rad"), j.full_scale_rad)?,
            }
        } else if let Some(name) = &t.stage {
            let index = earlier
                .iter()
                .position(|s| &s.name == name)
                .ok_or_else(|| {
                    let names: Vec<&str> = earlier.iter().map(|s| s.name.as_str()).collect();
                    self.err(
                        format!("{field}.stage"),
                        format!(
                            "`{name}` is not an earlier stage (earlier: {})",
                            if names.is_empty() {
                                "none".to_string()
                            } else {
                                names.join(", ")
                            }
                        ),
                    )
                })?;
            Factor::Stage(index)
        } else {
            Factor::One
        };
        let when = t
            .when
            .as_ref()
            .map(|p| self.predicate(&format!("{field}.when"), p))
            .transpose()?;
        let clip = t
            .clip
            .map(|c| self.range(&format!("{field}.clip"), c))
            .transpose()?;
        Ok(Term {
            weight,
            when,
            factor,
            clip,
        })
    }

    fn observation(&self, o: &file::ObservationDef) -> Result<ObjectObservation> {
        let mut components = Vec::with_capacity(o.object.len());
        for (i, c) in o.object.iter().enumerate() {
            let field = format!("observation.object[{i}]");
            components.push(match c {
                ObsComponentDef::Position(p) => {
                    ObsComponent::Position(self.point(&format!("{field}.position"), p)?)
                }
                ObsComponentDef::QuatXyzw(b) => {
                    ObsComponent::QuatXyzw(self.body(&format!("{field}.quat_xyzw"), b)?)
                }
                ObsComponentDef::PointMinusEef(p) => {
                    ObsComponent::PointMinusEef(self.point(&format!("{field}.point_minus_eef"), p)?)
                }
                ObsComponentDef::EefMinusPoint(p) => {
                    ObsComponent::EefMinusPoint(self.point(&format!("{field}.eef_minus_point"), p)?)
                }
                ObsComponentDef::Difference { from, to } => ObsComponent::Difference {
                    from: self.point(&format!("{field}.difference.from"), from)?,
                    to: self.point(&format!("{field}.difference.to"), to)?,
                },
                ObsComponentDef::PositionInEef(b) => {
                    ObsComponent::PositionInEef(self.body(&format!("{field}.position_in_eef"), b)?)
                }
                ObsComponentDef::QuatInEefXyzw(b) => {
                    ObsComponent::QuatInEefXyzw(self.body(&format!("{field}.quat_in_eef_xyzw"), b)?)
                }
                ObsComponentDef::JointPosition(j) => {
                    ObsComponent::JointPosition(self.joint(&format!("{field}.joint_position"), j)?)
                }
            });
        }
        let size = components.iter().map(|c| c.size()).sum();
        if let Some(declared) = o.object_size
            && declared != size
        {
            return Err(self.err(
                "observation.object_size",
                format!("declared {declared}, but the components add up to {size}"),
            ));
        }
        Ok(ObjectObservation { components, size })
    }
}

#[cfg(test)]
mod tests {
    use super::super::parse_task;
    use super::*;

    const MINIMAL: &str = r#"
[task]
name = "t"
description = "d"
horizon_steps = 100
success_hold_steps = 5
[arena.table]
full_size_m = [0.8, 0.8, 0.05]
top_center_m = [0.0, 0.0, 0.8]
[[arena.fixtures]]
name = "pad"
pos_m = [0.1, 0.0, 0.8]
geoms = [{ kind = "box", half_size_m = [0.05, 0.05, 0.001] }]
[robot]
base_pos_m = [-0.56, 0.0, 0.912]
[[objects]]
name = "block"
mass_kg = 0.1
geoms = [{ kind = "box", half_size_m = [0.02, 0.02, 0.02] }]
placement = { reference = "table", x_range_m = [0.0, 0.0], y_range_m = [0.0, 0.0] }
[[cameras]]
name = "c"
pos_m = [1.0, 0.0, 1.0]
quat_wxyz = [2.0, 0.0, 0.0, 0.0]
[success.object_in_box]
object = "block"
relative_to = "pad"
min_m = [-0.05, -0.05, -inf]
max_m = [0.05, 0.05, inf]
[reward]
success_reward = 1.0
normaliser = 1.0
combine = "sum"
[observation]
object = [{ position = "block" }]
"#;

    #[test]
    fn boxes_relative_to_a_fixture_are_made_absolute_and_quaternions_normalised() {
        let spec = parse_task(MINIMAL, "minimal.toml").unwrap();
        let Predicate::InBox { min_m, max_m, .. } = &spec.success else {
            panic!("{:?}", spec.success)
        };
        assert!((min_m.x - 0.05).abs() < 1e-15 && (max_m.x - 0.15).abs() < 1e-15);
        assert_eq!(min_m.z, f64::NEG_INFINITY);
        assert_eq!(spec.cameras[0].quat_wxyz, [1.0, 0.0, 0.0, 0.0]);
        assert_eq!(spec.cameras[0].fovy_deg, 45.0);
        assert_eq!(spec.objects[0].placement.z_rotation_rad, [0.0, 2.0 * PI]);
        // ids: table, then fixtures, then objects
        assert_eq!(spec.body_id("table"), Some(BodyId(0)));
        assert_eq!(spec.body_id("pad"), Some(BodyId(1)));
        assert_eq!(spec.body_id("block"), Some(BodyId(2)));
        assert_eq!(spec.object_observation_size(), 3);
    }

    #[test]
    fn a_fixture_without_support_cannot_carry_objects() {
        let text = MINIMAL.replace(
            "placement = { reference = \"table\"",
            "placement = { reference = \"pad\"",
        );
        let err = parse_task(&text, "minimal.toml").unwrap_err();
        assert_eq!(err.field(), "objects[0].placement.reference");
        assert!(
            err.to_string().contains("no `support_half_extent_m`"),
            "{err}"
        );
    }

    #[test]
    fn reserved_and_malformed_names_are_refused() {
        for (name, problem) in [
            ("gripper", "is reserved"),
            ("my block", "may use only"),
            ("", "must not be empty"),
        ] {
            let text = MINIMAL.replace("name = \"block\"", &format!("name = \"{name}\""));
            let err = parse_task(&text, "minimal.toml").unwrap_err();
            assert_eq!(err.field(), "objects[0].name");
            assert!(err.to_string().contains(problem), "{err}");
        }
    }
}
