//! Environments for Python: `EnvCore` (one env, behind `bco.envs.BcoEnv`, a `gymnasium.Env`),
//! the registry's specs, and what `VecEnvCore` (`crate::vec_env`) shares with it.

use std::sync::Mutex;

use bco_envs::{Action, Env, EnvError, Info, InfoKind, PhysicalState, Space, TimeLimit};
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArrayLike1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyList};

use crate::{guard, to_py};

/// Every registered env, for `bco`'s registration with Gymnasium: a list of dicts with `id`,
/// `max_episode_steps`, `reward_threshold`, `observation_space`, `action_space`, `mujoco`.
#[pyfunction]
pub fn env_specs(py: Python<'_>) -> PyResult<Bound<'_, PyList>> {
    let list = PyList::empty(py);
    for spec in bco_envs::registry() {
        let d = PyDict::new(py);
        d.set_item("id", spec.id)?;
        d.set_item("max_episode_steps", spec.max_episode_steps)?;
        d.set_item("reward_threshold", spec.reward_threshold)?;
        d.set_item("mujoco", bco_envs::mujoco::is_mujoco(spec.id))?;
        list.append(d)?;
    }
    Ok(list)
}

/// The ids of bco's own envs.
#[pyfunction]
pub fn builtin_env_ids() -> Vec<&'static str> {
    bco_envs::registry().iter().map(|s| s.id).collect()
}

/// Register (or replace) a Gymnasium env of the user's for bco's learners, as `id` (`py:...`;
/// `None`: `py:` and its spec id): `make()` makes one (made once here, to read its spaces and
/// spec). Returns the id and the kwargs the run's config records, as JSON.
#[pyfunction]
#[pyo3(signature = (id, make))]
pub fn register_env(
    py: Python<'_>,
    id: Option<&str>,
    make: Bound<'_, PyAny>,
) -> PyResult<(String, String)> {
    guard(|| {
        if let Some(id) = id.filter(|id| !id.starts_with(bco_envs::PYTHON_PREFIX)) {
            return Err(PyValueError::new_err(format!(
                "{id}: the id of an env of your own starts with `{}`",
                bco_envs::PYTHON_PREFIX
            )));
        }
        let registration = bco_gym::registration(py, id, &make).map_err(to_py)?;
        let spec = bco_envs::register(registration).map_err(to_py)?;
        Ok((spec.id.to_string(), spec.kwargs()))
    })
}

/// Where the MuJoCo model XMLs are (the Python package passes Gymnasium's own assets
/// folder); `$BCO_MUJOCO_MODELS` still comes first. Returns whether this choice took effect.
#[pyfunction]
pub fn set_models_dir(dir: std::path::PathBuf, remedy: String) -> bool {
    bco_envs::mujoco::set_models_dir(dir, remedy)
}

/// A space as a dict the Python side turns into a `gymnasium.spaces` object.
pub(crate) fn space_dict<'py>(py: Python<'py>, space: &Space) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    match space {
        Space::Discrete { n } => {
            d.set_item("type", "Discrete")?;
            d.set_item("n", *n)?;
        }
        Space::Box { low, high, shape } => {
            d.set_item("type", "Box")?;
            d.set_item("low", PyArray1::from_slice(py, low))?;
            d.set_item("high", PyArray1::from_slice(py, high))?;
            d.set_item("shape", shape.clone())?;
        }
    }
    Ok(d)
}

/// An env of `id` inside a time limit of `max_episode_steps`, or without one (`None`: under
/// `gym.make`, which adds Gymnasium's own `TimeLimit`); or a clear error.
pub(crate) fn new_env(
    id: &str,
    max_episode_steps: Option<usize>,
) -> Result<Box<dyn Env>, EnvError> {
    let spec = bco_envs::spec(id)?;
    let bare = spec
        .make_unlimited()
        .ok_or_else(|| EnvError::Unsupported {
            env: id.to_string(),
            what: "be made as a bco/ env",
            why: "only bco's own environments are; make yours with gymnasium.make".into(),
        })??;
    // Without a limit, keep the wrapper's reset-before-step check.
    let limit = max_episode_steps.unwrap_or(usize::MAX);
    Ok(Box::new(TimeLimit::new(bare, limit)))
}

