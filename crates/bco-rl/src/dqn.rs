//! DQN (Mnih et al. 2015) as Stable-Baselines3 implements it: a learned expert for discrete
//! actions (MountainCar-v0 with rl-zoo's preset, [`DqnConfig::mountain_car`]).
//!
//! Per environment step: act epsilon-greedily (uniformly at random before
//! `learning_starts`), store the transition; every `train_freq` steps past
//! `learning_starts`, `gradient_steps` times: the Huber loss of
//! `Q(s, a)` against `r + gamma * (1 - terminated) * max_a' Q'(s', a')`, one Adam step with
//! the gradient's global norm clipped to `max_grad_norm`; every `target_update_interval` steps
//! `Q' <- (1 - tau) Q' + tau Q` (tau = 1: a copy). Epsilon falls linearly from
//! `exploration_initial_eps` to `exploration_final_eps` over the first `exploration_fraction`
//! of the run. The loop around it is [`crate::off_policy`]'s, which [`Dqn`] plugs into.

use std::path::Path;

use bco_envs::{Action, Env, EnvRng, Space};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::expert::ExpertAlgorithm;
use crate::off_policy::{self, OffPolicy};
use crate::run::{ExpertLearner, ExpertRun, ExpertSummary, StepLosses, checkpoint_scalars};
use crate::{Batch, Error, Observer};
use bco_nn::adam::slice_sizes;
use bco_nn::kernel::{self, LayerGrad, Parallelism, Pass};
use bco_nn::mlp::{Dense, argmax};
use bco_nn::{Adam, Head, Net, init_layers};

/// DQN's hyperparameters; the defaults are Stable-Baselines3's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DqnConfig {
    /// Hidden ReLU layers of the Q-network.
    pub hidden: Vec<usize>,
    pub learning_rate: f64,
    pub buffer_size: usize,
    pub learning_starts: usize,
    pub batch_size: usize,
    /// Target network update coefficient (1 = hard copy).
    pub tau: f64,
    pub gamma: f64,
    /// Environment steps between training phases.
    pub train_freq: usize,
    /// Gradient steps per training phase.
    pub gradient_steps: usize,
    /// Environment steps between target updates.
    pub target_update_interval: usize,
    /// Fraction of the run over which epsilon falls from the initial to the final value.
    pub exploration_fraction: f64,
    pub exploration_initial_eps: f64,
    pub exploration_final_eps: f64,
    /// Clip the gradient's global norm (PyTorch's `clip_grad_norm_`).
    pub max_grad_norm: f64,
    /// `"cpu"`, the only device: the updates run on bco's MLP kernel (the key is kept so
    /// that configs written with it still load; any other device is refused).
    pub device: String,
}

impl Default for DqnConfig {
    fn default() -> Self {
        Self {
            hidden: vec![64, 64],
            learning_rate: 1e-4,
            buffer_size: 1_000_000,
            learning_starts: 100,
            batch_size: 32,
            tau: 1.0,
            gamma: 0.99,
            train_freq: 4,
            gradient_steps: 1,
            target_update_interval: 10_000,
            exploration_fraction: 0.1,
            exploration_initial_eps: 1.0,
            exploration_final_eps: 0.05,
            max_grad_norm: 10.0,
            device: "cpu".into(),
        }
    }
}

impl DqnConfig {
    /// rl-zoo's tuned preset for MountainCar-v0 (120k steps).
    pub fn mountain_car() -> Self {
        Self {
            hidden: vec![256, 256],
            learning_rate: 4e-3,
            buffer_size: 10_000,
            learning_starts: 1_000,
            batch_size: 128,
            gamma: 0.98,
            train_freq: 16,
            gradient_steps: 8,
            target_update_interval: 600,
            exploration_fraction: 0.2,
            exploration_final_eps: 0.07,
            ..Self::default()
        }
    }

    /// Epsilon at `env_steps` of a run of `total_steps` (SB3's `get_linear_fn`).
    pub fn exploration_rate(&self, env_steps: u64, total_steps: u64) -> f64 {
        let progress = env_steps as f64 / total_steps.max(1) as f64;
        if progress > self.exploration_fraction {
            self.exploration_final_eps
        } else {
            self.exploration_initial_eps
                + progress * (self.exploration_final_eps - self.exploration_initial_eps)
                    / self.exploration_fraction
        }
    }
}

