//! Reinforcement learning for experts: Soft Actor-Critic for continuous actions and DQN for
//! discrete ones, with Stable-Baselines3's defaults, training in a resumable run directory.
//!
//! * [`sac`], [`dqn`]: the algorithms, each with its config at the top of its file.
//! * [`ReplayBuffer`]: uniform experience replay that bootstraps through time-limit
//!   truncations (only `terminated` transitions cut the return).
//! * [`run`]: the expert run directory (progress, evaluations, checkpoints, resume).
//!
//! The networks train on burn (the device chosen by name, as [`crate::nn`]); the actor a run
//! leaves behind is a plain [`Net`](crate::nn::Net) with a
//! [`Head::TanhGaussian`](crate::nn::Head::TanhGaussian) head, which `bco eval --policy` and
//! `bco demos collect --expert` load like any other network file.

pub mod dqn;
mod pair;
pub mod ppo;
mod replay;
pub mod run;
pub mod sac;

pub use replay::{Batch, ReplayBuffer};

use burn::module::ParamId;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Bytes, Device, Tensor, TensorData};
use rand::Rng;
use rand_distr::StandardNormal;

use crate::Error;
use crate::nn::NnError;
use crate::nn::train::read;

/// Stable-Baselines3's bounds on the actor's log standard deviation.
pub const LOG_STD_MIN: f32 = -20.0;
pub const LOG_STD_MAX: f32 = 2.0;

/// A draw from the tanh-squashed Gaussian whose raw actor outputs are `out` (`dim` means,
/// then `dim` log standard deviations): `tanh(mean + exp(log_std) * eps)`, `eps ~ N(0, 1)`,
/// a point of `[-1, 1]^dim` (map it onto the action box with [`crate::nn::squash`]).
pub fn sample_squashed(out: &[f32], rng: &mut impl Rng) -> Vec<f32> {
    let dim = out.len() / 2;
    (0..dim)
        .map(|k| {
            let eps: f32 = rng.sample(StandardNormal);
            let log_std = out[dim + k].clamp(LOG_STD_MIN, LOG_STD_MAX);
            (out[k] + log_std.exp() * eps).tanh()
        })
        .collect()
}

/// A `[rows, cols]` tensor of row-major `v` on `device`.
pub(crate) fn tensor2(v: Vec<f32>, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v, [rows, cols]), device)
}

/// Adam with PyTorch's betas and this `epsilon`, going on from `saved` (burn's optimizer
/// record as burnpack bytes) unless it is empty.
pub(crate) fn adam(epsilon: f64, saved: Vec<u8>) -> Result<ModuleOptimizer, Error> {
    let optim = crate::nn::adam::FusedAdam::module_optimizer(epsilon as f32);
    if saved.is_empty() {
        return Ok(optim);
    }
    optim
        .from_bytes(Bytes::from_bytes_vec(saved))
        .map_err(|e| Error::Nn(NnError::Backend(format!("optimizer state: {e:?}"))))
}

/// An optimizer's state as burnpack bytes, for a checkpoint.
pub(crate) fn adam_bytes(optim: &ModuleOptimizer) -> Result<Vec<u8>, Error> {
    optim
        .into_bytes()
        .map(|b| b.to_vec())
        .map_err(|e| Error::Nn(NnError::Backend(format!("optimizer state: {e:?}"))))
}

/// The rank of a parameter tensor (weights are matrices, biases and log stds vectors).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum ParamRank {
    One,
    Two,
}

/// Scale the gradients of the parameters `ids` so that their global L2 norm is at most
/// `max_norm` (PyTorch's `clip_grad_norm_`, which SB3 applies; burn's own clipping is per
/// tensor).
pub(crate) fn clip_grad_norm(
    grads: &mut GradientsParams,
    ids: &[(ParamId, ParamRank)],
    max_norm: f64,
) -> Result<(), Error> {
    let mut sq = 0f64;
    for &(id, rank) in ids {
        let s = match rank {
            ParamRank::Two => grads.get::<2>(id).map(|g| g.square().sum()),
            ParamRank::One => grads.get::<1>(id).map(|g| g.square().sum()),
        };
        if let Some(s) = s {
            sq += read(s)?[0] as f64;
        }
    }
    // PyTorch: clip_coef = max_norm / (norm + 1e-6), applied when below 1.
    let coef = max_norm / (sq.sqrt() + 1e-6);
    if coef < 1.0 {
        for &(id, rank) in ids {
            match rank {
                ParamRank::Two => {
                    if let Some(g) = grads.remove::<2>(id) {
                        grads.register(id, g.mul_scalar(coef));
                    }
                }
                ParamRank::One => {
                    if let Some(g) = grads.remove::<1>(id) {
                        grads.register(id, g.mul_scalar(coef));
                    }
                }
            }
        }
    }
    Ok(())
}
