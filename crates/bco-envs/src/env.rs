//! The [`Env`] trait: Gymnasium's `reset`/`step` contract, plus exact state access.

use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::{EnvError, Space};

/// The random generator every environment and policy draws from: ChaCha8, because its stream
/// is fixed by its seed on every platform and every version of `rand_chacha`.
pub type EnvRng = rand_chacha::ChaCha8Rng;

/// A generator seeded from a `u64`.
pub fn seeded_rng(seed: u64) -> EnvRng {
    EnvRng::seed_from_u64(seed)
}

/// An action: an integer for a `Discrete` space, float32 values for a `Box`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Action {
    Discrete(usize),
    Continuous(Vec<f32>),
}

impl Action {
    pub(crate) fn kind(&self) -> &'static str {
        match self {
            Action::Discrete(_) => "discrete",
            Action::Continuous(_) => "continuous",
        }
    }

    /// The integer of a discrete action.
    pub fn as_discrete(&self) -> Option<usize> {
        match self {
            Action::Discrete(a) => Some(*a),
            Action::Continuous(_) => None,
        }
    }

    /// The values of a continuous action.
    pub fn as_continuous(&self) -> Option<&[f32]> {
        match self {
            Action::Discrete(_) => None,
            Action::Continuous(v) => Some(v),
        }
    }
}

/// What `step` returns: Gymnasium's `(obs, reward, terminated, truncated)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The next observation, float32 as Gymnasium returns it.
    pub obs: Vec<f32>,
    /// The reward, as the Python float Gymnasium returns.
    pub reward: f64,
    /// The MDP ended (goal reached, pole fell, ...).
    pub terminated: bool,
    /// The episode was cut short by the time limit. Both flags can be true at once.
    pub truncated: bool,
}

impl Step {
    /// The episode is over, for whichever reason.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// The Python type Gymnasium gives an info value, so that bco's Python envs give the same type
/// (and a vector env's batched array the same dtype, which `SyncVectorEnv` takes from it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InfoKind {
    /// `np.float64` (a value read from MuJoCo's data, or computed from one).
    Float64,
    /// `np.float32` (a float32 control cost); the value is exactly a float32.
    Float32,
    /// A Python `float`.
    Float,
}

/// One entry of Gymnasium's `info` dict.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InfoItem {
    pub key: &'static str,
    pub value: f64,
    pub kind: InfoKind,
}

/// Gymnasium's `info` dict of a reset or a step, in Gymnasium's key order.
pub type Info = Vec<InfoItem>;

/// The exact physical state of an environment, for replay and tests.
///
/// In JSON it is `{"state": [...]}` (Gymnasium's `env.unwrapped.state`, float64) for classic
/// control and `{"qpos": [...], "qvel": [...]}` for MuJoCo environments. An env whose state
/// bco cannot read (a Gymnasium env in Python) is put back where it was by replaying: it is
/// `{"reset_seed": s, "actions": [...]}`, the seed of its last reset and every action since,
/// which Gymnasium's seeding contract makes deterministic.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum PhysicalState {
    Classic {
        state: Vec<f64>,
    },
    Mujoco {
        qpos: Vec<f64>,
        qvel: Vec<f64>,
    },
    Replay {
        reset_seed: u64,
        actions: Vec<Action>,
    },
}

/// An environment with Gymnasium semantics.
///
/// Implement the six required methods; the time limit and the reset-before-step check are
/// added by [`crate::TimeLimit`], which [`crate::make`] wraps around every registered env.
pub trait Env: Send {
    /// The Gymnasium id, e.g. `MountainCar-v0`.
    fn id(&self) -> &str;

    fn observation_space(&self) -> &Space;

    fn action_space(&self) -> &Space;

    /// Start an episode and return its first observation. `Some(seed)` reseeds the env's own
    /// generator (as `env.reset(seed=...)`); `None` continues its stream. An env that was never
    /// seeded behaves as if seeded with 0, so that runs are reproducible. bco's own envs never
    /// fail here; an env in Python can raise ([`EnvError::Foreign`]).
    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError>;

    /// Advance one step. A discrete action out of range or an action of the wrong kind or
    /// length is an error; continuous values out of bounds are handled as Gymnasium does.
    fn step(&mut self, action: &Action) -> Result<Step, EnvError>;

    /// The exact physical state, or, for an env that cannot give one (an env in Python), the
    /// seed of its last reset and the actions since ([`PhysicalState::Replay`]).
    fn state(&self) -> Result<PhysicalState, EnvError>;

    /// Put the env in an exact physical state and return the observation there. Under a
    /// [`crate::TimeLimit`] the step count restarts from 0, as after a reset.
    fn set_state(&mut self, state: &PhysicalState) -> Result<Vec<f32>, EnvError>;

    /// The registered time limit, if this env (or a wrapper) applies one.
    fn max_episode_steps(&self) -> Option<usize> {
        None
    }

    /// The current observation in float64, for an env whose Gymnasium observations are
    /// float64 (the MuJoCo envs): the values the float32 observation rounds, computed on
    /// request. `None` for the others.
    fn obs_f64(&self) -> Option<Vec<f64>> {
        None
    }

    /// Gymnasium's `info` of the last `reset` or `step` (after `set_state`, the keys of a
    /// reset's info), computed on request from what the step kept, so that stepping without
    /// asking for it costs nothing. Empty for an env whose Gymnasium info is `{}`.
    fn info(&self) -> Info {
        Info::new()
    }
}

impl<E: Env + ?Sized> Env for Box<E> {
    fn id(&self) -> &str {
        (**self).id()
    }
    fn observation_space(&self) -> &Space {
        (**self).observation_space()
    }
    fn action_space(&self) -> &Space {
        (**self).action_space()
    }
    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError> {
        (**self).reset(seed)
    }
    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        (**self).step(action)
    }
    fn state(&self) -> Result<PhysicalState, EnvError> {
        (**self).state()
    }
    fn set_state(&mut self, state: &PhysicalState) -> Result<Vec<f32>, EnvError> {
        (**self).set_state(state)
    }
    fn max_episode_steps(&self) -> Option<usize> {
        (**self).max_episode_steps()
    }
    fn obs_f64(&self) -> Option<Vec<f64>> {
        (**self).obs_f64()
    }
    fn info(&self) -> Info {
        (**self).info()
    }
}

/// Read a classic-control state of exactly `N` values, or say what was expected.
pub(crate) fn classic_state<const N: usize>(
    env: &str,
    state: &PhysicalState,
    layout: &'static str,
) -> Result<[f64; N], EnvError> {
    match state {
        PhysicalState::Classic { state } => {
            state
                .as_slice()
                .try_into()
                .map_err(|_| EnvError::WrongStateLength {
                    env: env.to_string(),
                    expected: N,
                    got: state.len(),
                    layout,
                })
        }
        PhysicalState::Mujoco { .. } | PhysicalState::Replay { .. } => {
            Err(EnvError::WrongStateKind {
                env: env.to_string(),
                expected: "{\"state\": [...]}",
            })
        }
    }
}
