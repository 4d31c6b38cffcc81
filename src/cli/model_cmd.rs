//! `ds4d model info` and `ds4d model check`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};

use crate::model::reference::{ReferenceFile, compare_file};
use crate::model::{JointKind, Model, ModelOptions, PANDA_URDF, Shape, panda_urdf_path};

fn parse_locks(locked: &[String]) -> anyhow::Result<Vec<(String, f64)>> {
    locked
        .iter()
        .map(|spec| {
            let (name, value) = spec
                .split_once('=')
                .with_context(|| format!("--lock '{spec}': expected NAME=VALUE"))?;
            let value: f64 = value
                .trim()
                .parse()
                .with_context(|| format!("--lock '{spec}': '{value}' is not a number"))?;
            Ok((name.trim().to_string(), value))
        })
        .collect()
}

/// The URDF text and the folder its meshes resolve against.
fn urdf_source(urdf: Option<&Path>) -> anyhow::Result<(String, Option<PathBuf>, String)> {
    match urdf {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read URDF {}", path.display()))?;
            Ok((
                text,
                path.parent().map(Path::to_path_buf),
                path.display().to_string(),
            ))
        }
        None => Ok((
            PANDA_URDF.to_string(),
            panda_urdf_path().parent().map(Path::to_path_buf),
            format!("{} (shipped)", panda_urdf_path().display()),
        )),
    }
}

