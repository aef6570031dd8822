//! Stable-Baselines' expert `.npz` (what `stable_baselines.gail.generate_expert_traj` saves
//! and `ExpertDataset` loads).
//!
//! # The arrays
//!
//! Stable-Baselines stores one row per step, episodes back to back, `N` rows in all:
//! - `obs` `(N, *obs_shape)` float32 (`(N, 1)` int64 for a `Discrete` observation space): the
//!   observation *before* each step's action;
//! - `actions` `(N, 1)` int64 for `Discrete`, `(N, *act_shape)` float32 for a `Box`;
//! - `rewards` `(N,)` float64;
//! - `episode_starts` `(N,)` bool, true on each episode's first row;
//! - `episode_returns` `(n_episodes,)` float64, each episode's undiscounted return.
//!
//! The format keeps no final observation, no terminated/truncated distinction and no seed.
//! [`save`] writes the five arrays above exactly so (an episode of `T` steps gives `T` rows:
//! observations `0 .. T-1`, all `T` actions and rewards), and adds arrays that Stable-Baselines
//! ignores, from which [`load`] rebuilds the dataset exactly:
//! - `bco_final_obs` `(n_episodes, *obs_shape)`: each episode's observation `T`;
//! - `bco_terminations`, `bco_truncations` `(N,)` bool;
//! - `bco_seeds` `(n_episodes,)` uint64 with `bco_seed_known` `(n_episodes,)` bool;
//! - `bco_meta` `(bytes,)` uint8: UTF-8 JSON `{"env_id", "dataset_id", "algorithm_name",
//!   "author", "description"}` (in Python: `json.loads(bytes(a))`).
//!
//! So `load(save(d)) == d`. A file without `bco_final_obs` (one Stable-Baselines wrote) is
//! read the only way it can be: an episode of `N_e` rows becomes `N_e - 1` steps with the
//! `N_e` stored observations, the last row's action and reward are dropped (its next
//! observation was never stored), no step is terminated, and the last step is truncated (the
//! episode is cut short there). Saving what was loaded so and loading it again gives the same
//! dataset: the file then carries `bco_final_obs`, and nothing more is dropped.
//!
//! An observation-only dataset is saved without `actions` (Stable-Baselines' loader then
//! refuses it, which is right: it has nothing to clone), and a file without `actions` loads
//! with `actions: None`. A dataset in which only some episodes have actions cannot be stored
//! in this format, nor can an episode of zero steps (it would have no row to start it).
//!
//! [`load`] is lenient about what Stable-Baselines variants write: any float width for `obs`,
//! `actions` (Box) and `rewards`, any integer width for discrete actions, `(N,)` or `(N, 1)`
//! for `rewards`, `episode_starts` and discrete actions, and a flattened `(N, dim)` for
//! multi-dimensional observations.

mod read;
mod write;

use serde::{Deserialize, Serialize};

use bco_envs::Space;

use crate::DatasetInfo;

pub use read::load;
pub use write::save;

/// What `bco_meta` holds.
#[derive(Serialize, Deserialize)]
pub(super) struct Meta {
    pub(super) env_id: String,
    #[serde(flatten)]
    pub(super) info: DatasetInfo,
}

/// The shape of one row of `obs`: `[1]` for a `Discrete` space (an int64 column), the
/// box's own shape otherwise.
pub(super) fn obs_row_shape(space: &Space) -> Vec<usize> {
    match space {
        Space::Discrete { .. } => vec![1],
        Space::Box { shape, .. } => shape.clone(),
    }
}
