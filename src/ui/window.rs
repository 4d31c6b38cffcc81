//! The window loop (winit 0.30): one window whose surface gets the scene (the renderer) and the
//! overlay (egui) each frame. View commands (camera, pointing cue, the file dialog) stay in the
//! window; every other command goes to the `OperatorApp`, which owns the simulation. Keys that
//! no text field takes go to the app too (the keyboard input device).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc;
use std::time::Instant;

use winit::application::ApplicationHandler;
use winit::event::{ElementState, WindowEvent};
use winit::event_loop::{ActiveEventLoop, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::window::{Window, WindowId};

use super::{KeyPress, OperatorView, UiCommand, UiError, draw_overlay};
use crate::render::{
    FrameOptions, Gpu, RenderScene, Renderer, RendererOptions, SceneGeometry, SceneState,
};

/// The session behind the window: it advances the simulation and applies commands.
pub trait OperatorApp {
    /// The scene to draw (called once at start, and again after `take_new_scene` says so).
    fn scene(&self) -> &SceneGeometry;
    /// A new scene since the last frame (a reset with a new layout), if any.
    fn take_new_scene(&mut self) -> bool;
    /// Advances by `dt_s` seconds of wall time; the poses to draw and the overlay's view (the
    /// window fills in the camera list, the shown camera and the cue switch).
    fn frame(&mut self, dt_s: f64) -> (&SceneState, OperatorView);
    /// A command the window does not handle itself.
    fn apply(&mut self, command: UiCommand);
    /// A key press (or auto-repeat) that no text field took.
    fn key(&mut self, key: &KeyPress);
}

/// A winit key as `KeyPress::name` spells it: arrows "up"/"down"/"left"/"right", "space",
/// "enter", "escape", "backspace", characters lower-cased ("e", ".", ";"); None for the rest.
pub fn key_name(key: &Key) -> Option<String> {
    Some(match key {
        Key::Named(NamedKey::ArrowUp) => "up".into(),
        Key::Named(NamedKey::ArrowDown) => "down".into(),
        Key::Named(NamedKey::ArrowLeft) => "left".into(),
        Key::Named(NamedKey::ArrowRight) => "right".into(),
        Key::Named(NamedKey::Space) => "space".into(),
        Key::Named(NamedKey::Enter) => "enter".into(),
        Key::Named(NamedKey::Escape) => "escape".into(),
        Key::Named(NamedKey::Backspace) => "backspace".into(),
        Key::Character(c) => c.to_lowercase(),
        _ => return None,
    })
}

/// How the window starts.
#[derive(Clone, Debug, PartialEq)]
pub struct WindowOptions {
    pub title: String,
    /// Inner size, physical pixels.
    pub width: u32,
    pub height: u32,
    pub camera: String,
    pub pointing_cue: bool,
    /// Close after this many frames (tests, smoke runs).
    pub max_frames: Option<u64>,
}

/// What a closed window did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct WindowReport {
    pub adapter: String,
    pub frames: u64,
    pub seconds: f64,
    pub width: u32,
    pub height: u32,
    /// Median time between frames (ms) and its inverse.
    pub median_frame_ms: f64,
    pub median_fps: f64,
    /// Keys handed to the app (not taken by a text field).
    pub keys_forwarded: u64,
}

struct Running {
    window: Arc<Window>,
    surface: wgpu::Surface<'static>,
    config: wgpu::SurfaceConfiguration,
    gpu: Gpu,
    renderer: Renderer,
    scene: RenderScene,
    egui_state: egui_winit::State,
    egui_renderer: egui_wgpu::Renderer,
}

struct Handler<'a> {
    options: WindowOptions,
    app: &'a mut dyn OperatorApp,
    running: Option<Running>,
    error: Option<UiError>,
    camera: String,
    pointing_cue: bool,
    frames: u64,
    started: Option<Instant>,
    last_frame: Option<Instant>,
    commands: Vec<UiCommand>,
    report: Option<WindowReport>,
    frame_intervals_s: Vec<f64>,
    keys_forwarded: u64,
    /// The file dialog's answer, while one is open.
    dialog: Option<mpsc::Receiver<Option<PathBuf>>>,
    /// The window's own line for the operator (the file dialog's outcome).
    note: String,
}

