//! Demonstration datasets for Python: `DatasetCore`, behind `bco.Demonstrations`.

use std::path::PathBuf;

use bco_demos::{Actions, Dataset, DatasetInfo, Episode, ObservationDtype, StoredDataset};
use bco_envs::Space;
use numpy::ndarray::Array2;
use numpy::{AllowTypeChange, IntoPyArray, PyArrayLike1, PyArrayLike2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{guard, to_py};

/// A dataset in memory: Minari's layout, episodes of `T + 1` observations and `T` of the rest,
/// the observations in their file's dtype.
#[pyclass(module = "bco._bco", frozen)]
pub struct DatasetCore {
    pub stored: StoredDataset,
    /// Read from a file or a Minari dataset: its `dataset_id` names that source, which a save
    /// elsewhere does not reuse.
    from_source: bool,
}

impl DatasetCore {
    fn dataset(&self) -> &Dataset {
        &self.stored.dataset
    }
}

/// `"float32"` or `"float64"`, as NumPy names them.
fn observation_dtype(name: Option<&str>) -> PyResult<ObservationDtype> {
    match name {
        None | Some("float32") => Ok(ObservationDtype::Float32),
        Some("float64") => Ok(ObservationDtype::Float64),
        Some(other) => Err(PyValueError::new_err(format!(
            "observation_dtype {other:?}: bco stores observations as \"float32\" or \"float64\""
        ))),
    }
}

/// One episode as given from Python (`bco.Demonstrations.from_episodes`).
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
pub struct EpisodeArrays<'py> {
    observations: PyArrayLike2<'py, f64, AllowTypeChange>,
    actions: Option<Bound<'py, PyAny>>,
    rewards: Option<PyArrayLike1<'py, f64, AllowTypeChange>>,
    terminations: Option<PyArrayLike1<'py, bool, AllowTypeChange>>,
    truncations: Option<PyArrayLike1<'py, bool, AllowTypeChange>>,
}

fn flat<T: Copy>(a: numpy::ndarray::ArrayViewD<'_, T>) -> Vec<T> {
    a.iter().copied().collect()
}

impl EpisodeArrays<'_> {
    /// The episode (its observations cast to float32) and its observations as float64, or
    /// what is wrong with it (episode `i`).
    fn episode(
        &self,
        i: usize,
        obs_dim: usize,
        action_space: &Space,
    ) -> PyResult<(Episode, Vec<f64>)> {
        let bad = |what: String| PyValueError::new_err(format!("episode {i}: {what}"));
        let obs = self.observations.as_array();
        if obs.ncols() != obs_dim {
            return Err(bad(format!(
                "observations have {} columns, the env's observations {obs_dim}",
                obs.ncols()
            )));
        }
        if obs.nrows() < 2 {
            return Err(bad(format!(
                "{} observations: an episode has T + 1 >= 2 (the first, then one per step)",
                obs.nrows()
            )));
        }
        let t = obs.nrows() - 1;
        let actions = match &self.actions {
            None => None,
            Some(a) if a.is_none() => None,
            Some(a) => Some(match action_space {
                Space::Discrete { n } => {
                    // Read as float64, so that a cast to integers does not truncate 0.5 (or
                    // NaN) into an action in silence; every action of a space bco takes is
                    // exact in a float64.
                    let a: PyArrayLike1<'_, f64, AllowTypeChange> = a.extract().map_err(|_| {
                        bad("actions of a Discrete env are an integer array of shape (T,)".into())
                    })?;
                    let values = a.as_array();
                    if let Some(x) = values.iter().find(|&&x| x.fract() != 0.0 || !x.is_finite()) {
                        return Err(bad(format!(
                            "action {x} is not a whole number: a Discrete env's actions are \
                             integers from 0 to {}",
                            n.saturating_sub(1)
                        )));
                    }
                    if let Some(x) = values.iter().find(|&&x| x < 0.0 || x >= *n as f64) {
                        return Err(bad(format!("action {x} is outside Discrete({n})")));
                    }
                    Actions::Discrete(values.iter().map(|&x| x as usize).collect())
                }
                Space::Box { low, .. } => {
                    let dim = low.len();
                    let a: PyArrayLike2<'_, f32, AllowTypeChange> = a.extract().map_err(|_| {
                        bad(format!(
                            "actions of this Box env are a float array of shape (T, {dim})"
                        ))
                    })?;
                    let values = a.as_array();
                    if values.ncols() != dim {
                        return Err(bad(format!(
                            "actions have {} columns, the action space {dim}",
                            values.ncols()
                        )));
                    }
                    Actions::Continuous {
                        dim,
                        values: flat(values.into_dyn()),
                    }
                }
            }),
        };
        if let Some(a) = &actions
            && a.len() != t
        {
            return Err(bad(format!(
                "{} actions for {} observations: give T actions for T + 1 observations",
                a.len(),
                t + 1
            )));
        }
        let rewards = column(
            i,
            "rewards",
            self.rewards.as_ref().map(|r| flat(r.as_array().into_dyn())),
            vec![0.0; t],
        )?;
        let terminations = column(
            i,
            "terminations",
            self.terminations
                .as_ref()
                .map(|r| flat(r.as_array().into_dyn())),
            vec![false; t],
        )?;
        // Without flags, an episode of a log ends by being cut off, not by the MDP.
        let mut cut = vec![false; t];
        cut[t - 1] = !terminations[t - 1];
        let truncations = column(
            i,
            "truncations",
            self.truncations
                .as_ref()
                .map(|r| flat(r.as_array().into_dyn())),
            cut,
        )?;
        let observations64 = flat(obs.into_dyn());
        let episode = Episode {
            seed: None,
            observations: observations64.iter().map(|&x| x as f32).collect(),
            actions,
            rewards,
            terminations,
            truncations,
        };
        Ok((episode, observations64))
    }
}

