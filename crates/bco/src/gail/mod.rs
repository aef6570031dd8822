//! GAIL (Ho & Ermon 2016) and its state-only form GAIfO (Torabi et al. 2018): adversarial
//! imitation with a PPO generator, with the round structure of the `imitation` library.
//!
//! Each round:
//!
//! 1. the generator (PPO) collects `n_steps * n_envs` environment steps; each step's reward is
//!    the discriminator's `softplus(D(x)) = -log(1 - sigmoid(D(x)))` (`imitation`'s
//!    `RewardNetFromDiscriminatorLogit`), `x = (s, a)` for GAIL and `(s, s')` for GAIfO; the
//!    environment's own reward is never used;
//! 2. one PPO update on those rewards;
//! 3. `n_disc_updates_per_round` discriminator steps, each on `demo_batch_size` expert
//!    samples and as many of this round's generator samples (the generator replay buffer holds
//!    one round: `imitation`'s default capacity), binary cross-entropy with the expert as 1.
//!
//! Every `rounds_per_iteration` rounds the generator's policy is evaluated in normalized
//! reward (a row of `progress.csv`). GAIL learns from demonstrations with actions (the `K`
//! labeled ones); GAIfO, like BCO, from observations only (all of them).
//!
//! Plain PPO on the environment's own reward runs in the same loop without a discriminator
//! ([`crate::ppo`], `bco train --algo ppo`), so that it too is measured in normalized reward in
//! an experiment run directory.
//!
//! An interrupted run resumes from its last finished iteration: the generator (PPO's
//! networks, Adam state, every environment's state) and the discriminator are saved in the
//! run directory's `checkpoints/learner/iter-K/` before the iteration is committed.

mod checkpoint;
mod discriminator;
#[cfg(test)]
mod tests;

use std::time::Instant;

use bco_demos::{Actions, Dataset};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::algo::{self, Commit, Demonstrations, Stage, State, stage_rng};
use crate::evaluation::{Evaluator, Metrics};
use crate::learner::{Labels, Learner, budget_and_eval_episodes};
use bco_rl::ppo::{Ppo, PpoConfig, Workers};
use checkpoint::{load_learner, save_learner};
use discriminator::Discriminator;

pub use discriminator::Input;

/// GAIL's and GAIfO's hyperparameters: `imitation`'s defaults where it has them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdversarialConfig {
    /// The generator (Stable-Baselines3's PPO defaults; `PpoConfig::cart_pole` is rl-zoo's
    /// CartPole preset).
    pub ppo: PpoConfig,
    /// Environment steps the generator takes in all (whole rounds: rounded up).
    pub total_steps: usize,
    /// Rounds between evaluations.
    pub rounds_per_iteration: usize,
    /// Expert samples per discriminator step, and as many generator samples (`imitation`
    /// requires it; its examples use 1024).
    pub demo_batch_size: usize,
    /// Discriminator steps after each generator round (`imitation`: 2).
    pub n_disc_updates_per_round: usize,
    /// The discriminator's hidden ReLU layers (`imitation`'s `BasicRewardNet`: 32, 32).
    pub disc_hidden: Vec<usize>,
    /// The discriminator's Adam learning rate (`imitation`: torch's default, 1e-3).
    pub disc_learning_rate: f64,
    /// Optional warm start: behavioral cloning of the generator's policy on the labeled
    /// demonstrations for this many epochs before the first round (0: off, the default).
    pub bc_warm_start_epochs: usize,
    /// The warm start's minibatch size and Adam learning rate (`imitation`'s BC: 32, 1e-3).
    pub bc_batch_size: usize,
    pub bc_learning_rate: f64,
    pub eval_episodes: usize,
}

impl Default for AdversarialConfig {
    fn default() -> Self {
        Self {
            ppo: PpoConfig::default(),
            total_steps: 1_000_000,
            rounds_per_iteration: 10,
            demo_batch_size: 1024,
            n_disc_updates_per_round: 2,
            disc_hidden: vec![32, 32],
            disc_learning_rate: 1e-3,
            bc_warm_start_epochs: 0,
            bc_batch_size: 32,
            bc_learning_rate: 1e-3,
            eval_episodes: 50,
        }
    }
}

