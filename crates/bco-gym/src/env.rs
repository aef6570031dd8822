//! [`GymEnv`]: a `gymnasium.Env` behind bco's [`Env`], its observations read, its actions
//! handed over, its state replayed.

use bco_envs::{Action, Env, EnvError, PhysicalState, Space, Step};
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyTuple};

use crate::arrays::{NumpyTypes, reusable};
use crate::error::{foreign, repr, unusable};
use crate::interpreter::attach;
use crate::spaces::space_of;

/// A `gymnasium.Env` seen as a bco [`Env`].
pub struct GymEnv {
    /// The id bco knows it by (`py:...`).
    id: String,
    env: Py<PyAny>,
    /// `env.step` and `env.reset`, looked up once.
    step: Py<PyAny>,
    reset: Py<PyAny>,
    observation_space: Space,
    action_space: Space,
    /// The action space's shape, for the arrays handed to `step`.
    action_shape: Vec<usize>,
    pub(crate) max_episode_steps: Option<usize>,
    /// The seed of the last reset (`None`: never reset, or reset without a seed) and the
    /// actions since: the state [`Env::state`] reports.
    reset_seed: Option<u64>,
    actions: Taken,
    /// The arguments of the last `step` call, `(action,)`, which the next step refills where
    /// nothing else refers to them ([`GymEnv::step_args`]).
    step_args: Option<Py<PyTuple>>,
    /// `numpy.ndarray` and NumPy's float32 dtype, looked up once.
    numpy: NumpyTypes,
}

/// The actions since the last reset, flat: one allocation an episode, not one a step.
#[derive(Default)]
struct Taken {
    discrete: Vec<usize>,
    continuous: Vec<f32>,
    /// Values per continuous action.
    dim: usize,
}

impl Taken {
    fn clear(&mut self) {
        self.discrete.clear();
        self.continuous.clear();
    }

    fn push(&mut self, action: &Action) {
        match action {
            Action::Discrete(a) => self.discrete.push(*a),
            Action::Continuous(v) => {
                self.dim = v.len();
                self.continuous.extend_from_slice(v);
            }
        }
    }

    fn to_actions(&self) -> Vec<Action> {
        if self.continuous.is_empty() {
            self.discrete.iter().map(|&a| Action::Discrete(a)).collect()
        } else {
            let dim = self.dim.max(1);
            self.continuous
                .chunks(dim)
                .map(|v| Action::Continuous(v.to_vec()))
                .collect()
        }
    }
}

impl GymEnv {
    /// Wrap `env` (a `gymnasium.Env`), known to bco as `id`.
    pub fn new(id: &str, env: &Bound<'_, PyAny>) -> Result<Self, EnvError> {
        let err = |e| foreign(id, e);
        let observation_space = space_of(
            id,
            "observation",
            &env.getattr("observation_space").map_err(err)?,
        )?;
        let action_bound = env.getattr("action_space").map_err(err)?;
        let action_space = space_of(id, "action", &action_bound)?;
        let action_shape = match &action_space {
            Space::Box { shape, .. } => shape.clone(),
            Space::Discrete { .. } => Vec::new(),
        };
        Ok(Self {
            id: id.to_string(),
            step: env.getattr("step").map_err(err)?.unbind(),
            reset: env.getattr("reset").map_err(err)?.unbind(),
            max_episode_steps: max_episode_steps(env).map_err(err)?,
            env: env.clone().unbind(),
            observation_space,
            action_space,
            action_shape,
            reset_seed: None,
            actions: Taken::default(),
            step_args: None,
            numpy: NumpyTypes::new(env.py()),
        })
    }

    /// The wrapped `gymnasium.Env`.
    pub fn py_env(&self) -> &Py<PyAny> {
        &self.env
    }

