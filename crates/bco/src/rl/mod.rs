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
mod replay;
pub mod run;
pub mod sac;

pub use replay::{Batch, ReplayBuffer};

use rand::Rng;
use rand_distr::StandardNormal;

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
