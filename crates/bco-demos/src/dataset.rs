//! Demonstration datasets: episodes of observations with (optionally) their actions.
//!
//! An [`Episode`] holds `T + 1` observations and `T` of everything else, as Minari does. The
//! learner-facing operations are the paper's: [`Dataset::without_actions`] makes the
//! observation-only demonstrations `D_demo`, [`Dataset::split_labeled`] splits off the labeled
//! subset `D0`. Files: [`crate::minari`] (the default format) and [`crate::npz`].

use bco_envs::{Action, Space};
use serde::{Deserialize, Serialize};

use crate::DataError;

/// The actions of one episode, stored flat.
#[derive(Clone, Debug, PartialEq)]
pub enum Actions {
    /// One integer per step.
    Discrete(Vec<usize>),
    /// `dim` float32 values per step, row-major.
    Continuous { dim: usize, values: Vec<f32> },
}

impl Actions {
    /// Empty actions for a space.
    pub fn for_space(space: &Space) -> Self {
        match space {
            Space::Discrete { .. } => Actions::Discrete(Vec::new()),
            Space::Box { .. } => Actions::Continuous {
                dim: space.flat_dim(),
                values: Vec::new(),
            },
        }
    }

    /// Number of steps.
    pub fn len(&self) -> usize {
        match self {
            Actions::Discrete(a) => a.len(),
            Actions::Continuous { dim, values } => values.len() / (*dim).max(1),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The action at step `t`.
    pub fn get(&self, t: usize) -> Action {
        match self {
            Actions::Discrete(a) => Action::Discrete(a[t]),
            Actions::Continuous { dim, values } => {
                Action::Continuous(values[t * dim..(t + 1) * dim].to_vec())
            }
        }
    }

    /// Append an action of the matching kind (the caller checked it against the space).
    pub fn push(&mut self, action: &Action) {
        match (self, action) {
            (Actions::Discrete(a), Action::Discrete(x)) => a.push(*x),
            (Actions::Continuous { values, .. }, Action::Continuous(x)) => {
                values.extend_from_slice(x)
            }
            _ => panic!("action kind does not match the dataset's action space"),
        }
    }
}

/// One episode: `T + 1` observations, `T` actions (unless stripped), rewards and flags.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// The seed its reset used, where known.
    pub seed: Option<u64>,
    /// `(T + 1) * obs_dim` float32 values, row-major.
    pub observations: Vec<f32>,
    /// `None` for observation-only demonstrations.
    pub actions: Option<Actions>,
    pub rewards: Vec<f64>,
    pub terminations: Vec<bool>,
    pub truncations: Vec<bool>,
}

impl Episode {
    /// Number of steps `T`.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Undiscounted return.
    pub fn episode_return(&self) -> f64 {
        self.rewards.iter().sum()
    }

    /// Observation `t` (0 ..= T) of an episode whose observations have `obs_dim` components.
    pub fn observation(&self, t: usize, obs_dim: usize) -> &[f32] {
        &self.observations[t * obs_dim..(t + 1) * obs_dim]
    }
}

/// Descriptive metadata that travels with a dataset (Minari's `metadata.json` fields).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DatasetInfo {
    /// Minari's `dataset_id`, e.g. `mountaincar/expert-v0`.
    pub dataset_id: String,
    /// The policy that made it, e.g. `scripted epsilon-expert (epsilon 0.01)`.
    pub algorithm_name: Option<String>,
    pub author: Option<String>,
    pub description: Option<String>,
}

/// A set of demonstrations of one environment.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    /// The Gymnasium id of the environment the episodes come from.
    pub env_id: String,
    pub observation_space: Space,
    pub action_space: Space,
    pub episodes: Vec<Episode>,
    pub info: DatasetInfo,
}

impl Dataset {
    /// Observation components per step.
    pub fn obs_dim(&self) -> usize {
        self.observation_space.flat_dim()
    }

    /// Steps over all episodes.
    pub fn total_steps(&self) -> usize {
        self.episodes.iter().map(Episode::len).sum()
    }

    /// Each episode's return.
    pub fn returns(&self) -> Vec<f64> {
        self.episodes.iter().map(Episode::episode_return).collect()
    }

    /// Every episode has its actions.
    pub fn is_labeled(&self) -> bool {
        self.episodes.iter().all(|e| e.actions.is_some())
    }

    /// The observation-only version of this dataset (the paper's `D_demo`).
    pub fn without_actions(&self) -> Dataset {
        let mut out = self.clone();
        for e in &mut out.episodes {
            e.actions = None;
        }
        out
    }

