//! Loading a [`Dataset`] from Minari's `main_data.hdf5` and `metadata.json`, checking both.

use std::path::Path;

use bco_envs::{EnvError, Space};
use hdf5::types::TypeDescriptor;
use serde_json::Value;

use super::space::deserialize_space;
use super::{
    CHECKSUM_KEY, DATA_DIR, MAIN_FILE, METADATA_FILE, OBSERVATION_ONLY_ATTR, check_spaces,
    metadata_digest, pyjson, space_shape, swap,
};
use crate::checksum::sha256_file;
use crate::{Actions, DataError, Dataset, DatasetInfo, Episode};

/// Read the dataset in `dir` (or in `dir` itself when it is a Minari `data` folder).
///
/// A missing directory or file is [`DataError::NotFound`]; an unreadable HDF5 file or
/// metadata that does not describe it is [`DataError::Corrupt`], naming the file; spaces whose
/// kind or shape differ from the registered env's are [`DataError::EnvMismatch`]. The result
/// is checked with [`Dataset::validate`]. A dataset bco wrote is checked against the
/// checksums in its `metadata.json` first, `main_data.hdf5` before libhdf5 parses any of it
/// (see the module documentation): a damaged file is [`DataError::Corrupt`], never read.
///
/// A load waits for a [`save`](super::save) into the same directory to finish, and first
/// repairs what a killed save left there (see `swap.rs`): it finds the dataset as it was before
/// that save or after it, and removes bco's stale temporaries. That holds for `dir/data` named
/// directly too; a data folder of another name is read as it is.
pub fn load(dir: &Path) -> Result<Dataset, DataError> {
    let named_data = dir.file_name().is_some_and(|n| n == DATA_DIR);
    let parent = dir.parent().filter(|p| !p.as_os_str().is_empty());
    let is_data_folder = !dir.join(DATA_DIR).is_dir() && dir.join(METADATA_FILE).is_file();
    // The dataset directory whose `data` folder is read, where there is one.
    let root = if is_data_folder || !dir.is_dir() {
        match parent {
            Some(p) if named_data => Some(p.to_path_buf()),
            None if named_data => Some(std::path::PathBuf::from(".")),
            _ => None,
        }
    } else {
        Some(dir.to_path_buf())
    };
    let (_guard, data_dir) = match &root {
        Some(root) if root.is_dir() => {
            let (guard, data_dir) = swap::open(root);
            (Some(guard), data_dir)
        }
        _ => (None, dir.to_path_buf()),
    };
    if !data_dir.is_dir() {
        return Err(DataError::NotFound {
            path: dir.to_path_buf(),
            why: if dir.is_dir() {
                format!("{} is missing", data_dir.join(METADATA_FILE).display())
            } else {
                "no such directory".into()
            },
        });
    }
    let md_path = data_dir.join(METADATA_FILE);
    let h5_path = data_dir.join(MAIN_FILE);
    if !md_path.is_file() {
        return Err(DataError::NotFound {
            path: dir.to_path_buf(),
            why: format!("{} is missing", md_path.display()),
        });
    }
    let text = std::fs::read_to_string(&md_path).map_err(|e| corrupt(&md_path, e))?;
    let meta = parse_metadata(&text).map_err(|why| corrupt(&md_path, why))?;
    let edited = format!(
        "if another program changed the dataset on purpose, remove the `{CHECKSUM_KEY}` key from {METADATA_FILE} to load it unchecked"
    );
    // First: a damaged field is named as damage, not as the wrong env or space it now reads.
    if let Some(sum) = &meta.checksum
        && sum.metadata != sum.fields
    {
        return Err(corrupt(
            &md_path,
            format!(
                "its fields differ from those bco wrote (their SHA-256 is {}, `{CHECKSUM_KEY}` records {}): \
                 the file is damaged; restore the dataset from a copy or collect it again \
                 (`bco demos collect ... --force`); {edited}",
                sum.fields, sum.metadata
            ),
        ));
    }
    // The spaces: the metadata's, checked against the env where this process can make it,
    // else the env's. A user's env recorded elsewhere need not be importable here.
    let spaces = (meta.observation_space, meta.action_space);
    let (observation_space, action_space) = match (bco_envs::spec(&meta.env_id), spaces) {
        (Ok(spec), (observation_space, action_space)) => {
            let env = spec.make().map_err(|e| {
                corrupt(
                    &md_path,
                    format!("its env_spec names an environment that cannot be made: {e}"),
                )
            })?;
            let observation_space =
                observation_space.unwrap_or_else(|| env.observation_space().clone());
            let action_space = action_space.unwrap_or_else(|| env.action_space().clone());
            check_spaces(&observation_space, &action_space, env.as_ref(), spec.id)?;
            (observation_space, action_space)
        }
        (
            Err(EnvError::UnknownEnv { .. } | EnvError::Unavailable { .. }),
            (Some(observation_space), Some(action_space)),
        ) => (observation_space, action_space),
        (Err(e), _) => {
            return Err(corrupt(
                &md_path,
                format!(
                    "its env_spec names an environment bco does not have, and it records no spaces: {e}"
                ),
            ));
        }
    };

    if !h5_path.is_file() {
        return Err(DataError::NotFound {
            path: dir.to_path_buf(),
            why: format!("{} is missing", h5_path.display()),
        });
    }
    // Before libhdf5 sees the file: it may crash on a damaged one. Other counts than the
    // recorded ones: another writer (Minari appending episodes) changed the dataset.
    if let Some(sum) = &meta.checksum
        && sum.total_episodes == meta.total_episodes
        && sum.total_steps == meta.total_steps
    {
        let actual = sha256_file(&h5_path).map_err(|e| corrupt(&h5_path, e))?;
        if actual != sum.main_data {
            return Err(corrupt(
                &h5_path,
                format!(
                    "its SHA-256 is {actual} but {METADATA_FILE} records {} for it: the file \
                     was damaged after bco wrote it, and is not read; restore the dataset \
                     from a copy or collect it again (`bco demos collect ... --force`); {edited}",
                    sum.main_data
                ),
            ));
        }
    }
    let episodes = read_hdf5(
        &h5_path,
        meta.total_episodes,
        &observation_space,
        &action_space,
    )
    .map_err(|why| corrupt(&h5_path, why))?;
    let steps: usize = episodes.iter().map(Episode::len).sum();
    if steps != meta.total_steps {
        return Err(corrupt(
            &md_path,
            format!(
                "total_steps is {} but the episodes in {MAIN_FILE} have {steps} steps",
                meta.total_steps
            ),
        ));
    }
    let dataset = Dataset {
        env_id: meta.env_id,
        observation_space,
        action_space,
        episodes,
        info: meta.info,
    };
    dataset.validate()?;
    Ok(dataset)
}