impl ExpertAlgorithm for DqnConfig {
    fn check_action_space(&self, env: &str, space: &Space) -> Result<(), Error> {
        match space {
            Space::Discrete { .. } => Ok(()),
            _ => Err(refused(env, space)),
        }
    }
    fn validate(&self) -> Result<(), Error> {
        let bad = |s: &str| Err(Error::Config(format!("dqn: {s}")));
        bco_nn::host_device("dqn", &self.device)?;
        crate::expert::check_net("dqn", &self.hidden, self.learning_rate)?;
        if self.batch_size == 0 || self.buffer_size == 0 || self.train_freq == 0 {
            return bad("batch_size, buffer_size and train_freq must be at least 1");
        }
        if self.target_update_interval == 0 {
            return bad("target_update_interval must be at least 1");
        }
        let unit = |x: f64| (0.0..=1.0).contains(&x);
        if !(unit(self.tau)
            && unit(self.gamma)
            && unit(self.exploration_fraction)
            && unit(self.exploration_initial_eps)
            && unit(self.exploration_final_eps))
        {
            return bad("tau, gamma, exploration_fraction and the epsilons must lie in [0, 1]");
        }
        if !(self.max_grad_norm > 0.0 && self.max_grad_norm.is_finite()) {
            return bad("max_grad_norm must be positive");
        }
        Ok(())
    }
    fn set_learning_starts(&mut self, steps: usize) -> Result<(), Error> {
        self.learning_starts = steps;
        Ok(())
    }
    /// Train a DQN expert for `run.config.env` until `run.config.total_steps` environment
    /// steps, going on from the run's last checkpoint if it has one.
    fn train(&self, run: &ExpertRun, observer: &mut dyn Observer) -> Result<ExpertSummary, Error> {
        let env = bco_envs::make(&run.config.env)?;
        let Space::Discrete { n } = *env.action_space() else {
            return Err(refused(&run.config.env, env.action_space()));
        };
        let obs_dim = env.observation_space().flat_dim();
        off_policy::train(
            run,
            env,
            1,
            self.buffer_size,
            |dir, scalars| Dqn::load_from(self, run, dir, scalars, obs_dim),
            |rng| Dqn::new(self, obs_dim, n, rng),
            observer,
        )
    }
}

/// DQN's refusal of an env whose actions are not discrete.
fn refused(env: &str, space: &Space) -> Error {
    Error::Config(format!(
        "DQN needs a discrete action space; {env} has {space:?}; use --algo sac or ppo"
    ))
}

/// The optimizer state's file in a checkpoint folder.
const OPTIM: &str = "q_adam.safetensors";

/// The learner: Q-network, target network, optimizer, all on bco's MLP kernel.
pub struct Dqn {
    cfg: DqnConfig,
    n: usize,
    q: Vec<Dense>,
    adam: Adam,
    /// The target network (never trained, only moved towards `q`).
    target: Vec<Dense>,
    /// The kernel's buffers: `Q(s, .)` and `Q'(s', .)`.
    pass: Pass,
    target_pass: Pass,
    pub gradient_steps: u64,
}

/// The scalars of a [`Dqn`] kept in a checkpoint's `state.json`.
#[derive(Deserialize)]
struct DqnScalars {
    gradient_steps: u64,
}

impl Dqn {
    /// A fresh learner for `n` actions; the weights are drawn from `rng` (PyTorch's init); the
    /// target starts as a copy.
    pub fn new(cfg: &DqnConfig, obs_dim: usize, n: usize, rng: &mut EnvRng) -> Result<Self, Error> {
        cfg.validate()?;
        let q = init_layers(&[&[obs_dim][..], &cfg.hidden, &[n]].concat(), rng);
        Ok(Self {
            cfg: cfg.clone(),
            n,
            adam: Adam::for_layers(1e-8, &q),
            target: q.clone(),
            q,
            pass: Pass::default(),
            target_pass: Pass::default(),
            gradient_steps: 0,
        })
    }

    /// Read a learner written by [`ExpertLearner::save_to`].
    pub fn load_from(
        cfg: &DqnConfig,
        run: &ExpertRun,
        dir: &Path,
        scalars: serde_json::Value,
        obs_dim: usize,
    ) -> Result<Self, Error> {
        let scalars: DqnScalars = checkpoint_scalars(dir, scalars, "DQN")?;
        let q = run.checkpoint_net(dir, "q.safetensors", obs_dim)?;
        let q_target = run.checkpoint_net(dir, "q_target.safetensors", obs_dim)?;
        let sizes: Vec<usize> = slice_sizes(&q.layers).collect();
        let adam = Adam::load(&dir.join(OPTIM), 1e-8, &sizes)?;
        // A fresh learner (its buffers) given the saved state.
        let mut dqn = Self::new(cfg, obs_dim, q.out_dim(), &mut bco_envs::seeded_rng(0))?;
        (dqn.q, dqn.target, dqn.adam) = (q.layers, q_target.layers, adam);
        dqn.gradient_steps = scalars.gradient_steps;
        Ok(dqn)
    }
}

