//! Saving a [`Dataset`] as Minari's `main_data.hdf5` and `metadata.json`, swapped in whole.

use std::io::Write;
use std::path::Path;

use bco_envs::{EnvError, EnvSpec, Space};

use super::space::{serialize_space, serialize_space_as};
use super::{
    CHECKSUM_KEY, DATA_DIR, MAIN_FILE, METADATA_FILE, MINARI_VERSION, OBSERVATION_ONLY_ATTR,
    check_spaces, metadata_digest, pyjson, space_shape, swap,
};
use crate::checksum::sha256_file;
use crate::{Actions, DataError, Dataset, Episode, ObservationDtype, StoredDataset, failpoint};

/// What [`save`] writes: a [`Dataset`] (float32 observations, as bco's envs give them) or a
/// [`StoredDataset`] (its observations in their own dtype).
#[derive(Clone, Copy, Debug)]
pub enum ToSave<'a> {
    Float32(&'a Dataset),
    Stored(&'a StoredDataset),
}

impl<'a> From<&'a Dataset> for ToSave<'a> {
    fn from(dataset: &'a Dataset) -> Self {
        ToSave::Float32(dataset)
    }
}

impl<'a> From<&'a StoredDataset> for ToSave<'a> {
    fn from(stored: &'a StoredDataset) -> Self {
        ToSave::Stored(stored)
    }
}

impl ToSave<'_> {
    fn dataset(&self) -> &Dataset {
        match self {
            ToSave::Float32(d) => d,
            ToSave::Stored(s) => &s.dataset,
        }
    }

    fn float64_observations(&self) -> Option<&[Vec<f64>]> {
        match self {
            ToSave::Float32(_) => None,
            ToSave::Stored(s) => s.float64_observations.as_deref(),
        }
    }

    fn observation_dtype(&self) -> ObservationDtype {
        match self {
            ToSave::Float32(_) => ObservationDtype::Float32,
            ToSave::Stored(s) => s.observation_dtype(),
        }
    }

    /// The `env_spec` to write for an env this process has no spec of: the file's, where the
    /// dataset was read from one.
    fn env_spec(&self) -> Option<&str> {
        match self {
            ToSave::Float32(_) => None,
            ToSave::Stored(s) => s.env_spec.as_deref(),
        }
    }

    fn validate(&self) -> Result<(), DataError> {
        match self {
            ToSave::Float32(d) => d.validate(),
            ToSave::Stored(s) => s.validate(),
        }
    }
}

/// Write `dataset` to `dir` (`dir/data/main_data.hdf5` and `dir/data/metadata.json`),
/// replacing the whole `data` folder in one atomic step.
///
/// Both files are written in full to a new folder beside `data` and `fsync`ed, which is then
/// swapped in by renames (see `swap.rs`): killed at any instant, a save leaves the previous
/// dataset or the new one, complete, and the next save or [`load`](super::load) removes what it
/// left. Anything else in `dir/data` does not survive a save.
///
/// A [`StoredDataset`] of float64 observations is written as float64, with a float64
/// `observation_space`: what Minari's `recover_environment()` gives for Gymnasium's MuJoCo
/// envs.
pub fn save<'a>(dataset: impl Into<ToSave<'a>>, dir: &Path) -> Result<(), DataError> {
    let to_save: ToSave<'a> = dataset.into();
    to_save.validate()?;
    let dataset = to_save.dataset();
    // An env this process cannot make (a user's env recorded elsewhere): the dataset's own
    // spaces stand.
    let spec = match bco_envs::spec(&dataset.env_id) {
        Ok(spec) => Some(spec),
        Err(EnvError::UnknownEnv { .. } | EnvError::Unavailable { .. }) => None,
        Err(e) => return Err(e.into()),
    };
    if let Some(spec) = spec {
        check_spaces(
            &dataset.observation_space,
            &dataset.action_space,
            spec.make()?.as_ref(),
            spec.id,
        )?;
    }
    // Errors name the files as they will be called, not their temporary names.
    let data_dir = dir.join(DATA_DIR);
    let h5_path = data_dir.join(MAIN_FILE);
    let md_path = data_dir.join(METADATA_FILE);
    let dataset_id = if dataset.info.dataset_id.is_empty() {
        default_dataset_id(&dataset.env_id)
    } else {
        dataset.info.dataset_id.clone()
    };
    if let Err(why) = check_dataset_id(&dataset_id) {
        return Err(write_error(&md_path, why));
    }
    swap::replace(dir, |temp| {
        let h5_temp = temp.join(MAIN_FILE);
        write_hdf5(dataset, to_save.float64_observations(), &h5_temp)
            .map_err(|e| write_error(&h5_path, e))?;
        sync_file(&h5_temp).map_err(|e| write_error(&h5_path, e))?;
        failpoint::hit("minari save: main_data.hdf5 written aside");
        let h5_bytes = std::fs::metadata(&h5_temp)
            .map_err(|e| write_error(&h5_path, e))?
            .len();
        // The file as it is on disk: what a load will hash.
        let h5_sha256 = sha256_file(&h5_temp).map_err(|e| write_error(&h5_path, e))?;
        // Minari's `dataset_size` counts every file in the data folder, metadata.json too.
        let dtype = to_save.observation_dtype();
        let env_spec = match (spec, to_save.env_spec()) {
            (None, Some(read)) => read.to_string(),
            _ => env_spec_json(&dataset.env_id, spec),
        };
        let draft = metadata_json(dataset, dtype, &env_spec, &dataset_id, 0.0, &h5_sha256)
            .map_err(|e| write_error(&md_path, e))?;
        let mb = (h5_bytes as f64 + draft.len() as f64) / 1e6;
        let size_mb = (mb * 10.0).round() / 10.0;
        let text = metadata_json(dataset, dtype, &env_spec, &dataset_id, size_mb, &h5_sha256)
            .map_err(|e| write_error(&md_path, e))?;
        write_file(&temp.join(METADATA_FILE), text.as_bytes())
            .map_err(|e| write_error(&md_path, e))?;
        failpoint::hit("minari save: metadata.json written aside");
        Ok(())
    })
}