    /// An observation as float32 values: float32 and float64 arrays are read directly,
    /// anything else through `numpy.asarray(obs)` if it holds real numbers, cast to float32.
    fn observation(&self, obs: &Bound<'_, PyAny>) -> Result<Vec<f32>, EnvError> {
        // Read without numpy's borrow tracking (a global registry, a few hundred ns a step):
        // the array is copied at once, with the GIL held, and nothing in Rust writes to it.
        let values: Vec<f32> = if let Some(values) = self.float32_values(obs) {
            values
        } else if let Ok(a) = obs.cast::<PyArrayDyn<f32>>() {
            // Memory order is C order only for a C-contiguous array (numpy's `as_slice` also
            // takes a Fortran-ordered one); the others are read in C order, element by element.
            // SAFETY: see above; no Rust reference to the data outlives this statement.
            match unsafe { a.as_slice() } {
                Ok(s) if a.is_c_contiguous() => s.to_vec(),
                _ => a.readonly().as_array().iter().copied().collect(),
            }
        } else if let Ok(a) = obs.cast::<PyArrayDyn<f64>>() {
            // float64 cast to float32, as Gymnasium's MuJoCo envs' observations are in bco.
            // SAFETY: as for float32.
            match unsafe { a.as_slice() } {
                Ok(s) if a.is_c_contiguous() => s.iter().map(|&x| x as f32).collect(),
                _ => a.readonly().as_array().iter().map(|&x| x as f32).collect(),
            }
        } else {
            let py = obs.py();
            let np = py.import("numpy").map_err(|e| foreign(&self.id, e))?;
            let not_numbers = || {
                unusable(
                    &self.id,
                    format!("its observation {} is not an array of numbers", repr(obs)),
                )
            };
            // numpy would cast a complex array to float32 by dropping its imaginary parts,
            // and strings or objects that parse: only real numbers are an observation.
            let array = np
                .call_method1("asarray", (obs,))
                .map_err(|_| not_numbers())?;
            let kind: String = array
                .getattr("dtype")
                .and_then(|d| d.getattr("kind"))
                .and_then(|k| k.extract())
                .map_err(|_| not_numbers())?;
            if !matches!(kind.as_str(), "b" | "i" | "u" | "f") {
                let dtype = array.getattr("dtype").map_or("?".into(), |d| repr(&d));
                return Err(unusable(
                    &self.id,
                    format!(
                        "its observation {} has dtype {dtype}: give real numbers (an array \
                         of the observation space's dtype)",
                        repr(obs)
                    ),
                ));
            }
            let float32 = np.getattr("float32").map_err(|e| foreign(&self.id, e))?;
            let cast = array
                .call_method1("astype", (float32,))
                .map_err(|_| not_numbers())?;
            return self.observation(&cast);
        };
        let expected = self.observation_space.flat_dim();
        if values.len() != expected {
            return Err(unusable(
                &self.id,
                format!(
                    "it returned an observation of {} value{}, but its observation space {} has {expected}",
                    values.len(),
                    if values.len() == 1 { "" } else { "s" },
                    self.observation_space.describe()
                ),
            ));
        }
        Ok(values)
    }

    /// The values of an aligned, C-contiguous float32 `numpy.ndarray` (not a subclass; the
    /// common case, a few tens of ns a step less than through `numpy`'s checks), read from the
    /// array's fields in C order, as the general path reads them; `None` for anything else.
    fn float32_values(&self, obs: &Bound<'_, PyAny>) -> Option<Vec<f32>> {
        use numpy::npyffi::{NPY_ARRAY_ALIGNED, NPY_ARRAY_C_CONTIGUOUS};
        let a = self.numpy.float32_array(obs)?;
        let layout = NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED;
        if a.flags & layout != layout {
            return None;
        }
        // SAFETY: `a` has `nd` dimensions (a zero-dimensional array holds one value) and, being
        // aligned, C-contiguous float32, their product of float32 values at `data`. The GIL is
        // held and the values are copied at once.
        unsafe {
            let nd = usize::try_from(a.nd).ok()?;
            let len = if nd == 0 {
                1
            } else {
                std::slice::from_raw_parts(a.dimensions, nd)
                    .iter()
                    .map(|&d| usize::try_from(d).unwrap_or(0))
                    .product()
            };
            if len == 0 {
                return Some(Vec::new());
            }
            Some(std::slice::from_raw_parts(a.data.cast::<f32>(), len).to_vec())
        }
    }

