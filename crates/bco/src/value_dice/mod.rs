//! Value-DICE (Kostrikov, Nachum & Tompson 2019): off-policy distribution matching for
//! continuous actions, as the authors' release (`google-research/value_dice`) implements it.
//!
//! A network `nu(s, a)` and a tanh-Gaussian actor `pi` play one saddle-point objective,
//!
//! ```text
//! J(pi, nu) = log E_mix[exp(nu(s, a) - gamma nu(s', a'))] - E_lin[...]
//!   E_mix = (1 - r) expert (s, a, s') + r replay (s, a, s'),     a' ~ pi(.|s')
//!   E_lin = (1 - r) (1 - gamma) E_expert[nu(s0, a0)] + r E_replay[nu(s, a) - gamma nu(s', a')],
//!           a0 ~ pi(.|s0), s0 = the expert batch's states
//! ```
//!
//! (`r` = replay regularization; the log-sum-exp's gradient is taken with its softmax weights
//! held fixed, as the release does). `nu` descends `J` plus a gradient penalty (WGAN-GP style,
//! `(|grad_x nu| - 1)^2` on interpolations of expert and replay inputs, coefficient 10); the
//! actor ascends it, with orthogonal regularization of its weights. Per environment step,
//! after `start_training_steps`, `updates_per_step` such updates, each on a batch of expert
//! transitions and a batch of the agent's replay buffer. The agent acts with its mean action
//! plus Gaussian noise (uniformly at random for the first `random_steps`).
//!
//! Absorbing states: every state gets an indicator dimension (0); an episode that ends by
//! termination (not by the time limit) leads to the absorbing state (zeros, indicator 1), which
//! leads to itself: the expert data gets one such transition per terminated episode, the
//! replay buffer up to `absorbing_per_episode`. States are standardized with the expert's
//! statistics (`std + 1e-3`), actions scaled to `[-1, 1]`.
//!
//! Value-DICE learns from demonstrations with actions: the `K` labeled ones. The policy it
//! leaves is an ordinary network file over raw observations (the standardizer and the dropped
//! indicator folded in); it acts with `tanh(mean)` mapped onto the action box. Every
//! `steps_per_iteration` environment steps the policy is evaluated (a row of `progress.csv`)
//! and the learner saved in `checkpoints/learner/iter-K/`, from which an interrupted run
//! resumes.

mod absorbing;
mod checkpoint;
pub(crate) mod cpu;
// The update's matrix products, listed for benches/value_dice_bound.rs (which includes the file
// itself) and checked here against those the update calls.
#[cfg(test)]
mod products;
#[cfg(test)]
mod products_tests;
#[cfg(test)]
mod reference;
#[cfg(test)]
mod tests;
mod update;

use std::time::Instant;

use bco_envs::{Action, Env, Space};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::algo::{self, Commit, Demonstrations, Stage, State, stage_rng};
use crate::evaluation::{Evaluator, Metrics};
use crate::learner::{Labels, Learner, budget_and_eval_episodes, train_by};
use absorbing::{ExpertStream, States, expert_transitions, store_step};
use bco_rl::run::episode_reset_seed;
use bco_rl::{Batch, ReplayBuffer};
use checkpoint::{Agent, export_policy, load_learner, save_learner};
use update::ValueDice;

/// Value-DICE's hyperparameters; the defaults are those of the authors' release
/// (`train_eval.py` and `value_dice.py`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ValueDiceConfig {
    /// Hidden ReLU layers of `nu` and of the actor (256, 256).
    pub hidden: Vec<usize>,
    /// Adam's learning rate for `nu` (1e-3) and for the actor (1e-5).
    pub nu_learning_rate: f64,
    pub actor_learning_rate: f64,
    /// Expert and replay transitions per update (256 each).
    pub batch_size: usize,
    pub discount: f64,
    /// `r`: the weight of the agent's replay data in the objective (0.1).
    pub replay_regularization: f64,
    /// Coefficient of `nu`'s gradient penalty (10).
    pub gradient_penalty: f64,
    /// Coefficient of the actor's orthogonal regularization (1e-4).
    pub orthogonal_regularization: f64,
    /// Updates per environment step (5).
    pub updates_per_step: usize,
    /// Environment steps in all (`max_timesteps`, 1e5).
    pub total_steps: usize,
    /// Uniformly random actions for this many first steps (2000).
    pub random_steps: usize,
    /// Updates start once this many steps are taken (1000).
    pub start_training_steps: usize,
    /// Standard deviation of the Gaussian noise on the mean action while acting (0.1, in the
    /// `[-1, 1]` action scale).
    pub exploration_noise: f64,
    /// Absorbing-to-absorbing transitions added to the replay buffer after a terminated
    /// episode (10, fewer where the time limit would have come first).
    pub absorbing_per_episode: usize,
    /// Standardize states with the expert's statistics (true).
    pub normalize_states: bool,
    /// Leave the state dimensions that the expert's data never vary (std under bco's
    /// `STD_FLOOR`) unscaled, only shifted by their mean, instead of the release's scale
    /// `1 / (0 + 1e-3) = 1000` (false: the release's rule). That rule is harmless where such
    /// a dimension is constant for every policy, as the release's Ant-v2 contact forces were
    /// (always 0 with MuJoCo 2.0, openai/gym#1541). In Ant-v5 they are real: 54 of its
    /// 105 dimensions are 0 in the SAC expert's episodes and up to 1 in a falling agent's,
    /// 1000 once standardized. bco's other learners floor such a std to 1 as well. On Ant it
    /// did not make Value-DICE learn (docs/results/comparison).
    pub unscaled_constant_states: bool,
    /// Environment steps between evaluations (`eval_interval`, 1000).
    pub steps_per_iteration: usize,
    /// Evaluation episodes (the release's 10).
    pub eval_episodes: usize,
    /// `"cpu"`, the only device: the updates run on bco's MLP kernel (the key is kept so
    /// that configs written with it still load; any other device is refused).
    pub device: String,
}

