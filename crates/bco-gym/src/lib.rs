//! A Gymnasium env in Python as a bco [`Env`]: the bridge that lets every learner, rollout and
//! evaluation of bco run on a user's own environment.
//!
//! [`GymEnv`] wraps a `gymnasium.Env`: Box and Discrete spaces (any other space is a clear
//! error naming it), observations cast to float32 as bco's MuJoCo envs do, `terminated` and
//! `truncated` kept apart, seeded resets. The GIL is held only around each call into the env.
//! A Python exception raised inside it travels as [`EnvError::Foreign`] carrying the `PyErr`
//! itself, so that the Python package raises that exception again, traceback and all.
//!
//! Its physical state is out of bco's reach: [`Env::state`] gives the seed of the last reset
//! and the actions since ([`PhysicalState::Replay`]), and [`Env::set_state`] replays them,
//! which Gymnasium's seeding contract makes exact.
//!
//! [`registration`] turns a Python callable that makes envs into a
//! [`bco_envs::Registration`]; [`install_resolver`] lets `bco_envs::make("py:MODULE:ID")`
//! import `MODULE` and make `ID` with `gymnasium.make`, in the Python package and in a CLI built
//! with the `python` feature (which embeds the interpreter: [`embed`]).

use bco_envs::{
    Action, Env, EnvError, EnvFactory, ForeignError, PYTHON_PREFIX, PhysicalState, Registration,
    Space, Step,
};
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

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
    max_episode_steps: Option<usize>,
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

/// `numpy.ndarray` and NumPy's float32 dtype: what the fast paths of observations and actions
/// compare an object's type and dtype with.
struct NumpyTypes {
    ndarray: Py<pyo3::types::PyType>,
    float32: Py<numpy::PyArrayDescr>,
}

impl NumpyTypes {
    fn new(py: Python<'_>) -> Self {
        // SAFETY: NumPy's array type object, which lives as long as NumPy (never unloaded).
        let ndarray = unsafe {
            pyo3::types::PyType::from_borrowed_type_ptr(
                py,
                numpy::npyffi::get_type_object(py, numpy::npyffi::NpyTypes::PyArray_Type),
            )
        };
        Self {
            ndarray: ndarray.unbind(),
            float32: numpy::dtype::<f32>(py).unbind(),
        }
    }

    /// The fields of `obj` where it is a `numpy.ndarray` (not a subclass) of NumPy's own
    /// float32 dtype.
    fn float32_array<'a>(
        &self,
        obj: &'a Bound<'_, PyAny>,
    ) -> Option<&'a numpy::npyffi::PyArrayObject_fields> {
        // SAFETY: an exact ndarray is a `PyArrayObject`; the reference lives no longer than
        // `obj`'s borrow, with the GIL held.
        unsafe {
            if pyo3::ffi::Py_TYPE(obj.as_ptr()) != self.ndarray.as_ptr().cast() {
                return None;
            }
            let a = &*numpy::npyffi::_PyArray_GET_ITEM_DATA(obj.as_ptr().cast());
            (a.descr.cast() == self.float32.as_ptr()).then_some(a)
        }
    }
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

/// `id`'s env cannot be used by bco, and why.
fn unusable(id: &str, why: impl Into<String>) -> EnvError {
    EnvError::Unsupported {
        env: id.to_string(),
        what: "be used",
        why: why.into(),
    }
}

/// `repr(obj)`, for an error message.
fn repr(obj: &Bound<'_, PyAny>) -> String {
    obj.repr().map_or_else(|_| "?".into(), |r| r.to_string())
}

/// A Python exception inside `id`'s env, as an [`EnvError`].
fn foreign(id: &str, e: PyErr) -> EnvError {
    EnvError::Foreign {
        env: id.to_string(),
        error: ForeignError::new(PythonError::new(e)),
    }
}

/// A Python exception raised in a user's env: the exception itself (the Python package raises
/// it again, traceback and all) and its traceback as text (what the CLI prints).
#[derive(Debug)]
pub struct PythonError {
    pub exception: PyErr,
    traceback: String,
}

impl PythonError {
    fn new(exception: PyErr) -> Self {
        let traceback = attach(|py| {
            let format = py
                .import("traceback")
                .and_then(|t| t.getattr("format_exception"))?;
            // The three-argument form: Python 3.9 has no other.
            let args = (
                exception.get_type(py),
                exception.value(py),
                exception.traceback(py),
            );
            let lines: Vec<String> = format.call1(args)?.extract()?;
            Ok::<String, PyErr>(lines.concat())
        })
        .unwrap_or_default();
        Self {
            exception,
            traceback,
        }
    }
}