fn corrupt(path: &Path, why: impl ToString) -> DataError {
    DataError::Corrupt {
        path: path.to_path_buf(),
        why: why.to_string(),
    }
}

/// What `metadata.json` says.
struct Metadata {
    env_id: String,
    total_episodes: usize,
    total_steps: usize,
    observation_space: Option<Space>,
    action_space: Option<Space>,
    info: DatasetInfo,
    /// bco's checksum record, where the file has one.
    checksum: Option<Checksum>,
}

/// What `metadata.json`'s `bco_sha256` records, and the digest of the fields as read.
struct Checksum {
    main_data: String,
    total_episodes: usize,
    total_steps: usize,
    metadata: String,
    /// [`metadata_digest`] of the file as read.
    fields: String,
}

fn parse_checksum(
    value: &Value,
    metadata: &serde_json::Map<String, Value>,
) -> Result<Checksum, String> {
    let bad = |what: String| {
        format!(
            "`{CHECKSUM_KEY}` {what} (bco writes {{\"{MAIN_FILE}\": <SHA-256>, \"total_episodes\", \"total_steps\", \"metadata\": <SHA-256>}}); the file is damaged, or remove the key to load the dataset unchecked"
        )
    };
    let obj = value
        .as_object()
        .ok_or_else(|| bad(format!("is {value}, not an object")))?;
    let digest = |key: &str| -> Result<String, String> {
        match obj.get(key).and_then(Value::as_str) {
            Some(s)
                if s.len() == 64 && s.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f')) =>
            {
                Ok(s.to_string())
            }
            Some(s) => Err(bad(format!("has `{key}` = {s:?}, not a SHA-256 in hex"))),
            None => Err(bad(format!("has no `{key}` digest"))),
        }
    };
    let count = |key: &str| -> Result<usize, String> {
        obj.get(key)
            .and_then(Value::as_u64)
            .and_then(|n| usize::try_from(n).ok())
            .ok_or_else(|| bad(format!("has no count `{key}`")))
    };
    Ok(Checksum {
        main_data: digest(MAIN_FILE)?,
        total_episodes: count("total_episodes")?,
        total_steps: count("total_steps")?,
        metadata: digest("metadata")?,
        fields: metadata_digest(metadata),
    })
}