/// `fsync` the file at `path`.
fn sync_file(path: &Path) -> std::io::Result<()> {
    std::fs::File::open(path)?.sync_all()
}

fn write_file(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut file = std::fs::File::create(path)?;
    file.write_all(bytes)?;
    file.sync_all()
}

fn write_error(path: &Path, why: impl ToString) -> DataError {
    DataError::Write {
        path: path.to_path_buf(),
        why: why.to_string(),
    }
}

/// The id used when a dataset has none: `bco/<env name, lowercase>-v0`.
pub fn default_dataset_id(env_id: &str) -> String {
    let env_id = bco_envs::gymnasium_name(env_id);
    let name = env_id.rsplit_once("-v").map_or(env_id, |(n, _)| n);
    let name: String = name
        .chars()
        .map(|c| {
            if c.is_alphanumeric() || c == '-' || c == '_' {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    format!("bco/{name}-v0")
}

/// Minari's `parse_dataset_id`: `(namespace/)name-vN`, `\w`, `-` and `_` only.
fn check_dataset_id(id: &str) -> Result<(), String> {
    let bad = |what: &str| {
        Err(format!(
            "dataset_id `{id}` is not a Minari id ({what}); use `(namespace/)name-vN`, e.g. `mountaincar/expert-v0`"
        ))
    };
    let word = |c: char| c.is_alphanumeric() || c == '_' || c == '-';
    let Some((rest, version)) = id.rsplit_once("-v") else {
        return bad("no `-vN` version suffix");
    };
    if version.is_empty() || !version.chars().all(|c| c.is_ascii_digit()) {
        return bad("no `-vN` version suffix");
    }
    let (namespace, name) = match rest.rsplit_once('/') {
        Some((ns, name)) => (Some(ns), name),
        None => (None, rest),
    };
    if name.is_empty() || !name.chars().all(word) {
        return bad("the name may use only letters, digits, `-` and `_`");
    }
    if let Some(ns) = namespace {
        let ok = ns.chars().count() >= 2
            && ns.chars().all(|c| word(c) || c == '/')
            && !ns.starts_with('/')
            && !ns.ends_with('/');
        if !ok {
            return bad("malformed namespace");
        }
    }
    Ok(())
}

fn write_hdf5(
    dataset: &Dataset,
    float64_observations: Option<&[Vec<f64>]>,
    path: &Path,
) -> hdf5::Result<()> {
    let file = hdf5::File::create(path)?;
    for (i, episode) in dataset.episodes.iter().enumerate() {
        let obs64 = float64_observations
            .and_then(|o| o.get(i))
            .map(Vec::as_slice);
        write_episode(&file, i, episode, obs64, dataset)?;
    }
    file.flush()?;
    file.close()
}

fn scalar_attr<T: hdf5::H5Type>(group: &hdf5::Group, name: &str, value: T) -> hdf5::Result<()> {
    group.new_attr::<T>().create(name)?.write_scalar(&value)
}

/// Create a dataset shaped `(rows, *inner)`, chunked and resizable along the first axis as
/// h5py's `create_dataset(..., chunks=True, maxshape=(None, ...), fletcher32=True)` makes it
/// (each chunk with HDF5's Fletcher32 checksum, which every reader verifies), and fill it.
fn array<T: hdf5::H5Type>(
    group: &hdf5::Group,
    name: &str,
    rows: usize,
    inner: &[usize],
    values: &[T],
) -> hdf5::Result<()> {
    let mut extents = vec![hdf5::Extent::resizable(rows)];
    extents.extend(inner.iter().map(|&d| hdf5::Extent::fixed(d)));
    let row_len: usize = inner.iter().product::<usize>().max(1);
    let chunk_rows = rows.clamp(1, (65_536 / row_len).max(1));
    let mut chunk = vec![chunk_rows];
    chunk.extend(inner.iter().map(|&d| d.max(1)));
    let ds = group
        .new_dataset::<T>()
        .chunk(chunk)
        .fletcher32()
        .shape(hdf5::SimpleExtents::from_vec(extents))
        .create(name)?;
    ds.write_raw(values)
}

fn write_episode(
    file: &hdf5::File,
    i: usize,
    episode: &Episode,
    observations64: Option<&[f64]>,
    dataset: &Dataset,
) -> hdf5::Result<()> {
    let t = episode.len();
    let group = file.create_group(&format!("episode_{i}"))?;
    scalar_attr(&group, "id", i as i64)?;
    if let Some(seed) = episode.seed {
        match i64::try_from(seed) {
            Ok(s) => scalar_attr(&group, "seed", s)?,
            Err(_) => scalar_attr(&group, "seed", seed)?,
        }
    }
    scalar_attr(&group, "total_steps", t as i64)?;
    if t > 0 {
        let r = &episode.rewards;
        let sum: f64 = r.iter().sum();
        let mean = sum / t as f64;
        let var = r.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / t as f64;
        let max = r.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let min = r.iter().copied().fold(f64::INFINITY, f64::min);
        scalar_attr(&group, "rewards_sum", sum)?;
        scalar_attr(&group, "rewards_mean", mean)?;
        scalar_attr(&group, "rewards_std", var.sqrt())?;
        scalar_attr(&group, "rewards_max", max)?;
        scalar_attr(&group, "rewards_min", min)?;
    }

    match &dataset.observation_space {
        Space::Box { shape, .. } => match observations64 {
            Some(obs) => array(&group, "observations", t + 1, shape, obs)?,
            None => array(&group, "observations", t + 1, shape, &episode.observations)?,
        },
        Space::Discrete { .. } => {
            let obs: Vec<i64> = episode.observations.iter().map(|&x| x as i64).collect();
            array(&group, "observations", t + 1, &[], &obs)?;
        }
    }

    let act_shape = space_shape(&dataset.action_space);
    match &episode.actions {
        Some(Actions::Discrete(a)) => {
            let a: Vec<i64> = a.iter().map(|&x| x as i64).collect();
            array(&group, "actions", t, &[], &a)?;
        }
        Some(Actions::Continuous { values, .. }) => {
            array(&group, "actions", t, &act_shape, values)?;
        }
        None => {
            match &dataset.action_space {
                Space::Discrete { .. } => array(&group, "actions", t, &[], &vec![-1i64; t])?,
                Space::Box { .. } => {
                    let n = t * dataset.action_space.flat_dim();
                    array(&group, "actions", t, &act_shape, &vec![f32::NAN; n])?
                }
            }
            scalar_attr(&group, OBSERVATION_ONLY_ATTR, true)?;
        }
    }
    array(&group, "rewards", t, &[], &episode.rewards)?;
    array(&group, "terminations", t, &[], &episode.terminations)?;
    array(&group, "truncations", t, &[], &episode.truncations)?;
    group.create_group("infos")?;
    Ok(())
}

/// `metadata.json`'s text, bco's checksum key last (see `mod.rs`).
fn metadata_json(
    dataset: &Dataset,
    observation_dtype: ObservationDtype,
    env_spec: &str,
    dataset_id: &str,
    size_mb: f64,
    h5_sha256: &str,
) -> Result<String, String> {
    let mut fields: Vec<(&str, String)> = vec![
        ("total_episodes", dataset.episodes.len().to_string()),
        ("total_steps", dataset.total_steps().to_string()),
        ("data_format", pyjson::string("hdf5")),
        ("jpeg_encoding", "false".to_string()),
        (
            "observation_space",
            pyjson::string(&serialize_space_as(
                &dataset.observation_space,
                observation_dtype,
            )),
        ),
        (
            "action_space",
            pyjson::string(&serialize_space(&dataset.action_space)),
        ),
        ("env_spec", pyjson::string(env_spec)),
        ("dataset_size", pyjson::float(size_mb)),
        ("dataset_id", pyjson::string(dataset_id)),
    ];
    let info = &dataset.info;
    if let Some(author) = &info.author {
        fields.push(("author", format!("[{}]", pyjson::string(author))));
    }
    if let Some(algorithm) = &info.algorithm_name {
        fields.push(("algorithm_name", pyjson::string(algorithm)));
    }
    if let Some(description) = &info.description {
        fields.push(("description", pyjson::string(description)));
    }
    fields.push(("minari_version", pyjson::string(MINARI_VERSION)));
    // The digest of the fields as a load parses them back.
    let parsed: serde_json::Value =
        serde_json::from_str(&pyjson::sanitize(&pyjson::object(&fields)))
            .map_err(|e| format!("metadata does not parse back: {e}"))?;
    let parsed = parsed
        .as_object()
        .ok_or("metadata does not parse back as an object")?;
    let checksum = pyjson::object(&[
        (MAIN_FILE, pyjson::string(h5_sha256)),
        ("total_episodes", dataset.episodes.len().to_string()),
        ("total_steps", dataset.total_steps().to_string()),
        ("metadata", pyjson::string(&metadata_digest(parsed))),
    ]);
    fields.push((CHECKSUM_KEY, checksum));
    Ok(pyjson::object(&fields))
}

/// Gymnasium's `EnvSpec.to_json()` for env `env_id`, key for key, from its spec where this
/// process has one. The id is Gymnasium's: a Python env's `py:` is dropped (`py:MODULE:ID`
/// becomes `MODULE:ID`, which `gym.make` takes).
pub fn env_spec_json(env_id: &str, spec: Option<&EnvSpec>) -> String {
    let null = || "null".to_string();
    let gym_id = env_id
        .strip_prefix(bco_envs::PYTHON_PREFIX)
        .unwrap_or(env_id);
    pyjson::object(&[
        ("id", pyjson::string(gym_id)),
        (
            "entry_point",
            spec.map_or_else(null, |s| pyjson::string(s.gym_entry_point)),
        ),
        (
            "reward_threshold",
            spec.and_then(|s| s.reward_threshold)
                .map_or_else(null, pyjson::float),
        ),
        ("nondeterministic", "false".to_string()),
        (
            "max_episode_steps",
            spec.map_or_else(null, |s| s.max_episode_steps.to_string()),
        ),
        ("order_enforce", "true".to_string()),
        ("disable_env_checker", "false".to_string()),
        (
            "kwargs",
            spec.map_or_else(|| "{}".to_string(), |s| s.kwargs()),
        ),
        ("additional_wrappers", "[]".to_string()),
        (
            "vector_entry_point",
            vector_entry_point(env_id).map_or_else(null, pyjson::string),
        ),
    ])
}

/// Gymnasium's `vector_entry_point`s, which `bco_envs::EnvSpec` does not carry.
fn vector_entry_point(env_id: &str) -> Option<&'static str> {
    match env_id {
        "CartPole-v1" => Some("gymnasium.envs.classic_control.cartpole:CartPoleVectorEnv"),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_python_envs_default_dataset_id_is_named_by_its_gymnasium_id() {
        assert_eq!(
            default_dataset_id("py:my_robot:MyRobot-v0"),
            "bco/myrobot-v0"
        );
        assert_eq!(default_dataset_id("MountainCar-v0"), "bco/mountaincar-v0");
        assert!(check_dataset_id(&default_dataset_id("py:a.b:C-v1")).is_ok());
    }

    #[test]
    fn dataset_ids_follow_minari() {
        for ok in [
            "mountaincar/expert-v0",
            "a-v1",
            "ns/sub/name_x-v12",
            "bco/mountaincar-v0",
        ] {
            assert!(check_dataset_id(ok).is_ok(), "{ok}");
        }
        for bad in [
            "",
            "mountaincar",
            "x-v",
            "/a-v0",
            "a/-v0",
            "a b-v0",
            "n/x-v0a",
        ] {
            assert!(check_dataset_id(bad).is_err(), "{bad}");
        }
        assert_eq!(default_dataset_id("MountainCar-v0"), "bco/mountaincar-v0");
        assert_eq!(
            default_dataset_id("MountainCarContinuous-v0"),
            "bco/mountaincarcontinuous-v0"
        );
    }
}
