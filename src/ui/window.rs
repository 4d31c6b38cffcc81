//! The window loop (winit 0.30): one window whose surface gets the scene (the renderer) and the
//! overlay (egui) each frame. View commands (camera, pointing cue) stay in the window; every
//! other command goes to the `OperatorApp`, which owns the simulation.

use std::sync::Arc;
use std::time::Instant;

use winit::application::ApplicationHandler;
use winit::event::WindowEvent;
use winit::event_loop::{ActiveEventLoop, EventLoop};
use winit::window::{Window, WindowId};

use super::{OperatorView, UiCommand, UiError, draw_overlay};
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
        let format = capabilities
            .formats
            .iter()
            .copied()
            .find(wgpu::TextureFormat::is_srgb)
            .or_else(|| capabilities.formats.first().copied())
            .ok_or_else(|| UiError::Window("the surface offers no format".into()))?;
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
            view_formats: vec![],
            color_space: Default::default(),
        };
        surface.configure(&gpu.device, &config);
        let renderer = Renderer::new(&gpu, RendererOptions::monitor(&gpu));
        let scene = RenderScene::new(&gpu, self.app.scene().clone());
        let egui_ctx = egui::Context::default();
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
        let Some(running) = self.running.as_mut() else {
            return Ok(true);
        };
        let now = Instant::now();
        let dt_s = self
            .last_frame
            .map_or(0.0, |last| now.duration_since(last).as_secs_f64());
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
        let camera = running.scene.geometry.camera_view(state, &self.camera)?;
        let options = FrameOptions {
            pointing_cue: self.pointing_cue,
            ..Default::default()
        };
        running.renderer.render(
            &running.gpu,
            &running.scene,
            state,
            &camera,
            &target,
            &options,
        )?;

        // the overlay on top
        self.commands.clear();
        let input = running.egui_state.take_egui_input(&running.window);
        let ctx = running.egui_state.egui_ctx().clone();
        let commands = &mut self.commands;
        let output = ctx.run_pass(input, |ctx| draw_overlay(ctx, &view, commands));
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
        for command in self.commands.drain(..) {
            match command {
                UiCommand::SelectCamera(name) => self.camera = name,
                UiCommand::SetPointingCue(on) => self.pointing_cue = on,
                UiCommand::Quit => keep_open = false,
                other => self.app.apply(other),
            }
        }
        if self.options.max_frames.is_some_and(|n| self.frames >= n) {
            keep_open = false;
        }
        Ok(keep_open)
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
        match event {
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