impl Default for ValueDiceConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            nu_learning_rate: 1e-3,
            actor_learning_rate: 1e-5,
            batch_size: 256,
            discount: 0.99,
            replay_regularization: 0.1,
            gradient_penalty: 10.0,
            orthogonal_regularization: 1e-4,
            updates_per_step: 5,
            total_steps: 100_000,
            random_steps: 2_000,
            start_training_steps: 1_000,
            exploration_noise: 0.1,
            absorbing_per_episode: 10,
            normalize_states: true,
            unscaled_constant_states: false,
            steps_per_iteration: 1_000,
            eval_episodes: 10,
            device: "cpu".into(),
        }
    }
}

impl Learner for ValueDiceConfig {
    fn name(&self) -> &'static str {
        "value-dice"
    }
    fn validate(&self) -> Result<(), Error> {
        let bad = |s: &str| Err(Error::Config(format!("value-dice: {s}")));
        bco_nn::host_device("value-dice", &self.device)?;
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("hidden must list at least one positive width, e.g. [256, 256]");
        }
        // The bounds every net of bco has (widths, depth, parameters): a clear error, not an
        // allocation failure.
        if let Err(why) = bco_nn::check_hidden("hidden", &self.hidden) {
            return bad(&why);
        }
        for (name, lr) in [
            ("nu_learning_rate", self.nu_learning_rate),
            ("actor_learning_rate", self.actor_learning_rate),
        ] {
            if !(lr > 0.0 && lr.is_finite()) {
                return bad(&format!("{name} must be positive"));
            }
        }
        if self.batch_size == 0 || self.steps_per_iteration == 0 || self.eval_episodes == 0 {
            return bad("batch_size, steps_per_iteration and eval_episodes must be at least 1");
        }
        if !(0.0..1.0).contains(&self.discount) {
            return bad("discount must lie in [0, 1)");
        }
        if !(0.0..=1.0).contains(&self.replay_regularization) {
            return bad("replay_regularization must lie in [0, 1]");
        }
        if !(self.gradient_penalty >= 0.0 && self.orthogonal_regularization >= 0.0) {
            return bad("gradient_penalty and orthogonal_regularization must not be negative");
        }
        if !(self.exploration_noise >= 0.0 && self.exploration_noise.is_finite()) {
            return bad("exploration_noise must not be negative");
        }
        Ok(())
    }
    budget_and_eval_episodes!(EnvSteps, total_steps; eval_episodes);
    fn labels(&self) -> Labels {
        Labels::Required
    }
    fn check_env(&self, env: &dyn bco_envs::Env) -> Result<(), Error> {
        action_bounds(env.action_space(), env.id()).map(|_| ())
    }
    train_by!(train);
}

/// The action box's bounds (`low`, `high`); another action space (of the env `env_id`) is an
/// error.
fn action_bounds(space: &Space, env_id: &str) -> Result<(Vec<f32>, Vec<f32>), Error> {
    match space {
        Space::Box { low, high, .. } => Ok((low.clone(), high.clone())),
        other => Err(Error::Config(format!(
            "value-dice needs a continuous (Box) action space; {env_id} has {other:?}; use gail for discrete actions"
        ))),
    }
}

