//! Uniform experience replay.

use std::path::Path;

use rand::Rng;
use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use crate::Error;
use bco_nn::{bytes_of, f32s};
use bco_run::run_error;

/// A ring buffer of transitions `(s, a, r, s', terminated)`, Stable-Baselines3's
/// `ReplayBuffer` with `handle_timeout_termination`: a transition cut by the time limit is
/// stored as not terminated, so its target bootstraps from `s'` (the true last observation,
/// not the next episode's first).
///
/// Actions are stored as the learner sees them (SAC: scaled to `[-1, 1]`; a discrete action:
/// its index as one float).
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayBuffer {
    obs_dim: usize,
    act_dim: usize,
    capacity: usize,
    /// The slot the next transition goes to, once the buffer is full.
    pos: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    next_obs: Vec<f32>,
    terminated: Vec<f32>,
}

/// A minibatch, row-major.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    pub size: usize,
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub next_obs: Vec<f32>,
    /// 1 where the transition ended the MDP, else 0.
    pub terminated: Vec<f32>,
}

impl ReplayBuffer {
    pub fn new(obs_dim: usize, act_dim: usize, capacity: usize) -> Self {
        Self {
            obs_dim,
            act_dim,
            capacity: capacity.max(1),
            pos: 0,
            obs: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            next_obs: Vec::new(),
            terminated: Vec::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Store a transition; once full, the oldest is overwritten.
    pub fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f64,
        next_obs: &[f32],
        terminated: bool,
    ) {
        debug_assert_eq!(obs.len(), self.obs_dim);
        debug_assert_eq!(action.len(), self.act_dim);
        let t = if terminated { 1.0 } else { 0.0 };
        if self.len() < self.capacity {
            self.obs.extend_from_slice(obs);
            self.actions.extend_from_slice(action);
            self.rewards.push(reward as f32);
            self.next_obs.extend_from_slice(next_obs);
            self.terminated.push(t);
            return;
        }
        let (i, o, a) = (self.pos, self.obs_dim, self.act_dim);
        self.obs[i * o..(i + 1) * o].copy_from_slice(obs);
        self.actions[i * a..(i + 1) * a].copy_from_slice(action);
        self.rewards[i] = reward as f32;
        self.next_obs[i * o..(i + 1) * o].copy_from_slice(next_obs);
        self.terminated[i] = t;
        self.pos = (self.pos + 1) % self.capacity;
    }

    /// `size` transitions drawn uniformly with replacement (as SB3). The buffer must not be
    /// empty.
    pub fn sample(&self, size: usize, rng: &mut impl Rng, batch: &mut Batch) {
        let rows: Vec<usize> = (0..size).map(|_| rng.random_range(0..self.len())).collect();
        self.gather(&rows, batch);
    }

    /// The transitions at `rows` (indices below [`ReplayBuffer::len`]), in that order.
    pub fn gather(&self, rows: &[usize], batch: &mut Batch) {
        let (o, a) = (self.obs_dim, self.act_dim);
        batch.size = rows.len();
        for (out, data, width) in [
            (&mut batch.obs, &self.obs, o),
            (&mut batch.actions, &self.actions, a),
            (&mut batch.rewards, &self.rewards, 1),
            (&mut batch.next_obs, &self.next_obs, o),
            (&mut batch.terminated, &self.terminated, 1),
        ] {
            out.clear();
            extend_rows(out, data, width, rows);
        }
    }

    /// Write the buffer to a safetensors file (atomically).
    pub fn save(&self, path: &Path) -> Result<(), Error> {
        let n = self.len();
        let tensors = [
            ("obs", vec![n, self.obs_dim], bytes_of(&self.obs)),
            ("actions", vec![n, self.act_dim], bytes_of(&self.actions)),
            ("rewards", vec![n], bytes_of(&self.rewards)),
            ("next_obs", vec![n, self.obs_dim], bytes_of(&self.next_obs)),
            ("terminated", vec![n], bytes_of(&self.terminated)),
        ];
        let views = tensors
            .iter()
            .map(|(name, shape, data)| {
                TensorView::new(Dtype::F32, shape.clone(), data).map(|v| (name.to_string(), v))
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| run_error(path, e))?;
        let info = std::collections::HashMap::from([
            ("format".to_string(), "bco-replay".to_string()),
            ("capacity".to_string(), self.capacity.to_string()),
            ("pos".to_string(), self.pos.to_string()),
        ]);
        let data = safetensors::serialize(views, Some(info)).map_err(|e| run_error(path, e))?;
        bco_demos::atomic::write_bytes(path, &data)?;
        Ok(())
    }

    /// Read a buffer written by [`ReplayBuffer::save`]; its dimensions must be these.
    pub fn load(path: &Path, obs_dim: usize, act_dim: usize) -> Result<Self, Error> {
        let err = |why: String| Error::Run {
            path: path.to_path_buf(),
            why: format!("replay buffer: {why}; delete the run's checkpoints to start afresh"),
        };
        let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
        let (_, meta) = SafeTensors::read_metadata(&bytes).map_err(|e| err(e.to_string()))?;
        let info = meta.metadata().clone().unwrap_or_default();
        if info.get("format").map(String::as_str) != Some("bco-replay") {
            return Err(err("not a bco replay buffer".into()));
        }
        let num = |k: &str| -> Result<usize, Error> {
            info.get(k)
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| err(format!("no {k:?} in its metadata")))
        };
        let (capacity, pos) = (num("capacity")?, num("pos")?);
        let st = SafeTensors::deserialize(&bytes).map_err(|e| err(e.to_string()))?;
        let get = |name: &str, width: usize| -> Result<Vec<f32>, Error> {
            let t = st
                .tensor(name)
                .map_err(|_| err(format!("no tensor {name:?}")))?;
            if t.dtype() != Dtype::F32 || t.shape().iter().skip(1).product::<usize>() != width {
                return Err(err(format!(
                    "tensor {name:?} is {:?} {:?}, expected F32 rows of {width}",
                    t.dtype(),
                    t.shape()
                )));
            }
            Ok(f32s(t.data()))
        };
        let buf = Self {
            obs_dim,
            act_dim,
            capacity,
            pos,
            obs: get("obs", obs_dim)?,
            actions: get("actions", act_dim)?,
            rewards: get("rewards", 1)?,
            next_obs: get("next_obs", obs_dim)?,
            terminated: get("terminated", 1)?,
        };
        let n = buf.rewards.len();
        if buf.obs.len() != n * obs_dim
            || buf.actions.len() != n * act_dim
            || buf.next_obs.len() != n * obs_dim
            || buf.terminated.len() != n
            || n > capacity
            || pos >= capacity
        {
            return Err(err("its tensors disagree in length".into()));
        }
        Ok(buf)
    }
}

/// Append the rows `rows` of `data` (rows of `width` values) to `out`, in that order: a copy
/// of each row's slice.
pub(crate) fn extend_rows(out: &mut Vec<f32>, data: &[f32], width: usize, rows: &[usize]) {
    for &i in rows {
        out.extend_from_slice(&data[i * width..(i + 1) * width]);
    }
}