impl AdversarialConfig {
    pub fn validate(&self) -> Result<(), Error> {
        let bad = |s: &str| Err(Error::Config(format!("gail/gaifo: {s}")));
        bco_nn::host_device("gail/gaifo", &self.ppo.device)?;
        if self.rounds_per_iteration == 0 || self.eval_episodes == 0 {
            return bad("rounds_per_iteration and eval_episodes must be at least 1");
        }
        if self.demo_batch_size == 0 {
            return bad("demo_batch_size must be at least 1");
        }
        if let Err(e) = bco_nn::check_hidden("disc_hidden", &self.disc_hidden)
            .and_then(|()| bco_nn::check_hidden("ppo.hidden", &self.ppo.hidden))
        {
            return bad(&e);
        }
        // The sizes that allocate: a round's rollout buffers, a discriminator batch; and the
        // step counts, which must not overflow.
        if self.ppo.n_envs > MAX_ENVS {
            return bad(&format!(
                "ppo.n_envs = {} is more than {MAX_ENVS} environments",
                self.ppo.n_envs
            ));
        }
        let per_round = self.ppo.n_steps.checked_mul(self.ppo.n_envs);
        if per_round.is_none_or(|n| n > MAX_STEPS_PER_ROUND) {
            return bad(&format!(
                "a round of ppo.n_steps * ppo.n_envs = {} * {} steps is more than the \
                 {MAX_STEPS_PER_ROUND} one round may hold",
                self.ppo.n_steps, self.ppo.n_envs
            ));
        }
        for (key, n, max) in [
            ("demo_batch_size", self.demo_batch_size, MAX_STEPS_PER_ROUND),
            (
                "rounds_per_iteration",
                self.rounds_per_iteration,
                MAX_ROUNDS_PER_ITERATION,
            ),
            ("ppo.n_epochs", self.ppo.n_epochs, MAX_EPOCHS),
        ] {
            if n > max {
                return bad(&format!("{key} = {n} is more than {max}"));
            }
        }
        if self.steps_taken().is_none() {
            return bad(&format!(
                "total_steps = {} rounded up to whole iterations overflows a step count",
                self.total_steps
            ));
        }
        if !(self.disc_learning_rate > 0.0 && self.disc_learning_rate.is_finite()) {
            return bad("disc_learning_rate must be positive");
        }
        if self.bc_batch_size == 0
            || !(self.bc_learning_rate > 0.0 && self.bc_learning_rate.is_finite())
        {
            return bad("bc_batch_size and bc_learning_rate must be positive");
        }
        self.ppo.validate()
    }

    fn steps_per_round(&self) -> usize {
        self.ppo.n_steps * self.ppo.n_envs
    }

    /// The environment steps a run takes: `total_steps` rounded up to whole iterations, each
    /// `rounds_per_iteration` rounds of `ppo.n_steps * ppo.n_envs` steps (`None` where that
    /// overflows; `validate` refuses such a config).
    pub fn steps_taken(&self) -> Option<usize> {
        let per_round = self.ppo.n_steps.checked_mul(self.ppo.n_envs)?.max(1);
        let per_iteration = per_round.checked_mul(self.rounds_per_iteration.max(1))?;
        self.total_steps
            .div_ceil(per_iteration)
            .checked_mul(per_iteration)
    }

    /// A line saying that `total_steps` is rounded up, and to what, where it is (`what`
    /// names the learner, as `gail`).
    pub fn rounding_note(&self, what: &str) -> Option<String> {
        let taken = self.steps_taken()?;
        (taken != self.total_steps).then(|| {
            let per_round = self.steps_per_round();
            format!(
                "{what} runs whole iterations of {} rounds of ppo.n_steps * ppo.n_envs = {} \
                 steps ({} steps each): {} steps are rounded up to {taken} (fewer rounds per \
                 iteration or a smaller n_steps in a config give finer budgets)",
                self.rounds_per_iteration,
                per_round,
                per_round * self.rounds_per_iteration,
                self.total_steps,
            )
        })
    }
}

/// The most environments a PPO generator steps side by side.
const MAX_ENVS: usize = 4096;
/// The most steps one generator round collects (and the largest discriminator batch): each is
/// held in memory with its observations.
const MAX_STEPS_PER_ROUND: usize = 1 << 22;
/// The most rounds between evaluations.
const MAX_ROUNDS_PER_ITERATION: usize = 1 << 20;
/// The most PPO epochs per round.
const MAX_EPOCHS: usize = 1 << 20;

/// GAIL (Ho & Ermon, 2016): the discriminator sees `(s, a)`. Its config is [`AdversarialConfig`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Gail(pub AdversarialConfig);

/// GAIfO (Torabi et al., 2018): the discriminator sees `(s, s')`, no actions.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Gaifo(pub AdversarialConfig);

