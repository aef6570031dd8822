//! HalfCheetah-v5 (`gymnasium.envs.mujoco.half_cheetah_v5.HalfCheetahEnv`, defaults).
//!
//! `half_cheetah.xml`, `frame_skip` 5 (`dt` 0.05). Observation `qpos[1:]` + `qvel` (17;
//! float64 in Gymnasium, `Box(-inf, inf)`). Reward `x_velocity - ctrl_cost` with
//! `x_velocity = (qpos[0] after - qpos[0] before) / dt` (float64, times the weight 1.0) and
//! `ctrl_cost = 0.1 * np.sum(np.square(action))`, which is float32 for a float32 action
//! (NEP 50) and is widened only when it is subtracted. Never terminates. Reset:
//! `qpos = init_qpos + U(-0.1, 0.1)`, `qvel = init_qvel + 0.1 * N(0, 1)`.

use super::{Sim, control_cost};
use crate::classic::{continuous_action, reset_needed};
use crate::{Action, Env, EnvError, EnvRng, PhysicalState, Space, Step, seeded_rng};

const ID: &str = "HalfCheetah-v5";
const XML: &str = "half_cheetah.xml";
const FRAME_SKIP: usize = 5;
const FORWARD_REWARD_WEIGHT: f64 = 1.0;
const CTRL_COST_WEIGHT: f64 = 0.1;
const RESET_NOISE_SCALE: f64 = 0.1;

/// HalfCheetah-v5: run forward on a planar cheetah with six joint torques in [-1, 1].
pub struct HalfCheetah {
    sim: Sim,
    started: bool,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
}

impl HalfCheetah {
    /// Load the model; [`EnvError::Unavailable`] when `half_cheetah.xml` is missing.
    pub fn new() -> Result<Self, EnvError> {
        let sim = Sim::load(ID, XML, FRAME_SKIP)?.without_contact_forces();
        let (low, high) = sim.ctrl_bounds();
        let obs_dim = sim.nq() + sim.nv() - 1;
        Ok(Self {
            observation_space: Space::uniform_box(f32::NEG_INFINITY, f32::INFINITY, obs_dim),
            action_space: Space::boxed(low, high),
            sim,
            started: false,
            rng: seeded_rng(0),
        })
    }

    /// `np.concatenate((qpos[1:], qvel))`, rounded to float32.
    fn obs(&self) -> Vec<f32> {
        self.sim.qpos()[1..]
            .iter()
            .chain(self.sim.qvel())
            .map(|&x| x as f32)
            .collect()
    }
}

impl Env for HalfCheetah {
    fn id(&self) -> &str {
        ID
    }

    fn observation_space(&self) -> &Space {
        &self.observation_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Vec<f32> {
        if let Some(seed) = seed {
            self.rng = seeded_rng(seed);
        }
        let (qpos, qvel) = self.sim.noisy_init(&mut self.rng, RESET_NOISE_SCALE);
        self.sim.reset_to(&qpos, &qvel);
        self.started = true;
        self.obs()
    }

    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let a = continuous_action(&self.action_space, ID, action)?;
        if !self.started {
            return Err(reset_needed(ID));
        }
        let x_before = self.sim.qpos()[0];
        self.sim.do_simulation(a);
        let x_after = self.sim.qpos()[0];
        let x_velocity = (x_after - x_before) / self.sim.dt();
        let forward_reward = FORWARD_REWARD_WEIGHT * x_velocity;
        let ctrl_cost = control_cost(CTRL_COST_WEIGHT, a);
        Ok(Step {
            obs: self.obs(),
            reward: forward_reward - f64::from(ctrl_cost),
            terminated: false,
            truncated: false,
        })
    }

    /// `{qpos, qvel}` (9 + 9 values); both empty before the first reset or `set_state`.
    fn state(&self) -> PhysicalState {
        if self.started {
            self.sim.state()
        } else {
            PhysicalState::Mujoco {
                qpos: Vec::new(),
                qvel: Vec::new(),
            }
        }
    }

    fn set_state(&mut self, state: &PhysicalState) -> Result<Vec<f32>, EnvError> {
        let (qpos, qvel) = self.sim.check_state(ID, state)?;
        self.sim.reset_to(qpos, qvel);
        self.started = true;
        Ok(self.obs())
    }
}