/// A per-step column of `T` values, or its default when not given.
fn column<T>(i: usize, name: &str, values: Option<Vec<T>>, default: Vec<T>) -> PyResult<Vec<T>> {
    match values {
        None => Ok(default),
        Some(v) if v.len() == default.len() => Ok(v),
        Some(v) => Err(PyValueError::new_err(format!(
            "episode {i}: {} {name} for T = {} steps",
            v.len(),
            default.len()
        ))),
    }
}

#[pymethods]
impl DatasetCore {
    /// A Minari dataset folder (the one `bco demos collect` writes, or Minari's own).
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        guard(|| {
            let stored = py
                .detach(|| bco_demos::minari::read(&path))
                .map_err(to_py)?;
            Ok(Self {
                stored,
                from_source: true,
            })
        })
    }

    /// Episodes of `env_id` from NumPy arrays; checked as a saved dataset would be. The
    /// observations are kept as `observation_dtype` (`"float32"`, the default, or
    /// `"float64"`); `from_source`: the arrays are another dataset's (a Minari one), whose
    /// `dataset_id` a save does not reuse.
    #[staticmethod]
    #[pyo3(signature = (env_id, episodes, dataset_id = None, algorithm_name = None, author = None, description = None, observation_dtype = None, from_source = false))]
    #[allow(clippy::too_many_arguments)]
    fn from_episodes(
        env_id: &str,
        episodes: Vec<EpisodeArrays<'_>>,
        dataset_id: Option<String>,
        algorithm_name: Option<String>,
        author: Option<String>,
        description: Option<String>,
        observation_dtype: Option<&str>,
        from_source: bool,
    ) -> PyResult<Self> {
        let dtype = self::observation_dtype(observation_dtype)?;
        guard(|| {
            let env = bco_envs::make(env_id).map_err(to_py)?;
            let observation_space = env.observation_space().clone();
            let action_space = env.action_space().clone();
            if episodes.is_empty() {
                return Err(PyValueError::new_err("no episodes: give at least one"));
            }
            let obs_dim = observation_space.flat_dim();
            let (episodes, observations64): (Vec<_>, Vec<_>) = episodes
                .iter()
                .enumerate()
                .map(|(i, e)| e.episode(i, obs_dim, &action_space))
                .collect::<PyResult<Vec<_>>>()?
                .into_iter()
                .unzip();
            let dataset = Dataset {
                env_id: env_id.to_string(),
                observation_space,
                action_space,
                episodes,
                info: DatasetInfo {
                    dataset_id: dataset_id.unwrap_or_default(),
                    algorithm_name,
                    author,
                    description,
                },
            };
            let stored = match (dtype, &dataset.observation_space) {
                (ObservationDtype::Float64, Space::Box { .. }) => {
                    StoredDataset::with_float64_observations(dataset, observations64)
                        .map_err(to_py)?
                }
                _ => StoredDataset::from(dataset),
            };
            stored.validate().map_err(to_py)?;
            Ok(Self {
                stored,
                from_source,
            })
        })
    }

    /// Write the dataset as a Minari folder (`path/data/main_data.hdf5`, `metadata.json`),
    /// replacing what was there in one atomic step, its observations in their dtype. Its
    /// `dataset_id` is `dataset_id` where given; else its own, unless that names the source
    /// it was read from (or it has none): then bco's default, `bco/<env>-v0`. Returns the
    /// dataset as saved there.
    #[pyo3(signature = (path, dataset_id = None))]
    fn save(&self, py: Python<'_>, path: PathBuf, dataset_id: Option<String>) -> PyResult<Self> {
        guard(|| {
            let mut stored = self.stored.clone();
            let info = &mut stored.dataset.info;
            match dataset_id {
                Some(id) => info.dataset_id = id,
                None if self.from_source || info.dataset_id.is_empty() => {
                    info.dataset_id = bco_demos::minari::default_dataset_id(&stored.dataset.env_id)
                }
                None => {}
            }
            py.detach(|| bco_demos::minari::save(&stored, &path))
                .map_err(to_py)?;
            // What is now in `path`, whose id names it.
            Ok(Self {
                stored,
                from_source: true,
            })
        })
    }

    /// `"float32"` or `"float64"`: the observations' dtype, as stored.
    #[getter]
    fn observation_dtype(&self) -> &'static str {
        self.stored.observation_dtype().name()
    }

    #[getter]
    fn env_id(&self) -> &str {
        &self.dataset().env_id
    }

    #[getter]
    fn dataset_id(&self) -> &str {
        &self.dataset().info.dataset_id
    }

    #[getter]
    fn algorithm_name(&self) -> Option<&str> {
        self.dataset().info.algorithm_name.as_deref()
    }

    fn __len__(&self) -> usize {
        self.dataset().episodes.len()
    }

    #[getter]
    fn total_steps(&self) -> usize {
        self.dataset().total_steps()
    }

    #[getter]
    fn returns(&self) -> Vec<f64> {
        self.dataset().returns()
    }

    #[getter]
    fn is_labeled(&self) -> bool {
        self.dataset().is_labeled()
    }

    /// The observation-only version (the paper's `D_demo`).
    fn without_actions(&self) -> Self {
        Self {
            stored: self.stored.without_actions(),
            from_source: self.from_source,
        }
    }

    /// The first `n` episodes.
    fn head(&self, n: usize) -> PyResult<Self> {
        if n > self.dataset().episodes.len() {
            return Err(PyValueError::new_err(format!(
                "{n} episodes asked, the dataset has {}",
                self.dataset().episodes.len()
            )));
        }
        Ok(Self {
            stored: self.stored.head(n).map_err(to_py)?,
            from_source: self.from_source,
        })
    }

    /// Episode `i` as a dict of NumPy arrays: `observations` (T + 1, obs_dim) float32 or
    /// float64 (as stored),
    /// `actions` (T,) int64 or (T, act_dim) float32 or None, `rewards` (T,) float64,
    /// `terminations` and `truncations` (T,) bool, `seed`.
    fn episode<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyDict>> {
        let n = self.dataset().episodes.len();
        let e = self.dataset().episodes.get(i).ok_or_else(|| {
            pyo3::exceptions::PyIndexError::new_err(format!(
                "episode {i} of a dataset of {n} episodes"
            ))
        })?;
        let d = self.dataset().obs_dim();
        let to2 = |values: Vec<f32>, cols: usize| {
            let rows = values.len() / cols.max(1);
            Array2::from_shape_vec((rows, cols), values)
                .map_err(|e| PyValueError::new_err(e.to_string()))
        };
        let out = PyDict::new(py);
        match &self.stored.float64_observations {
            Some(all) => {
                let values = all[i].clone();
                let rows = values.len() / d.max(1);
                let array = Array2::from_shape_vec((rows, d), values)
                    .map_err(|e| PyValueError::new_err(e.to_string()))?;
                out.set_item("observations", array.into_pyarray(py))?
            }
            None => out.set_item(
                "observations",
                to2(e.observations.clone(), d)?.into_pyarray(py),
            )?,
        }
        match &e.actions {
            None => out.set_item("actions", py.None())?,
            Some(Actions::Discrete(a)) => out.set_item(
                "actions",
                a.iter()
                    .map(|&x| x as i64)
                    .collect::<Vec<_>>()
                    .into_pyarray(py),
            )?,
            Some(Actions::Continuous { dim, values }) => {
                out.set_item("actions", to2(values.clone(), *dim)?.into_pyarray(py))?
            }
        }
        out.set_item("rewards", e.rewards.clone().into_pyarray(py))?;
        out.set_item("terminations", e.terminations.clone().into_pyarray(py))?;
        out.set_item("truncations", e.truncations.clone().into_pyarray(py))?;
        out.set_item("seed", e.seed)?;
        Ok(out)
    }
}

