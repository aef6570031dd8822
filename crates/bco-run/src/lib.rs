//! What every training run shares, whether it trains an imitation learner (`bco`) or an expert
//! (`bco-rl`): the [`Error`], the [`Observer`] that shows progress, the seeding of a run's
//! stages ([`stage_rng`]), the run-directory core ([`RunCore`]: open or resume a folder for
//! one config, refuse another, an exclusive lock against a second process, atomic commits)
//! with its [`progress`] file and [`commit`] record.

pub mod commit;
mod error;
mod kwargs;
mod observer;
pub mod progress;
mod rundir;
mod seeds;
pub mod tensorboard;

pub use error::Error;
pub use kwargs::env_kwargs;
pub use observer::{Observer, Quiet, Row};
pub use progress::Metrics;
pub use rundir::{CHECKPOINTS, CONFIG, Opened, Reopen, RunCore, STATE, in_use, run_error};
pub use seeds::{Stage, stage_rng};