    /// Split off the first `k` episodes, which keep their actions (the labeled set `D0`), from
    /// the rest, which keep them too so that label accuracy can be measured: call
    /// [`Dataset::without_actions`] on the second part before giving it to a learner.
    pub fn split_labeled(&self, k: usize) -> Result<(Dataset, Dataset), DataError> {
        if k > self.episodes.len() {
            return Err(DataError::TooFewEpisodes {
                wanted: k,
                have: self.episodes.len(),
            });
        }
        let mut labeled = self.clone();
        let rest = labeled.episodes.split_off(k);
        let unlabeled = Dataset {
            episodes: rest,
            ..self.clone_empty()
        };
        if let Some(i) = labeled.episodes.iter().position(|e| e.actions.is_none()) {
            return Err(DataError::MissingActions { episode: i });
        }
        Ok((labeled, unlabeled))
    }

    fn clone_empty(&self) -> Dataset {
        Dataset {
            env_id: self.env_id.clone(),
            observation_space: self.observation_space.clone(),
            action_space: self.action_space.clone(),
            episodes: Vec::new(),
            info: self.info.clone(),
        }
    }

    /// Check internal consistency: lengths, finite observations, actions in the action space.
    pub fn validate(&self) -> Result<(), DataError> {
        let d = self.obs_dim();
        for (i, e) in self.episodes.iter().enumerate() {
            let t = e.len();
            let bad = |what: String| DataError::Inconsistent { episode: i, what };
            if e.observations.len() != (t + 1) * d {
                return Err(bad(format!(
                    "{} observation values, expected (T+1)*{d} = {} for T = {t} steps",
                    e.observations.len(),
                    (t + 1) * d
                )));
            }
            if e.terminations.len() != t || e.truncations.len() != t {
                return Err(bad(format!(
                    "{} rewards but {} terminations and {} truncations",
                    t,
                    e.terminations.len(),
                    e.truncations.len()
                )));
            }
            if let Some(pos) = e.observations.iter().position(|x| !x.is_finite()) {
                return Err(DataError::NonFinite {
                    episode: i,
                    step: pos / d.max(1),
                    field: "observations",
                });
            }
            if let Some(pos) = e.rewards.iter().position(|x| !x.is_finite()) {
                return Err(DataError::NonFinite {
                    episode: i,
                    step: pos,
                    field: "rewards",
                });
            }
            if let Some(actions) = &e.actions {
                if actions.len() != t {
                    return Err(bad(format!("{} actions for {t} steps", actions.len())));
                }
                match (actions, &self.action_space) {
                    (Actions::Discrete(a), Space::Discrete { n }) => {
                        if let Some(s) = a.iter().position(|x| x >= n) {
                            return Err(bad(format!(
                                "action {} at step {s} is outside Discrete({n})",
                                a[s]
                            )));
                        }
                    }
                    (Actions::Continuous { dim, values }, Space::Box { .. }) => {
                        if *dim != self.action_space.flat_dim() {
                            return Err(bad(format!(
                                "actions of dimension {dim}, the action space has {}",
                                self.action_space.flat_dim()
                            )));
                        }
                        if let Some(pos) = values.iter().position(|x| !x.is_finite()) {
                            return Err(DataError::NonFinite {
                                episode: i,
                                step: pos / dim,
                                field: "actions",
                            });
                        }
                    }
                    _ => return Err(bad("action kind does not match the action space".into())),
                }
            }
        }
        Ok(())
    }

    /// Check that this dataset fits an environment: same id and spaces.
    pub fn check_env(&self, env: &dyn bco_envs::Env) -> Result<(), DataError> {
        let mismatch = |what: &str, ours: String, env_s: String| DataError::EnvMismatch {
            what: what.to_string(),
            dataset: ours,
            env: env_s,
            env_id: env.id().to_string(),
        };
        // A Python env's dataset may name it as Minari does (`MODULE:ID`), the run as bco does
        // (`py:MODULE:ID`).
        if bco_envs::gymnasium_name(&self.env_id) != bco_envs::gymnasium_name(env.id()) {
            return Err(mismatch(
                "environment id",
                self.env_id.clone(),
                env.id().to_string(),
            ));
        }
        if &self.observation_space != env.observation_space() {
            return Err(mismatch(
                "observation space",
                self.observation_space.describe(),
                env.observation_space().describe(),
            ));
        }
        if &self.action_space != env.action_space() {
            return Err(mismatch(
                "action space",
                self.action_space.describe(),
                env.action_space().describe(),
            ));
        }
        Ok(())
    }
}

/// The element type of a dataset's Box observations in its file, as Gymnasium names a Box's
/// `dtype`: bco's own envs give float32, Gymnasium's MuJoCo envs float64.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObservationDtype {
    #[default]
    Float32,
    Float64,
}

impl ObservationDtype {
    /// NumPy's name: `float32`, `float64`.
    pub fn name(self) -> &'static str {
        match self {
            ObservationDtype::Float32 => "float32",
            ObservationDtype::Float64 => "float64",
        }
    }
}

