//! `ds4d.Env`: one task's environment (`ds4d::env::Env`) with its dataset cameras
//! (`EnvCameras`) and any further render cameras, driven from Python. `reset`, `step`,
//! `set_state`, `observation` and `render` run with the GIL released, so threads (and Ray
//! workers in one process) step several environments at once.

use numpy::{AllowTypeChange, PyArray1, PyArrayLikeDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use ds4d::demo::cameras::EnvCameras;
use ds4d::env::{Action, Env, EnvConfig, GripperAction, StepInfo};
use ds4d::record::Observation;
use ds4d::render::RenderError;
use ds4d::tasks::{RewardShaping, load_builtin_or_file};

use crate::errors::{SimulationDiverged, env_error, render_error, task_error};
use crate::obs;

/// robosuite's action size for one arm: dx dy dz, axis-angle, gripper.
const ACTION_DIM: usize = 7;

/// How many render cameras (name, size) an env keeps open at once.
const MAX_VIEWERS: usize = 4;

/// A failure inside a GIL-free call, turned into a Python exception once the GIL is back.
enum Failure {
    Env(ds4d::env::EnvError),
    Render(RenderError),
    Diverged { step: usize, seed: u64 },
}

impl From<ds4d::env::EnvError> for Failure {
    fn from(error: ds4d::env::EnvError) -> Self {
        Failure::Env(error)
    }
}

impl From<RenderError> for Failure {
    fn from(error: RenderError) -> Self {
        Failure::Render(error)
    }
}

impl Failure {
    fn into_py(self, task: &str) -> PyErr {
        match self {
            Failure::Env(e) => env_error(e),
            Failure::Render(e) => render_error(e),
            Failure::Diverged { step, seed } => SimulationDiverged::new_err(format!(
                "{task}: the simulation diverged at step {step}; the episode was reset to seed \
                 {seed} (call reset() to start a new one)"
            )),
        }
    }
}

/// Everything an `Env` owns; all of it is `Send`, so calls run without the GIL.
struct Core {
    env: Env,
    config: EnvConfig,
    camera_names: Vec<String>,
    /// (height, width) of the dataset cameras.
    camera_size: (u32, u32),
    cameras: Option<EnvCameras>,
    /// Cameras for `render`, by (name, height, width); most recently used last.
    viewers: Vec<(String, u32, u32, EnvCameras)>,
    /// The seed `reset()` without a seed uses next.
    next_seed: u64,
}

impl Core {
    fn observation(&mut self) -> Result<Observation, Failure> {
        let mut map = self.env.observations().to_map();
        if let Some(cameras) = self.cameras.as_mut() {
            for (key, value) in cameras.images(&self.env)? {
                map.insert(key, value);
            }
        }
        Ok(map)
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Observation, Failure> {
        let seed = seed.unwrap_or(self.next_seed);
        self.env.reset(seed)?;
        self.next_seed = seed.wrapping_add(1);
        self.observation()
    }

    fn step(&mut self, action: [f64; ACTION_DIM]) -> Result<(StepInfo, Observation), Failure> {
        let step = self.env.steps();
        let info = self.env.step(&Action::Delta(action))?;
        if info.diverged {
            return Err(Failure::Diverged {
                step,
                seed: self.env.seed(),
            });
        }
        Ok((info, self.observation()?))
    }

    fn set_state(&mut self, state: &[f64], seed: Option<u64>) -> Result<Observation, Failure> {
        if let Some(seed) = seed
            && seed != self.env.seed()
        {
            self.env.reset(seed)?;
            self.next_seed = seed.wrapping_add(1);
        }
        self.env.set_state(state)?;
        self.observation()
    }

    fn render(&mut self, camera: &str, height: u32, width: u32) -> Result<Vec<u8>, Failure> {
        let found = self
            .viewers
            .iter()
            .position(|(c, h, w, _)| c == camera && *h == height && *w == width);
        let index = match found {
            Some(index) => index,
            None => {
                let viewer = match self.cameras.as_ref() {
                    Some(cameras) => EnvCameras::with_gpu(
                        cameras.gpu().clone(),
                        &self.env,
                        &[camera],
                        width,
                        height,
                    )?,
                    None => match self.viewers.first() {
                        Some((_, _, _, other)) => EnvCameras::with_gpu(
                            other.gpu().clone(),
                            &self.env,
                            &[camera],
                            width,
                            height,
                        )?,
                        None => EnvCameras::new(&self.env, &[camera], width, height)?,
                    },
                };
                if self.viewers.len() == MAX_VIEWERS {
                    self.viewers.remove(0);
                }
                self.viewers
                    .push((camera.to_string(), height, width, viewer));
                self.viewers.len() - 1
            }
        };
        let entry = self.viewers.remove(index);
        let (name, h, w, mut viewer) = entry;
        let pixels = viewer.render(&self.env).map(<[u8]>::to_vec);
        self.viewers.push((name, h, w, viewer));
        Ok(pixels?)
    }
}

/// A ds4d task environment: robosuite's actions (normalised delta, 7 values in [-1, 1]),
/// robomimic's observations, the task's reward and success, and the exact simulator state.
#[pyclass(name = "Env", module = "ds4d")]
pub struct PyEnv {
    core: Core,
}

fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// A 1-D float array of `len` finite values from any array-like, or a `ValueError` naming
/// what is wrong.
fn finite_vector(
    array: &PyArrayLikeDyn<'_, f64, AllowTypeChange>,
    what: &str,
    len: Option<usize>,
) -> PyResult<Vec<f64>> {
    let shape = array.shape().to_vec();
    let ok = shape.len() == 1 && len.is_none_or(|n| shape[0] == n);
    if !ok {
        let wanted = len.map_or("(n,)".to_string(), |n| format!("({n},)"));
        return Err(PyValueError::new_err(format!(
            "{what} must have shape {wanted}, got {}",
            shape_text(&shape)
        )));
    }
    let values: Vec<f64> = array.as_array().iter().copied().collect();
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{what}[{i}] is {} (every value must be finite)",
            values[i]
        )));
    }
    Ok(values)
}