/// What `bco demos collect` records ([`bco::collect::Collect`]): `episodes` episodes of the
/// policy `expert` (`random`, `scripted` or a policy file, an epsilon-expert with `epsilon` or
/// `noise_variance`) on `env`, on `threads` threads, with the GIL released; Ctrl-C stops it
/// after the episodes in flight with `KeyboardInterrupt`.
#[pyfunction]
#[pyo3(signature = (env, expert, episodes, seed, epsilon = None, noise_variance = None, dataset_id = None, threads = None))]
#[allow(clippy::too_many_arguments)]
pub fn collect(
    py: Python<'_>,
    env: String,
    expert: String,
    episodes: usize,
    seed: u64,
    epsilon: Option<f64>,
    noise_variance: Option<f64>,
    dataset_id: Option<String>,
    threads: Option<usize>,
) -> PyResult<DatasetCore> {
    guard(|| {
        let collect = bco::collect::Collect {
            env,
            expert,
            epsilon,
            noise_variance,
            episodes,
            seed,
            dataset_id,
        };
        let dataset = crate::train::interruptible_rollouts(py, threads, move |on_episode| {
            collect.run(on_episode)
        })?;
        Ok(DatasetCore {
            stored: StoredDataset::from(dataset),
            from_source: false,
        })
    })
}

/// Whether `path` holds a dataset ([`bco_demos::minari::holds_dataset`]): what
/// `bco.collect(out=...)` refuses to replace without `force`.
#[pyfunction]
pub fn holds_dataset(path: PathBuf) -> bool {
    bco_demos::minari::holds_dataset(&path)
}