/// A Python action as an [`Action`] of `space`: an int (or NumPy integer) for `Discrete`, an
/// array-like of floats (converted to float32, the space's dtype) for `Box`.
fn action_of(space: &Space, action: &Bound<'_, PyAny>) -> PyResult<Action> {
    match space {
        Space::Discrete { n } => {
            let a: i64 = action.extract().map_err(|_| {
                PyValueError::new_err(format!(
                    "a Discrete({n}) action is an integer in 0..{n}, not {}",
                    action.repr().map_or("this".into(), |r| r.to_string())
                ))
            })?;
            if a < 0 || a as u64 >= *n as u64 {
                return Err(PyValueError::new_err(format!(
                    "action {a} is out of range for Discrete({n}): it must be in 0..{n}"
                )));
            }
            Ok(Action::Discrete(a as usize))
        }
        Space::Box { low, .. } => {
            let values: PyArrayLike1<'_, f32, AllowTypeChange> =
                action.extract().map_err(|_| {
                    PyValueError::new_err(format!(
                        "a Box action is an array of {} floats, not {}",
                        low.len(),
                        action.repr().map_or("this".into(), |r| r.to_string())
                    ))
                })?;
            let values = values.as_slice().map_or_else(
                |_| values.as_array().iter().copied().collect(),
                |s| s.to_vec(),
            );
            if values.len() != low.len() {
                return Err(PyValueError::new_err(format!(
                    "a Box action has {} values here, not {}",
                    low.len(),
                    values.len()
                )));
            }
            Ok(Action::Continuous(values))
        }
    }
}

/// An env's info as the dict Gymnasium's env gives: each value of the Python type Gymnasium
/// gives it (`np.float64`, `np.float32` or `float`).
fn info_dict<'py>(py: Python<'py>, info: &Info) -> PyResult<Bound<'py, PyDict>> {
    static FLOAT64: PyOnceLock<Py<PyAny>> = PyOnceLock::new();
    static FLOAT32: PyOnceLock<Py<PyAny>> = PyOnceLock::new();
    let d = PyDict::new(py);
    for item in info {
        match item.kind {
            InfoKind::Float => d.set_item(item.key, item.value)?,
            kind => {
                let (cell, name) = if kind == InfoKind::Float32 {
                    (&FLOAT32, "float32")
                } else {
                    (&FLOAT64, "float64")
                };
                let ty = cell.get_or_try_init(py, || {
                    Ok::<_, PyErr>(py.import("numpy")?.getattr(name)?.unbind())
                })?;
                d.set_item(item.key, ty.bind(py).call1((item.value,))?)?
            }
        }
    }
    Ok(d)
}

/// What `EnvCore.step` returns to Python.
type StepTuple<'py> = (Bound<'py, PyAny>, f64, bool, bool, Bound<'py, PyDict>);

/// One environment. Steps hold the GIL: a step costs less than releasing it.
#[pyclass(module = "bco._bco")]
pub struct EnvCore {
    env: Mutex<Box<dyn Env>>,
    observation_space: Space,
    action_space: Space,
    /// Observations in float64 (Gymnasium's MuJoCo dtype), not float32.
    float64: bool,
}

impl EnvCore {
    fn env(&self) -> std::sync::MutexGuard<'_, Box<dyn Env>> {
        // A panic while stepping is caught by `guard`; the env is still whole (a step either
        // happened or did not), so a poisoned lock is taken over.
        self.env.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The observation `env` just gave as `obs`, as an array of this env's dtype.
    fn obs_array<'py>(
        &self,
        py: Python<'py>,
        env: &dyn Env,
        obs: Vec<f32>,
    ) -> PyResult<Bound<'py, PyAny>> {
        if !self.float64 {
            return Ok(obs.into_pyarray(py).into_any());
        }
        let exact = env.obs_f64().ok_or_else(|| {
            PyValueError::new_err(format!("{}: no float64 observations", env.id()))
        })?;
        Ok(exact.into_pyarray(py).into_any())
    }
}

