//! A Gymnasium env in Python as a bco [`Env`]: the bridge that lets every learner, rollout and
//! evaluation of bco run on a user's own environment.
//!
//! [`GymEnv`] wraps a `gymnasium.Env`: Box and Discrete spaces (any other space is a clear
//! error naming it), observations cast to float32 as bco's MuJoCo envs do, `terminated` and
//! `truncated` kept apart, seeded resets. The GIL is held only around each call into the env.
//! A Python exception raised inside it travels as [`EnvError::Foreign`] carrying the `PyErr`
//! itself, so that the Python package raises that exception again, traceback and all.
//!
//! Its physical state is out of bco's reach: [`Env::state`] gives the seed of the last reset
//! and the actions since ([`PhysicalState::Replay`]), and [`Env::set_state`] replays them,
//! which Gymnasium's seeding contract makes exact.
//!
//! [`registration`] turns a Python callable that makes envs into a
//! [`bco_envs::Registration`]; [`install_resolver`] lets `bco_envs::make("py:MODULE:ID")`
//! import `MODULE` and make `ID` with `gymnasium.make`, in the Python package and in a CLI built
//! with the `python` feature (which embeds the interpreter: [`embed`]).

// The names the crate doc links to.
#[cfg(doc)]
use bco_envs::{Env, EnvError, PhysicalState};

mod arrays;
mod env;
mod error;
mod interpreter;
mod registration;
mod spaces;

pub use env::GymEnv;
pub use error::PythonError;
pub use interpreter::embed;
pub use registration::{GymFactory, gym_id, install_resolver, registration, resolve};
