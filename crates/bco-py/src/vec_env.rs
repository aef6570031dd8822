//! `VecEnvCore`, many envs of one id behind `bco.envs.BcoVectorEnv` (a
//! `gymnasium.vector.VectorEnv`): Gymnasium's autoreset modes, the sub-envs stepped in Rust,
//! their infos batched as `SyncVectorEnv` batches them.

use crate::{guard, to_py};
use bco_envs::{Action, Env, EnvError, Info, InfoKind, Space};
use numpy::ndarray::Array2;
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArrayLike1, PyArrayLike2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use std::sync::Mutex;

use crate::env::{new_env, space_dict};

/// Gymnasium 1.x's autoreset modes (`gymnasium.vector.AutoresetMode`), by their values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Autoreset {
    /// `"NextStep"`: the step after an episode ends resets that sub-env (its action is
    /// ignored) and returns the first observation with reward 0 and both flags false.
    NextStep,
    /// `"SameStep"`: the step that ends an episode resets at once; the step's observation and
    /// info are in `infos["final_obs"]` and `infos["final_info"]`.
    SameStep,
    /// `"Disabled"`: never; a sub-env whose episode ended is reset by
    /// `reset(options={"reset_mask": mask})` before its next step.
    Disabled,
}

impl Autoreset {
    fn parse(mode: &str) -> PyResult<Self> {
        match mode {
            "NextStep" => Ok(Self::NextStep),
            "SameStep" => Ok(Self::SameStep),
            "Disabled" => Ok(Self::Disabled),
            _ => Err(PyValueError::new_err(format!(
                "autoreset_mode {mode:?}: give one of gymnasium.vector.AutoresetMode's \
                 NEXT_STEP, SAME_STEP, DISABLED"
            ))),
        }
    }
}

/// `num_envs` envs of one id, each inside its time limit, stepped in Rust.
///
/// Autoreset is one of Gymnasium 1.x's three modes ([`Autoreset`]). Steps run with the GIL
/// released. MuJoCo envs step on `num_threads` threads; classic-control ones on the calling
/// thread, since one of their steps (~0.1 us) costs far less than handing work to another
/// thread (`docs/benchmarks.md` has the figures). Infos are batched as `SyncVectorEnv`
/// batches them: an array per key, with its `_key` mask of the sub-envs that gave it.
#[pyclass(module = "bco._bco")]
pub struct VecEnvCore {
    envs: Mutex<Vec<SubEnv>>,
    observation_space: Space,
    action_space: Space,
    obs_dim: usize,
    autoreset: Autoreset,
    pool: Option<rayon::ThreadPool>,
}

struct SubEnv {
    env: Box<dyn Env>,
    /// The last step ended the episode: the next step resets (next-step mode) or is refused
    /// (disabled).
    needs_reset: bool,
    /// The last observation, for a `reset` that leaves this sub-env as it is.
    obs: Vec<f32>,
}

/// One sub-env's part of a batch step.
struct Out<'a> {
    obs: &'a mut [f32],
    reward: &'a mut f64,
    terminated: &'a mut bool,
    truncated: &'a mut bool,
    info: &'a mut Info,
    /// Same-step mode, an episode's last step: its observation and info.
    last: &'a mut Option<(Vec<f32>, Info)>,
}

impl SubEnv {
    /// Disabled mode: `VecEnvCore::step` refuses the batch before any sub-env steps when one
    /// of them needs a reset, so it never gets here with `needs_reset`.
    fn step(&mut self, mode: Autoreset, action: Action, out: Out<'_>) -> Result<(), EnvError> {
        if self.needs_reset {
            self.needs_reset = false;
            self.obs = self.env.reset(None)?;
            out.obs.copy_from_slice(&self.obs);
            *out.reward = 0.0;
            *out.terminated = false;
            *out.truncated = false;
            *out.info = self.env.info();
            return Ok(());
        }
        let step = self.env.step(&action)?;
        *out.reward = step.reward;
        *out.terminated = step.terminated;
        *out.truncated = step.truncated;
        *out.info = self.env.info();
        if step.done() && mode == Autoreset::SameStep {
            *out.last = Some((step.obs, std::mem::take(out.info)));
            self.obs = self.env.reset(None)?;
            *out.info = self.env.info();
        } else {
            self.needs_reset = step.done();
            self.obs = step.obs;
        }
        out.obs.copy_from_slice(&self.obs);
        Ok(())
    }
}

/// One key of batched infos: `SyncVectorEnv._add_info`'s array (of the dtype of the first
/// value given: float32 for an `np.float32`, float64 otherwise) and its mask.
struct Column {
    key: &'static str,
    kind: InfoKind,
    values: Vec<f64>,
    mask: Vec<bool>,
}