fn info_dict<'py>(
    py: Python<'py>,
    info: &StepInfo,
    steps: usize,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    dict.set_item("success", info.success)?;
    dict.set_item("success_held", info.success_held)?;
    dict.set_item("horizon_reached", info.horizon_reached)?;
    dict.set_item("steps", steps)?;
    dict.set_item("seed", seed)?;
    Ok(dict)
}

#[pymethods]
impl PyEnv {
    /// `task`: a built-in task name (`ds4d.builtin_tasks()`) or a task file's path. `cameras`:
    /// dataset cameras (e.g. `("agentview", "robot0_eye_in_hand")`) rendered into every
    /// observation as `<camera>_image` at `camera_size` (height, width). `reward_shaping`: the
    /// task's staged reward instead of the sparse success reward. `horizon`: steps per
    /// episode (default: the task's). `gripper_action`: what the action's gripper value
    /// commands: `"target"` (ds4d's finger-opening target, proportional to the value) or
    /// `"robosuite"` (robosuite 1.5's Panda gripper: the value's sign moves the command 0.01
    /// of its range per 2 ms substep, zero holds).
    #[new]
    #[pyo3(signature = (task, seed=0, cameras=Vec::new(), camera_size=(84, 84), reward_shaping=false, horizon=None, gripper_action="target"))]
    fn new(
        py: Python<'_>,
        task: &str,
        seed: u64,
        cameras: Vec<String>,
        camera_size: (u32, u32),
        reward_shaping: bool,
        horizon: Option<u32>,
        gripper_action: &str,
    ) -> PyResult<Self> {
        let gripper_action = GripperAction::from_name(gripper_action).ok_or_else(|| {
            PyValueError::new_err(format!(
                "gripper_action must be \"target\" or \"robosuite\", got {gripper_action:?}"
            ))
        })?;
        let mut spec = load_builtin_or_file(task).map_err(task_error)?;
        if let Some(horizon) = horizon {
            if horizon == 0 {
                return Err(PyValueError::new_err("horizon must be at least 1 step"));
            }
            spec.horizon_steps = horizon;
        }
        let (height, width) = camera_size;
        if height == 0 || width == 0 {
            return Err(PyValueError::new_err(format!(
                "camera_size must be positive (height, width), got ({height}, {width})"
            )));
        }
        let config = EnvConfig {
            reward_shaping: if reward_shaping {
                RewardShaping::Shaped
            } else {
                RewardShaping::Sparse
            },
            gripper_action,
            ..EnvConfig::default()
        };
        let name = spec.name.clone();
        let run_config = config;
        let camera_list = cameras.clone();
        let core = py
            .detach(move || -> Result<Core, Failure> {
                let env = Env::new(spec, run_config.clone(), seed)?;
                let cameras = if camera_list.is_empty() {
                    None
                } else {
                    let names: Vec<&str> = camera_list.iter().map(String::as_str).collect();
                    Some(EnvCameras::new(&env, &names, width, height)?)
                };
                Ok(Core {
                    env,
                    config: run_config,
                    camera_names: camera_list,
                    camera_size,
                    cameras,
                    viewers: Vec::new(),
                    next_seed: seed,
                })
            })
            .map_err(|f| f.into_py(&name))?;
        Ok(PyEnv { core })
    }

