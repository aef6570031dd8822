//! Datasets in Minari 0.5's HDF5 layout, readable by Python's `minari` and written by it.
//!
//! A dataset directory `DIR` holds `DIR/data/main_data.hdf5` and `DIR/data/metadata.json`,
//! as `minari.DataCollector.create_dataset` leaves them under `MINARI_DATASETS_PATH/<id>/`:
//! Python opens it with `minari.MinariDataset("DIR/data")`, or with `minari.load_dataset(id)`
//! when `DIR` is `MINARI_DATASETS_PATH/<dataset_id>`. [`load`] also accepts the `data` folder
//! itself.
//!
//! # `main_data.hdf5`
//!
//! One group `episode_{i}` per episode, `i = 0 .. total_episodes`, with
//! - attributes `id` (int64), `total_steps` (int64), `seed` (int64, only where known; uint64
//!   for a seed above `i64::MAX`) and, for episodes with at least one step, the statistics
//!   Minari's `EpisodeMetadataCallback` adds: `rewards_sum`, `rewards_mean`, `rewards_std`
//!   (population), `rewards_max`, `rewards_min` (float64);
//! - datasets, chunked and resizable along the first axis as h5py makes them:
//!   `observations` `(T+1, *obs_shape)` float32 (`(T+1,)` int64 for a `Discrete` observation
//!   space), `actions` `(T,)` int64 for `Discrete` or `(T, *act_shape)` float32 for a `Box`,
//!   `rewards` `(T,)` float64, `terminations` and `truncations` `(T,)` bool (HDF5 enum
//!   `FALSE = 0, TRUE = 1` on int8, as h5py writes numpy booleans);
//! - an empty group `infos` (the classic-control envs report no info keys).
//!
//! **Observation-only episodes.** Minari's reader indexes `episode["actions"]` unconditionally,
//! so an episode without it cannot be opened by Python at all. Such an episode therefore gets a
//! placeholder `actions` dataset of the usual shape and dtype, filled with `-1` (Discrete: never
//! a valid action) or NaN (Box), and the group attribute `bco_observation_only = True`.
//! [`load`] returns `actions: None` for an episode with that attribute, for one whose actions
//! are all such placeholders (Minari's `combine_datasets` copies episodes without their
//! attributes), and for one with no `actions` dataset at all.
//!
//! # `metadata.json`
//!
//! The fields Minari 0.5.4 writes, in its order, with Python's `json.dumps` separators:
//! `total_episodes`, `total_steps`, `data_format` (`"hdf5"`), `jpeg_encoding` (`false`: nothing
//! here is an image), `observation_space` and `action_space` (each a JSON *string* in
//! `minari.serialization.serialize_space`'s form, unbounded box bounds as Python's `Infinity`
//! tokens), `env_spec` (a JSON string, Gymnasium's `EnvSpec.to_json()` for the registered
//! env), `dataset_size` (MB, one decimal), `dataset_id`, `author` (a list), `algorithm_name`,
//! `description` (each only where set) and `minari_version` (`"0.5.4"`). The env id is read
//! back from `env_spec`; [`load`] accepts Python's `NaN`/`Infinity`/`-Infinity` tokens anywhere.
//!
//! `dataset_id` must be a Minari id, `(namespace/)name-vN` (Minari's `dataset.spec` fails on
//! anything else); an empty one is written as `bco/<env name, lowercase>-v0`, e.g.
//! `bco/mountaincar-v0`.
//!
//! # Loading
//!
//! The env id comes from `env_spec` and must be registered in `bco_envs`. The spaces are the
//! metadata's (the env's where the metadata has none); their kind and shape (and a
//! `Discrete`'s `n`) must be the registered env's, their bounds are kept as written. Every
//! dataset's shape and dtype is checked against them, `total_episodes`/`total_steps` against
//! the file, and the result with [`Dataset::validate`](crate::Dataset::validate). Unknown metadata fields (Minari's
//! `code_permalink`, `combined_datasets`, `ref_*_score`, ...), `infos` and `options` are
//! ignored.
//!
//! # Code
//!
//! This file holds the layout both directions share (the file names, the checks of a
//! dataset's spaces against its env); `read.rs` loads, `write.rs` saves, `swap.rs` makes a save
//! one atomic step (the new `data` folder is written aside as `DIR/.data.<random>.tmp` and
//! swapped in by renames, the old one passing through `DIR/.data.old`; a load repairs what a
//! killed save left, and finds the old dataset or the new one, complete), `space.rs` is Minari's
//! space serialization both ways and `pyjson.rs` Python's JSON dialect.

use bco_envs::{Env, Space};

use crate::DataError;

pub(crate) mod pyjson;
mod read;
mod space;
mod swap;
mod write;

pub use read::load;
pub use space::{deserialize_space, serialize_space};
pub use swap::OLD_DIR;
pub use write::{env_spec_json, save};

/// The folder inside a dataset directory that holds the files.
pub const DATA_DIR: &str = "data";
/// The HDF5 file's name, as Minari names it.
pub const MAIN_FILE: &str = "main_data.hdf5";
/// The metadata file's name.
pub const METADATA_FILE: &str = "metadata.json";
/// The Minari version whose layout is written (and stored as `minari_version`).
pub const MINARI_VERSION: &str = "0.5.4";
/// The episode attribute that marks placeholder actions.
pub const OBSERVATION_ONLY_ATTR: &str = "bco_observation_only";

/// A space's shape: `[]` for a `Discrete`.
fn space_shape(space: &Space) -> Vec<usize> {
    match space {
        Space::Discrete { .. } => Vec::new(),
        Space::Box { shape, .. } => shape.clone(),
    }
}

/// Same kind and shape (and, for `Discrete`, the same `n`): bounds may differ.
fn same_layout(a: &Space, b: &Space) -> bool {
    match (a, b) {
        (Space::Discrete { n: x }, Space::Discrete { n: y }) => x == y,
        (Space::Box { shape: x, .. }, Space::Box { shape: y, .. }) => x == y,
        _ => false,
    }
}

fn check_layout(what: &str, ours: &Space, env: &Space, env_id: &str) -> Result<(), DataError> {
    if same_layout(ours, env) {
        Ok(())
    } else {
        Err(DataError::EnvMismatch {
            what: what.to_string(),
            dataset: ours.describe(),
            env: env.describe(),
            env_id: env_id.to_string(),
        })
    }
}

/// Both spaces of a dataset have `env`'s layout (see [`same_layout`]), observation space first.
fn check_spaces(
    observation_space: &Space,
    action_space: &Space,
    env: &dyn Env,
    env_id: &str,
) -> Result<(), DataError> {
    check_layout(
        "observation space",
        observation_space,
        env.observation_space(),
        env_id,
    )?;
    check_layout("action space", action_space, env.action_space(), env_id)
}