/// GAIL's and GAIfO's `impl Learner`: the same config, another discriminator input.
macro_rules! adversarial_learner {
    ($ty:ty, $name:literal, $input:expr, $labels:expr) => {
        impl Learner for $ty {
            fn name(&self) -> &'static str {
                $name
            }
            fn validate(&self) -> Result<(), Error> {
                self.0.validate()
            }
            budget_and_eval_episodes!(EnvSteps, 0.total_steps; 0.eval_episodes);
            fn labels(&self) -> Labels {
                $labels
            }
            fn train(
                &self,
                demos: &Demonstrations,
                evaluator: &Evaluator,
                seed: u64,
                state: State,
                commit: &mut dyn Commit,
            ) -> Result<State, Error> {
                train_generator(&self.0, Some(($input, demos)), evaluator, seed, state, commit)
            }
        }
    };
}
adversarial_learner!(Gail, "gail", Input::StateAction, Labels::Required);
adversarial_learner!(Gaifo, "gaifo", Input::StateNextState, Labels::Optional);

/// The labeled demonstrations' `(s, a)` rows (a discrete action as its index), for the
/// behavioral-cloning warm start.
fn labeled_rows(labeled: &Dataset, obs_dim: usize) -> Result<(Vec<f32>, Vec<f32>), Error> {
    let unlabeled = || {
        Error::Config(
            "bc_warm_start_epochs needs labeled demonstrations: set labeled to 1 or more".into(),
        )
    };
    let (mut obs, mut actions) = (Vec::new(), Vec::new());
    for e in &labeled.episodes {
        obs.extend_from_slice(&e.observations[..e.len() * obs_dim]);
        match &e.actions {
            Some(Actions::Discrete(a)) => actions.extend(a.iter().map(|&a| a as f32)),
            Some(Actions::Continuous { values, .. }) => actions.extend_from_slice(values),
            None => return Err(unlabeled()),
        }
    }
    if obs.is_empty() {
        return Err(unlabeled());
    }
    Ok((obs, actions))
}

/// The expert's feature rows for the discriminator.
fn expert_rows(d: &Discriminator, datasets: &[&Dataset]) -> Result<Vec<f32>, Error> {
    let o = d.obs_dim;
    let mut x = Vec::new();
    for ds in datasets {
        for e in &ds.episodes {
            for t in 0..e.len() {
                let (s, next) = (e.observation(t, o), e.observation(t + 1, o));
                let a: Vec<f32> = match (&e.actions, d.input) {
                    (_, Input::StateNextState) => Vec::new(),
                    (Some(Actions::Discrete(a)), _) => vec![a[t] as f32],
                    (Some(Actions::Continuous { dim, values }), _) => {
                        values[t * dim..(t + 1) * dim].to_vec()
                    }
                    (None, _) => {
                        return Err(Error::Config(
                            "gail needs demonstrations with actions: set labeled to the number of demonstrations (GAIfO learns from observations alone)".into(),
                        ));
                    }
                };
                d.push(s, &a, next, &mut x);
            }
        }
    }
    if x.is_empty() {
        return Err(Error::Config(
            "gail/gaifo: the demonstrations hold no transitions".into(),
        ));
    }
    Ok(x)
}