#[pymethods]
impl EnvCore {
    /// `max_episode_steps`: a time limit applied here (`None` under `gym.make`, which adds
    /// Gymnasium's `TimeLimit`); `dtype`: of the observations, `"float32"` or `"float64"`
    /// (MuJoCo envs only: Gymnasium's own values).
    #[new]
    #[pyo3(signature = (env_id, max_episode_steps = None, dtype = "float32"))]
    fn new(env_id: &str, max_episode_steps: Option<usize>, dtype: &str) -> PyResult<Self> {
        guard(|| {
            let env = new_env(env_id, max_episode_steps).map_err(to_py)?;
            let float64 = match dtype {
                "float32" => false,
                "float64" if env.obs_f64().is_some() => true,
                "float64" => {
                    return Err(PyValueError::new_err(format!(
                        "{env_id}: observations are float32 here, as in Gymnasium (float64 \
                         is for the MuJoCo envs, whose Gymnasium observations are float64)"
                    )));
                }
                other => {
                    return Err(PyValueError::new_err(format!(
                        "observation dtype {other:?}: give float32 or float64"
                    )));
                }
            };
            Ok(Self {
                observation_space: env.observation_space().clone(),
                action_space: env.action_space().clone(),
                env: Mutex::new(env),
                float64,
            })
        })
    }

    /// The observations' dtype: `"float32"` or `"float64"`.
    #[getter]
    fn dtype(&self) -> &'static str {
        if self.float64 { "float64" } else { "float32" }
    }

    #[getter]
    fn observation_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        space_dict(py, &self.observation_space)
    }

    #[getter]
    fn action_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        space_dict(py, &self.action_space)
    }

    #[pyo3(signature = (seed = None))]
    fn reset<'py>(&self, py: Python<'py>, seed: Option<u64>) -> PyResult<Bound<'py, PyAny>> {
        guard(|| {
            let mut env = self.env();
            let obs = env.reset(seed).map_err(to_py)?;
            self.obs_array(py, &**env, obs)
        })
    }

    /// `(observation, reward, terminated, truncated, info)`, as `gymnasium.Env.step`.
    fn step<'py>(&self, py: Python<'py>, action: &Bound<'py, PyAny>) -> PyResult<StepTuple<'py>> {
        guard(|| {
            let action = action_of(&self.action_space, action)?;
            let mut env = self.env();
            let step = env.step(&action).map_err(to_py)?;
            let info = info_dict(py, &env.info())?;
            Ok((
                self.obs_array(py, &**env, step.obs)?,
                step.reward,
                step.terminated,
                step.truncated,
                info,
            ))
        })
    }

    /// Gymnasium's `info` of the last `reset` or `step` (after `set_state`: a reset's keys).
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        guard(|| info_dict(py, &self.env().info()))
    }

    /// The exact physical state: `{"state": array}` (classic control, float64, Gymnasium's
    /// `unwrapped.state`) or `{"qpos": array, "qvel": array}` (MuJoCo).
    fn get_state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        guard(|| {
            let d = PyDict::new(py);
            match self.env().state().map_err(to_py)? {
                PhysicalState::Classic { state } => d.set_item("state", state.into_pyarray(py))?,
                PhysicalState::Mujoco { qpos, qvel } => {
                    d.set_item("qpos", qpos.into_pyarray(py))?;
                    d.set_item("qvel", qvel.into_pyarray(py))?;
                }
                // bco's own envs, the only ones here, have a physical state.
                PhysicalState::Replay { .. } => {}
            }
            Ok(d)
        })
    }

    /// Put the env in a classic-control state (`qvel` `None`) or a MuJoCo `(qpos, qvel)`;
    /// returns the observation there.
    #[pyo3(signature = (state, qvel = None))]
    fn set_state<'py>(
        &self,
        py: Python<'py>,
        state: Vec<f64>,
        qvel: Option<Vec<f64>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        guard(|| {
            let state = match qvel {
                None => PhysicalState::Classic { state },
                Some(qvel) => PhysicalState::Mujoco { qpos: state, qvel },
            };
            let mut env = self.env();
            let obs = env.set_state(&state).map_err(to_py)?;
            self.obs_array(py, &**env, obs)
        })
    }
}
