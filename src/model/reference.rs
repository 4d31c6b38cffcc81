//! Reference dynamics files (Pinocchio's values for random q, v, a, tau; the format of
//! `tests/fixtures/panda_pinocchio.json`): parsing with precise errors, and the comparison of
//! every quantity against our own algorithms.
//!
//! Format: a JSON object with an optional `about` string, an optional `gravity` [x, y, z], and
//! one or more model variants `{ "joint_names": [...], "cases": [...] }` under any key. A variant's
//! degrees of freedom are its `joint_names`; every other movable URDF joint is locked at 0. A case
//! holds `q`, `v`, `a`, `tau_in` (nv each) and any of: `frames_world` ({frame: {translation,
//! rotation}}), `jacobian_<frame>_local_world_aligned` / `jacobian_<frame>_local` (6 x nv),
//! `rnea_tau`, `gravity_tau`, `nonlinear_effects`, `aba_qdd` (nv), `mass_matrix` (nv x nv).

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use serde_json::Value;

use super::algo::{self, ReferenceFrame};
use super::{Data, Model, ModelError, ModelOptions};
use crate::spatial::Se3;

/// A reference file that is not in the expected format: `path` says where (e.g.
/// `arm7.cases[3].q`) and `message` what is wrong.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{path}: {message}")]
pub struct FormatError {
    pub path: String,
    pub message: String,
}

fn format_error(path: &str, message: impl Into<String>) -> FormatError {
    FormatError {
        path: path.to_string(),
        message: message.into(),
    }
}

#[derive(Clone, Debug)]
pub struct JacobianReference {
    pub key: String,
    pub frame_suffix: String,
    pub reference: ReferenceFrame,
    pub rows: Vec<Vec<f64>>,
}

#[derive(Clone, Debug)]
pub struct ReferenceCase {
    pub q: Vec<f64>,
    pub v: Vec<f64>,
    pub a: Vec<f64>,
    pub tau_in: Vec<f64>,
    pub frames_world: BTreeMap<String, Se3>,
    pub jacobians: Vec<JacobianReference>,
    pub rnea_tau: Option<Vec<f64>>,
    pub gravity_tau: Option<Vec<f64>>,
    pub nonlinear_effects: Option<Vec<f64>>,
    pub mass_matrix: Option<Vec<Vec<f64>>>,
    pub aba_qdd: Option<Vec<f64>>,
}

#[derive(Clone, Debug)]
pub struct ReferenceVariant {
    pub name: String,
    pub joint_names: Vec<String>,
    pub cases: Vec<ReferenceCase>,
}

#[derive(Clone, Debug)]
pub struct ReferenceFile {
    pub about: Option<String>,
    pub gravity: Option<Vector3<f64>>,
    pub variants: Vec<ReferenceVariant>,
}

fn numbers(value: &Value, path: &str, len: Option<usize>) -> Result<Vec<f64>, FormatError> {
    let items = value
        .as_array()
        .ok_or_else(|| format_error(path, "expected an array of numbers"))?;
    if let Some(len) = len
        && items.len() != len
    {
        return Err(format_error(
            path,
            format!("expected {len} numbers, found {}", items.len()),
        ));
    }
    items
        .iter()
        .enumerate()
        .map(|(k, x)| {
            x.as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| format_error(&format!("{path}[{k}]"), "expected a finite number"))
        })
        .collect()
}

fn matrix(
    value: &Value,
    path: &str,
    rows: usize,
    cols: usize,
) -> Result<Vec<Vec<f64>>, FormatError> {
    let items = value
        .as_array()
        .ok_or_else(|| format_error(path, format!("expected a {rows} x {cols} array of rows")))?;
    if items.len() != rows {
        return Err(format_error(
            path,
            format!("expected {rows} rows, found {}", items.len()),
        ));
    }
    items
        .iter()
        .enumerate()
        .map(|(r, row)| numbers(row, &format!("{path}[{r}]"), Some(cols)))
        .collect()
}