/// Opens the window and runs until the operator quits, the window closes or `max_frames`.
pub fn run_window(
    options: WindowOptions,
    app: &mut dyn OperatorApp,
) -> Result<WindowReport, UiError> {
    let event_loop = EventLoop::new().map_err(|e| UiError::Window(e.to_string()))?;
    let mut handler = Handler {
        camera: options.camera.clone(),
        pointing_cue: options.pointing_cue,
        options,
        app,
        running: None,
        error: None,
        frames: 0,
        started: None,
        last_frame: None,
        commands: Vec::new(),
        report: None,
        frame_intervals_s: Vec::new(),
        keys_forwarded: 0,
        dialog: None,
        note: String::new(),
    };
    event_loop
        .run_app(&mut handler)
        .map_err(|e| UiError::Window(e.to_string()))?;
    if let Some(error) = handler.error {
        return Err(error);
    }
    handler
        .report
        .ok_or_else(|| UiError::Window("the event loop ended before a window opened".into()))
}

impl Handler<'_> {
    fn open(&mut self, event_loop: &ActiveEventLoop) -> Result<Running, UiError> {
        let attributes = Window::default_attributes()
            .with_title(self.options.title.clone())
            .with_inner_size(winit::dpi::PhysicalSize::new(
                self.options.width,
                self.options.height,
            ));
        let window = Arc::new(
            event_loop
                .create_window(attributes)
                .map_err(|e| UiError::Window(e.to_string()))?,
        );
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_with_display_handle_from_env(
                Box::new(event_loop.owned_display_handle()),
            ));
        let surface = instance
            .create_surface(Arc::clone(&window))
            .map_err(|e| UiError::Window(format!("no surface for the window: {e}")))?;
        let gpu = Gpu::with_instance(instance, Some(&surface))?;
        let size = window.inner_size();
        let capabilities = surface.get_capabilities(&gpu.adapter);
        // A UNORM surface with an sRGB view for the scene (shaded in linear light, encoded on
        // store) and the UNORM view for egui, which blends in gamma space as it is designed to:
        // on a software rasterizer, egui on an sRGB target decodes and encodes every blended
        // pixel (pow per channel), which cost as much as the whole scene.
        let format = capabilities
            .formats
            .iter()
            .copied()
            .find(|f| !f.is_srgb() && f.add_srgb_suffix().is_srgb())
            .or_else(|| capabilities.formats.iter().copied().find(|f| f.is_srgb()))
            .or_else(|| capabilities.formats.first().copied())
            .ok_or_else(|| UiError::Window("the surface offers no format".into()))?;
        let scene_format = format.add_srgb_suffix();
        let config = wgpu::SurfaceConfiguration {
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            format,
            width: size.width.max(1),
            height: size.height.max(1),
            present_mode: wgpu::PresentMode::AutoVsync,
            desired_maximum_frame_latency: 2,
            alpha_mode: capabilities
                .alpha_modes
                .first()
                .copied()
                .unwrap_or(wgpu::CompositeAlphaMode::Auto),
            view_formats: if scene_format == format {
                vec![]
            } else {
                vec![scene_format]
            },
            color_space: Default::default(),
        };
        surface.configure(&gpu.device, &config);
        let renderer = Renderer::new(&gpu, RendererOptions::monitor(&gpu));
        let scene = RenderScene::new(&gpu, self.app.scene().clone());
        let egui_ctx = egui::Context::default();
        // the panels float over the scene: no drop shadows (on a software rasterizer their
        // blurred margins were most of the overlay's pixels)
        egui_ctx.all_styles_mut(|style| {
            style.visuals.window_shadow = egui::Shadow::NONE;
            style.visuals.popup_shadow = egui::Shadow::NONE;
        });
        let egui_state = egui_winit::State::new(
            egui_ctx,
            egui::ViewportId::ROOT,
            &window,
            Some(window.scale_factor() as f32),
            None,
            Some(gpu.device.limits().max_texture_dimension_2d as usize),
        );
        let egui_renderer = egui_wgpu::Renderer::new(&gpu.device, format, Default::default());
        Ok(Running {
            window,
            surface,
            config,
            gpu,
            renderer,
            scene,
            egui_state,
            egui_renderer,
        })
    }

    /// Draws one frame; returns false when the window should close.
    fn redraw(&mut self) -> Result<bool, UiError> {
        self.poll_dialog();
        let Some(running) = self.running.as_mut() else {
            return Ok(true);
        };
        let now = Instant::now();
        let dt_s = self
            .last_frame
            .map_or(0.0, |last| now.duration_since(last).as_secs_f64());
        if self.last_frame.is_some() {
            self.frame_intervals_s.push(dt_s);
        }
        self.last_frame = Some(now);
        self.started.get_or_insert(now);
        if self.app.take_new_scene() {
            running.scene = RenderScene::new(&running.gpu, self.app.scene().clone());
        }
        let frame = match running.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(frame)
            | wgpu::CurrentSurfaceTexture::Suboptimal(frame) => frame,
            wgpu::CurrentSurfaceTexture::Timeout | wgpu::CurrentSurfaceTexture::Occluded => {
                return Ok(true);
            }
            wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                running
                    .surface
                    .configure(&running.gpu.device, &running.config);
                return Ok(true);
            }
            other => {
                return Err(UiError::Window(format!(
                    "cannot draw to the window: {other:?}"
                )));
            }
        };
        let target = frame.texture.create_view(&Default::default());
        let scene_format = running.config.format.add_srgb_suffix();
        let scene_target = frame.texture.create_view(&wgpu::TextureViewDescriptor {
            format: Some(scene_format),
            ..Default::default()
        });

        // the scene
        let (state, mut view) = self.app.frame(dt_s);
        view.cameras = running
            .scene
            .geometry
            .camera_names()
            .map(str::to_string)
            .collect();
        view.camera = self.camera.clone();
        view.pointing_cue = self.pointing_cue;
        if !self.note.is_empty() {
            if !view.status.is_empty() {
                view.status.push('\n');
            }
            view.status.push_str(&self.note);
        }
        let camera = running.scene.geometry.camera_view(state, &self.camera)?;
        let options = FrameOptions {
            pointing_cue: self.pointing_cue,
            target_view_format: Some(scene_format),
            ..Default::default()
        };
        running.renderer.render(
            &running.gpu,
            &running.scene,
            state,
            &camera,
            &scene_target,
            &options,
        )?;

        // the overlay on top
        self.commands.clear();
        let input = running.egui_state.take_egui_input(&running.window);
        let ctx = running.egui_state.egui_ctx().clone();
        let commands = &mut self.commands;
        let output = ctx.run_pass(input, |ctx| draw_overlay(ctx, &view, commands));
        // a clicked button keeps keyboard focus, and Space or Enter would click it again: only
        // a text field being typed into keeps the keys from the robot
        if !ctx.egui_wants_keyboard_input()
            && let Some(id) = ctx.memory(|m| m.focused())
        {
            ctx.memory_mut(|m| m.surrender_focus(id));
        }
        running
            .egui_state
            .handle_platform_output(&running.window, output.platform_output);
        let jobs = ctx.tessellate(output.shapes, output.pixels_per_point);
        let screen = egui_wgpu::ScreenDescriptor {
            size_in_pixels: [running.config.width, running.config.height],
            pixels_per_point: output.pixels_per_point,
        };
        let device = &running.gpu.device;
        let queue = &running.gpu.queue;
        for (id, deltas) in &output.textures_delta.set {
            for delta in deltas {
                running
                    .egui_renderer
                    .update_texture(device, queue, *id, delta);
            }
        }
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("overlay"),
        });
        let extra =
            running
                .egui_renderer
                .update_buffers(device, queue, &mut encoder, &jobs, &screen);
        {
            let mut pass = encoder
                .begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("overlay"),
                    color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                        view: &target,
                        depth_slice: None,
                        resolve_target: None,
                        ops: wgpu::Operations {
                            load: wgpu::LoadOp::Load,
                            store: wgpu::StoreOp::Store,
                        },
                    })],
                    ..Default::default()
                })
                .forget_lifetime();
            running.egui_renderer.render(&mut pass, &jobs, &screen);
        }
        queue.submit(extra.into_iter().chain([encoder.finish()]));
        for id in &output.textures_delta.free {
            running.egui_renderer.free_texture(id);
        }
        if let Some(error) = running.gpu.take_error() {
            return Err(error.into());
        }
        running.window.pre_present_notify();
        queue.present(frame);
        self.frames += 1;

        // commands: what is shown stays here, the rest goes to the app
        let mut keep_open = true;
        let mut commands = std::mem::take(&mut self.commands);
        for command in commands.drain(..) {
            match command {
                UiCommand::SelectCamera(name) => self.camera = name,
                UiCommand::SetPointingCue(on) => self.pointing_cue = on,
                UiCommand::ChooseDataset => self.open_dialog(),
                UiCommand::Quit => keep_open = false,
                other => self.app.apply(other),
            }
        }
        self.commands = commands;
        if self.options.max_frames.is_some_and(|n| self.frames >= n) {
            keep_open = false;
        }
        Ok(keep_open)
    }

    /// Opens the dataset file dialog on a thread of its own (the XDG desktop portal over
    /// D-Bus, or zenity); the window keeps drawing while it is open.
    fn open_dialog(&mut self) {
        if self.dialog.is_some() {
            return;
        }
        let (answer, receiver) = mpsc::channel();
        let spawned = std::thread::Builder::new()
            .name("ui-file-dialog".into())
            .spawn(move || {
                let path = rfd::FileDialog::new()
                    .set_title("ds4d: where demonstrations go")
                    .add_filter("HDF5 dataset", &["hdf5", "h5"])
                    .set_file_name("demos.hdf5")
                    .save_file();
                let _ = answer.send(path);
            });
        match spawned {
            Ok(_) => {
                self.dialog = Some(receiver);
                self.note = "choosing the dataset file...".into();
            }
            Err(error) => self.note = format!("cannot open a file dialog: {error}"),
        }
    }

    fn poll_dialog(&mut self) {
        let Some(receiver) = &self.dialog else {
            return;
        };
        match receiver.try_recv() {
            Ok(Some(path)) => {
                self.dialog = None;
                self.note.clear();
                self.app.apply(UiCommand::SetDataset(path));
            }
            Ok(None) | Err(mpsc::TryRecvError::Disconnected) => {
                self.dialog = None;
                self.note = "no file chosen (without a desktop file dialog, type the path into \
                             the dataset field and press Enter)"
                    .into();
            }
            Err(mpsc::TryRecvError::Empty) => {}
        }
    }

    fn close(&mut self, event_loop: &ActiveEventLoop) {
        if let Some(running) = &self.running {
            let size = running.window.inner_size();
            self.report = Some(WindowReport {
                adapter: running.gpu.adapter_description(),
                frames: self.frames,
                seconds: self.started.map_or(0.0, |s| s.elapsed().as_secs_f64()),
                width: size.width,
                height: size.height,
                median_frame_ms: 1e3 * median(&mut self.frame_intervals_s),
                median_fps: 1.0 / median(&mut self.frame_intervals_s).max(1e-9),
                keys_forwarded: self.keys_forwarded,
            });
        }
        event_loop.exit();
    }
}