/// Infos batched over `n` sub-envs, keys in the order `SyncVectorEnv` inserts them.
struct Batched {
    n: usize,
    columns: Vec<Column>,
}

impl Batched {
    fn new(n: usize) -> Self {
        Self {
            n,
            columns: Vec::new(),
        }
    }

    /// `_add_info(infos, info, i)`.
    fn add(&mut self, info: &Info, i: usize) {
        for item in info {
            let column = match self.columns.iter().position(|c| c.key == item.key) {
                Some(k) => &mut self.columns[k],
                None => {
                    self.columns.push(Column {
                        key: item.key,
                        kind: item.kind,
                        values: vec![0.0; self.n],
                        mask: vec![false; self.n],
                    });
                    self.columns.last_mut().expect("just pushed")
                }
            };
            column.values[i] = item.value;
            column.mask[i] = true;
        }
    }

    /// Each key, then `_key`, into `d`.
    fn write(self, py: Python<'_>, d: &Bound<'_, PyDict>) -> PyResult<()> {
        for c in self.columns {
            if c.kind == InfoKind::Float32 {
                let v: Vec<f32> = c.values.iter().map(|&x| x as f32).collect();
                d.set_item(c.key, v.into_pyarray(py))?;
            } else {
                d.set_item(c.key, c.values.into_pyarray(py))?;
            }
            d.set_item(format!("_{}", c.key), c.mask.into_pyarray(py))?;
        }
        Ok(())
    }
}

/// The infos of a batch step or reset, as `SyncVectorEnv` builds them: per sub-env in order,
/// `final_obs` and `final_info` where an episode ended (same-step mode), then its info; `None`
/// for a sub-env a masked reset left alone.
fn batch_infos<'py>(
    py: Python<'py>,
    infos: &[Option<Info>],
    lasts: Vec<Option<(Vec<f32>, Info)>>,
) -> PyResult<Bound<'py, PyDict>> {
    let n = infos.len();
    let d = PyDict::new(py);
    if infos.iter().flatten().all(|i| i.is_empty()) && lasts.iter().all(Option::is_none) {
        return Ok(d);
    }
    if lasts.iter().all(Option::is_none) {
        let mut batched = Batched::new(n);
        for (i, info) in infos.iter().enumerate() {
            if let Some(info) = info {
                batched.add(info, i);
            }
        }
        batched.write(py, &d)?;
        return Ok(d);
    }
    // Same-step mode with an episode ended: keys in the order of first appearance, the
    // `final_*` ones at the first sub-env whose episode ended.
    let np = py.import("numpy")?;
    let final_obs = np.call_method1("full", (n, py.None(), np.getattr("object_")?))?;
    let mut final_obs_mask = vec![false; n];
    let mut final_info = Batched::new(n);
    let mut final_info_mask = vec![false; n];
    // Keys seen before the first ended episode come first.
    let first_last = lasts.iter().position(Option::is_some).unwrap_or(n);
    let mut before = Batched::new(n);
    let mut after = Batched::new(n);
    for (i, (info, last)) in infos.iter().zip(lasts).enumerate() {
        if let Some((obs, info)) = last {
            final_obs.set_item(i, obs.into_pyarray(py))?;
            final_obs_mask[i] = true;
            final_info.add(&info, i);
            final_info_mask[i] = true;
        }
        if let Some(info) = info {
            if i < first_last {
                before.add(info, i);
            } else {
                // A key already among `before` stays there.
                let (known, new): (Info, Info) = info
                    .iter()
                    .partition(|item| before.columns.iter().any(|c| c.key == item.key));
                before.add(&known, i);
                after.add(&new, i);
            }
        }
    }
    before.write(py, &d)?;
    d.set_item("final_obs", final_obs)?;
    d.set_item("_final_obs", final_obs_mask.into_pyarray(py))?;
    let nested = PyDict::new(py);
    final_info.write(py, &nested)?;
    d.set_item("final_info", nested)?;
    d.set_item("_final_info", final_info_mask.into_pyarray(py))?;
    after.write(py, &d)?;
    Ok(d)
}

type Batch<'py> = (
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyDict>,
);

