//! `ds4d._ds4d`: the Python extension module over the ds4d library (pyo3 + rust-numpy). It holds
//! no logic of its own: `Env` is `ds4d::env::Env` with `ds4d::demo::cameras::EnvCameras` for
//! image observations, arrays cross as numpy arrays, every long call releases the GIL, and
//! ds4d's errors become Python exceptions (never a panic across the boundary).

mod env;
mod errors;
mod obs;

use pyo3::prelude::*;

/// The shipped tasks' names, in the order of `ds4d::tasks::builtin_tasks`.
#[pyfunction]
fn builtin_tasks() -> Vec<&'static str> {
    ds4d::tasks::builtin_tasks()
        .iter()
        .map(|t| t.name)
        .collect()
}

/// robosuite's class name of a task (`lift` -> `Lift`), as datasets' `env_name` carries it.
#[pyfunction]
fn robosuite_env_name(task: &str) -> String {
    ds4d::env::robosuite_env_name(task)
}

/// The `env_version` this build writes into datasets (`ds4d-<crate version>`).
#[pyfunction]
fn env_version() -> String {
    ds4d::env::env_version()
}

#[pymodule]
fn _ds4d(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<env::PyEnv>()?;
    m.add_function(wrap_pyfunction!(builtin_tasks, m)?)?;
    m.add_function(wrap_pyfunction!(robosuite_env_name, m)?)?;
    m.add_function(wrap_pyfunction!(env_version, m)?)?;
    errors::add_to_module(m)?;
    Ok(())
}
