//! ds4d's errors as Python exceptions: bad input is a `ValueError`, a simulation or renderer
//! fault a `RuntimeError` (`SimulationDiverged` and `RendererUnavailable` are subclasses a
//! caller can catch on their own), each with ds4d's own message.

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

use ds4d::env::EnvError;
use ds4d::render::RenderError;
use ds4d::tasks::TaskError;

pyo3::create_exception!(
    ds4d,
    SimulationDiverged,
    PyRuntimeError,
    "The simulation diverged during a step; the env reset the episode to its seed (call reset())."
);
pyo3::create_exception!(
    ds4d,
    RendererUnavailable,
    PyRuntimeError,
    "No GPU adapter or device for camera observations (without a GPU: Mesa's lavapipe)."
);

pub fn add_to_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("SimulationDiverged", py.get_type::<SimulationDiverged>())?;
    m.add("RendererUnavailable", py.get_type::<RendererUnavailable>())?;
    Ok(())
}

pub fn env_error(error: EnvError) -> PyErr {
    match error {
        EnvError::InvalidAction(_) | EnvError::StateLength { .. } => {
            PyValueError::new_err(error.to_string())
        }
        EnvError::Sim(_) | EnvError::Placement(_) | EnvError::Control(_) => {
            PyRuntimeError::new_err(error.to_string())
        }
    }
}

pub fn render_error(error: RenderError) -> PyErr {
    match error {
        RenderError::UnknownCamera { .. } | RenderError::Size { .. } => {
            PyValueError::new_err(error.to_string())
        }
        RenderError::NoAdapter(_) | RenderError::Device(_) => {
            RendererUnavailable::new_err(error.to_string())
        }
        _ => PyRuntimeError::new_err(error.to_string()),
    }
}

pub fn task_error(error: TaskError) -> PyErr {
    PyValueError::new_err(error.to_string())
}
