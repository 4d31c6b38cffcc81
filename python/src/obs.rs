//! Observations as Python values: a dict of numpy arrays with the keys, shapes and dtypes of a
//! recorded file's obs group (low-dim float64 vectors, `<camera>_image` HxWx3 uint8, rows top to
//! bottom, C-contiguous).

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use ds4d::record::{ObsValue, Observation};

pub fn to_dict<'py>(py: Python<'py>, obs: Observation) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    for (key, value) in obs {
        match value {
            ObsValue::LowDim(values) => dict.set_item(key, PyArray1::from_vec(py, values))?,
            ObsValue::Image {
                height,
                width,
                channels,
                pixels,
            } => {
                let image = PyArray1::from_vec(py, pixels).reshape([height, width, channels])?;
                dict.set_item(key, image)?
            }
        }
    }
    Ok(dict)
}

/// One camera's image as an HxWx3 uint8 array.
pub fn image<'py>(
    py: Python<'py>,
    pixels: Vec<u8>,
    height: usize,
    width: usize,
) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, pixels)
        .reshape([height, width, 3])?
        .into_any())
}