fn parse_metadata(text: &str) -> Result<Metadata, String> {
    let value: Value = serde_json::from_str(&pyjson::sanitize(text))
        .map_err(|e| format!("not valid JSON: {e}"))?;
    let obj = value.as_object().ok_or("not a JSON object".to_string())?;
    let count = |key: &str| -> Result<usize, String> {
        let v = obj.get(key).ok_or(format!("no `{key}` field"))?;
        v.as_u64()
            .and_then(|n| usize::try_from(n).ok())
            .ok_or(format!("`{key}` is {v}, not a count"))
    };
    let string = |key: &str| -> Result<Option<String>, String> {
        match obj.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::String(s)) => Ok(Some(s.clone())),
            Some(v) => Err(format!("`{key}` is {v}, not a string")),
        }
    };
    if let Some(format) = string("data_format")?
        && format != "hdf5"
    {
        return Err(format!(
            "data_format is `{format}`; only Minari's `hdf5` format is supported"
        ));
    }
    let total_episodes = count("total_episodes")?;
    let total_steps = count("total_steps")?;
    let env_spec = string("env_spec")?
        .ok_or("no `env_spec`: cannot tell which environment the dataset is of".to_string())?;
    let env_spec: Value = serde_json::from_str(&pyjson::sanitize(&env_spec))
        .map_err(|e| format!("env_spec is not valid JSON: {e}"))?;
    let env_id = env_spec
        .get("id")
        .and_then(Value::as_str)
        .ok_or("env_spec has no `id`".to_string())?
        .to_string();
    let space = |key: &str| -> Result<Option<Space>, String> {
        string(key)?
            .map(|s| deserialize_space(&s).map_err(|e| format!("{key}: {e}")))
            .transpose()
    };
    let observation_space = space("observation_space")?;
    let action_space = space("action_space")?;
    let author = match obj.get("author") {
        None | Some(Value::Null) => None,
        Some(Value::String(s)) => Some(s.clone()),
        Some(Value::Array(items)) => {
            let names: Option<Vec<&str>> = items.iter().map(Value::as_str).collect();
            let names = names.ok_or("`author` is not a list of strings".to_string())?;
            (!names.is_empty()).then(|| names.join(", "))
        }
        Some(v) => return Err(format!("`author` is {v}, not a list of names")),
    };
    let info = DatasetInfo {
        dataset_id: string("dataset_id")?.unwrap_or_default(),
        algorithm_name: string("algorithm_name")?,
        author,
        description: string("description")?,
    };
    let checksum = obj
        .get(CHECKSUM_KEY)
        .map(|v| parse_checksum(v, obj))
        .transpose()?;
    Ok(Metadata {
        env_id,
        total_episodes,
        total_steps,
        observation_space,
        action_space,
        info,
        checksum,
    })
}

fn read_hdf5(
    path: &Path,
    total_episodes: usize,
    observation_space: &Space,
    action_space: &Space,
) -> Result<Vec<Episode>, String> {
    let file = hdf5::File::open(path).map_err(|e| format!("not a readable HDF5 file: {e}"))?;
    (0..total_episodes)
        .map(|i| read_episode(&file, i, total_episodes, observation_space, action_space))
        .collect()
}

fn descriptor(ds: &hdf5::Dataset) -> hdf5::Result<TypeDescriptor> {
    ds.dtype()?.to_descriptor()
}

