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

use std::io::Write;
use std::path::Path;

use bco_envs::Space;
use npyz::WriterBuilder;
use serde::{Deserialize, Serialize};

use crate::{Actions, DataError, Dataset, DatasetInfo, Episode, atomic};

/// What `bco_meta` holds.
#[derive(Serialize, Deserialize)]
struct Meta {
    env_id: String,
    #[serde(flatten)]
    info: DatasetInfo,
}

// ------------------------------------------------------------------------------------------
// Saving
// ------------------------------------------------------------------------------------------

/// Write `dataset` to `path` as a Stable-Baselines expert `.npz`, atomically.
pub fn save(dataset: &Dataset, path: &Path) -> Result<(), DataError> {
    dataset.validate()?;
    let refuse = |why: String| DataError::Write {
        path: path.to_path_buf(),
        why,
    };
    if let Some(i) = dataset.episodes.iter().position(Episode::is_empty) {
        return Err(refuse(format!(
            "episode {i} has no steps, and the npz format cannot store an episode without a row; drop it or save as Minari"
        )));
    }
    let labeled = dataset
        .episodes
        .iter()
        .filter(|e| e.actions.is_some())
        .count();
    if labeled != 0 && labeled != dataset.episodes.len() {
        return Err(refuse(format!(
            "{labeled} of {} episodes have actions; the npz format stores actions for all episodes or none: strip them with without_actions(), or save as Minari",
            dataset.episodes.len()
        )));
    }
    let arrays = build_arrays(dataset, labeled != 0);
    atomic::write_with(path, |tmp| {
        write_npz(tmp, &arrays).map_err(|e| DataError::Write {
            path: path.to_path_buf(),
            why: e.to_string(),
        })
    })
}

enum Data {
    F32(Vec<f32>),
    F64(Vec<f64>),
    I64(Vec<i64>),
    U64(Vec<u64>),
    U8(Vec<u8>),
    Bool(Vec<bool>),
}

struct Array {
    name: &'static str,
    shape: Vec<usize>,
    data: Data,
}

fn obs_row_shape(space: &Space) -> Vec<usize> {
    match space {
        Space::Discrete { .. } => vec![1],
        Space::Box { shape, .. } => shape.clone(),
    }
}

fn obs_data(space: &Space, values: Vec<f32>) -> Data {
    match space {
        Space::Discrete { .. } => Data::I64(values.into_iter().map(|x| x as i64).collect()),
        Space::Box { .. } => Data::F32(values),
    }
}

