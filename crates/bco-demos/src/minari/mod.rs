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
//! - datasets, chunked and resizable along the first axis as h5py makes them, each with the
//!   Fletcher32 filter (see Checksums below):
//!   `observations` `(T+1, *obs_shape)` float32, or float64 for a [`StoredDataset`](crate::StoredDataset) of
//!   float64 observations (`(T+1,)` int64 for a `Discrete` observation space), `actions`
//!   `(T,)` int64 for `Discrete` or `(T, *act_shape)` float32 for a `Box`,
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
//! For an env this process has no spec of (Gymnasium's Reacher-v5, a user's env), a
//! [`StoredDataset`](crate::StoredDataset) read from a file writes back that file's `env_spec`, which
//! `recover_environment()` makes the env from.
//!
//! bco adds one key, `bco_sha256` (Minari keeps keys it does not know, and ignores them):
//! `{"main_data.hdf5": <hex SHA-256 of the whole file>, "total_episodes", "total_steps": the
//! counts it was written with, "metadata": <hex SHA-256 of the metadata's fields, below>}`.
//! The metadata's digest is over the compact JSON array of the values of
//! [`CHECKED_FIELDS`], in that order (`null` for an absent one), as `serde_json` writes them
//! after parsing the file: every field [`load`] reads but the counts (checked against
//! `main_data.hdf5` instead). Values, not text: the digest survives Minari writing the file
//! again (`update_metadata` uses `json.dump`; appending episodes changes the counts and
//! `dataset_size`).
//!
//! `dataset_id` must be a Minari id, `(namespace/)name-vN` (Minari's `dataset.spec` fails on
//! anything else); an empty one is written as `bco/<env name, lowercase>-v0`, e.g.
//! `bco/mountaincar-v0`.
//!
//! # Loading
//!
//! The env id comes from `env_spec`. The spaces are the metadata's (the env's where the
//! metadata has none); where the env is registered in `bco_envs`, their kind and shape (and a
//! `Discrete`'s `n`) must be its, their bounds are kept as written. A Box space may be float32
//! or float64 (every Gymnasium MuJoCo env's observations; float64 actions are read as
//! float32); integer datasets of any width are read as int64. [`read`] keeps float64
//! observations exactly (a [`StoredDataset`](crate::StoredDataset)), beside their float32 casts, which learners take
//! ([`load`] returns those alone); [`save`] of a `StoredDataset` writes them back as float64.
//! Every dataset's shape and dtype is checked against the spaces, `total_episodes`/
//! `total_steps` against the file, and the result with
//! [`Dataset::validate`](crate::Dataset::validate). Unknown metadata fields (Minari's
//! `code_permalink`, `combined_datasets`, `ref_*_score`, ...), `infos` and `options` are
//! ignored.
//!
//! A file without bco's checksum is parsed by libhdf5 however it is damaged, so what it
//! reports is checked before anything is read: each episode's length against what is left of
//! `total_steps` (a damaged shape can ask for terabytes), every element type against HDF5's
//! standard ones (a damaged float type converts into other numbers where h5py refuses the
//! file), each chunk's record in the chunk index (inside the file, every chunk of the extent
//! there, and at least Fletcher32's 4 bytes long: libhdf5's Fletcher32 filter, h5py's too,
//! crashes on a shorter one), flags against 0 and 1 (h5py's bool enum is read into a byte, not into a Rust
//! `bool`), and the group's links as listed (a damaged `actions` name is not read as an
//! observation-only episode). `tests/corruption.rs` flips every byte of a file Minari wrote
//! and compares each load with what h5py reads, and flips bytes of a file bco wrote with its
//! checksum removed.
//!
//! # Checksums
//!
//! Every dataset is written chunked with HDF5's Fletcher32 filter (a checksum per chunk,
//! which libhdf5, h5py and Minari verify on every read, whoever wrote the file). That covers
//! the numbers, not HDF5's own structures, and libhdf5 can crash on a damaged structure; so
//! where `metadata.json` has `bco_sha256`, [`load`] checks, before libhdf5 opens the file:
//! - the metadata's digest (once the file parses as JSON): a mismatch is
//!   [`DataError::Corrupt`] naming `metadata.json`;
//! - when the metadata's counts are the recorded ones, the file's SHA-256: a mismatch is
//!   [`DataError::Corrupt`] naming `main_data.hdf5`, which is then not parsed at all.
//!
//! Counts other than the recorded ones mean another writer changed the dataset (Minari's
//! `DataCollector` appending episodes rewrites the counts and keeps the key): the file is then
//! read unchecked, as every dataset without the key is (Python's, and bco's before it had
//! checksums). A dataset edited on purpose loads again once the key is removed.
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

mod metadata;
pub(crate) mod pyjson;
mod read;
mod space;
mod swap;
mod write;

pub use read::{load, read};
pub use space::{deserialize_space, serialize_space};
pub use swap::OLD_DIR;
pub use write::{ToSave, default_dataset_id, env_spec_json, save};

/// Whether `dir` holds a dataset: `data/main_data.hdf5`, or a save killed between its two
/// renames, which leaves it in `.data.old` (the next load puts it back): a dataset all the
/// same. What `bco demos collect` refuses to replace without `--force`, and a sweep's input
/// that is there.
pub fn holds_dataset(dir: &std::path::Path) -> bool {
    [DATA_DIR, OLD_DIR]
        .iter()
        .any(|d| dir.join(d).join(MAIN_FILE).exists())
}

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
/// bco's checksum key in `metadata.json` (see the module documentation).
pub const CHECKSUM_KEY: &str = "bco_sha256";
/// The `metadata.json` fields whose values the checksum's `"metadata"` digest covers, in order.
pub const CHECKED_FIELDS: [&str; 8] = [
    "data_format",
    "env_spec",
    "observation_space",
    "action_space",
    "dataset_id",
    "author",
    "algorithm_name",
    "description",
];

/// The digest of a parsed `metadata.json`'s [`CHECKED_FIELDS`] (see the module documentation).
fn metadata_digest(metadata: &serde_json::Map<String, serde_json::Value>) -> String {
    let values: Vec<serde_json::Value> = CHECKED_FIELDS
        .iter()
        .map(|k| metadata.get(*k).cloned().unwrap_or(serde_json::Value::Null))
        .collect();
    let text = serde_json::Value::Array(values).to_string();
    crate::checksum::sha256_hex(text.as_bytes())
}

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