/// A [`Dataset`] with its observations as its file holds them. Learners compute in float32:
/// they take [`StoredDataset::dataset`], whose observations are the file's cast to float32
/// (rounded to nearest) where the file's are float64. The float64 values themselves are kept,
/// so that a dataset saved back ([`crate::minari::save`]) holds the numbers and the dtype it
/// was read with.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredDataset {
    /// The dataset learners take.
    pub dataset: Dataset,
    /// Each episode's `(T + 1) * obs_dim` observations as float64, where the file's are
    /// float64; `None` for float32 ones (and Discrete observation spaces).
    pub float64_observations: Option<Vec<Vec<f64>>>,
    /// The file's `env_spec` (Gymnasium's `EnvSpec.to_json()`), written back for an env this
    /// process has no spec of (Gymnasium's Reacher-v5, a user's env), so that Minari's
    /// `recover_environment()` still makes it.
    pub env_spec: Option<String>,
}

impl From<Dataset> for StoredDataset {
    fn from(dataset: Dataset) -> Self {
        StoredDataset {
            dataset,
            float64_observations: None,
            env_spec: None,
        }
    }
}

impl StoredDataset {
    /// A dataset whose observations are `observations` (one `(T + 1) * obs_dim` vector per
    /// episode of `dataset`, float64), `dataset`'s own replaced by their float32 casts.
    pub fn with_float64_observations(
        mut dataset: Dataset,
        observations: Vec<Vec<f64>>,
    ) -> Result<Self, DataError> {
        if observations.len() != dataset.episodes.len() {
            return Err(DataError::Inconsistent {
                episode: observations.len().min(dataset.episodes.len()),
                what: format!(
                    "{} episodes of float64 observations for {} episodes",
                    observations.len(),
                    dataset.episodes.len()
                ),
            });
        }
        for (i, (e, obs)) in dataset.episodes.iter_mut().zip(&observations).enumerate() {
            // A float64 too large for float32 would become infinite: refused by name, not
            // passed to a learner as infinity.
            if let Some(pos) = obs
                .iter()
                .position(|x| x.is_finite() && !(*x as f32).is_finite())
            {
                let d = (obs.len() / (e.len() + 1)).max(1);
                return Err(DataError::Inconsistent {
                    episode: i,
                    what: format!(
                        "observation {} at step {} is {}, beyond float32's range, which \
                         bco's learners compute in",
                        pos % d,
                        pos / d,
                        obs[pos]
                    ),
                });
            }
            e.observations = obs.iter().map(|&x| x as f32).collect();
        }
        Ok(StoredDataset {
            dataset,
            float64_observations: Some(observations),
            env_spec: None,
        })
    }

    /// The dtype of the observations as stored.
    pub fn observation_dtype(&self) -> ObservationDtype {
        if self.float64_observations.is_some() {
            ObservationDtype::Float64
        } else {
            ObservationDtype::Float32
        }
    }

    /// The observation-only version (the paper's `D_demo`), in the same dtype.
    pub fn without_actions(&self) -> StoredDataset {
        StoredDataset {
            dataset: self.dataset.without_actions(),
            float64_observations: self.float64_observations.clone(),
            env_spec: self.env_spec.clone(),
        }
    }

    /// The first `n` episodes.
    pub fn head(&self, n: usize) -> Result<StoredDataset, DataError> {
        if n > self.dataset.episodes.len() {
            return Err(DataError::TooFewEpisodes {
                wanted: n,
                have: self.dataset.episodes.len(),
            });
        }
        let mut out = self.clone();
        out.dataset.episodes.truncate(n);
        if let Some(obs) = &mut out.float64_observations {
            obs.truncate(n);
        }
        Ok(out)
    }

    /// [`Dataset::validate`], and float64 observations that are those the dataset's float32
    /// ones were cast from.
    pub fn validate(&self) -> Result<(), DataError> {
        self.dataset.validate()?;
        if let Some(all) = &self.float64_observations {
            for (i, (e, obs)) in self.dataset.episodes.iter().zip(all).enumerate() {
                let cast = obs.len() == e.observations.len()
                    && obs
                        .iter()
                        .zip(&e.observations)
                        .all(|(&x, &y)| (x as f32).to_bits() == y.to_bits());
                if !cast {
                    return Err(DataError::Inconsistent {
                        episode: i,
                        what: "float64 observations that are not those of the float32 ones".into(),
                    });
                }
            }
            if all.len() != self.dataset.episodes.len() {
                return Err(DataError::Inconsistent {
                    episode: all.len().min(self.dataset.episodes.len()),
                    what: "float64 observations of another number of episodes".into(),
                });
            }
        }
        Ok(())
    }
}
