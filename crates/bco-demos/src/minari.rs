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
//! the file, and the result with [`Dataset::validate`]. Unknown metadata fields (Minari's
//! `code_permalink`, `combined_datasets`, `ref_*_score`, ...), `infos` and `options` are
//! ignored.

use std::path::Path;

use bco_envs::{EnvSpec, Space};
use hdf5::types::TypeDescriptor;
use serde_json::Value;

use crate::{Actions, DataError, Dataset, DatasetInfo, Episode, atomic};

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

/// Gymnasium's `vector_entry_point`s, which `bco_envs::EnvSpec` does not carry.
fn vector_entry_point(env_id: &str) -> Option<&'static str> {
    match env_id {
        "CartPole-v1" => Some("gymnasium.envs.classic_control.cartpole:CartPoleVectorEnv"),
        _ => None,
    }
}

// ------------------------------------------------------------------------------------------
// Saving
// ------------------------------------------------------------------------------------------

/// Write `dataset` to `dir` (`dir/data/main_data.hdf5` and `dir/data/metadata.json`).
///
/// Both files are written in full to temporary files beside their targets before either is
/// renamed into place, so an interrupted save leaves any previous dataset there intact.
pub fn save(dataset: &Dataset, dir: &Path) -> Result<(), DataError> {
    dataset.validate()?;
    let spec = bco_envs::spec(&dataset.env_id)?;
    check_layout_against_env(dataset, spec)?;
    let data_dir = dir.join(DATA_DIR);
    let h5_path = data_dir.join(MAIN_FILE);
    let md_path = data_dir.join(METADATA_FILE);
    let dataset_id = if dataset.info.dataset_id.is_empty() {
        default_dataset_id(&dataset.env_id)
    } else {
        dataset.info.dataset_id.clone()
    };
    if let Err(why) = check_dataset_id(&dataset_id) {
        return Err(DataError::Write { path: md_path, why });
    }
    atomic::write_with(&h5_path, |tmp| {
        write_hdf5(dataset, tmp).map_err(|e| DataError::Write {
            path: h5_path.clone(),
            why: e.to_string(),
        })?;
        let h5_bytes = std::fs::metadata(tmp)
            .map_err(|e| DataError::Write {
                path: h5_path.clone(),
                why: e.to_string(),
            })?
            .len();
        // Minari's `dataset_size` counts every file in the data folder, metadata.json too.
        let draft = metadata_json(dataset, spec, &dataset_id, 0.0);
        let mb = (h5_bytes as f64 + draft.len() as f64) / 1e6;
        let text = metadata_json(dataset, spec, &dataset_id, (mb * 10.0).round() / 10.0);
        atomic::write_bytes(&md_path, text.as_bytes())
    })
}

/// The id used when a dataset has none: `bco/<env name, lowercase>-v0`.
fn default_dataset_id(env_id: &str) -> String {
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

fn write_hdf5(dataset: &Dataset, path: &Path) -> hdf5::Result<()> {
    let file = hdf5::File::create(path)?;
    for (i, episode) in dataset.episodes.iter().enumerate() {
        write_episode(&file, i, episode, dataset)?;
    }
    file.flush()?;
    file.close()
}

fn scalar_attr<T: hdf5::H5Type>(group: &hdf5::Group, name: &str, value: T) -> hdf5::Result<()> {
    group.new_attr::<T>().create(name)?.write_scalar(&value)
}

/// Create a dataset shaped `(rows, *inner)`, chunked and resizable along the first axis as
/// h5py's `create_dataset(..., chunks=True, maxshape=(None, ...))` makes it, and fill it.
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
        .shape(hdf5::SimpleExtents::from_vec(extents))
        .create(name)?;
    ds.write_raw(values)
}

fn space_shape(space: &Space) -> Vec<usize> {
    match space {
        Space::Discrete { .. } => Vec::new(),
        Space::Box { shape, .. } => shape.clone(),
    }
}