fn build_arrays(dataset: &Dataset, labeled: bool) -> Vec<Array> {
    let d = dataset.obs_dim();
    let n_rows = dataset.total_steps();
    let n_eps = dataset.episodes.len();
    let mut obs = Vec::with_capacity(n_rows * d);
    let mut final_obs = Vec::with_capacity(n_eps * d);
    let mut rewards = Vec::with_capacity(n_rows);
    let mut starts = Vec::with_capacity(n_rows);
    let mut terminations = Vec::with_capacity(n_rows);
    let mut truncations = Vec::with_capacity(n_rows);
    let mut discrete = Vec::new();
    let mut continuous = Vec::new();
    for e in &dataset.episodes {
        let t = e.len();
        obs.extend_from_slice(&e.observations[..t * d]);
        final_obs.extend_from_slice(&e.observations[t * d..]);
        rewards.extend_from_slice(&e.rewards);
        starts.extend((0..t).map(|k| k == 0));
        terminations.extend_from_slice(&e.terminations);
        truncations.extend_from_slice(&e.truncations);
        match &e.actions {
            Some(Actions::Discrete(a)) => discrete.extend(a.iter().map(|&x| x as i64)),
            Some(Actions::Continuous { values, .. }) => continuous.extend_from_slice(values),
            None => {}
        }
    }
    let row = obs_row_shape(&dataset.observation_space);
    let with_rows = |n: usize, inner: &[usize]| {
        let mut s = vec![n];
        s.extend_from_slice(inner);
        s
    };
    let mut arrays = vec![Array {
        name: "obs",
        shape: with_rows(n_rows, &row),
        data: obs_data(&dataset.observation_space, obs),
    }];
    if labeled {
        arrays.push(match &dataset.action_space {
            Space::Discrete { .. } => Array {
                name: "actions",
                shape: vec![n_rows, 1],
                data: Data::I64(discrete),
            },
            Space::Box { shape, .. } => Array {
                name: "actions",
                shape: with_rows(n_rows, shape),
                data: Data::F32(continuous),
            },
        });
    }
    let meta = Meta {
        env_id: dataset.env_id.clone(),
        info: dataset.info.clone(),
    };
    let meta = serde_json::to_vec(&meta).unwrap_or_default();
    arrays.extend([
        Array {
            name: "rewards",
            shape: vec![n_rows],
            data: Data::F64(rewards),
        },
        Array {
            name: "episode_returns",
            shape: vec![n_eps],
            data: Data::F64(dataset.returns()),
        },
        Array {
            name: "episode_starts",
            shape: vec![n_rows],
            data: Data::Bool(starts),
        },
        Array {
            name: "bco_final_obs",
            shape: with_rows(n_eps, &row),
            data: obs_data(&dataset.observation_space, final_obs),
        },
        Array {
            name: "bco_terminations",
            shape: vec![n_rows],
            data: Data::Bool(terminations),
        },
        Array {
            name: "bco_truncations",
            shape: vec![n_rows],
            data: Data::Bool(truncations),
        },
        Array {
            name: "bco_seeds",
            shape: vec![n_eps],
            data: Data::U64(
                dataset
                    .episodes
                    .iter()
                    .map(|e| e.seed.unwrap_or(0))
                    .collect(),
            ),
        },
        Array {
            name: "bco_seed_known",
            shape: vec![n_eps],
            data: Data::Bool(dataset.episodes.iter().map(|e| e.seed.is_some()).collect()),
        },
        Array {
            name: "bco_meta",
            shape: vec![meta.len()],
            data: Data::U8(meta),
        },
    ]);
    arrays
}

fn write_npz(path: &Path, arrays: &[Array]) -> std::io::Result<()> {
    let file = std::fs::File::create(path)?;
    let mut npz = npyz::npz::NpzWriter::new(std::io::BufWriter::new(file));
    for a in arrays {
        match &a.data {
            Data::F32(v) => write_one(&mut npz, a, v)?,
            Data::F64(v) => write_one(&mut npz, a, v)?,
            Data::I64(v) => write_one(&mut npz, a, v)?,
            Data::U64(v) => write_one(&mut npz, a, v)?,
            Data::U8(v) => write_one(&mut npz, a, v)?,
            Data::Bool(v) => write_one(&mut npz, a, v)?,
        }
    }
    let mut out = npz
        .zip_writer()
        .finish()
        .map_err(|e| std::io::Error::other(e.to_string()))?;
    out.flush()?;
    out.get_ref().sync_all()
}

fn write_one<T, W>(
    npz: &mut npyz::npz::NpzWriter<W>,
    array: &Array,
    values: &[T],
) -> std::io::Result<()>
where
    T: npyz::AutoSerialize + Copy,
    W: std::io::Write + std::io::Seek,
{
    let bytes = std::mem::size_of_val(values) as u64;
    // np.savez stores its members uncompressed.
    let options = npyz::zip::write::FileOptions::default()
        .compression_method(npyz::zip::CompressionMethod::Stored)
        .large_file(bytes >= (1 << 31));
    let shape: Vec<u64> = array.shape.iter().map(|&d| d as u64).collect();
    let mut w = npz
        .array::<T>(array.name, options)?
        .default_dtype()
        .shape(&shape)
        .begin_nd()?;
    w.extend(values.iter().copied())?;
    w.finish()
}

// ------------------------------------------------------------------------------------------
// Loading
// ------------------------------------------------------------------------------------------

