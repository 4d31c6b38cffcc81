//! The SimulatorNode's cameras (feature `gui`): a thread `simnode-cameras` that draws the newest
//! [`SimFrame`] at most `camera_rate_hz` times a second with the dataset renderer
//! (`render::ObservationRenderer`: the robot from the frame's joint positions by our forward
//! kinematics, the task bodies from its poses) and hands a [`CameraFrame`] to the publishing
//! thread. It owns its own `Gpu` (or lavapipe); none is not an error for the node: the cameras
//! say why they are off and the state topics go on. The thread runs at nice +10 (and so do the
//! software rasteriser's threads it starts), so drawing never takes the simulation's core.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::watch;

use super::{CameraFrame, CameraPose, FrameScene, Shared, SimFrame, SimNodeConfig};
use crate::model::Model;
use crate::render::{
    Gpu, ObservationRenderer, RenderError, RenderScene, SceneGeometry, SceneState,
};
use crate::spatial::{Matrix3, Se3};
use crate::tasks::BodyId;

/// ds4d's camera frame (x right, y up, looking along -z) to ROS's optical frame (x right,
/// y down, z forward): half a turn about x.
fn camera_from_optical() -> Se3 {
    Se3::from_rotation(Matrix3::from_diagonal(&crate::spatial::Vector3::new(
        1.0, -1.0, -1.0,
    )))
}

/// Draws frames; the scene is rebuilt when a frame carries another episode's scene.
pub struct FrameCameras {
    gpu: Gpu,
    model: Model,
    names: Vec<String>,
    width: u32,
    height: u32,
    built: Option<(Arc<FrameScene>, RenderScene, ObservationRenderer)>,
}

impl std::fmt::Debug for FrameCameras {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameCameras")
            .field("names", &self.names)
            .field("width", &self.width)
            .field("height", &self.height)
            .finish_non_exhaustive()
    }
}

impl FrameCameras {
    /// Opens the GPU; cameras are resolved against the first frame's scene.
    pub fn new(names: &[String], width: u32, height: u32) -> Result<Self, RenderError> {
        Ok(Self {
            gpu: Gpu::new()?,
            model: Model::panda_full9(),
            names: names.to_vec(),
            width,
            height,
            built: None,
        })
    }

    pub fn adapter_description(&self) -> String {
        self.gpu.adapter_description()
    }

    /// Every camera's image of `frame` (None: the frame has no scene).
    pub fn render(&mut self, frame: &SimFrame) -> Result<Option<CameraFrame>, RenderError> {
        let Some(source) = &frame.scene else {
            return Ok(None);
        };
        let current = matches!(&self.built, Some((built, ..)) if Arc::ptr_eq(built, source));
        if !current {
            self.built = None;
            let geometry = SceneGeometry::new(&self.model, &source.spec, &source.layout)?;
            let scene = RenderScene::new(&self.gpu, geometry);
            let names: Vec<&str> = self.names.iter().map(String::as_str).collect();
            let observer =
                ObservationRenderer::new(&self.gpu, &scene, &names, self.width, self.height)?;
            self.built = Some((source.clone(), scene, observer));
        }
        let Some((source, scene, observer)) = self.built.as_mut() else {
            return Ok(None);
        };
        let mut state =
            SceneState::for_configuration(&scene.geometry, &self.model, &frame.joint_positions)?;
        if frame.world_from_task_body.len() != source.spec.bodies.len() {
            return Err(RenderError::State(format!(
                "{} task body poses in the frame, task `{}` has {} bodies",
                frame.world_from_task_body.len(),
                source.spec.name,
                source.spec.bodies.len()
            )));
        }
        for (index, (body, pose)) in source
            .spec
            .bodies
            .iter()
            .zip(&frame.world_from_task_body)
            .enumerate()
        {
            if body.kind.is_movable() {
                state.set_task_body(BodyId(index), *pose)?;
            }
        }
        let mut pixels = vec![0u8; self.names.len() * observer.image_bytes()];
        observer.render(&self.gpu, scene, &state, &mut pixels)?;
        let cameras = self
            .names
            .iter()
            .map(|name| {
                let view = scene.geometry.camera_view(&state, name)?;
                Ok(CameraPose {
                    name: name.clone(),
                    world_from_optical: view.world_from_camera * camera_from_optical(),
                    fovy_deg: view.fovy_deg,
                })
            })
            .collect::<Result<Vec<_>, RenderError>>()?;
        Ok(Some(CameraFrame {
            stamp_secs: frame.stamp_secs,
            width: self.width,
            height: self.height,
            pixels,
            cameras,
        }))
    }
}

