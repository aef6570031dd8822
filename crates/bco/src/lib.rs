//! The imitation learners (BC, BCO, BCO*, and the paper's baselines GAIL, GAIfO, Value-DICE,
//! with PPO on the reward), experiments from TOML, run directories, and evaluation in
//! normalized reward. The networks are `bco-nn`'s, the expert trainers `bco-rl`'s.
//!
//! Every learner has the same shape (as in Stable-Baselines3): a config struct with the
//! paper's defaults at the top of its file implementing [`learner::Learner`], and a
//! `train(config, demos, evaluator, seed, state, commit)` that returns the final
//! [`algo::State`] (the policy, the inverse model, the per-iteration records).
//! [`experiment::run_learner`] ties any learner to a run directory.

pub mod algo;
pub mod bc;
pub mod bco;
pub mod bco_star;
pub mod collect;
pub mod data;
pub mod evaluation;
pub mod experiment;
pub mod gail;
pub mod learner;
pub mod normalize;
pub mod policies;
pub mod ppo;
pub mod run;
pub mod semi_supervised;
pub mod setup;
pub mod value_dice;

pub use bco_run::Error;