impl VecEnvCore {
    fn envs(&self) -> std::sync::MutexGuard<'_, Vec<SubEnv>> {
        self.envs.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The actions of a batch, one per sub-env, checked against the action space.
    fn actions(&self, actions: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<Action>> {
        let bad = |what: String| PyValueError::new_err(what);
        match &self.action_space {
            Space::Discrete { n: k } => {
                let a: PyArrayLike1<'_, i64, AllowTypeChange> =
                    actions.extract().map_err(|_| {
                        bad(format!("the actions are an integer array of shape ({n},)"))
                    })?;
                let a = a.as_array();
                if a.len() != n {
                    return Err(bad(format!(
                        "{} actions for {n} envs: give one per env, shape ({n},)",
                        a.len()
                    )));
                }
                a.iter()
                    .map(|&x| {
                        if x < 0 || x as u64 >= *k as u64 {
                            Err(bad(format!(
                                "action {x} is out of range for Discrete({k}): it must be in 0..{k}"
                            )))
                        } else {
                            Ok(Action::Discrete(x as usize))
                        }
                    })
                    .collect()
            }
            Space::Box { low, .. } => {
                let dim = low.len();
                let a: PyArrayLike2<'_, f32, AllowTypeChange> =
                    actions.extract().map_err(|_| {
                        bad(format!(
                            "the actions are a float array of shape ({n}, {dim})"
                        ))
                    })?;
                let a = a.as_array();
                if a.shape() != [n, dim] {
                    return Err(bad(format!(
                        "actions of shape {:?} for {n} envs of a {dim}-dimensional Box: give shape ({n}, {dim})",
                        a.shape()
                    )));
                }
                Ok(a.outer_iter()
                    .map(|row| Action::Continuous(row.iter().copied().collect()))
                    .collect())
            }
        }
    }
}

#[pymethods]
impl VecEnvCore {
    #[new]
    /// `max_episode_steps`: the time limit (default: the registered one); `autoreset_mode`:
    /// the value of a `gymnasium.vector.AutoresetMode` (`"NextStep"`, `"SameStep"`,
    /// `"Disabled"`).
    #[pyo3(signature = (env_id, num_envs, num_threads = None, max_episode_steps = None, autoreset_mode = "NextStep"))]
    fn new(
        env_id: &str,
        num_envs: usize,
        num_threads: Option<usize>,
        max_episode_steps: Option<usize>,
        autoreset_mode: &str,
    ) -> PyResult<Self> {
        guard(|| {
            let autoreset = Autoreset::parse(autoreset_mode)?;
            if num_envs == 0 || num_envs > 65_536 {
                return Err(PyValueError::new_err(format!(
                    "num_envs = {num_envs}: give 1 to 65536"
                )));
            }
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
            let threads = num_threads.unwrap_or(cores);
            if threads == 0 || threads > 1024 {
                return Err(PyValueError::new_err(format!(
                    "num_threads = {threads}: give 1 to 1024 (this machine has {cores} cores)"
                )));
            }
            let limit = match max_episode_steps {
                Some(n) => n,
                None => bco_envs::spec(env_id).map_err(to_py)?.max_episode_steps,
            };
            let envs = (0..num_envs)
                .map(|_| {
                    let env = new_env(env_id, Some(limit))?;
                    Ok(SubEnv {
                        obs: vec![0.0; env.observation_space().flat_dim()],
                        env,
                        needs_reset: false,
                    })
                })
                .collect::<Result<Vec<_>, EnvError>>()
                .map_err(to_py)?;
            let threads = threads.min(num_envs);
            let pool = if threads > 1 && bco_envs::mujoco::is_mujoco(env_id) {
                Some(
                    rayon::ThreadPoolBuilder::new()
                        .num_threads(threads)
                        .build()
                        .map_err(|e| PyValueError::new_err(format!("cannot start threads: {e}")))?,
                )
            } else {
                None
            };
            let first = &envs[0].env;
            Ok(Self {
                observation_space: first.observation_space().clone(),
                action_space: first.action_space().clone(),
                obs_dim: first.observation_space().flat_dim(),
                envs: Mutex::new(envs),
                autoreset,
                pool,
            })
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.envs().len()
    }

    #[getter]
    fn observation_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        space_dict(py, &self.observation_space)
    }

    #[getter]
    fn action_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        space_dict(py, &self.action_space)
    }

    /// The autoreset mode, as `AutoresetMode`'s value.
    #[getter]
    fn autoreset_mode(&self) -> &'static str {
        match self.autoreset {
            Autoreset::NextStep => "NextStep",
            Autoreset::SameStep => "SameStep",
            Autoreset::Disabled => "Disabled",
        }
    }