/// The generator loop: GAIL's (`input = StateAction`) or GAIfO's (`StateNextState`) with a
/// discriminator (and the demonstrations it learns from), the rewards its `softplus(D)`;
/// without one (PPO) the environment's.
pub(crate) fn train_generator(
    config: &AdversarialConfig,
    adversary: Option<(Input, &Demonstrations)>,
    evaluator: &Evaluator,
    seed: u64,
    mut state: State,
    observer: &mut dyn Commit,
) -> Result<State, Error> {
    config.validate()?;
    let per_round = config.steps_per_round();
    let rounds = config.total_steps.div_ceil(per_round);
    let iterations = rounds.div_ceil(config.rounds_per_iteration);
    if state.next_iteration >= iterations {
        return Ok(state);
    }
    let env = evaluator.env_id.clone();
    let probe = bco_envs::make(&env)?;
    let (obs_dim, action_space) = (
        probe.observation_space().flat_dim(),
        probe.action_space().clone(),
    );
    let input = adversary.map(|(input, _)| input);
    let (mut ppo, mut workers, mut disc) = match (state.next_iteration, &state.learner_dir) {
        (0, _) => {
            let mut init = stage_rng(seed, Stage::PolicyFit, 0);
            let mut ppo = Ppo::new(&config.ppo, obs_dim, &action_space, &mut init)?;
            if let (Some((_, demos)), true) = (adversary, config.bc_warm_start_epochs > 0) {
                observer.status("behavioral cloning warm start");
                let (obs, actions) = labeled_rows(&demos.labeled, obs_dim)?;
                let loss = ppo.behavior_clone(
                    &obs,
                    &actions,
                    config.bc_warm_start_epochs,
                    config.bc_batch_size,
                    config.bc_learning_rate,
                    &mut init,
                )?;
                tracing::debug!(loss, "bc warm start");
            }
            let disc = input
                .map(|input| Discriminator::new(config, input, obs_dim, &action_space, &mut init))
                .transpose()?;
            (ppo, Workers::new(&env, config.ppo.n_envs, seed)?, disc)
        }
        (k, Some(dir)) => {
            observer.status(&format!("resuming at iteration {k}"));
            load_learner(
                dir,
                k - 1,
                config,
                input,
                &env,
                obs_dim,
                &action_space,
                seed,
            )?
        }
        (_, None) => {
            return Err(Error::Config(
                "gail/gaifo/ppo: an interrupted run resumes only from a run directory".into(),
            ));
        }
    };
    let expert = match (adversary, &disc) {
        (Some((Input::StateAction, demos)), Some(d)) => expert_rows(d, &[&demos.labeled])?,
        (Some((Input::StateNextState, demos)), Some(d)) => {
            expert_rows(d, &[&demos.labeled, &demos.unlabeled])?
        }
        _ => Vec::new(),
    };
    while state.next_iteration < iterations {
        let start = Instant::now();
        let i = state.next_iteration;
        // Each iteration draws from a generator of its own, so that a resumed run draws what
        // an uninterrupted one would.
        let mut rng = stage_rng(seed, Stage::Rollouts, i);
        let mut disc_stats = (0.0, 0.0, 0usize);
        for _ in 0..config.rounds_per_iteration {
            observer.status(&format!("iteration {i}: generator round"));
            // 1. The generator's rollouts.
            let rollout = workers.collect(&ppo, config.ppo.n_steps, &mut rng, &mut |_, _| {})?;
            let n = rollout.rewards.len();
            state.env_steps += n;
            let Some(disc) = disc.as_mut() else {
                // Plain PPO: the environment's reward.
                ppo.learn(&rollout, &rollout.rewards, &mut rng)?;
                continue;
            };
            // 2. PPO on the discriminator's rewards.
            let mut x = Vec::with_capacity(n * disc.in_dim);
            let act_dim = rollout.actions.len() / n;
            for k in 0..n {
                disc.push(
                    &rollout.obs[k * obs_dim..(k + 1) * obs_dim],
                    &rollout.actions[k * act_dim..(k + 1) * act_dim],
                    &rollout.next_obs[k * obs_dim..(k + 1) * obs_dim],
                    &mut x,
                );
            }
            let rewards = disc.rewards(&x, n);
            ppo.learn(&rollout, &rewards, &mut rng)?;
            // 3. The discriminator: expert rows against this round's generator rows.
            let (b, width) = (config.demo_batch_size, disc.in_dim);
            let n_expert = expert.len() / width;
            for _ in 0..config.n_disc_updates_per_round {
                let mut e = Vec::with_capacity(b * width);
                let mut g = Vec::with_capacity(b * width);
                for _ in 0..b {
                    let r = rng.random_range(0..n_expert);
                    e.extend_from_slice(&expert[r * width..(r + 1) * width]);
                    let r = rng.random_range(0..n);
                    g.extend_from_slice(&x[r * width..(r + 1) * width]);
                }
                let (loss, acc) = disc.step(&e, &g, config.disc_learning_rate);
                disc_stats = (disc_stats.0 + loss, disc_stats.1 + acc, disc_stats.2 + 1);
            }
        }
        let k = disc_stats.2.max(1) as f64;
        tracing::debug!(
            iteration = i,
            disc_loss = disc_stats.0 / k,
            disc_accuracy = disc_stats.1 / k,
            "generator rounds"
        );
        // PPO's epochs over this iteration's generator samples, and the discriminator's
        // mean loss and accuracy over its updates.
        let mut metrics = Metrics::from([
            (
                "ppo_epochs".to_string(),
                (config.ppo.n_epochs * config.rounds_per_iteration) as f64,
            ),
            (
                "ppo_samples".to_string(),
                (per_round * config.rounds_per_iteration) as f64,
            ),
        ]);
        if disc_stats.2 > 0 {
            metrics.insert("discriminator_loss".into(), disc_stats.0 / k);
            metrics.insert("discriminator_accuracy".into(), disc_stats.1 / k);
        }
        if let Some(dir) = &state.learner_dir {
            save_learner(dir, i, &ppo, &mut workers, disc.as_ref())?;
        }
        let policy = (ppo.policy()?, metrics);
        algo::finish_learner_iteration(&mut state, evaluator, observer, policy, start)?;
    }
    Ok(state)
}
