//! `ds4d screenshot` (one task camera to a PNG) and `ds4d bench render`.

use std::path::Path;
use std::process::ExitCode;

use crate::control::PANDA_REST_POSTURE;
use crate::model::Model;
use crate::render::{
    COARSE_VIEWPORT_MAX_HEIGHT, FrameOptions, Gpu, Offscreen, RenderScene, Renderer,
    RendererOptions, SceneGeometry, SceneState, write_png,
};
use crate::tasks::{self, TaskSpec, sample_layout};

/// Finger opening of the screenshot's robot (each finger, metres: fully open).
const OPEN_FINGER_M: f64 = 0.04;

/// A built-in task by name, or a task file by path.
pub fn load_task(task: &str) -> anyhow::Result<TaskSpec> {
    if Path::new(task).is_file() {
        return tasks::load_task(task).map_err(anyhow::Error::from);
    }
    tasks::load_builtin(task).map_err(anyhow::Error::from)
}

/// "WxH" -> (width, height) of `--size`.
pub fn parse_size(size: &str) -> anyhow::Result<(u32, u32)> {
    super::parse_image_size("--size", size, 8192)
}

/// The robot of a screenshot: robosuite's rest posture, fingers open.
pub fn rest_configuration(model: &Model) -> Vec<f64> {
    let mut q = vec![OPEN_FINGER_M; model.nv];
    q[..PANDA_REST_POSTURE.len()].copy_from_slice(&PANDA_REST_POSTURE);
    q
}

pub fn screenshot(
    task: &str,
    camera: &str,
    size: &str,
    seed: u64,
    pointing_cue: bool,
    out: &Path,
) -> anyhow::Result<ExitCode> {
    let (width, height) = parse_size(size)?;
    let spec = load_task(task)?;
    let layout = sample_layout(&spec, seed)?;
    let model = Model::panda_full9();
    let geometry = SceneGeometry::new(&model, &spec, &layout)?;
    let state = SceneState::for_configuration(&geometry, &model, &rest_configuration(&model))?;
    let view = geometry.camera_view(&state, camera)?;
    let gpu = Gpu::new()?;
    let scene = RenderScene::new(&gpu, geometry);
    // small images exactly as a dataset's observations are drawn
    let renderer_options = if height <= COARSE_VIEWPORT_MAX_HEIGHT {
        RendererOptions::observation(1)
    } else {
        RendererOptions {
            max_viewports: 1,
            ..RendererOptions::monitor(&gpu)
        }
    };
    let mut renderer = Renderer::new(&gpu, renderer_options);
    let mut offscreen = Offscreen::new(&gpu, width, height, 1)?;
    let mut rgb = vec![0u8; offscreen.image_bytes()];
    let options = FrameOptions {
        pointing_cue,
        ..Default::default()
    };
    offscreen.render_rgb(
        &gpu,
        &mut renderer,
        &scene,
        &state,
        &[view],
        &options,
        &mut rgb,
    )?;
    write_png(out, width, height, &rgb)?;
    println!(
        "{}: task {} (seed {seed}), camera {camera}, {width}x{height}, on {}",
        out.display(),
        spec.name,
        gpu.adapter_description()
    );
    Ok(ExitCode::SUCCESS)
}

pub fn bench_render(batches: usize, frames: usize, json: bool) -> anyhow::Result<ExitCode> {
    let report = crate::bench::render::run(batches, frames)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(ExitCode::SUCCESS)
}
