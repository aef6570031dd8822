//! Experts and demonstrations: everything between an environment and a learner.
//!
//! - [`policy`]: the [`Policy`] trait, the random policy, the scripted MountainCar expert and
//!   the paper's epsilon-expert wrapper;
//! - [`rollout`]: collecting episodes from a policy in parallel, deterministically;
//! - [`threads`]: the one rayon pool each entry point installs, which all the work below runs on;
//! - [`dataset`]: demonstration datasets, observation-only versions and the labeled split `D0`;
//! - [`minari`] and [`npz`]: the files the field uses (Minari's HDF5 layout, Stable-Baselines'
//!   expert `.npz`).

pub mod atomic;
pub mod checksum;
pub mod dataset;
mod error;
pub mod failpoint;
pub mod minari;
pub mod npz;
pub mod policy;
pub mod rollout;
pub mod threads;

pub use dataset::{Actions, Dataset, DatasetInfo, Episode, ObservationDtype, StoredDataset};
pub use error::DataError;
pub use policy::{EpsilonExpert, Policy, RandomPolicy, ScriptedMountainCar};
pub use rollout::{ReturnStats, RolloutConfig, collect_episodes, evaluate};
