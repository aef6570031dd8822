//! Soft Actor-Critic (Haarnoja et al. 2018, with automatic entropy tuning), as
//! Stable-Baselines3 implements it: the experts of the paper's continuous-control experiments.
//!
//! Per environment step, after `learning_starts` uniformly random steps, one gradient step:
//!
//! 1. draw `a~ ~ pi(.|s)` with its log-probability (the reparameterized, tanh-squashed Gaussian);
//! 2. entropy coefficient: `alpha = exp(log_alpha)`, then one Adam step on
//!    `-log_alpha * (log pi(a~|s) + target_entropy)`;
//! 3. target: `y = r + gamma * (1 - terminated) * (min_i Q'_i(s', a') - alpha log pi(a'|s'))`,
//!    `a' ~ pi(.|s')`, from the target critics;
//! 4. critics: one Adam step on `0.5 * sum_i mean (Q_i(s, a) - y)^2` (each critic's Adam on
//!    its own term: the same numbers as SB3's one Adam over both);
//! 5. actor: one Adam step on `mean(alpha log pi(a~|s) - min_i Q_i(s, a~))` (the updated
//!    critics, held fixed);
//! 6. target critics: `Q' <- (1 - tau) Q' + tau Q`.
//!
//! The loop around it (acting, the replay buffer, the run's bookkeeping) is
//! [`crate::off_policy`]'s, which [`Sac`] plugs into.
//!
//! Speed (docs/benchmarks.md, "SAC experts"): the networks (ReLU MLPs) run forward and
//! backward on bco's MLP kernel ([`bco_nn::kernel`]) and step with its Adam
//! ([`bco_nn::Adam`]); the twin critics, and each
//! actor layer's weight and input gradients, run on two threads where the current pool has
//! two or more ([`bco_demos::threads`]).

mod checkpoint;
#[cfg(test)]
mod tests;
mod update;

use rand::Rng;
use serde::{Deserialize, Serialize};

use bco_envs::{Action, Env, EnvRng, Space};

use crate::expert::ExpertAlgorithm;
use crate::off_policy::{self, OffPolicy};
use crate::pair::Pair;
use crate::run::{ExpertRun, ExpertSummary, StepLosses};
use crate::{Batch, Error, Observer};
use bco_nn::mlp::Dense;
use bco_nn::{Adam, init_layers, kernel, sample_squashed, squash};

use checkpoint::SacScalars;
use update::ScalarAdam;

/// SAC's hyperparameters; the defaults are Stable-Baselines3's, with rl-zoo's
/// `learning_starts` for HalfCheetah and Ant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// Hidden ReLU layers of the actor and of each critic.
    pub hidden: Vec<usize>,
    /// Adam's learning rate for the actor, the critics and the entropy coefficient.
    pub learning_rate: f64,
    pub buffer_size: usize,
    /// Uniformly random actions for this many environment steps before learning starts
    /// (rl-zoo: 10000 for HalfCheetah and Ant; SB3's own default is 100).
    pub learning_starts: usize,
    pub batch_size: usize,
    /// Polyak coefficient of the target critics.
    pub tau: f64,
    pub gamma: f64,
    /// Gradient steps per environment step (SB3's `train_freq = 1`, `gradient_steps = 1`).
    pub gradient_steps: usize,
    /// Learn the entropy coefficient (SB3's `ent_coef = "auto"`); otherwise it stays at
    /// `ent_coef_init`.
    pub learn_ent_coef: bool,
    pub ent_coef_init: f64,
    /// `None` = `-dim(A)`, SB3's default.
    pub target_entropy: Option<f64>,
    /// Gradient steps between target updates.
    pub target_update_interval: usize,
    /// `"cpu"`, the only device: the updates run on bco's MLP kernel (the key is kept so
    /// that configs written with it still load; any other device is refused).
    pub device: String,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            learning_rate: 3e-4,
            buffer_size: 1_000_000,
            learning_starts: 10_000,
            batch_size: 256,
            tau: 0.005,
            gamma: 0.99,
            gradient_steps: 1,
            learn_ent_coef: true,
            ent_coef_init: 1.0,
            target_entropy: None,
            target_update_interval: 1,
            device: "cpu".into(),
        }
    }
}

impl ExpertAlgorithm for SacConfig {
    fn check_action_space(&self, env: &str, space: &Space) -> Result<(), Error> {
        match space {
            Space::Box { .. } => Ok(()),
            _ => Err(refused(env, space)),
        }
    }
    fn validate(&self) -> Result<(), Error> {
        let bad = |s: &str| Err(Error::Config(format!("sac: {s}")));
        bco_nn::host_device("sac", &self.device)?;
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("hidden must list at least one positive width, e.g. [256, 256]");
        }
        crate::expert::check_net("sac", &self.hidden, self.learning_rate)?;
        if self.batch_size == 0 || self.buffer_size == 0 {
            return bad("batch_size and buffer_size must be at least 1");
        }
        if !(0.0..=1.0).contains(&self.tau) || !(0.0..=1.0).contains(&self.gamma) {
            return bad("tau and gamma must lie in [0, 1]");
        }
        if !(self.ent_coef_init > 0.0 && self.ent_coef_init.is_finite()) {
            return bad("ent_coef_init must be positive");
        }
        if self.target_update_interval == 0 {
            return bad("target_update_interval must be at least 1");
        }
        Ok(())
    }
    fn set_learning_starts(&mut self, steps: usize) -> Result<(), Error> {
        self.learning_starts = steps;
        Ok(())
    }
    /// Train a SAC expert for `run.config.env` until `run.config.total_steps` environment
    /// steps, going on from the run's last checkpoint if it has one. Returns the final
    /// deterministic evaluation.
    fn train(&self, run: &ExpertRun, observer: &mut dyn Observer) -> Result<ExpertSummary, Error> {
        let env = bco_envs::make(&run.config.env)?;
        let Space::Box { low, high, .. } = env.action_space().clone() else {
            return Err(refused(&run.config.env, env.action_space()));
        };
        let obs_dim = env.observation_space().flat_dim();
        off_policy::train(
            run,
            env,
            low.len(),
            self.buffer_size,
            |dir, scalars| Sac::load_from(self, run, dir, scalars, obs_dim),
            |rng| Sac::new(self, obs_dim, &low, &high, rng),
            observer,
        )
    }
}