/// Starts the camera thread: frames in, images out (the newest wins on both sides).
pub(super) fn spawn(
    config: SimNodeConfig,
    frames: watch::Receiver<Option<Arc<SimFrame>>>,
    stop: watch::Receiver<bool>,
    images: watch::Sender<Option<Arc<CameraFrame>>>,
    shared: Arc<Shared>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()?;
    std::thread::Builder::new()
        .name("simnode-cameras".into())
        .spawn(move || {
            lower_priority();
            runtime.block_on(run(config, frames, stop, images, shared))
        })
}

/// Lowers this thread's scheduling priority (nice +10) before the renderer starts, so that a
/// software rasteriser's worker threads (lavapipe's, made by this thread, inherit it) give way
/// to the simulation's thread on a machine without a GPU.
fn lower_priority() {
    // SAFETY: gettid and setpriority take no pointers; on failure the priority stays as it is
    unsafe {
        let tid = libc::gettid();
        let _ = libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, 10);
    }
}

async fn run(
    config: SimNodeConfig,
    frames: watch::Receiver<Option<Arc<SimFrame>>>,
    mut stop: watch::Receiver<bool>,
    images: watch::Sender<Option<Arc<CameraFrame>>>,
    shared: Arc<Shared>,
) {
    shared.set_cameras("opening the renderer".into());
    let mut cameras =
        match FrameCameras::new(&config.cameras, config.camera_width, config.camera_height) {
            Ok(cameras) => cameras,
            Err(why) => {
                shared.set_cameras(format!("off: {why}"));
                return;
            }
        };
    let drawing = format!(
        "{} at {}x{}, {} Hz ({})",
        config.cameras.join(", "),
        config.camera_width,
        config.camera_height,
        config.camera_rate_hz,
        cameras.adapter_description()
    );
    shared.set_cameras(drawing.clone());
    let period_s = 1.0 / config.camera_rate_hz;
    let mut ticks = tokio::time::interval(Duration::from_secs_f64(period_s));
    ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut last_stamp = None;
    let mut failing = false;
    let mut last_tick: Option<std::time::Instant> = None;
    loop {
        tokio::select! {
            _ = stop.changed() => return,
            _ = ticks.tick() => {}
        }
        // with MissedTickBehavior::Delay a late tick comes once, then the period restarts: the
        // periods that passed in between had no drawing (counted, so a slow machine says so)
        let now = std::time::Instant::now();
        if let Some(previous) = last_tick.replace(now) {
            let periods = ((now - previous).as_secs_f64() / period_s).round() as u64;
            if periods > 1 && shared.connected.load(std::sync::atomic::Ordering::Relaxed) {
                shared.count_missed_camera_ticks(periods - 1);
            }
        }
        // nobody to publish to (the ROS master is away): nothing is drawn
        if !shared.connected.load(std::sync::atomic::Ordering::Relaxed) {
            continue;
        }
        let Some(frame) = frames.borrow().clone() else {
            continue;
        };
        // a paused simulation offers nothing new: nothing is drawn again
        if last_stamp == Some(frame.stamp_secs) {
            continue;
        }
        last_stamp = Some(frame.stamp_secs);
        match cameras.render(&frame) {
            Ok(Some(drawn)) => {
                images.send_replace(Some(Arc::new(drawn)));
                if failing {
                    shared.set_cameras(drawing.clone());
                    failing = false;
                }
            }
            Ok(None) => {}
            Err(why) => {
                shared.set_cameras(format!("drawing failed: {why}"));
                failing = true;
            }
        }
    }
}