/// Train Value-DICE from the labeled demonstrations.
pub fn train(
    config: &ValueDiceConfig,
    demos: &Demonstrations,
    evaluator: &Evaluator,
    seed: u64,
    mut state: State,
    observer: &mut dyn Commit,
) -> Result<State, Error> {
    config.validate()?;
    let iterations = config.total_steps.div_ceil(config.steps_per_iteration);
    if state.next_iteration >= iterations {
        return Ok(state);
    }
    let mut env = bco_envs::make(&evaluator.env_id)?;
    let (low, high) = action_bounds(env.action_space(), &evaluator.env_id)?;
    let act_dim = low.len();
    let obs_dim = env.observation_space().flat_dim();
    let max_steps = env.max_episode_steps().unwrap_or(usize::MAX);
    let states = States::fit(
        &[&demos.labeled],
        obs_dim,
        config.normalize_states,
        config.unscaled_constant_states,
    );
    let expert = expert_transitions(&demos.labeled, &states, &low, &high)?;

    let (mut vd, mut replay, mut agent) = match (state.next_iteration, &state.learner_dir) {
        (0, _) => {
            let mut init = stage_rng(seed, Stage::PolicyFit, 0);
            let vd = ValueDice::new(config, states.state_dim(), act_dim, &mut init)?;
            // The release keeps room for twice the steps (absorbing transitions).
            let replay = ReplayBuffer::new(states.state_dim(), act_dim, 2 * config.total_steps);
            (vd, replay, Agent::default())
        }
        (k, Some(dir)) => {
            observer.status(&format!("resuming at iteration {k}"));
            load_learner(dir, k - 1, config, act_dim)?
        }
        (_, None) => {
            return Err(Error::Config(
                "value-dice: an interrupted run resumes only from a run directory".into(),
            ));
        }
    };
    if let Some((physical, _)) = &agent.env {
        env.set_state(physical)?;
    }
    let mut obs = agent.env.as_ref().map(|(_, obs)| obs.clone());
    let noise = Normal::new(0.0, config.exploration_noise as f32)
        .map_err(|e| Error::Config(format!("value-dice: exploration_noise: {e}")))?;
    let (mut e_batch, mut r_batch) = (Batch::default(), Batch::default());

    while state.next_iteration < iterations {
        let start = Instant::now();
        let i = state.next_iteration;
        // Each iteration draws from a generator of its own, so that a resumed run draws what
        // an uninterrupted one would.
        let mut rng = stage_rng(seed, Stage::Rollouts, i);
        let mut stream = ExpertStream::new(expert.len());
        let (mut objective, mut penalty, mut updates) = (0.0, 0.0, 0usize);
        let end = ((i + 1) * config.steps_per_iteration).min(config.total_steps);
        observer.status(&format!("iteration {i}: acting and learning"));
        while state.env_steps < end {
            let current = match obs.take() {
                Some(o) => o,
                None => {
                    agent.elapsed = 0;
                    agent.episodes += 1;
                    env.reset(Some(episode_reset_seed(seed, agent.episodes - 1)))?
                }
            };
            let s = states.state(&current);
            // Act: at random at first, then the mean action plus Gaussian noise.
            let scaled: Vec<f32> = if state.env_steps < config.random_steps {
                (0..act_dim)
                    .map(|_| rng.random_range(-1.0f32..=1.0))
                    .collect()
            } else {
                vd.mean_action(&s)
                    .iter()
                    .map(|m| (m + noise.sample(&mut rng)).clamp(-1.0, 1.0))
                    .collect()
            };
            let step = env.step(&Action::Continuous(bco_nn::squash(
                scaled.iter().copied(),
                &low,
                &high,
            )))?;
            state.env_steps += 1;
            store_step(
                &mut replay,
                &states,
                (&s, &scaled, &step.obs),
                step.terminated,
                agent.elapsed,
                (config.absorbing_per_episode, max_steps),
                &mut rng,
            );
            agent.elapsed += 1;
            if state.env_steps.is_multiple_of(100) {
                observer.status(&format!(
                    "iteration {i}: {} of {} environment steps",
                    state.env_steps, config.total_steps
                ));
            }
            let over = step.terminated || step.truncated || agent.elapsed >= max_steps;
            obs = (!over).then_some(step.obs);

            if state.env_steps >= config.start_training_steps {
                for _ in 0..config.updates_per_step {
                    stream.batch(&expert, config.batch_size, &mut rng, &mut e_batch);
                    replay.sample(config.batch_size, &mut rng, &mut r_batch);
                    let l = vd.update(&e_batch, &r_batch, &mut rng)?;
                    agent.gradient_steps += 1;
                    objective += l.objective;
                    penalty += l.gradient_penalty;
                    updates += 1;
                }
            }
        }
        let k = updates.max(1) as f64;
        tracing::debug!(
            iteration = i,
            objective = objective / k,
            gradient_penalty = penalty / k,
            "value-dice updates"
        );
        let mut metrics = Metrics::from([("updates".to_string(), updates as f64)]);
        if updates > 0 {
            metrics.insert("objective".into(), objective / k);
            metrics.insert("gradient_penalty".into(), penalty / k);
        }
        agent.env = match &obs {
            Some(o) => Some((env.state()?, o.clone())),
            None => None,
        };
        if let Some(dir) = &state.learner_dir {
            save_learner(dir, i, &vd, &replay, &agent)?;
        }
        let policy = (export_policy(&vd, &states, &low, &high), metrics);
        algo::finish_learner_iteration(&mut state, evaluator, observer, policy, start)?;
    }
    Ok(state)
}
