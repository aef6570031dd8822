//! Gymnasium ids, their time limits, and `make`.

use crate::classic::{Acrobot, CartPole, MountainCar, MountainCarContinuous, Pendulum};
use crate::{Env, EnvError, TimeLimit};

/// A registered environment: Gymnasium's `EnvSpec`, the parts we use.
#[derive(Clone, Copy, Debug)]
pub struct EnvSpec {
    /// Gymnasium's id.
    pub id: &'static str,
    /// The time limit `gym.make` applies.
    pub max_episode_steps: usize,
    /// Gymnasium's `reward_threshold`, where it registers one.
    pub reward_threshold: Option<f64>,
    /// Gymnasium's Python entry point (`module:Class`), written into dataset metadata so that
    /// Python tools (Minari) can recreate the env.
    pub gym_entry_point: &'static str,
    /// A fresh, unwrapped instance.
    pub new_env: fn() -> Box<dyn Env>,
}

impl EnvSpec {
    /// A fresh instance wrapped in its time limit, as `gym.make(id)`.
    pub fn make(&self) -> Box<dyn Env> {
        Box::new(TimeLimit::new((self.new_env)(), self.max_episode_steps))
    }
}

fn boxed<E: Env + 'static>(env: E) -> Box<dyn Env> {
    Box::new(env)
}

static REGISTRY: &[EnvSpec] = &[
    EnvSpec {
        id: "CartPole-v1",
        gym_entry_point: "gymnasium.envs.classic_control.cartpole:CartPoleEnv",
        max_episode_steps: 500,
        reward_threshold: Some(475.0),
        new_env: || boxed(CartPole::new()),
    },
    EnvSpec {
        id: "MountainCar-v0",
        gym_entry_point: "gymnasium.envs.classic_control.mountain_car:MountainCarEnv",
        max_episode_steps: 200,
        reward_threshold: Some(-110.0),
        new_env: || boxed(MountainCar::new()),
    },
    EnvSpec {
        id: "MountainCarContinuous-v0",
        gym_entry_point: "gymnasium.envs.classic_control.continuous_mountain_car:Continuous_MountainCarEnv",
        max_episode_steps: 999,
        reward_threshold: Some(90.0),
        new_env: || boxed(MountainCarContinuous::new()),
    },
    EnvSpec {
        id: "Pendulum-v1",
        gym_entry_point: "gymnasium.envs.classic_control.pendulum:PendulumEnv",
        max_episode_steps: 200,
        reward_threshold: None,
        new_env: || boxed(Pendulum::new()),
    },
    EnvSpec {
        id: "Acrobot-v1",
        gym_entry_point: "gymnasium.envs.classic_control.acrobot:AcrobotEnv",
        max_episode_steps: 500,
        reward_threshold: Some(-100.0),
        new_env: || boxed(Acrobot::new()),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "HalfCheetah-v5",
        gym_entry_point: "gymnasium.envs.mujoco.half_cheetah_v5:HalfCheetahEnv",
        max_episode_steps: 1000,
        reward_threshold: Some(4800.0),
        // `make` checks first that the model is there (`mujoco::check_available`).
        new_env: || boxed(crate::mujoco::HalfCheetah::new().unwrap_or_else(|e| panic!("{e}"))),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Ant-v5",
        gym_entry_point: "gymnasium.envs.mujoco.ant_v5:AntEnv",
        max_episode_steps: 1000,
        reward_threshold: Some(6000.0),
        new_env: || boxed(crate::mujoco::Ant::new().unwrap_or_else(|e| panic!("{e}"))),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Hopper-v5",
        gym_entry_point: "gymnasium.envs.mujoco.hopper_v5:HopperEnv",
        max_episode_steps: 1000,
        reward_threshold: Some(3800.0),
        new_env: || boxed(crate::mujoco::Hopper::new().unwrap_or_else(|e| panic!("{e}"))),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Walker2d-v5",
        gym_entry_point: "gymnasium.envs.mujoco.walker2d_v5:Walker2dEnv",
        max_episode_steps: 1000,
        reward_threshold: None,
        new_env: || boxed(crate::mujoco::Walker2d::new().unwrap_or_else(|e| panic!("{e}"))),
    },
];

/// Every registered environment.
pub fn registry() -> &'static [EnvSpec] {
    REGISTRY
}

/// The spec of `id`, or an error that lists the known ids.
pub fn spec(id: &str) -> Result<&'static EnvSpec, EnvError> {
    REGISTRY
        .iter()
        .find(|s| s.id == id)
        .ok_or_else(|| EnvError::UnknownEnv {
            id: id.to_string(),
            known: REGISTRY.iter().map(|s| s.id.to_string()).collect(),
        })
}

/// Make `id` as `gym.make(id)` does: the env inside its time limit.
pub fn make(id: &str) -> Result<Box<dyn Env>, EnvError> {
    let spec = spec(id)?;
    #[cfg(feature = "mujoco")]
    crate::mujoco::check_available(id)?;
    Ok(spec.make())
}
