//! Vectorised environments for on-policy learning (SB3's `VecEnv` with `collect_rollouts`):
//! `n_envs` environments stepped side by side by a stochastic policy, each reset with the next
//! episode's seed when its episode ends, and where each one is, for checkpoints.

use bco_envs::{Action, Env, PhysicalState};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::ppo::Ppo;
use crate::run::episode_reset_seed;

/// One action drawn by the policy the workers step ([`Ppo::act`]).
pub struct Drawn {
    /// As the learner keeps it (an index, or the unclipped Gaussian draw).
    pub action: Vec<f32>,
    /// As the environment takes it.
    pub env_action: Action,
    pub log_prob: f32,
}

/// Where the workers are between two steps, with the learner's gradient steps: what a PPO
/// checkpoint keeps in `state.json` beside the loop's state, so that an interrupted run goes
/// on from there.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WorkersState {
    /// The learner's gradient steps when the snapshot was taken.
    pub gradient_steps: u64,
    /// Resets issued so far (the next reset's seed index).
    resets: u64,
    envs: Vec<EnvSlot>,
}

impl WorkersState {
    /// How many environments it holds.
    pub fn n_envs(&self) -> usize {
        self.envs.len()
    }
}

/// One environment between two steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct EnvSlot {
    state: PhysicalState,
    obs: Vec<f32>,
    elapsed: usize,
    episode_return: f64,
}

/// The environments stepped side by side, and where each one is between two steps.
pub struct Workers {
    envs: Vec<Box<dyn Env>>,
    state: WorkersState,
    max_steps: usize,
    seed: u64,
}

/// What one iteration's rollouts gathered, `[step][env]` row-major.
#[derive(Default)]
pub struct Rollout {
    pub n_envs: usize,
    pub n_steps: usize,
    pub obs: Vec<f32>,
    /// The observation after each step (the true last one when the episode ended).
    pub next_obs: Vec<f32>,
    pub actions: Vec<f32>,
    /// The environment's rewards.
    pub rewards: Vec<f32>,
    /// `gamma * V(s_T)` on steps cut by the time limit, else 0: added to whatever reward the
    /// learner is given (SB3's bootstrap through truncation).
    pub bootstrap: Vec<f32>,
    pub dones: Vec<bool>,
    pub values: Vec<f32>,
    pub log_probs: Vec<f32>,
    /// `V` of each env's observation after the last step.
    pub last_values: Vec<f32>,
}

impl Workers {
    /// `n` fresh environments, reset with the seeds of episodes `0..n` of `seed`.
    pub fn new(env_id: &str, n: usize, seed: u64) -> Result<Self, Error> {
        let mut w = Self::make(env_id, n, seed, WorkersState::default())?;
        for env in &mut w.envs {
            let obs = env.reset(Some(episode_reset_seed(seed, w.state.resets)))?;
            w.state.resets += 1;
            w.state.envs.push(EnvSlot {
                state: env.state()?,
                obs,
                elapsed: 0,
                episode_return: 0.0,
            });
        }
        Ok(w)
    }

    /// `n` environments of `env_id`, not reset yet, at `state`.
    fn make(env_id: &str, n: usize, seed: u64, state: WorkersState) -> Result<Self, Error> {
        let envs: Vec<Box<dyn Env>> = (0..n)
            .map(|_| bco_envs::make(env_id))
            .collect::<Result<_, _>>()?;
        let max_steps = envs
            .first()
            .and_then(|e| e.max_episode_steps())
            .unwrap_or(usize::MAX);
        Ok(Self {
            envs,
            state,
            max_steps,
            seed,
        })
    }

    /// The environments where a checkpoint left them.
    pub fn restore(env_id: &str, state: WorkersState, seed: u64) -> Result<Self, Error> {
        let mut w = Self::make(env_id, state.envs.len(), seed, state)?;
        for (env, slot) in w.envs.iter_mut().zip(&w.state.envs) {
            env.set_state(&slot.state)?;
        }
        Ok(w)
    }

    /// Where every environment is now, with the learner's `gradient_steps` (for a checkpoint).
    pub fn snapshot(&self, gradient_steps: u64) -> Result<WorkersState, Error> {
        let mut state = self.state.clone();
        state.gradient_steps = gradient_steps;
        for (slot, env) in state.envs.iter_mut().zip(&self.envs) {
            slot.state = env.state()?;
        }
        Ok(state)
    }

    /// Step every environment `n_steps` times with `policy`; `on_episode(return, length)` as
    /// each episode ends (and the env is reset with the next episode's seed).
    pub fn collect(
        &mut self,
        policy: &Ppo,
        n_steps: usize,
        rng: &mut impl Rng,
        on_episode: &mut dyn FnMut(f64, usize),
    ) -> Result<Rollout, Error> {
        let n_envs = self.envs.len();
        let mut r = Rollout {
            n_envs,
            n_steps,
            ..Rollout::default()
        };
        let gamma = policy.gamma();
        for _ in 0..n_steps {
            let obs: Vec<f32> = self.state.envs.iter().flat_map(|s| s.obs.clone()).collect();
            let (drawn, v) = policy.act(&obs, n_envs, rng);
            for (e, (env, d)) in self.envs.iter_mut().zip(drawn).enumerate() {
                let step = env.step(&d.env_action)?;
                let slot = &mut self.state.envs[e];
                slot.elapsed += 1;
                slot.episode_return += step.reward;
                let truncated =
                    (step.truncated || slot.elapsed >= self.max_steps) && !step.terminated;
                r.bootstrap.push(if truncated {
                    gamma * policy.values(&step.obs, 1)[0]
                } else {
                    0.0
                });
                r.obs.extend_from_slice(&slot.obs);
                r.next_obs.extend_from_slice(&step.obs);
                r.actions.extend_from_slice(&d.action);
                r.rewards.push(step.reward as f32);
                r.values.push(v[e]);
                r.log_probs.push(d.log_prob);
                let done = step.terminated || truncated;
                r.dones.push(done);
                if done {
                    on_episode(slot.episode_return, slot.elapsed);
                    slot.obs = env.reset(Some(episode_reset_seed(self.seed, self.state.resets)))?;
                    self.state.resets += 1;
                    slot.elapsed = 0;
                    slot.episode_return = 0.0;
                } else {
                    slot.obs = step.obs;
                }
            }
        }
        let last_obs: Vec<f32> = self.state.envs.iter().flat_map(|s| s.obs.clone()).collect();
        r.last_values = policy.values(&last_obs, n_envs);
        Ok(r)
    }
}
