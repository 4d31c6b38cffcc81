//! Camera observations of an `Env` (feature `gui`): the robot's body poses from our own forward
//! kinematics and the task bodies from the env's scene, drawn by `render::ObservationRenderer`
//! into robomimic's `<camera>_image` keys (uint8, rows top to bottom). The scene geometry is
//! rebuilt when the env's layout changes (a new seed: other object sizes).

use crate::env::Env;
use crate::model::{Data, Model, algo};
use crate::record::{ObsValue, Observation};
use crate::render::{
    Gpu, ObservationRenderer, RenderError, RenderScene, SceneGeometry, SceneState,
};

use super::recorder::ObservationSource;

/// The two cameras of robomimic's image datasets.
pub const DEFAULT_CAMERAS: [&str; 2] = ["agentview", "robot0_eye_in_hand"];

/// Renders named task cameras of an env at one size.
pub struct EnvCameras {
    gpu: Gpu,
    model: Model,
    data: Data,
    observer: ObservationRenderer,
    scene: RenderScene,
    scene_state: SceneState,
    /// (task, seed) the scene was built for.
    built_for: (String, u64),
    width: u32,
    height: u32,
    pixels: Vec<u8>,
    keys: Vec<String>,
}

impl std::fmt::Debug for EnvCameras {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EnvCameras")
            .field("cameras", &self.observer.camera_names())
            .field("width", &self.width)
            .field("height", &self.height)
            .finish_non_exhaustive()
    }
}

fn build_scene(
    gpu: &Gpu,
    model: &Model,
    env: &Env,
) -> Result<(RenderScene, SceneState), RenderError> {
    let geometry = SceneGeometry::new(model, env.spec(), env.layout())?;
    let q = env.world().robot_q().to_vec();
    let state = SceneState::for_configuration(&geometry, model, &q)?;
    Ok((RenderScene::new(gpu, geometry), state))
}

impl EnvCameras {
    /// Opens the GPU (or lavapipe); no adapter, an unknown camera or a bad size is an error.
    pub fn new(env: &Env, cameras: &[&str], width: u32, height: u32) -> Result<Self, RenderError> {
        Self::with_gpu(Gpu::new()?, env, cameras, width, height)
    }

    pub fn with_gpu(
        gpu: Gpu,
        env: &Env,
        cameras: &[&str],
        width: u32,
        height: u32,
    ) -> Result<Self, RenderError> {
        let model = Model::panda_full9();
        let data = Data::new(&model);
        let (scene, scene_state) = build_scene(&gpu, &model, env)?;
        let observer = ObservationRenderer::new(&gpu, &scene, cameras, width, height)?;
        let pixels = vec![0u8; cameras.len() * observer.image_bytes()];
        Ok(Self {
            keys: cameras.iter().map(|c| format!("{c}_image")).collect(),
            gpu,
            model,
            data,
            observer,
            scene,
            scene_state,
            built_for: (env.spec().name.clone(), env.seed()),
            width,
            height,
            pixels,
        })
    }

    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    /// Renders every camera for the env's current state; camera k's image at
    /// `k * width * height * 3` of the returned slice.
    pub fn render(&mut self, env: &Env) -> Result<&[u8], RenderError> {
        let key = (env.spec().name.clone(), env.seed());
        if key != self.built_for {
            let (scene, state) = build_scene(&self.gpu, &self.model, env)?;
            self.scene = scene;
            self.scene_state = state;
            self.built_for = key;
        }
        algo::frames_forward_kinematics(&self.model, &mut self.data, env.world().robot_q());
        self.scene_state
            .set_robot(&self.scene.geometry, &self.data.world_from_body)?;
        self.scene_state
            .set_task_bodies_from(env.spec(), &env.scene())?;
        self.observer
            .render(&self.gpu, &self.scene, &self.scene_state, &mut self.pixels)?;
        Ok(&self.pixels)
    }

    /// `(key, image)` pairs for the env's current state.
    pub fn images(&mut self, env: &Env) -> Result<Vec<(String, ObsValue)>, RenderError> {
        let (width, height) = (self.width as usize, self.height as usize);
        let bytes = width * height * 3;
        let keys = self.keys.clone();
        let pixels = self.render(env)?;
        Ok(keys
            .into_iter()
            .enumerate()
            .map(|(k, key)| {
                (
                    key,
                    ObsValue::Image {
                        height,
                        width,
                        channels: 3,
                        pixels: pixels[k * bytes..(k + 1) * bytes].to_vec(),
                    },
                )
            })
            .collect())
    }
}

impl ObservationSource for EnvCameras {
    fn observe(&mut self, env: &Env, out: &mut Observation) -> Result<(), String> {
        for (key, value) in self.images(env).map_err(|e| e.to_string())? {
            out.insert(key, value);
        }
        Ok(())
    }

    fn keys(&self) -> Vec<String> {
        self.keys.clone()
    }
}

/// What `add_images` did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ImageReport {
    pub keys: Vec<String>,
    pub demos: usize,
    pub steps: usize,
    pub wall_s: f64,
    pub render_us_per_step: f64,
    pub restore_us_per_step: f64,
    pub write_s: f64,
    pub adapter: String,
}

