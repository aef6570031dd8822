//! [`Locomotion`]: the env that HalfCheetah-v5, Ant-v5, Hopper-v5 and Walker2d-v5 share, and
//! the [`Task`] that tells them apart.
//!
//! What they share is Gymnasium's `MujocoEnv` with a forward reward: the spaces, `reset`
//! (`mj_resetData`, then the task's noise), `step` (`x_velocity` from the task's x position
//! before and after `do_simulation`, then the task's reward and termination; never truncated
//! here: `TimeLimit` does that), `state`, `set_state` and `info` (from the terms the last step
//! kept). Each env's file holds only what is its own: the model, its observation, its reward
//! terms and health check, its info keys, its defaults.

use std::marker::PhantomData;

use super::{ResetNoise, Sim};
use crate::classic::{continuous_action, reset_needed};
use crate::{
    Action, Env, EnvError, EnvRng, Info, InfoItem, InfoKind, PhysicalState, Space, Step, seeded_rng,
};

/// The terms of a step's reward, as Gymnasium's `_get_rew` computes them (a term an env does
/// not have is 0).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RewardTerms {
    /// `forward_reward`: the weight times `x_velocity`.
    pub forward: f64,
    /// `ctrl_cost`, float32 as Gymnasium's (NEP 50).
    pub ctrl_cost: f32,
    /// `contact_cost` (Ant).
    pub contact_cost: f64,
    /// `healthy_reward`: 0 on the step that ends unhealthy.
    pub healthy_reward: f64,
}

/// What a step keeps for [`Env::info`]: its velocities and its reward's terms.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepTerms {
    pub x_velocity: f64,
    /// Ant's; 0 for the planar envs.
    pub y_velocity: f64,
    pub reward: RewardTerms,
}

/// An info entry of type `np.float64`.
pub(crate) fn f64_item(key: &'static str, value: f64) -> InfoItem {
    InfoItem {
        key,
        value,
        kind: InfoKind::Float64,
    }
}

/// `reward_ctrl`: `-ctrl_cost`, an `np.float32`.
pub(crate) fn ctrl_item(ctrl_cost: f32) -> InfoItem {
    InfoItem {
        key: "reward_ctrl",
        value: f64::from(-ctrl_cost),
        kind: InfoKind::Float32,
    }
}

/// What one locomotion env has of its own. Implemented by the envs of this module only (its
/// methods read a `Sim`, which is private to it).
pub trait Task: Send + 'static {
    /// The Gymnasium id.
    const ID: &'static str;
    /// The model XML in [`super::models_dir`].
    const XML: &'static str;
    /// Gymnasium's `frame_skip`.
    const FRAME_SKIP: usize;
    /// Whether [`Task::obs`] or [`Task::reward`] reads `cfrc_ext`; if not, the
    /// `mj_rnePostConstraint` that fills it is skipped (see `Sim::without_contact_forces`).
    const CONTACT_FORCES: bool = false;
    /// The noise `reset_model` adds to `init_qpos` and `init_qvel`.
    const RESET_NOISE: ResetNoise;

    /// The observation's values, float64 as Gymnasium's (their number is the observation
    /// space's); bco's float32 observation rounds each.
    fn obs_values(sim: &Sim) -> impl Iterator<Item = f64>;

    /// The (x, y) position whose change over a step, divided by `dt`, is
    /// `(x_velocity, y_velocity)`: `(qpos[0], 0)` unless the env says otherwise (the planar
    /// envs have no y).
    fn xy_position(sim: &Sim) -> [f64; 2] {
        [sim.qpos()[0], 0.0]
    }

    /// The reward of the step just simulated with the float32 `action`, whether it terminates
    /// the episode, and the reward's terms.
    fn reward(sim: &Sim, x_velocity: f64, action: &[f32]) -> (f64, bool, RewardTerms);

    /// Gymnasium's `info`: of the step that kept `step`, or, with `None`, of a reset
    /// (`_get_reset_info`).
    fn info(sim: &Sim, step: Option<&StepTerms>) -> Info;
}

/// The float32 observation: each of [`Task::obs_values`] rounded.
fn obs<T: Task>(sim: &Sim) -> Vec<f32> {
    T::obs_values(sim).map(|x| x as f32).collect()
}

/// A Gymnasium v5 locomotion env: the [`Task`] `T` on its MuJoCo model.
pub struct Locomotion<T: Task> {
    sim: Sim,
    started: bool,
    /// The terms of the last step; `None` after a reset or `set_state`.
    last_step: Option<StepTerms>,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
    task: PhantomData<fn() -> T>,
}

impl<T: Task> Locomotion<T> {
    /// Load the model; [`EnvError::Unavailable`] when its XML is missing.
    pub fn new() -> Result<Self, EnvError> {
        let mut sim = Sim::load(T::ID, T::XML, T::FRAME_SKIP)?;
        if !T::CONTACT_FORCES {
            sim = sim.without_contact_forces();
        }
        let (low, high) = sim.ctrl_bounds();
        let obs_dim = obs::<T>(&sim).len();
        Ok(Self {
            observation_space: Space::uniform_box(f32::NEG_INFINITY, f32::INFINITY, obs_dim),
            action_space: Space::boxed(low, high),
            sim,
            started: false,
            last_step: None,
            rng: seeded_rng(0),
            task: PhantomData,
        })
    }
}

impl<T: Task> Env for Locomotion<T> {
    fn id(&self) -> &str {
        T::ID
    }

    fn observation_space(&self) -> &Space {
        &self.observation_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError> {
        if let Some(seed) = seed {
            self.rng = seeded_rng(seed);
        }
        let (qpos, qvel) = self.sim.noisy_init(&mut self.rng, T::RESET_NOISE);
        self.sim.reset_to(&qpos, &qvel);
        self.started = true;
        self.last_step = None;
        Ok(obs::<T>(&self.sim))
    }

    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let a = continuous_action(&self.action_space, T::ID, action)?;
        if !self.started {
            return Err(reset_needed(T::ID));
        }
        let before = T::xy_position(&self.sim);
        self.sim.do_simulation(a);
        let after = T::xy_position(&self.sim);
        let dt = self.sim.dt();
        let x_velocity = (after[0] - before[0]) / dt;
        let (reward, terminated, terms) = T::reward(&self.sim, x_velocity, a);
        self.last_step = Some(StepTerms {
            x_velocity,
            y_velocity: (after[1] - before[1]) / dt,
            reward: terms,
        });
        Ok(Step {
            obs: obs::<T>(&self.sim),
            reward,
            terminated,
            truncated: false,
        })
    }

    /// `{qpos, qvel}` (the model's `nq` and `nv` values); both empty before the first reset or
    /// `set_state`.
    fn state(&self) -> Result<PhysicalState, EnvError> {
        Ok(if self.started {
            self.sim.state()
        } else {
            PhysicalState::Mujoco {
                qpos: Vec::new(),
                qvel: Vec::new(),
            }
        })
    }

    fn set_state(&mut self, state: &PhysicalState) -> Result<Vec<f32>, EnvError> {
        let (qpos, qvel) = self.sim.check_state(T::ID, state)?;
        self.sim.reset_to(qpos, qvel);
        self.started = true;
        self.last_step = None;
        Ok(obs::<T>(&self.sim))
    }

    /// Gymnasium's float64 observation of the current state.
    fn obs_f64(&self) -> Option<Vec<f64>> {
        Some(T::obs_values(&self.sim).collect())
    }

    /// Empty before the first reset or `set_state`.
    fn info(&self) -> Info {
        if self.started {
            T::info(&self.sim, self.last_step.as_ref())
        } else {
            Info::new()
        }
    }
}
