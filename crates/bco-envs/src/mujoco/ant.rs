//! Ant-v5 (`gymnasium.envs.mujoco.ant_v5.AntEnv`, defaults).
//!
//! `ant.xml`, `frame_skip` 5 (`dt` 0.05). Observation `qpos[2:]` + `qvel` +
//! `clip(cfrc_ext[1:], -1, 1)` flattened (13 + 14 + 13 * 6 = 105; float64 in Gymnasium,
//! `Box(-inf, inf)`). Reward, all float64 except the float32 control cost:
//! `(x_velocity + healthy_reward) - (ctrl_cost + contact_cost)` with
//! - `x_velocity = (xpos[1][0] after - xpos[1][0] before) / dt`: the torso's (main body 1) frame
//!   position, which after `mj_step` is that of the last substep's *start* (kinematics run
//!   before the integration), not `qpos[0]`;
//! - `healthy_reward = is_healthy * 1.0`: 0 on the step that ends unhealthy;
//! - `ctrl_cost = 0.5 * np.sum(np.square(action))` in float32 (NEP 50), widened when added;
//! - `contact_cost = 5e-4 * np.sum(np.square(clip(cfrc_ext, -1, 1)))` over *all* `nbody` rows
//!   (the world body's included, unlike the observation), NumPy's pairwise float64 sum.
//!
//! Healthy: every `qpos` and `qvel` finite and `0.2 <= qpos[2] <= 1.0` (inclusive);
//! terminates when not healthy. Reset: `qpos = init_qpos + U(-0.1, 0.1)`,
//! `qvel = init_qvel + 0.1 * N(0, 1)`.

use super::{Sim, control_cost, np_sum_f64};
use crate::classic::{continuous_action, reset_needed};
use crate::{Action, Env, EnvError, EnvRng, PhysicalState, Space, Step, seeded_rng};

const ID: &str = "Ant-v5";
const XML: &str = "ant.xml";
const FRAME_SKIP: usize = 5;
/// `main_body`: the torso.
const MAIN_BODY: usize = 1;
const FORWARD_REWARD_WEIGHT: f64 = 1.0;
const CTRL_COST_WEIGHT: f64 = 0.5;
const CONTACT_COST_WEIGHT: f64 = 5e-4;
const HEALTHY_REWARD: f64 = 1.0;
const HEALTHY_Z_RANGE: (f64, f64) = (0.2, 1.0);
const CONTACT_FORCE_RANGE: (f64, f64) = (-1.0, 1.0);
const RESET_NOISE_SCALE: f64 = 0.1;

/// Ant-v5: walk forward on a four-legged body with eight joint torques in [-1, 1].
pub struct Ant {
    sim: Sim,
    started: bool,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
}

fn clip_force(f: f64) -> f64 {
    f.clamp(CONTACT_FORCE_RANGE.0, CONTACT_FORCE_RANGE.1)
}

impl Ant {
    /// Load the model; [`EnvError::Unavailable`] when `ant.xml` is missing.
    pub fn new() -> Result<Self, EnvError> {
        let sim = Sim::load(ID, XML, FRAME_SKIP)?;
        let (low, high) = sim.ctrl_bounds();
        let obs_dim = sim.nq() - 2 + sim.nv() + 6 * (sim.cfrc_ext().len() - 1);
        Ok(Self {
            observation_space: Space::uniform_box(f32::NEG_INFINITY, f32::INFINITY, obs_dim),
            action_space: Space::boxed(low, high),
            sim,
            started: false,
            rng: seeded_rng(0),
        })
    }

    /// `np.concatenate((qpos[2:], qvel, contact_forces[1:].flatten()))`, rounded to float32.
    fn obs(&self) -> Vec<f32> {
        let forces = self.sim.cfrc_ext()[1..]
            .iter()
            .flatten()
            .map(|&f| clip_force(f));
        self.sim.qpos()[2..]
            .iter()
            .chain(self.sim.qvel())
            .copied()
            .chain(forces)
            .map(|x| x as f32)
            .collect()
    }

    /// `5e-4 * np.sum(np.square(np.clip(cfrc_ext, -1, 1)))`, float64.
    fn contact_cost(&self) -> f64 {
        let squares: Vec<f64> = self
            .sim
            .cfrc_ext()
            .iter()
            .flatten()
            .map(|&f| {
                let c = clip_force(f);
                c * c
            })
            .collect();
        CONTACT_COST_WEIGHT * np_sum_f64(&squares)
    }

    fn is_healthy(&self) -> bool {
        let (qpos, qvel) = (self.sim.qpos(), self.sim.qvel());
        qpos.iter().chain(qvel).all(|x| x.is_finite())
            && HEALTHY_Z_RANGE.0 <= qpos[2]
            && qpos[2] <= HEALTHY_Z_RANGE.1
    }
}

impl Env for Ant {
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
        let x_before = self.sim.body_xpos(MAIN_BODY)[0];
        self.sim.do_simulation(a);
        let x_after = self.sim.body_xpos(MAIN_BODY)[0];
        let x_velocity = (x_after - x_before) / self.sim.dt();
        let healthy = self.is_healthy();
        let forward_reward = x_velocity * FORWARD_REWARD_WEIGHT;
        let healthy_reward = if healthy { HEALTHY_REWARD } else { 0.0 };
        let rewards = forward_reward + healthy_reward;
        let costs = f64::from(control_cost(CTRL_COST_WEIGHT, a)) + self.contact_cost();
        Ok(Step {
            obs: self.obs(),
            reward: rewards - costs,
            terminated: !healthy,
            truncated: false,
        })
    }

    /// `{qpos, qvel}` (15 + 14 values); both empty before the first reset or `set_state`.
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