/// Read a Stable-Baselines expert `.npz` of `env_id` (its spaces come from `bco_envs::make`).
///
/// A missing file is [`DataError::NotFound`], an unreadable one or inconsistent arrays are
/// [`DataError::Corrupt`], arrays whose shapes do not fit the env (or a file that says it is of
/// another env) are [`DataError::EnvMismatch`]. The result is checked with
/// [`Dataset::validate`].
pub fn load(path: &Path, env_id: &str) -> Result<Dataset, DataError> {
    let env = bco_envs::make(env_id)?;
    if !path.is_file() {
        return Err(DataError::NotFound {
            path: path.to_path_buf(),
            why: if path.exists() {
                "not a file".into()
            } else {
                "no such file".into()
            },
        });
    }
    let corrupt = |why: String| DataError::Corrupt {
        path: path.to_path_buf(),
        why,
    };
    let mut npz = npyz::npz::NpzArchive::open(path)
        .map_err(|e| corrupt(format!("not an npz archive: {e}")))?;
    let mut read = |name: &str| read_array(&mut npz, name).map_err(&corrupt);
    let obs = read("obs")?.ok_or_else(|| corrupt("no `obs` array".into()))?;
    let actions = read("actions")?;
    let rewards = read("rewards")?.ok_or_else(|| corrupt("no `rewards` array".into()))?;
    let starts =
        read("episode_starts")?.ok_or_else(|| corrupt("no `episode_starts` array".into()))?;
    let returns = read("episode_returns")?;
    let final_obs = read("bco_final_obs")?;
    let terminations = read("bco_terminations")?;
    let truncations = read("bco_truncations")?;
    let seeds = read("bco_seeds")?;
    let seed_known = read("bco_seed_known")?;
    let meta = read("bco_meta")?;

    let info = match meta {
        None => DatasetInfo::default(),
        Some(m) => {
            let bytes = m.to_u8().map_err(|e| corrupt(format!("`bco_meta`: {e}")))?;
            let meta: Meta = serde_json::from_slice(&bytes)
                .map_err(|e| corrupt(format!("`bco_meta` is not bco's JSON: {e}")))?;
            if meta.env_id != env.id() {
                return Err(DataError::EnvMismatch {
                    what: format!("environment id (per {})", path.display()),
                    dataset: meta.env_id,
                    env: env.id().to_string(),
                    env_id: env.id().to_string(),
                });
            }
            meta.info
        }
    };

    let observation_space = env.observation_space().clone();
    let action_space = env.action_space().clone();
    let d = observation_space.flat_dim();
    let n = obs.rows();
    let obs_flat = obs_values(&obs, "obs", &observation_space, env.id(), path)?;
    let column = |a: &RawArray, what: &str| -> Result<(), DataError> {
        let ok = a.rows() == n && (a.shape.len() == 1 || (a.shape.len() == 2 && a.shape[1] == 1));
        if ok {
            Ok(())
        } else {
            Err(corrupt(format!(
                "`{what}` has shape {:?}, expected ({n},) like `obs`",
                a.shape
            )))
        }
    };
    column(&rewards, "rewards")?;
    column(&starts, "episode_starts")?;
    let rewards = rewards
        .to_f64()
        .map_err(|e| corrupt(format!("`rewards`: {e}")))?;
    let starts = starts
        .to_bool()
        .map_err(|e| corrupt(format!("`episode_starts`: {e}")))?;
    let actions = actions
        .map(|a| read_actions(&a, n, &action_space, env.id(), path))
        .transpose()?;

    // Episode boundaries.
    if n > 0 && !starts[0] {
        return Err(corrupt(
            "`episode_starts[0]` is false: the first row must start an episode".into(),
        ));
    }
    let mut bounds: Vec<usize> = (0..n).filter(|&i| starts[i]).collect();
    let n_eps = bounds.len();
    bounds.push(n);
    if let Some(r) = &returns
        && r.len() != n_eps
    {
        return Err(corrupt(format!(
            "`episode_returns` has {} entries but `episode_starts` marks {n_eps} episodes",
            r.len()
        )));
    }

    let exact = match (&final_obs, &terminations, &truncations) {
        (Some(f), Some(te), Some(tr)) => {
            if f.rows() != n_eps {
                return Err(corrupt(format!(
                    "`bco_final_obs` has {} rows for {n_eps} episodes",
                    f.rows()
                )));
            }
            let f = obs_values(f, "bco_final_obs", &observation_space, env.id(), path)?;
            column(te, "bco_terminations")?;
            column(tr, "bco_truncations")?;
            let te = te
                .to_bool()
                .map_err(|e| corrupt(format!("`bco_terminations`: {e}")))?;
            let tr = tr
                .to_bool()
                .map_err(|e| corrupt(format!("`bco_truncations`: {e}")))?;
            Some((f, te, tr))
        }
        (None, None, None) => None,
        _ => {
            return Err(corrupt(
                "`bco_final_obs`, `bco_terminations` and `bco_truncations` go together; some are missing"
                    .into(),
            ));
        }
    };
    let seeds: Vec<Option<u64>> = match (seeds, seed_known) {
        (Some(s), Some(k)) => {
            let s = s
                .to_u64()
                .map_err(|e| corrupt(format!("`bco_seeds`: {e}")))?;
            let k = k
                .to_bool()
                .map_err(|e| corrupt(format!("`bco_seed_known`: {e}")))?;
            if s.len() != n_eps || k.len() != n_eps {
                return Err(corrupt(format!(
                    "`bco_seeds`/`bco_seed_known` have {}/{} entries for {n_eps} episodes",
                    s.len(),
                    k.len()
                )));
            }
            s.into_iter().zip(k).map(|(s, k)| k.then_some(s)).collect()
        }
        _ => vec![None; n_eps],
    };

    let mut episodes = Vec::with_capacity(n_eps);
    for e in 0..n_eps {
        let (a, b) = (bounds[e], bounds[e + 1]);
        let episode = match &exact {
            Some((final_obs, te, tr)) => {
                let mut observations = obs_flat[a * d..b * d].to_vec();
                observations.extend_from_slice(&final_obs[e * d..(e + 1) * d]);
                Episode {
                    seed: seeds[e],
                    observations,
                    actions: actions.as_ref().map(|x| slice_actions(x, a, b)),
                    rewards: rewards[a..b].to_vec(),
                    terminations: te[a..b].to_vec(),
                    truncations: tr[a..b].to_vec(),
                }
            }
            None => {
                // b - a rows: b - a observations, b - a - 1 steps.
                let t = b - a - 1;
                let mut truncations = vec![false; t];
                if let Some(last) = truncations.last_mut() {
                    *last = true;
                }
                Episode {
                    seed: seeds[e],
                    observations: obs_flat[a * d..b * d].to_vec(),
                    actions: actions.as_ref().map(|x| slice_actions(x, a, b - 1)),
                    rewards: rewards[a..b - 1].to_vec(),
                    terminations: vec![false; t],
                    truncations,
                }
            }
        };
        episodes.push(episode);
    }
    let dataset = Dataset {
        env_id: env.id().to_string(),
        observation_space,
        action_space,
        episodes,
        info,
    };
    dataset.validate()?;
    Ok(dataset)
}