    /// Reset the sub-envs, sub-env `i` with `seeds[i]` (`None`: continue its stream); with a
    /// `mask`, only those where it is true (the others keep their observation and episode).
    /// Returns `(observations, infos)`.
    #[pyo3(signature = (seeds = None, mask = None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seeds: Option<Vec<Option<u64>>>,
        mask: Option<Vec<bool>>,
    ) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyDict>)> {
        guard(|| {
            let mut envs = self.envs();
            let n = envs.len();
            let seeds = seeds.unwrap_or_else(|| vec![None; n]);
            let mask = mask.unwrap_or_else(|| vec![true; n]);
            for (what, len) in [("seeds", seeds.len()), ("mask values", mask.len())] {
                if len != n {
                    return Err(PyValueError::new_err(format!(
                        "{len} {what} for {n} envs: give one per env"
                    )));
                }
            }
            let mut obs = vec![0f32; n * self.obs_dim];
            let mut infos: Vec<Option<Info>> = vec![None; n];
            let envs: &mut Vec<SubEnv> = &mut envs;
            py.detach(|| {
                for (((sub, seed), o), (&reset, info)) in envs
                    .iter_mut()
                    .zip(seeds)
                    .zip(obs.chunks_mut(self.obs_dim))
                    .zip(mask.iter().zip(infos.iter_mut()))
                {
                    if reset {
                        sub.obs = sub.env.reset(seed)?;
                        sub.needs_reset = false;
                        *info = Some(sub.env.info());
                    }
                    o.copy_from_slice(&sub.obs);
                }
                Ok::<(), EnvError>(())
            })
            .map_err(to_py)?;
            let obs = Array2::from_shape_vec((n, self.obs_dim), obs)
                .map_err(|e| PyValueError::new_err(e.to_string()))?;
            let infos = batch_infos(py, &infos, vec![None; n])?;
            Ok((obs.into_pyarray(py), infos))
        })
    }

    /// `(observations, rewards, terminated, truncated, infos)` of one step of every sub-env:
    /// new arrays each call, filled in place by the sub-envs (no copy per env).
    fn step<'py>(&self, py: Python<'py>, actions: &Bound<'py, PyAny>) -> PyResult<Batch<'py>> {
        guard(|| {
            let mut envs = self.envs();
            let n = envs.len();
            let actions = self.actions(actions, n)?;
            if self.autoreset == Autoreset::Disabled
                && let Some(i) = envs.iter().position(|sub| sub.needs_reset)
            {
                // Before any sub-env steps, so that a refused batch changes nothing.
                return Err(PyValueError::new_err(format!(
                    "{}: sub-env {i}'s episode ended and autoreset is disabled: reset it \
                     first, with reset(options={{\"reset_mask\": mask}})",
                    envs[i].env.id()
                )));
            }
            let d = self.obs_dim;
            let mode = self.autoreset;
            let mut obs = vec![0f32; n * d];
            let mut rewards = vec![0f64; n];
            let mut terminated = vec![false; n];
            let mut truncated = vec![false; n];
            let mut infos: Vec<Info> = vec![Info::new(); n];
            let mut lasts: Vec<Option<(Vec<f32>, Info)>> = vec![None; n];
            let envs: &mut Vec<SubEnv> = &mut envs;
            let result = py.detach(|| {
                let jobs = envs
                    .iter_mut()
                    .zip(actions)
                    .zip(obs.chunks_mut(d))
                    .zip(rewards.iter_mut())
                    .zip(terminated.iter_mut().zip(truncated.iter_mut()))
                    .zip(infos.iter_mut().zip(lasts.iter_mut()))
                    .map(|(((((sub, a), o), r), (te, tr)), (info, last))| {
                        (
                            sub,
                            a,
                            Out {
                                obs: o,
                                reward: r,
                                terminated: te,
                                truncated: tr,
                                info,
                                last,
                            },
                        )
                    });
                match &self.pool {
                    None => jobs
                        .map(|(sub, a, out)| sub.step(mode, a, out))
                        .collect::<Result<Vec<()>, EnvError>>(),
                    Some(pool) => {
                        let jobs: Vec<_> = jobs.collect();
                        // One task per sub-env, balanced by rayon's work stealing: a MuJoCo
                        // step's cost varies with contacts, and fixed blocks would make every
                        // step wait for the slower one.
                        pool.install(|| {
                            jobs.into_par_iter()
                                .with_max_len(1)
                                .map(|(sub, a, out)| sub.step(mode, a, out))
                                .collect::<Result<Vec<()>, EnvError>>()
                        })
                    }
                }
            });
            result.map_err(to_py)?;
            let obs = Array2::from_shape_vec((n, d), obs)
                .map_err(|e| PyValueError::new_err(e.to_string()))?;
            let infos: Vec<Option<Info>> = infos.into_iter().map(Some).collect();
            let infos = batch_infos(py, &infos, lasts)?;
            Ok((
                obs.into_pyarray(py),
                rewards.into_pyarray(py),
                terminated.into_pyarray(py),
                truncated.into_pyarray(py),
                infos,
            ))
        })
    }
}
