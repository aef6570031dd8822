//! Learners from demonstrations: the networks (policy and inverse dynamics model), BC, BCO,
//! BCO*, and their evaluation in normalized reward.
//!
//! Every algorithm has the same shape (as in Stable-Baselines3): a config struct with the
//! paper's defaults at the top of its file, and a `train(config, demos, evaluator, seed, state,
//! observer)` that returns the final [`algo::State`] (the policy, the inverse model, the
//! per-iteration records). [`experiment::run`] ties one to a run directory.

pub mod algo;
pub mod bc;
pub mod bco;
pub mod bco_star;
pub mod data;
mod error;
pub mod evaluation;
pub mod experiment;
pub mod gail;
pub mod nn;
pub mod normalize;
pub mod rl;
pub mod run;
pub mod value_dice;

pub use error::Error;