fn slice_actions(actions: &Actions, a: usize, b: usize) -> Actions {
    match actions {
        Actions::Discrete(v) => Actions::Discrete(v[a..b].to_vec()),
        Actions::Continuous { dim, values } => Actions::Continuous {
            dim: *dim,
            values: values[a * dim..b * dim].to_vec(),
        },
    }
}

/// An array as read, its values widened.
struct RawArray {
    shape: Vec<usize>,
    values: RawValues,
}

enum RawValues {
    Float(Vec<f64>),
    Int(Vec<i128>),
    Bool(Vec<bool>),
}

impl RawArray {
    fn rows(&self) -> usize {
        self.shape.first().copied().unwrap_or(1)
    }

    fn len(&self) -> usize {
        match &self.values {
            RawValues::Float(v) => v.len(),
            RawValues::Int(v) => v.len(),
            RawValues::Bool(v) => v.len(),
        }
    }

    fn to_f64(&self) -> Result<Vec<f64>, String> {
        match &self.values {
            RawValues::Float(v) => Ok(v.clone()),
            RawValues::Int(v) => Ok(v.iter().map(|&x| x as f64).collect()),
            RawValues::Bool(_) => Err("booleans where numbers were expected".into()),
        }
    }

    fn to_f32(&self) -> Result<Vec<f32>, String> {
        Ok(self.to_f64()?.into_iter().map(|x| x as f32).collect())
    }

