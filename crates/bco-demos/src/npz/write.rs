//! [`save`]: a dataset as the arrays Stable-Baselines writes, and bco's own beside them.

use std::io::Write;
use std::path::Path;

use bco_envs::Space;
use npyz::WriterBuilder;

use super::{Meta, obs_row_shape};
use crate::{Actions, DataError, Dataset, Episode, atomic};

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
