//! Environments with Gymnasium semantics, and nothing else.
//!
//! This crate is the bottom of the workspace: it holds the [`Env`] trait, the [`Space`]s,
//! the [`TimeLimit`] that `gym.make` applies, the registry of Gymnasium ids ([`make`],
//! [`registry`]) and the environments themselves. It has no neural-network or file-format
//! dependency so that it builds in seconds.
//!
//! The classic-control environments are exact to Gymnasium 1.x: from the same state and the
//! same actions they give the same float32 observations bit for bit, the same float64 rewards
//! and the same flags (the fixture tests under `tests/` replay recorded Gymnasium trajectories).
//!
//! ```
//! use bco_envs::{make, Action};
//! let mut env = make("MountainCar-v0").unwrap();
//! let obs = env.reset(Some(42)).unwrap();
//! assert_eq!(obs.len(), 2);
//! let step = env.step(&Action::Discrete(2)).unwrap();
//! assert_eq!(step.reward, -1.0);
//! ```

pub mod classic;
mod env;
mod error;
#[cfg(feature = "mujoco")]
pub mod mujoco;
mod registry;
mod spaces;
mod time_limit;

pub use env::{Action, Env, EnvRng, Info, InfoItem, InfoKind, PhysicalState, Step, seeded_rng};
pub use error::{EnvError, ForeignError};
pub use registry::{
    EnvFactory, EnvSpec, PYTHON_PREFIX, Registration, gymnasium_name, make, register, registry,
    set_resolver, spec,
};
pub use spaces::Space;
pub use time_limit::TimeLimit;