fn placement(value: &Value, path: &str) -> Result<Se3, FormatError> {
    let t = value
        .get("translation")
        .ok_or_else(|| format_error(path, "missing 'translation'"))?;
    let r = value
        .get("rotation")
        .ok_or_else(|| format_error(path, "missing 'rotation'"))?;
    let t = numbers(t, &format!("{path}.translation"), Some(3))?;
    let r = matrix(r, &format!("{path}.rotation"), 3, 3)?;
    let rotation = Matrix3::from_fn(|i, j| r[i][j]);
    Ok(Se3::new(rotation, Vector3::new(t[0], t[1], t[2])))
}

fn parse_case(value: &Value, path: &str, nv: usize) -> Result<ReferenceCase, FormatError> {
    let object = value
        .as_object()
        .ok_or_else(|| format_error(path, "expected an object"))?;
    let field = |key: &str| -> Result<&Value, FormatError> {
        object
            .get(key)
            .ok_or_else(|| format_error(path, format!("missing '{key}'")))
    };
    let optional_vector = |key: &str| -> Result<Option<Vec<f64>>, FormatError> {
        object
            .get(key)
            .map(|v| numbers(v, &format!("{path}.{key}"), Some(nv)))
            .transpose()
    };
    let mut frames_world = BTreeMap::new();
    if let Some(frames) = object.get("frames_world") {
        let frames = frames
            .as_object()
            .ok_or_else(|| format_error(&format!("{path}.frames_world"), "expected an object"))?;
        for (name, p) in frames {
            frames_world.insert(
                name.clone(),
                placement(p, &format!("{path}.frames_world.{name}"))?,
            );
        }
    }
    let mut jacobians = Vec::new();
    for (key, value) in object {
        let Some(rest) = key.strip_prefix("jacobian_") else {
            continue;
        };
        let (frame_suffix, reference) = if let Some(f) = rest.strip_suffix("_local_world_aligned") {
            (f, ReferenceFrame::LocalWorldAligned)
        } else if let Some(f) = rest.strip_suffix("_local") {
            (f, ReferenceFrame::Local)
        } else {
            return Err(format_error(
                &format!("{path}.{key}"),
                "a Jacobian key must end in _local_world_aligned or _local",
            ));
        };
        jacobians.push(JacobianReference {
            key: key.clone(),
            frame_suffix: frame_suffix.to_string(),
            reference,
            rows: matrix(value, &format!("{path}.{key}"), 6, nv)?,
        });
    }
    Ok(ReferenceCase {
        q: numbers(field("q")?, &format!("{path}.q"), Some(nv))?,
        v: numbers(field("v")?, &format!("{path}.v"), Some(nv))?,
        a: numbers(field("a")?, &format!("{path}.a"), Some(nv))?,
        tau_in: numbers(field("tau_in")?, &format!("{path}.tau_in"), Some(nv))?,
        frames_world,
        jacobians,
        rnea_tau: optional_vector("rnea_tau")?,
        gravity_tau: optional_vector("gravity_tau")?,
        nonlinear_effects: optional_vector("nonlinear_effects")?,
        mass_matrix: object
            .get("mass_matrix")
            .map(|m| matrix(m, &format!("{path}.mass_matrix"), nv, nv))
            .transpose()?,
        aba_qdd: optional_vector("aba_qdd")?,
    })
}

impl ReferenceFile {
    pub fn parse(text: &str) -> Result<ReferenceFile, FormatError> {
        let root: Value = serde_json::from_str(text)
            .map_err(|e| format_error("(file)", format!("not valid JSON: {e}")))?;
        let object = root
            .as_object()
            .ok_or_else(|| format_error("(root)", "expected a JSON object"))?;
        let about = object
            .get("about")
            .and_then(Value::as_str)
            .map(str::to_string);
        let gravity = object
            .get("gravity")
            .map(|g| numbers(g, "gravity", Some(3)).map(|g| Vector3::new(g[0], g[1], g[2])))
            .transpose()?;
        let mut variants = Vec::new();
        for (name, value) in object {
            if name == "about" || name == "gravity" {
                continue;
            }
            let Some(variant) = value.as_object() else {
                return Err(format_error(
                    name,
                    "expected a model variant {joint_names, cases}",
                ));
            };
            let names = variant
                .get("joint_names")
                .ok_or_else(|| format_error(name, "missing 'joint_names'"))?;
            let names = names
                .as_array()
                .ok_or_else(|| format_error(&format!("{name}.joint_names"), "expected an array"))?;
            let joint_names = names
                .iter()
                .map(|n| n.as_str().map(str::to_string))
                .collect::<Option<Vec<_>>>()
                .ok_or_else(|| format_error(&format!("{name}.joint_names"), "expected strings"))?;
            let cases = variant
                .get("cases")
                .ok_or_else(|| format_error(name, "missing 'cases'"))?;
            let cases = cases
                .as_array()
                .ok_or_else(|| format_error(&format!("{name}.cases"), "expected an array"))?;
            if cases.is_empty() {
                return Err(format_error(&format!("{name}.cases"), "no cases"));
            }
            let nv = joint_names.len();
            let cases = cases
                .iter()
                .enumerate()
                .map(|(k, c)| parse_case(c, &format!("{name}.cases[{k}]"), nv))
                .collect::<Result<Vec<_>, _>>()?;
            variants.push(ReferenceVariant {
                name: name.clone(),
                joint_names,
                cases,
            });
        }
        if variants.is_empty() {
            return Err(format_error(
                "(root)",
                "no model variant (an object with joint_names and cases)",
            ));
        }
        Ok(ReferenceFile {
            about,
            gravity,
            variants,
        })
    }

