//! [`load`]: a Stable-Baselines expert `.npz` (with bco's own arrays, or without them) back
//! into a dataset.

use std::path::Path;

use bco_envs::Space;

use super::{Meta, obs_row_shape};
use crate::{Actions, DataError, Dataset, DatasetInfo, Episode};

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