    /// The arguments of `step` for `action`: `(action,)`, in the tuple of the last step where
    /// the env kept no reference to it (a tuple made and freed less a step). A one-dimensional
    /// Box env's array is refilled in place too where the env kept no reference to it either
    /// (no reference, view or weak reference) and left it as it was made ([`reusable`]):
    /// nothing can then tell it from a fresh array (a loop of Gymnasium's own may well pass
    /// one array again and again), and a step saves the array's making and freeing, some
    /// 100-150 ns. An env that keeps its action gets a fresh array the next step, as before.
    fn step_args<'py>(
        &mut self,
        py: Python<'py>,
        action: &Action,
    ) -> Result<Bound<'py, PyTuple>, EnvError> {
        if let (Action::Continuous(v), Space::Box { low, .. }) = (action, &self.action_space)
            && self.action_shape.len() == 1
            && v.len() == low.len()
            && let Some(args) = &self.step_args
        {
            let args = args.bind(py);
            if let Some(data) = reusable(args, v.len(), &self.numpy) {
                // SAFETY: `reusable` checked that `data` holds `v.len()` writable float32
                // values that nothing but `args` refers to; the GIL is held.
                unsafe { std::ptr::copy_nonoverlapping(v.as_ptr(), data, v.len()) };
                return Ok(args.clone());
            }
        }
        let a = self.py_action(py, action)?;
        if let Some(args) = &self.step_args {
            let args = args.bind(py);
            // SAFETY: the reference count of a live object, read with the GIL held; a tuple
            // that nothing else refers to may have its item replaced (`PyTuple_SetItem` takes
            // the new item's reference and drops the old one's).
            unsafe {
                if pyo3::ffi::Py_REFCNT(args.as_ptr()) == 1 {
                    if pyo3::ffi::PyTuple_SetItem(args.as_ptr(), 0, a.into_ptr()) != 0 {
                        return Err(foreign(&self.id, PyErr::fetch(py)));
                    }
                    return Ok(args.clone());
                }
            }
        }
        let args = PyTuple::new(py, [a]).map_err(|e| foreign(&self.id, e))?;
        self.step_args = Some(args.clone().unbind());
        Ok(args)
    }

    /// The Python value `step` is given for `action`.
    fn py_action<'py>(
        &self,
        py: Python<'py>,
        action: &Action,
    ) -> Result<Bound<'py, PyAny>, EnvError> {
        match (action, &self.action_space) {
            (Action::Discrete(a), Space::Discrete { n }) => {
                if *a >= *n {
                    return Err(EnvError::ActionOutOfRange {
                        n: *n,
                        got: *a as i64,
                    });
                }
                Ok(pyo3::types::PyInt::new(py, *a).into_any())
            }
            (Action::Continuous(v), Space::Box { low, .. }) => {
                if v.len() != low.len() {
                    return Err(EnvError::WrongActionDim {
                        env: self.id.clone(),
                        expected: low.len(),
                        got: v.len(),
                    });
                }
                let array = PyArray1::from_slice(py, v);
                if self.action_shape.len() == 1 {
                    Ok(array.into_any())
                } else {
                    array
                        .reshape(self.action_shape.clone())
                        .map(|a| a.into_any())
                        .map_err(|e| foreign(&self.id, e))
                }
            }
            (action, space) => Err(EnvError::WrongActionKind {
                env: self.id.clone(),
                expected: if space.is_discrete() {
                    "discrete"
                } else {
                    "continuous"
                },
                got: if action.as_discrete().is_some() {
                    "discrete"
                } else {
                    "continuous"
                },
            }),
        }
    }
}

impl Env for GymEnv {
    fn id(&self) -> &str {
        &self.id
    }