    pub fn read(path: &Path) -> Result<ReferenceFile, FormatError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format_error(&path.display().to_string(), e.to_string()))?;
        Self::parse(&text)
    }
}

/// Largest errors of one quantity over every compared value.
#[derive(Clone, Debug, Default)]
pub struct QuantityError {
    pub quantity: String,
    /// Number of scalar values compared.
    pub values: usize,
    pub max_abs: f64,
    /// max |ours - ref| / max(1, |ref|): absolute error, relative for magnitudes above 1.
    pub max_scaled: f64,
}

impl QuantityError {
    fn add(&mut self, ours: f64, reference: f64) {
        let abs = (ours - reference).abs();
        // a NaN must count as a failure, so compare with a negated test
        let abs = if abs.is_nan() { f64::INFINITY } else { abs };
        self.values += 1;
        self.max_abs = self.max_abs.max(abs);
        self.max_scaled = self.max_scaled.max(abs / reference.abs().max(1.0));
    }
}

/// Comparison of one variant: per-quantity errors, in a stable order.
#[derive(Clone, Debug)]
pub struct VariantReport {
    pub name: String,
    pub nv: usize,
    pub cases: usize,
    pub quantities: Vec<QuantityError>,
}

/// Builds the model a variant describes from URDF text: its joint names become the DoF (in the
/// URDF's depth-first order), every other movable joint is locked at 0.
pub fn model_for_variant(
    urdf_text: &str,
    base_dir: Option<&Path>,
    joint_names: &[String],
) -> Result<Model, ModelError> {
    let full = Model::from_urdf_str(urdf_text, base_dir, &ModelOptions::default())?;
    for name in joint_names {
        if full.joint_index(name).is_none() {
            return Err(ModelError::new(format!(
                "joint '{name}' is not a movable joint of the URDF"
            )));
        }
    }
    let locked_joints = full
        .joints
        .iter()
        .filter(|j| !joint_names.contains(&j.name))
        .map(|j| (j.name.clone(), 0.0))
        .collect();
    Model::from_urdf_str(urdf_text, base_dir, &ModelOptions { locked_joints })
}

fn resolve_frame(model: &Model, suffix: &str) -> Result<usize, ModelError> {
    if let Some(id) = model.frame_index(suffix) {
        return Ok(id);
    }
    let tail = format!("_{suffix}");
    let matches: Vec<usize> = (0..model.frames.len())
        .filter(|&k| model.frames[k].name.ends_with(&tail))
        .collect();
    match matches.as_slice() {
        [id] => Ok(*id),
        [] => Err(ModelError::new(format!(
            "no frame named '{suffix}' or '*_{suffix}'"
        ))),
        _ => Err(ModelError::new(format!(
            "several frames match '*_{suffix}'"
        ))),
    }
}

