//! `ds4d bench render`: frames per second of the monitor view (1280x720, shadows and the
//! pointing cue, waiting for the GPU each frame) and of dataset observations (agentview and
//! robot0_eye_in_hand at 84x84, drawn together and read back as RGB8), on the Lift scene with
//! the arm moving every frame, against robosuite's 5.5-7.7 env steps/s with two 84x84 cameras
//! on MuJoCo's renderer through Mesa on this machine class.

use std::time::Instant;

use super::timing::process_cpu_secs;
use crate::control::PANDA_REST_POSTURE;
use crate::model::algo::frames_forward_kinematics;
use crate::model::{Data, Model};
use crate::render::{
    FrameOptions, Gpu, OFFSCREEN_FORMAT, ObservationRenderer, RenderError, RenderScene, Renderer,
    RendererOptions, SceneGeometry, SceneState,
};
use crate::tasks::{self, sample_layout};

/// robosuite, two 84x84 cameras, MuJoCo's renderer through Mesa: env steps per second (low, high).
pub const ROBOSUITE_TWO_CAMERA_STEPS_PER_S: (f64, f64) = (5.5, 7.7);
/// Targets: observations at 50x robosuite's rate; the monitor view at 30 fps on lavapipe.
pub const OBSERVATION_TARGET_RATIO: f64 = 50.0;
pub const MONITOR_TARGET_FPS_SOFTWARE: f64 = 30.0;
pub const MONITOR_TARGET_FPS_GPU: f64 = 60.0;