    fn to_bool(&self) -> Result<Vec<bool>, String> {
        match &self.values {
            RawValues::Bool(v) => Ok(v.clone()),
            RawValues::Int(v) => Ok(v.iter().map(|&x| x != 0).collect()),
            RawValues::Float(_) => Err("floats where booleans were expected".into()),
        }
    }

    fn to_ints(&self) -> Result<Vec<i128>, String> {
        match &self.values {
            RawValues::Int(v) => Ok(v.clone()),
            RawValues::Bool(v) => Ok(v.iter().map(|&x| i128::from(x)).collect()),
            RawValues::Float(v) => v
                .iter()
                .map(|&x| {
                    if x.fract() == 0.0 && x.abs() < 9.0e15 {
                        Ok(x as i128)
                    } else {
                        Err(format!("{x} where an integer was expected"))
                    }
                })
                .collect(),
        }
    }

    fn to_u64(&self) -> Result<Vec<u64>, String> {
        self.to_ints()?
            .into_iter()
            .map(|x| u64::try_from(x).map_err(|_| format!("{x} is not a u64")))
            .collect()
    }

    fn to_u8(&self) -> Result<Vec<u8>, String> {
        self.to_ints()?
            .into_iter()
            .map(|x| u8::try_from(x).map_err(|_| format!("{x} is not a byte")))
            .collect()
    }
}

fn shape_str(shape: &[usize]) -> String {
    match shape {
        [d] => format!("({d},)"),
        _ => {
            let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
            format!("({})", dims.join(", "))
        }
    }
}

/// The observations of `array` (`(N, *shape)` or flattened `(N, dim)`), row-major float32.
fn obs_values(
    array: &RawArray,
    name: &str,
    space: &Space,
    env_id: &str,
    path: &Path,
) -> Result<Vec<f32>, DataError> {
    let n = array.rows();
    let row = obs_row_shape(space);
    let d = space.flat_dim();
    let shape_ok = !array.shape.is_empty()
        && (array.shape[1..] == row[..]
            || array.shape[1..] == [d]
            || (space.is_discrete() && array.shape.len() == 1));
    if !shape_ok {
        return Err(DataError::EnvMismatch {
            what: format!("observation shape (`{name}`: {})", shape_str(&array.shape)),
            dataset: shape_str(&array.shape[1.min(array.shape.len())..]),
            env: shape_str(&row),
            env_id: env_id.to_string(),
        });
    }
    debug_assert_eq!(array.len(), n * d);
    array.to_f32().map_err(|e| DataError::Corrupt {
        path: path.to_path_buf(),
        why: format!("`{name}`: {e}"),
    })
}

fn read_actions(
    array: &RawArray,
    n: usize,
    space: &Space,
    env_id: &str,
    path: &Path,
) -> Result<Actions, DataError> {
    let mismatch = |want: String| DataError::EnvMismatch {
        what: format!("action shape (`actions`: {})", shape_str(&array.shape)),
        dataset: shape_str(&array.shape[1.min(array.shape.len())..]),
        env: want,
        env_id: env_id.to_string(),
    };
    let corrupt = |why: String| DataError::Corrupt {
        path: path.to_path_buf(),
        why: format!("`actions`: {why}"),
    };
    if array.shape.is_empty() {
        return Err(corrupt("a scalar, expected one row per step".into()));
    }
    if array.rows() != n {
        return Err(corrupt(format!("{} rows but `obs` has {n}", array.rows())));
    }
    match space {
        Space::Discrete { .. } => {
            if !(array.shape.len() == 1 || array.shape[1..] == [1]) {
                return Err(mismatch("(1,)".into()));
            }
            let ints = array.to_ints().map_err(corrupt)?;
            let mut out = Vec::with_capacity(ints.len());
            for (i, a) in ints.into_iter().enumerate() {
                let a = usize::try_from(a)
                    .map_err(|_| corrupt(format!("{a} at row {i} is not a Discrete action")))?;
                out.push(a);
            }
            Ok(Actions::Discrete(out))
        }
        Space::Box { shape, .. } => {
            let d = space.flat_dim();
            if !(array.shape[1..] == shape[..] || array.shape[1..] == [d]) {
                return Err(mismatch(shape_str(shape)));
            }
            let values = array.to_f32().map_err(corrupt)?;
            Ok(Actions::Continuous { dim: d, values })
        }
    }
}

