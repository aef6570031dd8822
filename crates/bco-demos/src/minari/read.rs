//! Loading a [`Dataset`] from Minari's `main_data.hdf5` and `metadata.json`, checking both.

use std::path::Path;

use bco_envs::{EnvError, Space};
use hdf5::types::TypeDescriptor;

use super::metadata::parse_metadata;
use super::{
    CHECKSUM_KEY, DATA_DIR, MAIN_FILE, METADATA_FILE, OBSERVATION_ONLY_ATTR, check_spaces,
    space_shape, swap,
};
use crate::checksum::sha256_file;
use crate::{Actions, DataError, Dataset, Episode, ObservationDtype, StoredDataset};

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
    read(dir).map(|stored| stored.dataset)
}

/// [`load`], keeping the observations as the file holds them: float64 ones exactly (see
/// [`StoredDataset`]), beside their float32 casts, which learners take.
pub fn read(dir: &Path) -> Result<StoredDataset, DataError> {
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
    let float64 = meta.observation_dtype == ObservationDtype::Float64
        && matches!(observation_space, Space::Box { .. });
    let (episodes, float64_observations) = read_hdf5(
        &h5_path,
        meta.total_episodes,
        meta.total_steps,
        &observation_space,
        &action_space,
        float64,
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
    let mut stored = if float64 {
        StoredDataset::with_float64_observations(dataset, float64_observations)?
    } else {
        StoredDataset::from(dataset)
    };
    stored.env_spec = Some(meta.env_spec);
    stored.validate()?;
    Ok(stored)
}

fn corrupt(path: &Path, why: impl ToString) -> DataError {
    DataError::Corrupt {
        path: path.to_path_buf(),
        why: why.to_string(),
    }
}

fn read_hdf5(
    path: &Path,
    total_episodes: usize,
    total_steps: usize,
    observation_space: &Space,
    action_space: &Space,
    float64: bool,
) -> Result<(Vec<Episode>, Vec<Vec<f64>>), String> {
    let file_len = std::fs::metadata(path)
        .map_err(|e| format!("cannot read: {e}"))?
        .len();
    let file = hdf5::File::open(path).map_err(|e| format!("not a readable HDF5 file: {e}"))?;
    let mut episodes = Vec::with_capacity(total_episodes.min(1 << 20));
    let mut float64_observations = Vec::new();
    let mut steps = 0;
    for i in 0..total_episodes {
        // What is left of metadata.json's total_steps bounds each episode's length before
        // anything is read: a damaged shape can ask for terabytes.
        let (e, obs64) = read_episode(
            &file,
            i,
            total_episodes,
            total_steps - steps,
            observation_space,
            action_space,
            float64,
            file_len,
        )?;
        steps += e.len();
        episodes.push(e);
        float64_observations.extend(obs64);
    }
    Ok((episodes, float64_observations))
}

/// Check a chunked dataset's chunks as its chunk index records them, before libhdf5 reads
/// one: each inside the file, and where the Fletcher32 filter applies (bco writes it on every
/// dataset), at least its 4-byte checksum long; with Fletcher32 the only filter, exactly a
/// chunk's bytes and the checksum. libhdf5's Fletcher32 filter takes a chunk recorded as
/// shorter than 4 bytes for one of nearly 2^64 bytes, and crashes the process (h5py's
/// libhdf5 too): a damaged size is refused here instead. And every chunk of the extent is
/// there, each once, where a chunk of its shape can start.
fn check_chunks(ds: &hdf5::Dataset, file_len: u64) -> Result<(), String> {
    use hdf5::filters::Filter;
    let Some(chunk) = ds.chunk() else {
        return Ok(());
    };
    let filters = ds.filters();
    let fletcher32 = filters.iter().position(|f| matches!(f, Filter::Fletcher32));
    let element = ds.dtype().map_err(|e| e.to_string())?.size() as u64;
    let chunk_bytes = chunk
        .iter()
        .try_fold(element, |acc, &d| acc.checked_mul(d as u64))
        .ok_or_else(|| format!("chunks of impossible shape {chunk:?}"))?;
    // Every chunk of the extent is written (h5py and bco write every value): a chunk missing
    // from a damaged index would read as the fill value, zeros, where numbers were.
    let shape = ds.shape();
    let grid: Vec<u64> = shape
        .iter()
        .zip(&chunk)
        .map(|(&n, &c)| (n as u64).div_ceil((c as u64).max(1)))
        .collect();
    let expected: u64 = grid.iter().product();
    let mut seen = 0u64;
    let mut bad = None;
    let visited = ds.chunks_visit(|info| {
        seen += 1;
        let applied = |k: usize| info.filter_mask & (1 << k) == 0;
        let end = info.addr.checked_add(info.size);
        let placed = info.offset.len() == chunk.len()
            && info
                .offset
                .iter()
                .zip(&chunk)
                .zip(&shape)
                .all(|((&o, &c), &n)| o % (c as u64).max(1) == 0 && o < n as u64);
        let why = if !placed {
            Some(format!(
                "a chunk at {:?}, not a chunk of shape {chunk:?} inside {shape:?}",
                info.offset
            ))
        } else if end.is_none_or(|end| end > file_len) {
            Some(format!(
                "a chunk at byte {} of {} bytes ends past the file's {file_len} bytes",
                info.addr, info.size
            ))
        } else if let Some(k) = fletcher32.filter(|&k| applied(k)) {
            let only = filters.len() == 1 && k == 0;
            if info.size < 4 || (only && info.size != chunk_bytes + 4) {
                Some(format!(
                    "a chunk of {} bytes, where its {chunk_bytes} bytes and Fletcher32's 4 \
                     are stored",
                    info.size
                ))
            } else {
                None
            }
        } else {
            None
        };
        match why {
            Some(why) => {
                bad = Some(why);
                1
            }
            None => 0,
        }
    });
    match (bad, visited) {
        (Some(why), _) => Err(format!("{why}: the file is damaged")),
        (None, Err(e)) => Err(format!("its chunk index cannot be read: {e}")),
        (None, Ok(())) if seen != expected => Err(format!(
            "{seen} chunks are recorded where its shape {shape:?} has {expected}: the file is damaged"
        )),
        (None, Ok(())) => Ok(()),
    }
}

/// The links of an episode group that Minari writes.
const EPISODE_LINKS: [&str; 6] = [
    "observations",
    "actions",
    "rewards",
    "terminations",
    "truncations",
    "infos",
];

/// A dataset's element type, where it is one of HDF5's standard types (see [`standard_type`]).
fn descriptor(ds: &hdf5::Dataset) -> Result<TypeDescriptor, String> {
    standard_type(ds.dtype())
}

/// The element type of a dataset or attribute, where it is one of HDF5's standard types in this
/// machine's byte order: IEEE floats, two's-complement integers, h5py's bool enum (`FALSE = 0,
/// TRUE = 1` on int8), as Minari and h5py write them. A damaged datatype message can describe
/// a float with its fields elsewhere or an integer of another precision, which libhdf5
/// converts into other numbers where h5py refuses the file: such a type is refused. Other
/// classes are returned as they are, for the caller to refuse by name.
fn standard_type(dtype: hdf5::Result<hdf5::Datatype>) -> Result<TypeDescriptor, String> {
    let dtype = dtype.map_err(|e| e.to_string())?;
    let td = dtype.to_descriptor().map_err(|e| e.to_string())?;
    match td {
        TypeDescriptor::Integer(_)
        | TypeDescriptor::Unsigned(_)
        | TypeDescriptor::Float(_)
        | TypeDescriptor::Boolean => {
            let standard = hdf5::Datatype::from_descriptor(&td).map_err(|e| e.to_string())?;
            if dtype == standard {
                Ok(td)
            } else {
                Err(format!(
                    "its {td} type is not the standard one (IEEE float, two's-complement \
                     integer or h5py's bool, in little-endian order): the file is damaged, or \
                     was written by a program bco cannot read"
                ))
            }
        }
        other => Ok(other),
    }
}

/// A flag as h5py stores a numpy bool: the bool enum, read into a byte that may hold any value,
/// so that a damaged one (libhdf5 writes `0xFF` for a value no member has) is seen, not read
/// as a Rust `bool` it is not.
#[derive(Clone, Copy)]
#[repr(transparent)]
struct FlagByte(i8);

// SAFETY: the memory type is the bool enum on int8, one byte wide as `FlagByte` is, and every
// byte is a valid `i8`.
unsafe impl hdf5::H5Type for FlagByte {
    fn type_descriptor() -> TypeDescriptor {
        TypeDescriptor::Boolean
    }
}

#[allow(clippy::too_many_arguments)]
fn read_episode(
    file: &hdf5::File,
    i: usize,
    total: usize,
    max_steps: usize,
    observation_space: &Space,
    action_space: &Space,
    float64: bool,
    file_len: u64,
) -> Result<(Episode, Option<Vec<f64>>), String> {
    let name = format!("episode_{i}");
    let group = file.group(&name).map_err(|e| {
        format!("no group `{name}` (metadata.json says there are {total} episodes): {e}")
    })?;
    let dataset = |key: &str| -> Result<hdf5::Dataset, String> {
        let ds = group
            .dataset(key)
            .map_err(|e| format!("`{name}/{key}` is missing or unreadable: {e}"))?;
        check_chunks(&ds, file_len).map_err(|e| format!("`{name}/{key}`: {e}"))?;
        Ok(ds)
    };
    let err = |key: &str, e: hdf5::Error| format!("`{name}/{key}`: {e}");

    // Rewards fix T.
    let rewards_ds = dataset("rewards")?;
    let t = match rewards_ds.shape().as_slice() {
        [t] if *t <= max_steps => *t,
        [t] => {
            return Err(format!(
                "`{name}/rewards` has {t} steps, more than are left of metadata.json's \
                 total_steps ({max_steps})"
            ));
        }
        other => {
            return Err(format!(
                "`{name}/rewards` has shape {other:?}, expected (T,)"
            ));
        }
    };
    let rewards: Vec<f64> =
        match descriptor(&rewards_ds).map_err(|e| format!("`{name}/rewards`: {e}"))? {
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
        let values: Vec<i64> = match descriptor(&ds).map_err(|e| format!("`{name}/{key}`: {e}"))? {
            TypeDescriptor::Boolean => ds
                .read_raw::<FlagByte>()
                .map_err(|e| err(key, e))?
                .into_iter()
                .map(|FlagByte(x)| i64::from(x))
                .collect(),
            TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) => {
                ds.read_raw::<i64>().map_err(|e| err(key, e))?
            }
            other => return Err(format!("`{name}/{key}` has dtype {other}, expected bool")),
        };
        values
            .into_iter()
            .enumerate()
            .map(|(step, x)| match x {
                0 => Ok(false),
                1 => Ok(true),
                _ => Err(format!(
                    "`{name}/{key}` holds {x} at step {step}, neither false (0) nor true (1)"
                )),
            })
            .collect()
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
    let mut observations64 = None;
    let observations: Vec<f32> = match (
        observation_space,
        descriptor(&obs_ds).map_err(|e| format!("`{name}/observations`: {e}"))?,
    ) {
        // float64 values are kept as read; their float32 casts are made once, for all
        // episodes (`StoredDataset::with_float64_observations`).
        (Space::Box { .. }, TypeDescriptor::Float(_)) if float64 => {
            observations64 = Some(
                obs_ds
                    .read_raw::<f64>()
                    .map_err(|e| err("observations", e))?,
            );
            Vec::new()
        }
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
    // The links as the group lists them (`link_exists` reads a damaged name as absent): an
    // episode without `actions` is observation-only only where every link is one Minari writes.
    let links = group
        .member_names()
        .map_err(|e| format!("`{name}`'s links cannot be listed: {e}"))?;
    let has_actions = links.iter().any(|l| l == "actions");
    if !has_actions && let Some(other) = links.iter().find(|l| !EPISODE_LINKS.contains(&l.as_str()))
    {
        return Err(format!(
            "`{name}` has no `actions` but a link {other:?}, which Minari does not write: \
             the file is damaged"
        ));
    }
    let actions = if observation_only || !has_actions {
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
    let episode = Episode {
        seed,
        observations,
        actions,
        rewards,
        terminations,
        truncations,
    };
    Ok((episode, observations64))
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
    let dtype = descriptor(ds).map_err(|e| format!("`{name}/actions`: {e}"))?;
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
    match standard_type(attr.dtype())? {
        TypeDescriptor::Boolean => match attr.read_scalar::<FlagByte>() {
            Ok(FlagByte(0)) => Ok(false),
            Ok(FlagByte(1)) => Ok(true),
            Ok(FlagByte(x)) => Err(format!("{x}, neither false (0) nor true (1)")),
            Err(e) => Err(e.to_string()),
        },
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
    let values: Vec<i128> = match standard_type(attr.dtype())? {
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