    fn observation_space(&self) -> &Space {
        &self.observation_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError> {
        let obs = attach(|py| {
            let kwargs = PyDict::new(py);
            kwargs
                .set_item("seed", seed)
                .map_err(|e| foreign(&self.id, e))?;
            let out = self
                .reset
                .bind(py)
                .call((), Some(&kwargs))
                .map_err(|e| foreign(&self.id, e))?;
            // `(obs, info)`
            let obs = out.get_item(0).map_err(|_| {
                unusable(&self.id, "its reset() did not return (observation, info)")
            })?;
            self.observation(&obs)
        })?;
        self.reset_seed = seed;
        self.actions.clear();
        Ok(obs)
    }

    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let step = attach(|py| {
            let args = self.step_args(py, action)?;
            let out = self
                .step
                .bind(py)
                .call1(&args)
                .map_err(|e| foreign(&self.id, e))?;
            drop(args);
            let malformed = || {
                unusable(
                    &self.id,
                    "its step() did not return (observation, reward, terminated, truncated, info)",
                )
            };
            let out = out.cast::<PyTuple>().map_err(|_| malformed())?;
            if out.len() != 5 {
                return Err(malformed());
            }
            let item = |i| out.get_borrowed_item(i).map_err(|_| malformed());
            let obs = self.observation(&*item(0)?)?;
            // Gymnasium's own check: a flag is a bool or a numpy bool, not anything truthy
            // (`"no"` would count as true).
            let flag = |i, name: &str| -> Result<bool, EnvError> {
                let v = item(i)?;
                let ty = v.get_type();
                let numpy_bool = ty.name().is_ok_and(|n| n == "bool" || n == "bool_")
                    && ty.module().is_ok_and(|m| m == "numpy");
                if !(v.is_instance_of::<PyBool>() || numpy_bool) {
                    return Err(unusable(
                        &self.id,
                        format!(
                            "its step() returned {name} = {} ({}): give a bool",
                            repr(&v),
                            ty.name().map_or("?".into(), |n| n.to_string())
                        ),
                    ));
                }
                v.is_truthy().map_err(|e| foreign(&self.id, e))
            };
            Ok(Step {
                obs,
                reward: item(1)?.extract::<f64>().map_err(|_| malformed())?,
                terminated: flag(2, "terminated")?,
                truncated: flag(3, "truncated")?,
            })
        })?;
        if self.reset_seed.is_some() {
            self.actions.push(action);
        }
        Ok(step)
    }

    fn state(&self) -> Result<PhysicalState, EnvError> {
        match self.reset_seed {
            Some(reset_seed) => Ok(PhysicalState::Replay {
                reset_seed,
                actions: self.actions.to_actions(),
            }),
            None => Err(EnvError::Unsupported {
                env: self.id.clone(),
                what: "report its state",
                why: "a Python env's state is its last reset's seed and the actions since, and it \
                      was not reset with a seed"
                    .into(),
            }),
        }
    }

    fn set_state(&mut self, state: &PhysicalState) -> Result<Vec<f32>, EnvError> {
        let PhysicalState::Replay {
            reset_seed,
            actions,
        } = state
        else {
            return Err(EnvError::WrongStateKind {
                env: self.id.clone(),
                expected: "{\"reset_seed\": s, \"actions\": [...]} (a Python env's state is replayed)",
            });
        };
        let mut obs = self.reset(Some(*reset_seed))?;
        for a in actions {
            obs = self.step(a)?.obs;
        }
        Ok(obs)
    }

    fn max_episode_steps(&self) -> Option<usize> {
        self.max_episode_steps
    }
}

/// `env.spec.max_episode_steps`, where the env has a spec.
fn max_episode_steps(env: &Bound<'_, PyAny>) -> PyResult<Option<usize>> {
    let spec = env.getattr("spec")?;
    if spec.is_none() {
        return Ok(None);
    }
    spec.getattr("max_episode_steps")?.extract()
}