impl std::fmt::Display for PythonError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.traceback.is_empty() {
            self.exception.fmt(f)
        } else {
            // `Traceback (most recent call last): ...` down to `RuntimeError: ...`.
            write!(f, "{}", self.traceback.trim_end())
        }
    }
}

impl std::error::Error for PythonError {}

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
    /// anything else through `numpy.asarray(obs, dtype=numpy.float32)`.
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
            let kwargs = PyDict::new(py);
            kwargs
                .set_item(
                    "dtype",
                    np.getattr("float32").map_err(|e| foreign(&self.id, e))?,
                )
                .map_err(|e| foreign(&self.id, e))?;
            let cast = np
                .call_method("asarray", (obs,), Some(&kwargs))
                .map_err(|_| {
                    unusable(
                        &self.id,
                        format!("its observation {} is not an array of numbers", repr(obs)),
                    )
                })?;
            return self.observation(&cast);
        };
        let expected = self.observation_space.flat_dim();
        if values.len() != expected {
            return Err(unusable(
                &self.id,
                format!(
                    "it returned an observation of {} values, but its observation space {} has {expected}",
                    values.len(),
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
            let flag = |i| -> Result<bool, EnvError> {
                item(i)?.is_truthy().map_err(|e| foreign(&self.id, e))
            };
            Ok(Step {
                obs,
                reward: item(1)?.extract::<f64>().map_err(|_| malformed())?,
                terminated: flag(2)?,
                truncated: flag(3)?,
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

/// Where `args` is a `(array,)` that nothing else refers to, and its array still the
/// `numpy.ndarray` of `len` float32 values that [`GymEnv::step_args`] made (one-dimensional,
/// C-contiguous, writable, aligned, owning its data) and that nothing else refers to (no
/// reference, so no view either, and no weak reference): its data, to be refilled.
fn reusable(args: &Bound<'_, PyTuple>, len: usize, numpy: &NumpyTypes) -> Option<*mut f32> {
    use numpy::npyffi::{
        NPY_ARRAY_ALIGNED, NPY_ARRAY_C_CONTIGUOUS, NPY_ARRAY_OWNDATA, NPY_ARRAY_WRITEABLE, npy_intp,
    };
    let made = NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_WRITEABLE | NPY_ARRAY_ALIGNED | NPY_ARRAY_OWNDATA;
    // SAFETY: reference counts of live objects, read with the GIL held.
    if unsafe { pyo3::ffi::Py_REFCNT(args.as_ptr()) } != 1 {
        return None;
    }
    let array = args.get_borrowed_item(0).ok()?;
    if unsafe { pyo3::ffi::Py_REFCNT(array.as_ptr()) } != 1 {
        return None;
    }
    let a = numpy.float32_array(&array)?;
    // SAFETY: a one-dimensional array has one dimension and one stride.
    let ok = a.flags & made == made
        && a.base.is_null()
        && a.weakreflist.is_null()
        && a.nd == 1
        && unsafe {
            *a.dimensions == len as npy_intp && *a.strides == size_of::<f32>() as npy_intp
        };
    ok.then_some(a.data.cast())
}

/// A Gymnasium space as a bco [`Space`], or an error naming the space bco cannot take.
fn space_of(id: &str, role: &str, space: &Bound<'_, PyAny>) -> Result<Space, EnvError> {
    let err = |e| foreign(id, e);
    let py = space.py();
    let spaces = py.import("gymnasium.spaces").map_err(err)?;
    let unsupported = |why: String| unusable(id, why);
    let describe = || repr(space);
    if space
        .is_instance(&spaces.getattr("Discrete").map_err(err)?)
        .map_err(err)?
    {
        let n: usize = space.getattr("n").and_then(|n| n.extract()).map_err(err)?;
        let start: i64 = space
            .getattr("start")
            .and_then(|s| s.extract())
            .map_err(err)?;
        if start != 0 {
            return Err(unsupported(format!(
                "its {role} space {} starts at {start}; bco takes Discrete spaces that start at 0 \
                 (wrap the env to shift its actions)",
                describe()
            )));
        }
        return Ok(Space::Discrete { n });
    }
    if space
        .is_instance(&spaces.getattr("Box").map_err(err)?)
        .map_err(err)?
    {
        let np = py.import("numpy").map_err(err)?;
        let flat = |name: &str| -> Result<Vec<f32>, EnvError> {
            let a = space.getattr(name).map_err(err)?;
            let a = np
                .call_method1("ravel", (a,))
                .and_then(|a| a.call_method1("astype", ("float32",)))
                .and_then(|a| a.call_method0("tolist"))
                .map_err(err)?;
            a.extract::<Vec<f32>>().map_err(err)
        };
        let shape: Vec<usize> = space
            .getattr("shape")
            .and_then(|s| s.extract())
            .map_err(err)?;
        return Ok(Space::Box {
            low: flat("low")?,
            high: flat("high")?,
            shape,
        });
    }
    Err(unsupported(format!(
        "its {role} space is {}; bco takes Box and Discrete spaces (flatten others with \
         gymnasium.wrappers.FlattenObservation, or wrap the env)",
        describe()
    )))
}

/// `env.spec.max_episode_steps`, where the env has a spec.
fn max_episode_steps(env: &Bound<'_, PyAny>) -> PyResult<Option<usize>> {
    let spec = env.getattr("spec")?;
    if spec.is_none() {
        return Ok(None);
    }
    spec.getattr("max_episode_steps")?.extract()
}

/// Makes [`GymEnv`]s by calling a Python callable (`gymnasium.make` of an id, or the user's own
/// function).
pub struct GymFactory {
    id: String,
    make: Py<PyAny>,
    kwargs: String,
}

impl EnvFactory for GymFactory {
    fn make(&self) -> Result<Box<dyn Env>, EnvError> {
        attach(|py| {
            let env = self
                .make
                .bind(py)
                .call0()
                .map_err(|e| foreign(&self.id, e))?;
            Ok(Box::new(GymEnv::new(&self.id, &env)?) as Box<dyn Env>)
        })
    }

    fn kwargs(&self) -> String {
        self.kwargs.clone()
    }
}

/// The registration of the envs `make()` makes, as `id` (`None`: `py:` and the env's spec
/// id). One env is made and closed to read its spaces and spec (time limit, reward
/// threshold, entry point, kwargs). An env without a time limit is refused (bco's rollouts run
/// episodes to their end), and with it one without a spec, whose limit nothing records.
pub fn registration(
    py: Python<'_>,
    id: Option<&str>,
    make: &Bound<'_, PyAny>,
) -> Result<Registration, EnvError> {
    let probe = make
        .call0()
        .map_err(|e| foreign(id.unwrap_or("your env"), e))?;
    let spec = probe
        .getattr("spec")
        .map_err(|e| foreign(id.unwrap_or("your env"), e))?;
    let spec_id = (!spec.is_none())
        .then(|| spec.getattr("id").and_then(|i| i.extract::<String>()).ok())
        .flatten();
    let id = match (id, spec_id) {
        (Some(id), _) => id.to_string(),
        (None, Some(spec_id)) => format!("{PYTHON_PREFIX}{spec_id}"),
        (None, None) => {
            return Err(unusable(
                &repr(&probe),
                "it has no spec (env.spec is None): register it with gymnasium.register and \
                 make it with gymnasium.make, so that bco can record which env ran",
            ));
        }
    };
    let id = id.as_str();
    let err = |e| foreign(id, e);
    let gym = GymEnv::new(id, &probe)?;
    // `max_episode_steps` is the spec's: with one, there is a spec.
    let Some(max_episode_steps) = gym.max_episode_steps else {
        return Err(unusable(
            id,
            "it has no time limit (env.spec.max_episode_steps is None): register it with \
             max_episode_steps=..., or make it with gymnasium.make(..., max_episode_steps=N)",
        ));
    };
    let reward_threshold: Option<f64> = spec
        .getattr("reward_threshold")
        .and_then(|t| t.extract())
        .map_err(err)?;
    let entry = spec.getattr("entry_point").map_err(err)?;
    let entry_point = if entry.is_instance_of::<pyo3::types::PyString>() {
        entry.extract::<String>().map_err(err)?
    } else {
        entry
            .getattr("__module__")
            .and_then(|m| m.extract::<String>())
            .unwrap_or_default()
    };
    let kwargs = kwargs_json(py, &spec.getattr("kwargs").map_err(err)?).map_err(err)?;
    // A probe that cannot be closed is the env's own business.
    let _ = probe.call_method0("close");
    Ok(Registration {
        id: id.to_string(),
        max_episode_steps,
        reward_threshold,
        gym_entry_point: entry_point,
        factory: Box::new(GymFactory {
            id: id.to_string(),
            make: make.clone().unbind(),
            kwargs,
        }),
    })
}

/// `json.dumps(kwargs, sort_keys=True, default=repr)`: what a run directory records.
fn kwargs_json(py: Python<'_>, kwargs: &Bound<'_, PyAny>) -> PyResult<String> {
    let json = py.import("json")?;
    let options = PyDict::new(py);
    options.set_item("sort_keys", true)?;
    options.set_item("default", py.import("builtins")?.getattr("repr")?)?;
    json.call_method("dumps", (kwargs,), Some(&options))?
        .extract()
}

/// The Gymnasium id inside a `py:` id: `py:ID` is `ID`, `py:MODULE:ID` is `MODULE:ID` (which
/// `gymnasium.make` imports).
pub fn gym_id(id: &str) -> &str {
    id.strip_prefix(PYTHON_PREFIX).unwrap_or(id)
}

/// The registration of a `py:` id: its envs are `gymnasium.make(gym_id(id))`.
pub fn resolve(id: &str) -> Result<Registration, EnvError> {
    embed();
    attach(|py| {
        let err = |e| foreign(id, e);
        let make = py
            .import("gymnasium")
            .and_then(|g| g.getattr("make"))
            .map_err(err)?;
        let partial = py
            .import("functools")
            .and_then(|f| f.getattr("partial"))
            .map_err(err)?;
        let maker = partial.call1((make, gym_id(id))).map_err(err)?;
        registration(py, Some(id), &maker)
    })
}

/// Let `bco_envs` resolve `py:` ids through [`resolve`].
pub fn install_resolver() {
    bco_envs::set_resolver(PYTHON_PREFIX, resolve);
}

/// Start the interpreter in a program that embeds it (the CLI), once; in the Python package
/// it is already running and this does nothing. Like `python -m`, the current folder comes
/// first on `sys.path`; an active virtual environment's packages are added.
pub fn embed() {
    static STARTED: std::sync::Once = std::sync::Once::new();
    STARTED.call_once(|| {
        // PyO3's `initialize` does nothing where Python is already running.
        let embedded = !python_running();
        Python::initialize();
        if embedded {
            attach(|py| {
                let _ = py.run(
                    c"import os, sys, site\n\
                      sys.path.insert(0, os.getcwd())\n\
                      venv = os.environ.get('VIRTUAL_ENV')\n\
                      if venv:\n    \
                          site.addsitedir(os.path.join(venv, 'lib', 'python%d.%d' % sys.version_info[:2], 'site-packages'))\n",
                    None,
                    None,
                );
            });
        }
    });
}

/// `Python::attach`, on a thread that keeps its Python thread state between calls.
///
/// A thread without one (a rollout worker) would otherwise get a new thread state at every
/// call and drop it after: CPython then maps and unmaps the state's frame stack each time,
/// some 15 us a step. So the first call makes the thread's state resident (GIL released at
/// once), and the thread's end drops it.
fn attach<R>(f: impl for<'py> FnOnce(Python<'py>) -> R) -> R {
    RESIDENT.with(|resident| {
        if resident.borrow().is_none() {
            // SAFETY: the interpreter runs (a GymEnv or a factory exists, or `embed` started
            // it). A thread without a thread state gets one, then releases the GIL it took.
            unsafe {
                if pyo3::ffi::PyGILState_GetThisThreadState().is_null() {
                    let gil = pyo3::ffi::PyGILState_Ensure();
                    let state = pyo3::ffi::PyEval_SaveThread();
                    *resident.borrow_mut() = Some(Resident { gil, state });
                }
            }
        }
    });
    Python::attach(f)
}

/// A thread's own Python thread state, kept by [`attach`] until the thread ends.
struct Resident {
    gil: pyo3::ffi::PyGILState_STATE,
    state: *mut pyo3::ffi::PyThreadState,
}

impl Drop for Resident {
    fn drop(&mut self) {
        // SAFETY: the state was made on this thread by `PyGILState_Ensure` and released by
        // `PyEval_SaveThread`; restored and released in the reverse order. After the
        // interpreter has finalized (its states freed) nothing may be touched.
        unsafe {
            if pyo3::ffi::Py_IsInitialized() != 0 {
                pyo3::ffi::PyEval_RestoreThread(self.state);
                pyo3::ffi::PyGILState_Release(self.gil);
            }
        }
    }
}

thread_local! {
    static RESIDENT: std::cell::RefCell<Option<Resident>> = const { std::cell::RefCell::new(None) };
}

/// Whether an interpreter is already running in this process.
fn python_running() -> bool {
    // SAFETY: `Py_IsInitialized` may be called at any time, with or without the GIL.
    unsafe { pyo3::ffi::Py_IsInitialized() != 0 }
}