impl ExpertLearner for Dqn {
    /// The greedy policy: argmax of the Q-values.
    fn policy(&self) -> Result<Net, Error> {
        Ok(Net::plain(self.q.clone(), Head::Discrete { n: self.n }))
    }
    fn gradient_steps(&self) -> u64 {
        self.gradient_steps
    }
    /// Write the learner into a checkpoint folder.
    fn save_to(&self, dir: &Path, meta: &serde_json::Value) -> Result<serde_json::Value, Error> {
        self.policy()?.save(&dir.join("q.safetensors"), meta)?;
        let target = Net::plain(self.target.clone(), Head::Discrete { n: self.n });
        target.save(&dir.join("q_target.safetensors"), meta)?;
        self.adam.save(&dir.join(OPTIM))?;
        Ok(serde_json::json!({ "gradient_steps": self.gradient_steps }))
    }
}

impl OffPolicy for Dqn {
    /// At random before `learning_starts`, then epsilon-greedily; the replay buffer keeps the
    /// action's index.
    fn act(
        &self,
        obs: &[f32],
        env_steps: u64,
        total_steps: u64,
        rng: &mut EnvRng,
    ) -> Result<(Action, Vec<f32>), Error> {
        let epsilon = self.cfg.exploration_rate(env_steps, total_steps);
        let action =
            if (env_steps as usize) < self.cfg.learning_starts || rng.random::<f64>() < epsilon {
                rng.random_range(0..self.n)
            } else {
                argmax(Pass::default().forward(Parallelism::None, &self.q, obs, 1))
            };
        Ok((Action::Discrete(action), vec![action as f32]))
    }

    /// `gradient_steps` gradient steps every `train_freq` environment steps past
    /// `learning_starts`.
    fn gradient_steps_due(&self, env_steps: u64) -> usize {
        let steps = env_steps as usize;
        if steps > self.cfg.learning_starts && steps.is_multiple_of(self.cfg.train_freq) {
            self.cfg.gradient_steps
        } else {
            0
        }
    }

    fn batch_size(&self) -> usize {
        self.cfg.batch_size
    }

    /// One gradient step; returns the Huber loss (as `critic_loss`).
    fn train_on(&mut self, batch: &Batch, _rng: &mut EnvRng) -> Result<StepLosses, Error> {
        let _flush = bco_nn::FlushSubnormals::new();
        let (b, n, one) = (batch.size, self.n, Parallelism::None);
        // The target y = r + gamma (1 - terminated) max_a' Q'(s', a'), without gradients.
        let q_next = self
            .target_pass
            .forward(one, &self.target, &batch.next_obs, b);
        let gamma = self.cfg.gamma as f32;
        let y = q_next.chunks_exact(n).enumerate().map(|(r, row)| {
            let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            batch.rewards[r] + (1.0 - batch.terminated[r]) * (max * gamma)
        });
        // The Huber loss (smooth L1, beta 1) of Q(s, a) - y, its gradient clamp(d, -1, 1) / B
        // at the taken action's output, zero at the others.
        let q = self.pass.forward(one, &self.q, &batch.obs, b);
        let (mut loss, mut d_out) = (0f64, vec![0f32; b * n]);
        for (r, y) in y.enumerate() {
            let i = r * n + (batch.actions[r] as usize).min(n - 1);
            let d = q[i] - y;
            let small = d.abs().min(1.0);
            loss += (0.5 * small * small + (d.abs() - small)) as f64;
            d_out[i] = d.clamp(-1.0, 1.0) / b as f32;
        }
        self.pass.backward(one, &self.q, b, &d_out);
        let grads = self.pass.grads.iter_mut().flat_map(LayerGrad::parts);
        kernel::clip_grad_norm(grads, self.cfg.max_grad_norm);
        let lr = self.cfg.learning_rate;
        self.adam.step_layers(lr, &mut self.q, &self.pass.grads);
        self.gradient_steps += 1;
        Ok(vec![("critic_loss", loss / b as f64)])
    }

    /// The target update `Q' <- (1 - tau) Q' + tau Q`, every `target_update_interval`
    /// environment steps.
    fn after_step(&mut self, env_steps: u64) {
        if (env_steps as usize).is_multiple_of(self.cfg.target_update_interval) {
            bco_nn::polyak(&mut self.target, &self.q, self.cfg.tau as f32);
        }
    }

    fn exploration_rate(&self, env_steps: u64, total_steps: u64) -> Option<f64> {
        Some(self.cfg.exploration_rate(env_steps, total_steps))
    }
}