fn read_episode(
    file: &hdf5::File,
    i: usize,
    total: usize,
    observation_space: &Space,
    action_space: &Space,
) -> Result<Episode, String> {
    let name = format!("episode_{i}");
    let group = file.group(&name).map_err(|e| {
        format!("no group `{name}` (metadata.json says there are {total} episodes): {e}")
    })?;
    let dataset = |key: &str| -> Result<hdf5::Dataset, String> {
        group
            .dataset(key)
            .map_err(|e| format!("`{name}/{key}` is missing or unreadable: {e}"))
    };
    let err = |key: &str, e: hdf5::Error| format!("`{name}/{key}`: {e}");

    // Rewards fix T.
    let rewards_ds = dataset("rewards")?;
    let t = match rewards_ds.shape().as_slice() {
        [t] => *t,
        other => {
            return Err(format!(
                "`{name}/rewards` has shape {other:?}, expected (T,)"
            ));
        }
    };
    let rewards: Vec<f64> = match descriptor(&rewards_ds).map_err(|e| err("rewards", e))? {
        TypeDescriptor::Float(_) | TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) => {
            rewards_ds.read_raw().map_err(|e| err("rewards", e))?
        }
        other => {
            return Err(format!(
                "`{name}/rewards` has dtype {other}, expected float64"
            ));
        }
    };
    let flags = |key: &str| -> Result<Vec<bool>, String> {
        let ds = dataset(key)?;
        if ds.shape() != [t] {
            return Err(format!(
                "`{name}/{key}` has shape {:?}, expected ({t},) like rewards",
                ds.shape()
            ));
        }
        match descriptor(&ds).map_err(|e| err(key, e))? {
            TypeDescriptor::Boolean => ds.read_raw::<bool>().map_err(|e| err(key, e)),
            TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) => Ok(ds
                .read_raw::<i64>()
                .map_err(|e| err(key, e))?
                .into_iter()
                .map(|x| x != 0)
                .collect()),
            other => Err(format!("`{name}/{key}` has dtype {other}, expected bool")),
        }
    };
    let terminations = flags("terminations")?;
    let truncations = flags("truncations")?;

    let obs_ds = dataset("observations")?;
    let mut want = vec![t + 1];
    want.extend(space_shape(observation_space));
    if obs_ds.shape() != want {
        return Err(format!(
            "`{name}/observations` has shape {:?}, expected {want:?} for {t} steps of {}",
            obs_ds.shape(),
            observation_space.describe()
        ));
    }
    let observations: Vec<f32> = match (
        observation_space,
        descriptor(&obs_ds).map_err(|e| err("observations", e))?,
    ) {
        (Space::Box { .. }, TypeDescriptor::Float(_)) => {
            obs_ds.read_raw().map_err(|e| err("observations", e))?
        }
        (Space::Discrete { .. }, TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_)) => {
            obs_ds
                .read_raw::<i64>()
                .map_err(|e| err("observations", e))?
                .into_iter()
                .map(|x| x as f32)
                .collect()
        }
        (_, other) => {
            return Err(format!(
                "`{name}/observations` has dtype {other}, which does not fit {}",
                observation_space.describe()
            ));
        }
    };

    let observation_only = group
        .attr_names()
        .map_err(|e| err("attributes", e))?
        .iter()
        .any(|a| a == OBSERVATION_ONLY_ATTR)
        && read_bool_attr(&group, OBSERVATION_ONLY_ATTR)
            .map_err(|e| format!("`{name}` attribute {OBSERVATION_ONLY_ATTR}: {e}"))?;
    let actions = if observation_only || !group.link_exists("actions") {
        None
    } else {
        read_actions(&dataset("actions")?, &name, t, action_space)?
    };

    let attrs = group.attr_names().map_err(|e| err("attributes", e))?;
    let seed = if attrs.iter().any(|a| a == "seed") {
        Some(read_seed(&group).map_err(|e| format!("`{name}` attribute seed: {e}"))?)
    } else {
        None
    };
    if attrs.iter().any(|a| a == "total_steps") {
        let steps = read_int_attr(&group, "total_steps")
            .map_err(|e| format!("`{name}` attribute total_steps: {e}"))?;
        if steps != t as i128 {
            return Err(format!(
                "`{name}` has total_steps = {steps} but {t} rewards"
            ));
        }
    }
    Ok(Episode {
        seed,
        observations,
        actions,
        rewards,
        terminations,
        truncations,
    })
}