/// SAC's refusal of an env whose actions are not continuous.
fn refused(env: &str, space: &Space) -> Error {
    Error::Config(format!(
        "SAC needs a continuous (Box) action space; {env} has {space:?}; use --algo dqn or ppo"
    ))
}

/// The networks' weights: the trained actor's and critics', and the target critics' (never
/// trained, only moved towards the critics).
struct Weights {
    actor: Vec<Dense>,
    critics: [Vec<Dense>; 2],
    critic_targets: [Vec<Dense>; 2],
}

/// The learner: actor, critics, target critics, their optimizers, the entropy coefficient.
pub struct Sac {
    cfg: SacConfig,
    obs_dim: usize,
    act_dim: usize,
    low: Vec<f32>,
    high: Vec<f32>,
    target_entropy: f64,
    weights: Weights,
    /// The kernel's buffers.
    passes: update::Passes,
    actor_adam: Adam,
    /// One Adam per critic, so that each steps on its own thread (SB3's one Adam over both
    /// critics updates each parameter on its own: the same numbers).
    critic_adam: [Adam; 2],
    /// The entropy coefficient, its optimizer and the gradient steps taken.
    scalars: SacScalars,
    /// A second thread for the twin critics, where the pool the learner was made on has two
    /// threads or more; `None`: one thread.
    pair: Option<Pair>,
}

impl Sac {
    /// A fresh learner for observations of `obs_dim` and actions in the box `[low, high]`;
    /// the weights are drawn from `rng` (PyTorch's default init: actor, then critic 1, 2).
    pub fn new(
        cfg: &SacConfig,
        obs_dim: usize,
        low: &[f32],
        high: &[f32],
        rng: &mut EnvRng,
    ) -> Result<Self, Error> {
        cfg.validate()?;
        let act_dim = low.len();
        let dims = |input: usize, out: usize| [&[input][..], &cfg.hidden, &[out]].concat();
        let actor = init_layers(&dims(obs_dim, 2 * act_dim), rng);
        let q1 = init_layers(&dims(obs_dim + act_dim, 1), rng);
        let q2 = init_layers(&dims(obs_dim + act_dim, 1), rng);
        let adam = |layers: &[Dense]| Adam::for_layers(1e-8, layers);
        Ok(Self {
            cfg: cfg.clone(),
            obs_dim,
            act_dim,
            target_entropy: cfg.target_entropy.unwrap_or(-(act_dim as f64)),
            actor_adam: adam(&actor),
            critic_adam: [adam(&q1), adam(&q2)],
            weights: Weights {
                actor,
                critic_targets: [q1.clone(), q2.clone()],
                critics: [q1, q2],
            },
            passes: update::Passes::default(),
            scalars: SacScalars {
                log_ent_coef: cfg.ent_coef_init.ln(),
                ent_coef_optim: ScalarAdam::default(),
                gradient_steps: 0,
            },
            // The numbers are the same bits either way: each thread computes what the single
            // thread would, in the same order.
            pair: (bco_demos::threads::current() >= 2)
                .then(Pair::new)
                .flatten(),
            low: low.to_vec(),
            high: high.to_vec(),
        })
    }
}

impl OffPolicy for Sac {
    /// Uniformly at random before `learning_starts`, then a draw from the actor; the replay
    /// buffer keeps the action scaled to `[-1, 1]`.
    fn act(
        &self,
        obs: &[f32],
        env_steps: u64,
        _total_steps: u64,
        rng: &mut EnvRng,
    ) -> Result<(Action, Vec<f32>), Error> {
        let scaled: Vec<f32> = if (env_steps as usize) < self.cfg.learning_starts {
            (0..self.act_dim)
                .map(|_| rng.random_range(-1.0f32..=1.0))
                .collect()
        } else {
            // The actor's raw outputs (means, log stds) at `obs`.
            let (one, mut pass) = (kernel::Parallelism::None, kernel::Pass::default());
            sample_squashed(pass.forward(one, &self.weights.actor, obs, 1), rng)
        };
        let action = Action::Continuous(squash(scaled.iter().copied(), &self.low, &self.high));
        Ok((action, scaled))
    }

    /// `gradient_steps` gradient steps per environment step once past `learning_starts`.
    fn gradient_steps_due(&self, env_steps: u64) -> usize {
        if env_steps as usize > self.cfg.learning_starts {
            self.cfg.gradient_steps
        } else {
            0
        }
    }

    fn batch_size(&self) -> usize {
        self.cfg.batch_size
    }

    fn train_on(&mut self, batch: &Batch, rng: &mut EnvRng) -> Result<StepLosses, Error> {
        Ok(self.update(batch, rng))
    }
}