fn read_array<R: std::io::Read + std::io::Seek>(
    npz: &mut npyz::npz::NpzArchive<R>,
    name: &str,
) -> Result<Option<RawArray>, String> {
    let npy = match npz.by_name(name) {
        Ok(Some(npy)) => npy,
        Ok(None) => return Ok(None),
        Err(e) => return Err(format!("`{name}` is unreadable: {e}")),
    };
    let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
    let order = npy.order();
    let npyz::DType::Plain(ts) = npy.dtype() else {
        return Err(format!("`{name}` is a structured array, expected numbers"));
    };
    if ts.uses_pickled_array() {
        return Err(format!(
            "`{name}` is an array of Python objects (pickled), which only Python can read; re-save it with a numeric dtype, e.g. `.astype(bool)` or `.astype(np.float64)`"
        ));
    }
    let err = |e: std::io::Error| format!("`{name}` is unreadable: {e}");
    use npyz::TypeChar as C;
    let values = match (ts.type_char(), ts.size_field()) {
        (C::Float, 4) => RawValues::Float(
            npy.into_vec::<f32>()
                .map_err(err)?
                .into_iter()
                .map(f64::from)
                .collect(),
        ),
        (C::Float, 8) => RawValues::Float(npy.into_vec::<f64>().map_err(err)?),
        (C::Int, 1) => ints(npy.into_vec::<i8>().map_err(err)?),
        (C::Int, 2) => ints(npy.into_vec::<i16>().map_err(err)?),
        (C::Int, 4) => ints(npy.into_vec::<i32>().map_err(err)?),
        (C::Int, 8) => ints(npy.into_vec::<i64>().map_err(err)?),
        (C::Uint, 1) => ints(npy.into_vec::<u8>().map_err(err)?),
        (C::Uint, 2) => ints(npy.into_vec::<u16>().map_err(err)?),
        (C::Uint, 4) => ints(npy.into_vec::<u32>().map_err(err)?),
        (C::Uint, 8) => ints(npy.into_vec::<u64>().map_err(err)?),
        (C::Bool, 1) => RawValues::Bool(npy.into_vec::<bool>().map_err(err)?),
        _ => {
            return Err(format!(
                "`{name}` has dtype {ts}, expected numbers or booleans"
            ));
        }
    };
    let mut array = RawArray { shape, values };
    let expected = array
        .shape
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d));
    if expected != Some(array.len()) {
        return Err(format!(
            "`{name}` holds {} values for shape {:?}",
            array.len(),
            array.shape
        ));
    }
    if order == npyz::Order::Fortran && array.shape.len() > 1 {
        array.values = match array.values {
            RawValues::Float(v) => RawValues::Float(fortran_to_c(&v, &array.shape)),
            RawValues::Int(v) => RawValues::Int(fortran_to_c(&v, &array.shape)),
            RawValues::Bool(v) => RawValues::Bool(fortran_to_c(&v, &array.shape)),
        };
    }
    Ok(Some(array))
}

fn ints<T: Into<i128>>(v: Vec<T>) -> RawValues {
    RawValues::Int(v.into_iter().map(Into::into).collect())
}

/// Reorder column-major values into row-major ones.
fn fortran_to_c<T: Copy>(values: &[T], shape: &[usize]) -> Vec<T> {
    let mut out = Vec::with_capacity(values.len());
    let mut index = vec![0usize; shape.len()];
    for _ in 0..values.len() {
        // Column-major offset of `index`.
        let mut offset = 0;
        let mut stride = 1;
        for (k, &dim) in shape.iter().enumerate() {
            offset += index[k] * stride;
            stride *= dim;
        }
        out.push(values[offset]);
        // Advance `index` in row-major order.
        for k in (0..shape.len()).rev() {
            index[k] += 1;
            if index[k] < shape[k] {
                break;
            }
            index[k] = 0;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fortran_order_is_transposed() {
        // [[1, 2, 3], [4, 5, 6]] stored column-major.
        let f = [1, 4, 2, 5, 3, 6];
        assert_eq!(fortran_to_c(&f, &[2, 3]), vec![1, 2, 3, 4, 5, 6]);
    }
}