/// An episode's actions; `None` when they are all placeholders (`-1`, NaN) even though the
/// marker attribute is gone (Minari's `combine_datasets` copies episodes without it).
fn read_actions(
    ds: &hdf5::Dataset,
    name: &str,
    t: usize,
    action_space: &Space,
) -> Result<Option<Actions>, String> {
    let mut want = vec![t];
    want.extend(space_shape(action_space));
    // h5py writes Discrete actions as (T,); accept (T, 1) too.
    let shape = ds.shape();
    let shape_ok = shape == want || (action_space.is_discrete() && shape == [t, 1]);
    if !shape_ok {
        return Err(format!(
            "`{name}/actions` has shape {shape:?}, expected {want:?} for {t} steps of {}",
            action_space.describe()
        ));
    }
    let err = |e: hdf5::Error| format!("`{name}/actions`: {e}");
    let dtype = descriptor(ds).map_err(err)?;
    match (action_space, dtype) {
        (Space::Discrete { .. }, TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_)) => {
            let raw = ds.read_raw::<i64>().map_err(err)?;
            if t > 0 && raw.iter().all(|&a| a == -1) {
                return Ok(None);
            }
            let mut out = Vec::with_capacity(raw.len());
            for (step, a) in raw.into_iter().enumerate() {
                let a = usize::try_from(a).map_err(|_| {
                    format!("`{name}/actions` holds {a} at step {step}, not a Discrete action")
                })?;
                out.push(a);
            }
            Ok(Some(Actions::Discrete(out)))
        }
        (Space::Box { .. }, TypeDescriptor::Float(_)) => {
            let values = ds.read_raw::<f32>().map_err(err)?;
            if t > 0 && values.iter().all(|a| a.is_nan()) {
                return Ok(None);
            }
            Ok(Some(Actions::Continuous {
                dim: action_space.flat_dim(),
                values,
            }))
        }
        (_, other) => Err(format!(
            "`{name}/actions` has dtype {other}, which does not fit {}",
            action_space.describe()
        )),
    }
}

fn read_bool_attr(group: &hdf5::Group, key: &str) -> Result<bool, String> {
    let attr = group.attr(key).map_err(|e| e.to_string())?;
    match attr
        .dtype()
        .and_then(|d| d.to_descriptor())
        .map_err(|e| e.to_string())?
    {
        TypeDescriptor::Boolean => attr.read_scalar::<bool>().map_err(|e| e.to_string()),
        TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) => attr
            .read_scalar::<i64>()
            .map(|x| x != 0)
            .map_err(|e| e.to_string()),
        other => Err(format!("dtype {other}, expected bool")),
    }
}

fn read_int_attr(group: &hdf5::Group, key: &str) -> Result<i128, String> {
    let attr = group.attr(key).map_err(|e| e.to_string())?;
    if !attr.is_scalar() && attr.size() != 1 {
        return Err(format!("shape {:?}, expected a scalar", attr.shape()));
    }
    let values: Vec<i128> = match attr
        .dtype()
        .and_then(|d| d.to_descriptor())
        .map_err(|e| e.to_string())?
    {
        TypeDescriptor::Integer(_) => attr
            .read_raw::<i64>()
            .map_err(|e| e.to_string())?
            .into_iter()
            .map(i128::from)
            .collect(),
        TypeDescriptor::Unsigned(_) => attr
            .read_raw::<u64>()
            .map_err(|e| e.to_string())?
            .into_iter()
            .map(i128::from)
            .collect(),
        other => return Err(format!("dtype {other}, expected an integer")),
    };
    values
        .first()
        .copied()
        .ok_or_else(|| "no value".to_string())
}

fn read_seed(group: &hdf5::Group) -> Result<u64, String> {
    let seed = read_int_attr(group, "seed")?;
    u64::try_from(seed).map_err(|_| format!("{seed} is not a seed bco can use (0 ..= 2^64-1)"))
}