pub fn info(urdf: Option<&Path>, locked: &[String], json: bool) -> anyhow::Result<ExitCode> {
    let (text, base_dir, source) = urdf_source(urdf)?;
    let options = ModelOptions {
        locked_joints: parse_locks(locked)?,
    };
    let model = Model::from_urdf_str(&text, base_dir.as_deref(), &options)
        .with_context(|| format!("URDF {source}"))?;
    if json {
        let joints: Vec<_> = model
            .joints
            .iter()
            .enumerate()
            .map(|(k, j)| {
                serde_json::json!({
                    "index": k, "name": j.name, "kind": if j.kind == JointKind::Revolute { "revolute" } else { "prismatic" },
                    "parent_body": model.body_names[j.parent], "child_body": model.body_names[k + 1],
                    "axis": [j.axis.x, j.axis.y, j.axis.z], "lower": j.lower, "upper": j.upper,
                    "velocity_limit": j.velocity_limit, "effort_limit": j.effort_limit,
                    "body_mass_kg": model.inertias[k + 1].mass, "mimic_of": j.mimic.map(|(leader, _, _)| model.joints[leader].name.clone()),
                })
            })
            .collect();
        let frames: Vec<_> = model
            .frames
            .iter()
            .map(|f| serde_json::json!({"name": f.name, "body": model.body_names[f.body]}))
            .collect();
        let out = serde_json::json!({
            "source": source, "name": model.name, "nv": model.nv, "joints": joints, "frames": frames,
            "moving_mass_kg": model.moving_mass(), "fixed_mass_kg": model.fixed_mass(),
            "total_mass_kg": model.moving_mass() + model.fixed_mass(),
            "visual_geometries": model.visuals.len(), "collision_geometries": model.collisions.len(),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!("model '{}' from {source}", model.name);
    println!(
        "{} DoF, {} bodies (universe included), {} frames",
        model.nv,
        model.nv + 1,
        model.frames.len()
    );
    println!();
    println!(
        "{:<3} {:<22} {:<9} {:>22} {:>9} {:>9} {:>10}  body (mass kg)",
        "#", "joint", "kind", "limits", "vel", "effort", "axis"
    );
    for (k, j) in model.joints.iter().enumerate() {
        let (kind, unit) = if j.kind == JointKind::Revolute {
            ("revolute", "rad")
        } else {
            ("prismatic", "m")
        };
        let mimic = j
            .mimic
            .map(|(leader, m, o)| format!(", mimics {} x{m} {o:+}", model.joints[leader].name))
            .unwrap_or_default();
        println!(
            "{:<3} {:<22} {:<9} {:>9.4} .. {:>7.4} {unit:<3} {:>6.3} {:>9.1} [{:>2.0},{:>2.0},{:>2.0}]  {} ({:.4}){mimic}",
            k + 1,
            j.name,
            kind,
            j.lower,
            j.upper,
            j.velocity_limit,
            j.effort_limit,
            j.axis.x,
            j.axis.y,
            j.axis.z,
            model.body_names[k + 1],
            model.inertias[k + 1].mass,
        );
    }
    println!();
    println!(
        "mass: {:.4} kg moving, {:.4} kg fixed (root body '{}'), {:.4} kg total",
        model.moving_mass(),
        model.fixed_mass(),
        model.body_names[0],
        model.moving_mass() + model.fixed_mass()
    );
    println!();
    println!("frames (body, position in the body frame, m):");
    for f in &model.frames {
        let t = f.body_from_frame.translation;
        println!(
            "  {:<22} on {:<14} [{:>7.4}, {:>7.4}, {:>7.4}]",
            f.name, model.body_names[f.body], t.x, t.y, t.z
        );
    }
    let meshes = model
        .visuals
        .iter()
        .chain(&model.collisions)
        .filter(|g| matches!(g.shape, Shape::Mesh { .. }))
        .count();
    let unresolved: Vec<_> = model
        .visuals
        .iter()
        .chain(&model.collisions)
        .filter_map(|g| match &g.shape {
            Shape::Mesh {
                uri, path: None, ..
            } => Some(uri.as_str()),
            _ => None,
        })
        .collect();
    println!();
    println!(
        "geometry: {} visual, {} collision; {meshes} meshes, {} unresolved",
        model.visuals.len(),
        model.collisions.len(),
        unresolved.len()
    );
    for uri in unresolved {
        println!("  unresolved mesh: {uri}");
    }
    Ok(ExitCode::SUCCESS)
}

pub fn check(
    file: &Path,
    urdf: Option<&Path>,
    tolerance: f64,
    json: bool,
) -> anyhow::Result<ExitCode> {
    if !(tolerance.is_finite() && tolerance > 0.0) {
        bail!("--tolerance must be a positive number");
    }
    let reference = ReferenceFile::read(file)
        .with_context(|| format!("{} is not a reference dynamics file", file.display()))?;
    let (text, base_dir, source) = urdf_source(urdf)?;
    let reports = compare_file(&reference, &text, base_dir.as_deref())
        .with_context(|| format!("URDF {source}"))?;
    let failed = reports
        .iter()
        .flat_map(|r| &r.quantities)
        .any(|q| q.max_abs.is_nan() || q.max_abs > tolerance);
    if json {
        let variants: Vec<_> = reports
            .iter()
            .map(|r| {
                let quantities: Vec<_> = r
                    .quantities
                    .iter()
                    .map(|q| serde_json::json!({"quantity": q.quantity, "values": q.values, "max_abs_error": q.max_abs, "max_scaled_error": q.max_scaled, "ok": q.max_abs <= tolerance}))
                    .collect();
                serde_json::json!({"variant": r.name, "nv": r.nv, "cases": r.cases, "quantities": quantities})
            })
            .collect();
        let out = serde_json::json!({"file": file.display().to_string(), "urdf": source, "tolerance": tolerance, "ok": !failed, "variants": variants});
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!("{} against {source}", file.display());
        if let Some(about) = &reference.about {
            println!("about: {about}");
        }
        for r in &reports {
            println!();
            println!("{} ({} DoF, {} cases)", r.name, r.nv, r.cases);
            println!(
                "  {:<42} {:>7} {:>14}  ",
                "quantity", "values", "max abs error"
            );
            for q in &r.quantities {
                let verdict = if q.max_abs <= tolerance { "ok" } else { "FAIL" };
                println!(
                    "  {:<42} {:>7} {:>14.3e}  {verdict}",
                    q.quantity, q.values, q.max_abs
                );
            }
        }
        println!();
        println!(
            "{} (tolerance {tolerance:e})",
            if failed {
                "FAILED: some values differ"
            } else {
                "all values match"
            }
        );
    }
    Ok(if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}