fn write_episode(
    file: &hdf5::File,
    i: usize,
    episode: &Episode,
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
        Space::Box { shape, .. } => {
            array(&group, "observations", t + 1, shape, &episode.observations)?;
        }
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

fn metadata_json(dataset: &Dataset, spec: &EnvSpec, dataset_id: &str, size_mb: f64) -> String {
    let mut fields: Vec<(&str, String)> = vec![
        ("total_episodes", dataset.episodes.len().to_string()),
        ("total_steps", dataset.total_steps().to_string()),
        ("data_format", pyjson::string("hdf5")),
        ("jpeg_encoding", "false".to_string()),
        (
            "observation_space",
            pyjson::string(&serialize_space(&dataset.observation_space)),
        ),
        (
            "action_space",
            pyjson::string(&serialize_space(&dataset.action_space)),
        ),
        ("env_spec", pyjson::string(&env_spec_json(spec))),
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
    pyjson::object(&fields)
}

/// `minari.serialization.serialize_space`, as a JSON string.
pub fn serialize_space(space: &Space) -> String {
    match space {
        Space::Discrete { n } => pyjson::object(&[
            ("type", pyjson::string("Discrete")),
            ("dtype", pyjson::string("int64")),
            ("start", "0".to_string()),
            ("n", n.to_string()),
        ]),
        Space::Box { low, high, shape } => {
            let list = |v: &[f32]| {
                let items: Vec<String> = v.iter().map(|&x| pyjson::float(f64::from(x))).collect();
                nest(&items, shape)
            };
            let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
            pyjson::object(&[
                ("type", pyjson::string("Box")),
                ("dtype", pyjson::string("float32")),
                ("shape", format!("[{}]", dims.join(", "))),
                ("low", list(low)),
                ("high", list(high)),
            ])
        }
    }
}

/// numpy's `tolist()` of flat row-major values with `shape`: nested lists, a bare number for
/// shape `()`.
fn nest(items: &[String], shape: &[usize]) -> String {
    match shape {
        [] => items.first().cloned().unwrap_or_else(|| "0.0".to_string()),
        [_] => format!("[{}]", items.join(", ")),
        [first, rest @ ..] => {
            let step: usize = rest.iter().product();
            let parts: Vec<String> = (0..*first)
                .map(|k| nest(&items[k * step..(k + 1) * step], rest))
                .collect();
            format!("[{}]", parts.join(", "))
        }
    }
}

/// Gymnasium's `EnvSpec.to_json()` for a registered env, key for key.
pub fn env_spec_json(spec: &EnvSpec) -> String {
    pyjson::object(&[
        ("id", pyjson::string(spec.id)),
        ("entry_point", pyjson::string(spec.gym_entry_point)),
        (
            "reward_threshold",
            spec.reward_threshold
                .map_or_else(|| "null".to_string(), pyjson::float),
        ),
        ("nondeterministic", "false".to_string()),
        ("max_episode_steps", spec.max_episode_steps.to_string()),
        ("order_enforce", "true".to_string()),
        ("disable_env_checker", "false".to_string()),
        ("kwargs", "{}".to_string()),
        ("additional_wrappers", "[]".to_string()),
        (
            "vector_entry_point",
            vector_entry_point(spec.id).map_or_else(|| "null".to_string(), pyjson::string),
        ),
    ])
}

// ------------------------------------------------------------------------------------------
// Loading
// ------------------------------------------------------------------------------------------

/// Read the dataset in `dir` (or in `dir` itself when it is a Minari `data` folder).
///
/// A missing directory or file is [`DataError::NotFound`]; an unreadable HDF5 file or
/// metadata that does not describe it is [`DataError::Corrupt`], naming the file; spaces whose
/// kind or shape differ from the registered env's are [`DataError::EnvMismatch`]. The result
/// is checked with [`Dataset::validate`].
pub fn load(dir: &Path) -> Result<Dataset, DataError> {
    if !dir.is_dir() {
        return Err(DataError::NotFound {
            path: dir.to_path_buf(),
            why: "no such directory".into(),
        });
    }
    let data_dir = if !dir.join(DATA_DIR).is_dir() && dir.join(METADATA_FILE).is_file() {
        dir.to_path_buf()
    } else {
        dir.join(DATA_DIR)
    };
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
    let spec = bco_envs::spec(&meta.env_id).map_err(|e| {
        corrupt(
            &md_path,
            format!("its env_spec names an environment bco does not have: {e}"),
        )
    })?;
    let env = spec.make();
    let observation_space = meta
        .observation_space
        .unwrap_or_else(|| env.observation_space().clone());
    let action_space = meta
        .action_space
        .unwrap_or_else(|| env.action_space().clone());
    check_layout(
        "observation space",
        &observation_space,
        env.observation_space(),
        spec.id,
    )?;
    check_layout("action space", &action_space, env.action_space(), spec.id)?;

    if !h5_path.is_file() {
        return Err(DataError::NotFound {
            path: dir.to_path_buf(),
            why: format!("{} is missing", h5_path.display()),
        });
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
    Ok(Metadata {
        env_id,
        total_episodes,
        total_steps,
        observation_space,
        action_space,
        info,
    })
}

/// `minari.serialization.deserialize_space`, for the spaces bco has (`Discrete` starting at
/// 0, float32 `Box`).
pub fn deserialize_space(text: &str) -> Result<Space, String> {
    let v: Value = serde_json::from_str(&pyjson::sanitize(text))
        .map_err(|e| format!("not valid JSON: {e}"))?;
    let kind = v
        .get("type")
        .and_then(Value::as_str)
        .ok_or("no `type`".to_string())?;
    match kind {
        "Discrete" => {
            let n = v
                .get("n")
                .and_then(Value::as_u64)
                .and_then(|n| usize::try_from(n).ok())
                .filter(|&n| n > 0)
                .ok_or("Discrete without a positive `n`".to_string())?;
            let start = v.get("start").map_or(Some(0), Value::as_i64);
            if start != Some(0) {
                return Err(format!(
                    "Discrete space starting at {}: only start 0 is supported",
                    v.get("start").map_or(String::new(), Value::to_string)
                ));
            }
            Ok(Space::Discrete { n })
        }
        "Box" => {
            let dtype = v.get("dtype").and_then(Value::as_str).unwrap_or("float32");
            if dtype != "float32" {
                return Err(format!(
                    "Box of dtype {dtype}: only float32 boxes are supported"
                ));
            }
            let shape: Option<Vec<usize>> =
                v.get("shape").and_then(Value::as_array).and_then(|a| {
                    a.iter()
                        .map(|d| d.as_u64().and_then(|d| usize::try_from(d).ok()))
                        .collect()
                });
            let shape = shape.ok_or("Box without a `shape` list".to_string())?;
            let size = shape
                .iter()
                .try_fold(1usize, |acc, &d| acc.checked_mul(d))
                .ok_or(format!("Box of impossible shape {shape:?}"))?;
            let bound = |key: &str| -> Result<Vec<f32>, String> {
                let mut out = Vec::new();
                let b = v.get(key).ok_or(format!("Box without `{key}`"))?;
                flatten_floats(b, &mut out).map_err(|e| format!("`{key}`: {e}"))?;
                if out.len() != size {
                    return Err(format!(
                        "`{key}` has {} values but shape {shape:?} has {size}",
                        out.len()
                    ));
                }
                Ok(out)
            };
            let low = bound("low")?;
            let high = bound("high")?;
            Ok(Space::Box { low, high, shape })
        }
        other => Err(format!(
            "{other} spaces are not supported (only Discrete and Box)"
        )),
    }
}

fn flatten_floats(v: &Value, out: &mut Vec<f32>) -> Result<(), String> {
    match v {
        Value::Array(items) => items.iter().try_for_each(|x| flatten_floats(x, out)),
        other => {
            let x = pyjson::as_f64(other).ok_or(format!("{other} is not a number"))?;
            out.push(x as f32);
            Ok(())
        }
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

fn check_layout_against_env(dataset: &Dataset, spec: &EnvSpec) -> Result<(), DataError> {
    let env = spec.make();
    check_layout(
        "observation space",
        &dataset.observation_space,
        env.observation_space(),
        spec.id,
    )?;
    check_layout(
        "action space",
        &dataset.action_space,
        env.action_space(),
        spec.id,
    )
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

// ------------------------------------------------------------------------------------------
// Python's JSON
// ------------------------------------------------------------------------------------------

/// Python's `json` module: its `NaN`/`Infinity` tokens, and its `", "`/`": "` separators.
pub(crate) mod pyjson {
    use serde_json::Value;

    /// Replace the bare tokens `NaN`, `Infinity` and `-Infinity` that Python's `json` writes
    /// (and serde_json rejects) with the strings `"NaN"`, `"Infinity"`, `"-Infinity"`; text
    /// inside strings is left alone. Read them back with [`as_f64`].
    pub fn sanitize(text: &str) -> String {
        let mut out = String::with_capacity(text.len() + 16);
        let mut in_string = false;
        let mut escaped = false;
        let mut rest = text;
        while let Some(c) = rest.chars().next() {
            if in_string {
                if escaped {
                    escaped = false;
                } else if c == '\\' {
                    escaped = true;
                } else if c == '"' {
                    in_string = false;
                }
            } else if c == '"' {
                in_string = true;
            } else {
                let token = ["-Infinity", "Infinity", "NaN"]
                    .into_iter()
                    .find(|t| rest.starts_with(t));
                if let Some(token) = token {
                    out.push('"');
                    out.push_str(token);
                    out.push('"');
                    rest = &rest[token.len()..];
                    continue;
                }
            }
            out.push(c);
            rest = &rest[c.len_utf8()..];
        }
        out
    }

    /// A number, or one of [`sanitize`]'s stand-ins for Python's non-finite tokens.
    pub fn as_f64(v: &Value) -> Option<f64> {
        match v {
            Value::Number(n) => n.as_f64(),
            Value::String(s) => match s.as_str() {
                "Infinity" => Some(f64::INFINITY),
                "-Infinity" => Some(f64::NEG_INFINITY),
                "NaN" => Some(f64::NAN),
                _ => None,
            },
            _ => None,
        }
    }

    /// A float as Python's `json` writes it: shortest round-trip digits, always with a `.` or
    /// an exponent, and `Infinity`/`-Infinity`/`NaN` for the non-finite.
    pub fn float(x: f64) -> String {
        if x.is_nan() {
            "NaN".into()
        } else if x == f64::INFINITY {
            "Infinity".into()
        } else if x == f64::NEG_INFINITY {
            "-Infinity".into()
        } else {
            let s = serde_json::to_string(&x).unwrap_or_else(|_| format!("{x:?}"));
            if s.contains(['.', 'e', 'E']) {
                s
            } else {
                format!("{s}.0")
            }
        }
    }

    /// A JSON string literal.
    pub fn string(s: &str) -> String {
        serde_json::to_string(s).unwrap_or_else(|_| format!("{s:?}"))
    }

    /// `{"k": v, ...}` from rendered values, in the given order.
    pub fn object(fields: &[(&str, String)]) -> String {
        let parts: Vec<String> = fields
            .iter()
            .map(|(k, v)| format!("{}: {v}", string(k)))
            .collect();
        format!("{{{}}}", parts.join(", "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sanitize_replaces_tokens_outside_strings_only() {
        let text = r#"{"low": [-Infinity, 1.0, NaN], "s": "Infinity \"NaN\"", "h": Infinity}"#;
        let v: Value = serde_json::from_str(&pyjson::sanitize(text)).unwrap();
        let low = v["low"].as_array().unwrap();
        assert_eq!(pyjson::as_f64(&low[0]), Some(f64::NEG_INFINITY));
        assert_eq!(pyjson::as_f64(&low[1]), Some(1.0));
        assert!(pyjson::as_f64(&low[2]).unwrap().is_nan());
        assert_eq!(v["s"], "Infinity \"NaN\"");
        assert_eq!(pyjson::as_f64(&v["h"]), Some(f64::INFINITY));
    }

    #[test]
    fn spaces_round_trip_including_infinite_bounds() {
        let boxed = Space::Box {
            low: vec![-4.8, f32::NEG_INFINITY, -0.418_879, f32::NEG_INFINITY],
            high: vec![4.8, f32::INFINITY, 0.418_879, f32::INFINITY],
            shape: vec![4],
        };
        let text = serialize_space(&boxed);
        assert!(text.contains("-Infinity"), "{text}");
        assert_eq!(deserialize_space(&text).unwrap(), boxed);
        let grid = Space::Box {
            low: vec![0.0; 6],
            high: vec![1.0; 6],
            shape: vec![2, 3],
        };
        let text = serialize_space(&grid);
        assert!(
            text.contains("[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]"),
            "{text}"
        );
        assert_eq!(deserialize_space(&text).unwrap(), grid);
        let d = Space::Discrete { n: 3 };
        assert_eq!(
            serialize_space(&d),
            r#"{"type": "Discrete", "dtype": "int64", "start": 0, "n": 3}"#
        );
        assert_eq!(deserialize_space(&serialize_space(&d)).unwrap(), d);
    }

    #[test]
    fn python_written_spaces_parse() {
        // As minari.serialization.serialize_space writes MountainCar-v0's and CartPole-v1's.
        let mc = r#"{"type": "Box", "dtype": "float32", "shape": [2], "low": [-1.2000000476837158, -0.07000000029802322], "high": [0.6000000238418579, 0.07000000029802322]}"#;
        assert_eq!(
            deserialize_space(mc).unwrap(),
            Space::boxed(vec![-1.2, -0.07], vec![0.6, 0.07])
        );
        let cp = r#"{"type": "Box", "dtype": "float32", "shape": [4], "low": [-4.800000190734863, -Infinity, -0.41887903213500977, -Infinity], "high": [4.800000190734863, Infinity, 0.41887903213500977, Infinity]}"#;
        let s = deserialize_space(cp).unwrap();
        assert_eq!(s.flat_dim(), 4);
        assert!(deserialize_space(r#"{"type": "Discrete", "n": 3, "start": 1}"#).is_err());
        assert!(
            deserialize_space(
                r#"{"type": "Box", "dtype": "float64", "shape": [1], "low": [0.0], "high": [1.0]}"#
            )
            .is_err()
        );
        assert!(
            deserialize_space(r#"{"type": "Box", "shape": [2], "low": [0.0], "high": [1.0, 1.0]}"#)
                .is_err()
        );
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

    #[test]
    fn floats_are_written_as_python_does() {
        assert_eq!(pyjson::float(8.0), "8.0");
        assert_eq!(pyjson::float(-110.0), "-110.0");
        assert_eq!(pyjson::float(f64::from(-1.2f32)), "-1.2000000476837158");
        assert_eq!(pyjson::float(f64::NEG_INFINITY), "-Infinity");
    }
}