#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    #[error(transparent)]
    Render(#[from] RenderError),
    #[error(transparent)]
    Dataset(#[from] crate::record::DatasetError),
    #[error("environment: {0}")]
    Env(#[from] crate::env::EnvError),
    #[error("{0}")]
    Task(String),
}

fn image_column(height: usize, width: usize) -> crate::record::Column {
    crate::record::Column::Image {
        height,
        width,
        channels: 3,
        pixels: Vec::new(),
    }
}

/// Adds camera observations to every demo of a dataset from its states (robomimic's
/// `dataset_states_to_obs.py`, natively): `obs/<camera>_image` from each stored state,
/// `next_obs/<camera>_image` from the next one (for the last step: the last state stepped with
/// the last action, as robomimic does). `env_args` gets the cameras. Each demo is written (and
/// fsynced) before the next is rendered. `task_for` resolves a demo's task name.
pub fn add_images(
    path: &std::path::Path,
    cameras: &[&str],
    width: u32,
    height: u32,
    config: &crate::env::EnvConfig,
    task_for: impl Fn(&str) -> anyhow::Result<crate::tasks::TaskSpec>,
    mut progress: impl FnMut(usize, &str),
) -> Result<ImageReport, ImageError> {
    use crate::record::{Column, dataset};
    use std::collections::BTreeMap;
    use std::time::Instant;
    let started = Instant::now();
    let names = dataset::demo_names(path)?;
    let mut env_args = dataset::read_env_args(path)?;
    if let Some(kwargs) = env_args
        .get_mut("env_kwargs")
        .and_then(|k| k.as_object_mut())
    {
        kwargs.insert("has_offscreen_renderer".into(), true.into());
        kwargs.insert("use_camera_obs".into(), true.into());
        kwargs.insert("camera_names".into(), serde_json::json!(cameras));
        kwargs.insert("camera_heights".into(), height.into());
        kwargs.insert("camera_widths".into(), width.into());
    }
    let keys: Vec<String> = cameras.iter().map(|c| format!("{c}_image")).collect();
    let mut gpu = Some(Gpu::new()?);
    let mut cams: Option<EnvCameras> = None;
    let (mut render_s, mut restore_s, mut write_s, mut steps) = (0.0, 0.0, 0.0, 0usize);
    let mut adapter = String::new();
    for (done, name) in names.iter().enumerate() {
        let demo = dataset::read_demo(path, name)?;
        let spec = task_for(&demo.task).map_err(|e| ImageError::Task(format!("{e:#}")))?;
        let mut env = crate::env::Env::new(spec, config.clone(), demo.seed)?;
        if cams.is_none() {
            let g = gpu
                .take()
                .ok_or_else(|| ImageError::Task("no GPU".into()))?;
            adapter = g.adapter_description();
            cams = Some(EnvCameras::with_gpu(g, &env, cameras, width, height)?);
        }
        let Some(cams) = cams.as_mut() else {
            continue;
        };
        let (h, w) = (height as usize, width as usize);
        let bytes = h * w * 3;
        let n = demo.states.len();
        if n == 0 {
            continue;
        }
        let mut frames: Vec<Vec<u8>> = vec![Vec::with_capacity((n + 1) * bytes); keys.len()];
        for state in &demo.states {
            let t = Instant::now();
            env.set_state(state)?;
            let t_render = Instant::now();
            restore_s += (t_render - t).as_secs_f64();
            let pixels = cams.render(&env)?;
            for (k, frame) in frames.iter_mut().enumerate() {
                frame.extend_from_slice(&pixels[k * bytes..(k + 1) * bytes]);
            }
            render_s += t_render.elapsed().as_secs_f64();
        }
        // the last next_obs: the last state stepped with the last action
        if let Some(last) = demo.actions.last() {
            env.step(&crate::env::Action::Delta(*last))?;
            let t_render = Instant::now();
            let pixels = cams.render(&env)?;
            for (k, frame) in frames.iter_mut().enumerate() {
                frame.extend_from_slice(&pixels[k * bytes..(k + 1) * bytes]);
            }
            render_s += t_render.elapsed().as_secs_f64();
        }
        steps += n;
        let mut obs = BTreeMap::new();
        let mut next_obs = BTreeMap::new();
        for (key, frame) in keys.iter().zip(frames) {
            let mut column = image_column(h, w);
            let mut next = image_column(h, w);
            if let (
                Column::Image { pixels, .. },
                Column::Image {
                    pixels: next_pixels,
                    ..
                },
            ) = (&mut column, &mut next)
            {
                *pixels = frame[..n * bytes].to_vec();
                *next_pixels = frame[bytes..].to_vec();
            }
            obs.insert(key.clone(), column);
            next_obs.insert(key.clone(), next);
        }
        let t = Instant::now();
        dataset::write_observation_columns(
            path,
            name,
            &obs,
            &next_obs,
            Some(&env_args),
            dataset::WriterOptions::default().image_compression_level,
        )?;
        write_s += t.elapsed().as_secs_f64();
        progress(done + 1, name);
    }
    let per_step = |s: f64| 1e6 * s / steps.max(1) as f64;
    Ok(ImageReport {
        keys,
        demos: names.len(),
        steps,
        wall_s: started.elapsed().as_secs_f64(),
        render_us_per_step: per_step(render_s),
        restore_us_per_step: per_step(restore_s),
        write_s,
        adapter,
    })
}