/// Runs every algorithm on every case of `variant` and collects the errors against the reference.
pub fn compare_variant(
    urdf_text: &str,
    base_dir: Option<&Path>,
    gravity: Option<Vector3<f64>>,
    variant: &ReferenceVariant,
) -> Result<VariantReport, ModelError> {
    let mut model = model_for_variant(urdf_text, base_dir, &variant.joint_names)?;
    if let Some(g) = gravity {
        model.gravity = g;
    }
    let nv = model.nv;
    // reference index k -> our velocity index
    let order: Vec<usize> = variant
        .joint_names
        .iter()
        .filter_map(|n| model.joint_index(n))
        .collect();
    if order.len() != nv {
        return Err(ModelError::new(format!(
            "variant '{}' names {} joints; the model has {nv} DoF",
            variant.name,
            variant.joint_names.len()
        )));
    }
    let mut data = Data::new(&model);
    let mut errors: BTreeMap<String, QuantityError> = BTreeMap::new();
    let mut record = |quantity: &str, ours: f64, reference: f64| {
        errors
            .entry(quantity.to_string())
            .or_insert_with(|| QuantityError {
                quantity: quantity.into(),
                ..Default::default()
            })
            .add(ours, reference);
    };
    let to_model = |values: &[f64]| {
        let mut out = vec![0.0; nv];
        for (k, &i) in order.iter().enumerate() {
            out[i] = values[k];
        }
        out
    };
    for case in &variant.cases {
        let (q, v, a, tau) = (
            to_model(&case.q),
            to_model(&case.v),
            to_model(&case.a),
            to_model(&case.tau_in),
        );
        algo::frames_forward_kinematics(&model, &mut data, &q);
        for (name, reference) in &case.frames_world {
            let id = model
                .frame_index(name)
                .ok_or_else(|| ModelError::new(format!("no frame named '{name}'")))?;
            let ours = data.world_from_frame[id];
            for r in 0..3 {
                record(
                    "frame translation",
                    ours.translation[r],
                    reference.translation[r],
                );
                for c in 0..3 {
                    record(
                        "frame rotation",
                        ours.rotation[(r, c)],
                        reference.rotation[(r, c)],
                    );
                }
            }
        }
        for jacobian in &case.jacobians {
            let frame = resolve_frame(&model, &jacobian.frame_suffix)?;
            let ours =
                algo::compute_frame_jacobian(&model, &mut data, &q, frame, jacobian.reference);
            for r in 0..6 {
                for (k, &i) in order.iter().enumerate() {
                    record(&jacobian.key, ours[(r, i)], jacobian.rows[r][k]);
                }
            }
        }
        let mut compare_vector = |quantity: &str, ours: &[f64], reference: &Option<Vec<f64>>| {
            if let Some(reference) = reference {
                for (k, &i) in order.iter().enumerate() {
                    record(quantity, ours[i], reference[k]);
                }
            }
        };
        let ours = algo::rnea(&model, &mut data, &q, &v, &a)
            .as_slice()
            .to_vec();
        compare_vector("rnea_tau", &ours, &case.rnea_tau);
        let ours = algo::compute_generalized_gravity(&model, &mut data, &q)
            .as_slice()
            .to_vec();
        compare_vector("gravity_tau", &ours, &case.gravity_tau);
        let ours = algo::nonlinear_effects(&model, &mut data, &q, &v)
            .as_slice()
            .to_vec();
        compare_vector("nonlinear_effects", &ours, &case.nonlinear_effects);
        let ours = algo::aba(&model, &mut data, &q, &v, &tau)
            .as_slice()
            .to_vec();
        compare_vector("aba_qdd", &ours, &case.aba_qdd);
        if let Some(reference) = &case.mass_matrix {
            let ours = algo::crba(&model, &mut data, &q);
            for (r, &i) in order.iter().enumerate() {
                for (c, &j) in order.iter().enumerate() {
                    record("mass_matrix", ours[(i, j)], reference[r][c]);
                }
            }
        }
    }
    Ok(VariantReport {
        name: variant.name.clone(),
        nv,
        cases: variant.cases.len(),
        quantities: errors.into_values().collect(),
    })
}

/// `compare_variant` for every variant of `file`, against the URDF text given.
pub fn compare_file(
    file: &ReferenceFile,
    urdf_text: &str,
    base_dir: Option<&Path>,
) -> Result<Vec<VariantReport>, ModelError> {
    file.variants
        .iter()
        .map(|v| compare_variant(urdf_text, base_dir, file.gravity, v))
        .collect()
}