impl ApplicationHandler for Handler<'_> {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        if self.running.is_some() {
            return;
        }
        match self.open(event_loop) {
            Ok(running) => {
                running.window.request_redraw();
                self.running = Some(running);
            }
            Err(error) => {
                self.error = Some(error);
                event_loop.exit();
            }
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        let Some(running) = self.running.as_mut() else {
            return;
        };
        let _ = running.egui_state.on_window_event(&running.window, &event);
        let text_field_has_keys = running.egui_state.egui_ctx().egui_wants_keyboard_input();
        match event {
            WindowEvent::KeyboardInput { event, .. }
                if event.state == ElementState::Pressed && !text_field_has_keys =>
            {
                if let Some(name) = key_name(&event.logical_key) {
                    self.keys_forwarded += 1;
                    self.app.key(&KeyPress {
                        name,
                        repeat: event.repeat,
                    });
                }
            }
            WindowEvent::CloseRequested => self.close(event_loop),
            WindowEvent::Resized(size) if size.width > 0 && size.height > 0 => {
                running.config.width = size.width;
                running.config.height = size.height;
                running
                    .surface
                    .configure(&running.gpu.device, &running.config);
            }
            WindowEvent::RedrawRequested => match self.redraw() {
                Ok(true) => {
                    if let Some(running) = &self.running {
                        running.window.request_redraw();
                    }
                }
                Ok(false) => self.close(event_loop),
                Err(error) => {
                    self.error = Some(error);
                    self.close(event_loop);
                }
            },
            _ => {}
        }
    }
}

/// The median of `values` (0 for none); sorts them.
fn median(values: &mut [f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(f64::total_cmp);
    let mid = values.len() / 2;
    if values.len() % 2 == 1 {
        values[mid]
    } else {
        0.5 * (values[mid - 1] + values[mid])
    }
}