    /// Starts an episode: objects placed for `seed`, the robot at its noisy start posture.
    /// Without a seed, the next one in sequence (the constructor's seed, then +1 each reset).
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(&mut self, py: Python<'py>, seed: Option<u64>) -> PyResult<Bound<'py, PyDict>> {
        let core = &mut self.core;
        let map = py.detach(|| core.reset(seed));
        let map = map.map_err(|f| f.into_py(&self.core.env.spec().name))?;
        obs::to_dict(py, map)
    }

    /// One control step (20 Hz) of a normalised delta action (7 values; clipped to [-1, 1]).
    /// Returns `(obs, reward, done, info)`; `done` is the horizon reached. A diverged
    /// simulation raises `SimulationDiverged` after resetting the episode.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let values = finite_vector(&action, "action", Some(ACTION_DIM))?;
        let mut a = [0.0; ACTION_DIM];
        a.copy_from_slice(&values);
        let core = &mut self.core;
        let result = py.detach(|| core.step(a));
        let (info, map) = result.map_err(|f| f.into_py(&self.core.env.spec().name))?;
        let steps = self.core.env.steps();
        let seed = self.core.env.seed();
        let done = info.horizon_reached;
        let reward = info.reward;
        let obs = obs::to_dict(py, map)?;
        let info = info_dict(py, &info, steps, seed)?;
        PyTuple::new(
            py,
            [
                obs.into_any(),
                reward.into_pyobject(py)?.into_any(),
                done.into_pyobject(py)?.to_owned().into_any(),
                info.into_any(),
            ],
        )
    }

