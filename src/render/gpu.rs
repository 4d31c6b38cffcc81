//! `Gpu`: the wgpu instance, adapter, device and queue, opened headless (any backend compiled in:
//! Vulkan, GL, Metal; Mesa's lavapipe where there is no GPU). Failing to find an adapter is an
//! error with the reason, never a panic; device errors are collected instead of panicking.

use std::sync::{Arc, Mutex};

use super::RenderError;

/// An open GPU device. Clones share the device and its error list (wgpu's handles are
/// reference-counted), so several renderers of one process can draw on one device.
#[derive(Clone, Debug)]
pub struct Gpu {
    pub instance: wgpu::Instance,
    pub adapter: wgpu::Adapter,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    /// Uncaptured device errors since the last `take_error`, oldest first.
    errors: Arc<Mutex<Vec<String>>>,
}

impl Gpu {
    /// Opens the best adapter for headless rendering (`WGPU_BACKEND`, `WGPU_ADAPTER_NAME` and
    /// `WGPU_POWER_PREF` are honoured), falling back to a software adapter.
    pub fn new() -> Result<Gpu, RenderError> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        Self::with_instance(instance, None)
    }

    /// Opens an adapter of `instance`, compatible with `surface` when one is given (the window).
    pub fn with_instance(
        instance: wgpu::Instance,
        surface: Option<&wgpu::Surface<'_>>,
    ) -> Result<Gpu, RenderError> {
        let request = |force_fallback_adapter: bool| {
            pollster::block_on(
                instance.request_adapter(&wgpu::RequestAdapterOptions {
                    power_preference: wgpu::PowerPreference::from_env()
                        .unwrap_or(wgpu::PowerPreference::HighPerformance),
                    force_fallback_adapter,
                    compatible_surface: surface,
                    ..Default::default()
                }),
            )
        };
        let adapter = match request(false) {
            Ok(adapter) => adapter,
            Err(first) => request(true).map_err(|_| {
                let backends: Vec<String> =
                    pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()))
                        .iter()
                        .map(|a| {
                            let info = a.get_info();
                            format!("{} ({:?})", info.name, info.backend)
                        })
                        .collect();
                RenderError::NoAdapter(if backends.is_empty() {
                    format!("{first}; no adapter on any backend")
                } else {
                    format!(
                        "{first}; adapters present but unsuitable: {}",
                        backends.join(", ")
                    )
                })
            })?,
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("ds4d"),
            required_features: wgpu::Features::empty(),
            required_limits: adapter.limits(),
            ..Default::default()
        }))
        .map_err(|e| RenderError::Device(e.to_string()))?;
        let errors = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&errors);
        device.on_uncaptured_error(Arc::new(move |error: wgpu::Error| {
            tracing::error!("wgpu: {error}");
            sink.lock()
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .push(error.to_string());
        }));
        Ok(Gpu {
            instance,
            adapter,
            device,
            queue,
            errors,
        })
    }

    /// "name (backend, device type)", e.g. "llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan, Cpu)".
    pub fn adapter_description(&self) -> String {
        let info = self.adapter.get_info();
        format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type)
    }

    /// Whether the adapter is a software rasteriser (lavapipe, llvmpipe, WARP).
    pub fn is_software(&self) -> bool {
        self.adapter.get_info().device_type == wgpu::DeviceType::Cpu
    }

    /// The oldest device error since the last call, if any (the others are dropped).
    pub fn take_error(&self) -> Option<RenderError> {
        let mut errors = self
            .errors
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        if errors.is_empty() {
            return None;
        }
        let first = errors.remove(0);
        errors.clear();
        Some(RenderError::Gpu(first))
    }
}