#[derive(Clone, Debug, serde::Serialize)]
pub struct Rate {
    /// Median over the timed batches.
    pub per_second_median: f64,
    pub per_second_p10: f64,
    pub per_second_p90: f64,
    pub frames: usize,
    /// CPU time of the whole process (our thread and lavapipe's) per frame, milliseconds: on a
    /// software rasteriser the frame's cost whatever else the machine is running.
    pub cpu_ms_per_frame: f64,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct RenderReport {
    pub adapter: String,
    pub software_adapter: bool,
    pub task: String,
    /// Triangles drawn per view at the fine (monitor) and the coarse (84x84, shadow) detail.
    pub scene_triangles: usize,
    pub coarse_triangles: usize,
    pub monitor_width: u32,
    pub monitor_height: u32,
    pub monitor_fps: Rate,
    pub monitor_target_fps: f64,
    pub observation_width: u32,
    pub observation_height: u32,
    pub observation_cameras: Vec<String>,
    /// Two-camera observations (both images, read back) per second.
    pub observations_per_s: Rate,
    /// observations_per_s / robosuite's high (7.7) and low (5.5) figures.
    pub ratio_to_robosuite_high: f64,
    pub ratio_to_robosuite_low: f64,
    pub observation_target_ratio: f64,
    pub monitor_target_met: bool,
    pub observation_target_met: bool,
}

impl RenderReport {
    pub fn to_text(&self) -> String {
        let mut out = String::new();
        out.push_str(&format!(
            "adapter: {}\nscene: {} ({} triangles per monitor view, {} per observation view)\n",
            self.adapter, self.task, self.scene_triangles, self.coarse_triangles
        ));
        out.push_str(&format!(
            "monitor view {}x{} (shadows, pointing cue): {:.1} fps median (p10 {:.1}, p90 {:.1}; {:.1} ms CPU per frame); target {:.0} fps: {}\n",
            self.monitor_width,
            self.monitor_height,
            self.monitor_fps.per_second_median,
            self.monitor_fps.per_second_p10,
            self.monitor_fps.per_second_p90,
            self.monitor_fps.cpu_ms_per_frame,
            self.monitor_target_fps,
            if self.monitor_target_met { "met" } else { "NOT met" }
        ));
        out.push_str(&format!(
            "observations {} at {}x{} RGB8, read back: {:.0} per s median (p10 {:.0}, p90 {:.0}; {:.2} ms CPU each)\n",
            self.observation_cameras.join(" + "),
            self.observation_width,
            self.observation_height,
            self.observations_per_s.per_second_median,
            self.observations_per_s.per_second_p10,
            self.observations_per_s.per_second_p90,
            self.observations_per_s.cpu_ms_per_frame,
        ));
        out.push_str(&format!(
            "  x{:.0} robosuite's 7.7 steps/s (x{:.0} its 5.5); target x{:.0}: {}\n",
            self.ratio_to_robosuite_high,
            self.ratio_to_robosuite_low,
            self.observation_target_ratio,
            if self.observation_target_met {
                "met"
            } else {
                "NOT met"
            }
        ));
        out
    }
}

/// The arm's configuration at frame k: the rest posture with every joint swinging.
fn moving_configuration(k: usize, q: &mut [f64]) {
    let t = k as f64 * 0.05;
    for (j, value) in q.iter_mut().take(PANDA_REST_POSTURE.len()).enumerate() {
        *value = PANDA_REST_POSTURE[j] + 0.3 * (t + j as f64).sin();
    }
    q[7] = 0.02 + 0.02 * t.cos();
    q[8] = q[7];
}

/// Runs `frame(k)` in `batches` batches of `frames` frames (after one warm-up batch).
fn rate(
    batches: usize,
    frames: usize,
    mut frame: impl FnMut(usize) -> Result<(), RenderError>,
) -> Result<Rate, RenderError> {
    let (batches, frames) = (batches.max(1), frames.max(1));
    for k in 0..frames {
        frame(k)?;
    }
    let mut per_second = Vec::with_capacity(batches);
    let cpu_start_s = process_cpu_secs();
    for b in 0..batches {
        let start = Instant::now();
        for k in 0..frames {
            frame((b + 1) * frames + k)?;
        }
        per_second.push(frames as f64 / start.elapsed().as_secs_f64());
    }
    let cpu_ms_per_frame = 1e3 * (process_cpu_secs() - cpu_start_s) / (batches * frames) as f64;
    per_second.sort_by(f64::total_cmp);
    let at = |p: f64| per_second[((per_second.len() - 1) as f64 * p).round() as usize];
    Ok(Rate {
        per_second_median: at(0.5),
        per_second_p10: at(0.1),
        per_second_p90: at(0.9),
        frames: batches * frames,
        cpu_ms_per_frame,
    })
}

/// Measures both rates; `batches` timed batches of `frames` frames each.
pub fn run(batches: usize, frames: usize) -> Result<RenderReport, RenderError> {
    let gpu = Gpu::new()?;
    let model = Model::panda_full9();
    let spec = tasks::load_builtin("lift").map_err(|e| RenderError::Scene(e.to_string()))?;
    let layout = sample_layout(&spec, 0).map_err(|e| RenderError::Scene(e.to_string()))?;
    let geometry = SceneGeometry::new(&model, &spec, &layout)?;
    let (scene_triangles, coarse_triangles) = geometry.triangle_counts();
    let scene = RenderScene::new(&gpu, geometry);
    let mut data = Data::new(&model);
    let mut q = vec![0.0; model.nv];
    moving_configuration(0, &mut q);
    frames_forward_kinematics(&model, &mut data, &q);
    let mut state = SceneState::new(&scene.geometry, &data.world_from_body)?;

    // the monitor view: agentview at 1280x720 with the pointing cue, waiting for the GPU
    let (width, height) = (1280, 720);
    let mut monitor = Renderer::new(&gpu, RendererOptions::monitor(&gpu));
    let target = gpu.device.create_texture(&wgpu::TextureDescriptor {
        label: Some("bench monitor"),
        size: wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: OFFSCREEN_FORMAT,
        usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
        view_formats: &[],
    });
    let target_view = target.create_view(&Default::default());
    let monitor_options = FrameOptions {
        pointing_cue: true,
        ..Default::default()
    };
    let monitor_fps = rate(batches, frames, |k| {
        moving_configuration(k, &mut q);
        frames_forward_kinematics(&model, &mut data, &q);
        state.set_robot(&scene.geometry, &data.world_from_body)?;
        let camera = scene.geometry.camera_view(&state, "agentview")?;
        let index = monitor.render(
            &gpu,
            &scene,
            &state,
            &camera,
            &target_view,
            &monitor_options,
        )?;
        gpu.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(index),
                timeout: None,
            })
            .map_err(|e| RenderError::Gpu(e.to_string()))?;
        Ok(())
    })?;

    // observations: two 84x84 cameras per step, one submission, read back as RGB8
    let names = ["agentview", "robot0_eye_in_hand"];
    let (obs_width, obs_height) = (84, 84);
    let mut observer = ObservationRenderer::new(&gpu, &scene, &names, obs_width, obs_height)?;
    let mut images = vec![0u8; names.len() * observer.image_bytes()];
    let observations_per_s = rate(batches, frames * 8, |k| {
        moving_configuration(k, &mut q);
        frames_forward_kinematics(&model, &mut data, &q);
        state.set_robot(&scene.geometry, &data.world_from_body)?;
        observer.render(&gpu, &scene, &state, &mut images)
    })?;

    let software = gpu.is_software();
    let monitor_target_fps = if software {
        MONITOR_TARGET_FPS_SOFTWARE
    } else {
        MONITOR_TARGET_FPS_GPU
    };
    let ratio_high = observations_per_s.per_second_median / ROBOSUITE_TWO_CAMERA_STEPS_PER_S.1;
    let ratio_low = observations_per_s.per_second_median / ROBOSUITE_TWO_CAMERA_STEPS_PER_S.0;
    Ok(RenderReport {
        adapter: gpu.adapter_description(),
        software_adapter: software,
        task: spec.name.clone(),
        scene_triangles,
        coarse_triangles,
        monitor_width: width,
        monitor_height: height,
        monitor_target_met: monitor_fps.per_second_median >= monitor_target_fps,
        monitor_fps,
        monitor_target_fps,
        observation_width: obs_width,
        observation_height: obs_height,
        observation_cameras: names.iter().map(|n| n.to_string()).collect(),
        observation_target_met: ratio_high >= OBSERVATION_TARGET_RATIO,
        observations_per_s,
        ratio_to_robosuite_high: ratio_high,
        ratio_to_robosuite_low: ratio_low,
        observation_target_ratio: OBSERVATION_TARGET_RATIO,
    })
}