    /// The exact simulator state: a row of a dataset's `states`.
    fn get_state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.core.env.state())
    }

    /// Restores a state from `get_state()` (or a dataset's `states` row) exactly and returns
    /// the observation there. The state holds poses, not the episode's object sizes: pass the
    /// demo's `seed` (its `seed` attribute) to rebuild that episode first when it differs.
    #[pyo3(signature = (states, seed=None))]
    fn set_state<'py>(
        &mut self,
        py: Python<'py>,
        states: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
        seed: Option<u64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let values = finite_vector(&states, "states", None)?;
        let core = &mut self.core;
        let map = py.detach(|| core.set_state(&values, seed));
        let map = map.map_err(|f| f.into_py(&self.core.env.spec().name))?;
        obs::to_dict(py, map)
    }

    /// The observation now: the same keys, shapes and dtypes as a recorded file's obs group.
    fn observation<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let core = &mut self.core;
        let map = py.detach(|| core.observation());
        let map = map.map_err(|f| f.into_py(&self.core.env.spec().name))?;
        obs::to_dict(py, map)
    }

    /// The task's success check now (robosuite's `_check_success`).
    fn is_success(&self) -> bool {
        self.core.env.is_success()
    }

    /// The task's reward for the current state (sparse or shaped, as constructed).
    fn reward(&self) -> f64 {
        let spec = self.core.env.spec();
        spec.reward(
            &self.core.env.scene(),
            self.core.config.reward_shaping,
            self.core.config.reward_scale,
        )
    }

    /// An RGB image (height x width x 3 uint8, rows top to bottom) from a task camera; by
    /// default the first dataset camera, else `agentview`.
    #[pyo3(signature = (camera=None, height=512, width=512))]
    fn render<'py>(
        &mut self,
        py: Python<'py>,
        camera: Option<String>,
        height: u32,
        width: u32,
    ) -> PyResult<Bound<'py, PyAny>> {
        let camera = camera
            .or_else(|| self.core.camera_names.first().cloned())
            .unwrap_or_else(|| "agentview".to_string());
        let core = &mut self.core;
        let pixels = py.detach(|| core.render(&camera, height, width));
        let pixels = pixels.map_err(|f| f.into_py(&self.core.env.spec().name))?;
        obs::image(py, pixels, height as usize, width as usize)
    }

    /// robomimic's `env_args` for this env (the JSON a dataset recorded with these settings
    /// carries), as a dict.
    fn env_args<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let args = ds4d::env::env_args(
            self.core.env.spec(),
            &self.core.config,
            &self.core.camera_names,
            self.core.camera_size,
        );
        py.import("json")?
            .call_method1("loads", (args.to_string(),))
    }

    #[getter]
    fn action_dim(&self) -> usize {
        ACTION_DIM
    }

    /// Steps per episode.
    #[getter]
    fn horizon(&self) -> u32 {
        self.core.env.spec().horizon_steps
    }

    /// The task's name (`lift`, ...).
    #[getter]
    fn task(&self) -> String {
        self.core.env.spec().name.clone()
    }

    /// The task's instruction in English (its task file's `description`).
    #[getter]
    fn description(&self) -> String {
        self.core.env.spec().description.clone()
    }

    /// The current episode's seed.
    #[getter]
    fn seed(&self) -> u64 {
        self.core.env.seed()
    }

    /// The seed the next `reset()` without a seed uses (the constructor's seed, then one past
    /// the last episode's). Settable, to put an evaluation back at its place in the sequence
    /// (a resumed training run); the current episode is not changed.
    #[getter]
    fn next_seed(&self) -> u64 {
        self.core.next_seed
    }

    #[setter]
    fn set_next_seed(&mut self, seed: u64) {
        self.core.next_seed = seed;
    }

    /// What the action's gripper value means: `"target"` or `"robosuite"`.
    #[getter]
    fn gripper_action(&self) -> &'static str {
        self.core.env.gripper_action().name()
    }

    /// Control steps taken in this episode.
    #[getter]
    fn steps(&self) -> usize {
        self.core.env.steps()
    }

    /// The dataset cameras rendered into observations.
    #[getter]
    fn cameras(&self) -> Vec<String> {
        self.core.camera_names.clone()
    }

    /// (height, width) of the dataset cameras.
    #[getter]
    fn camera_size(&self) -> (u32, u32) {
        self.core.camera_size
    }

    /// Divergences since this env was made (each one reset its episode).
    #[getter]
    fn divergences(&self) -> usize {
        self.core.env.divergences
    }

    /// The observation's keys in order (low-dim, then images).
    fn observation_keys(&self) -> Vec<String> {
        let mut keys: Vec<String> = ds4d::env::LOW_DIM_KEYS
            .iter()
            .map(|k| k.to_string())
            .collect();
        keys.extend(self.core.camera_names.iter().map(|c| format!("{c}_image")));
        keys
    }

    fn __repr__(&self) -> String {
        format!(
            "ds4d.Env(task={:?}, seed={}, cameras={:?}, camera_size={:?})",
            self.core.env.spec().name,
            self.core.env.seed(),
            self.core.camera_names,
            self.core.camera_size
        )
    }
}
