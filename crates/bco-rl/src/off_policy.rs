//! The off-policy training loop (SB3's `OffPolicyAlgorithm`), which SAC and DQN share: act in
//! one environment, keep each transition in the replay buffer, let the learner learn from it,
//! then the run's bookkeeping; episodes start from seeded resets.

use std::path::Path;

use bco_envs::{Action, Env, EnvRng};

use crate::run::{
    Bookkeeping, ExpertLearner, ExpertRun, ExpertSummary, StepLosses, episode_reset_seed,
};
use crate::{Batch, Error, Observer, ReplayBuffer};

/// What the off-policy loop asks of a learner (SAC, DQN), beside what every expert run does.
pub trait OffPolicy: ExpertLearner {
    /// The action at `obs`, before environment step `env_steps + 1` of `total_steps`: the one
    /// the environment takes and the one the replay buffer keeps.
    fn act(
        &self,
        obs: &[f32],
        env_steps: u64,
        total_steps: u64,
        rng: &mut EnvRng,
    ) -> Result<(Action, Vec<f32>), Error>;

    /// How many gradient steps are due after `env_steps` environment steps (this one
    /// counted), each on a minibatch of [`OffPolicy::batch_size`] transitions.
    fn gradient_steps_due(&self, env_steps: u64) -> usize;

    fn batch_size(&self) -> usize;

    /// One gradient step on `batch`; returns its losses.
    fn train_on(&mut self, batch: &Batch, rng: &mut EnvRng) -> Result<StepLosses, Error>;

    /// After the gradient steps of environment step `env_steps` (DQN's target update).
    fn after_step(&mut self, _env_steps: u64) {}

    /// The probability of a random action at `env_steps` of `total_steps` (DQN's epsilon),
    /// for the progress rows.
    fn exploration_rate(&self, _env_steps: u64, _total_steps: u64) -> Option<f64> {
        None
    }
}

/// Train `run`'s expert in `env` until `total_steps` environment steps, going on from the run's
/// last checkpoint if it has one (`load` rebuilds the learner from it), else from `fresh`'s
/// learner and an empty replay buffer of `buffer_size` transitions of `act_dim`-wide actions.
pub fn train<L: OffPolicy>(
    run: &ExpertRun,
    mut env: Box<dyn Env>,
    act_dim: usize,
    buffer_size: usize,
    load: impl FnOnce(&Path, serde_json::Value) -> Result<L, Error>,
    fresh: impl FnOnce(&mut EnvRng) -> Result<L, Error>,
    observer: &mut dyn Observer,
) -> Result<ExpertSummary, Error> {
    let cfg = &run.config;
    let obs_dim = env.observation_space().flat_dim();
    let (mut learner, buffer, mut state) =
        run.resume_or_start(Some((obs_dim, act_dim)), load, fresh, observer)?;
    let mut buffer = buffer.unwrap_or_else(|| ReplayBuffer::new(obs_dim, act_dim, buffer_size));
    // The minibatch, its memory reused from draw to draw.
    let mut batch = Batch::default();
    let mut rng = state.rng();
    let mut books = Bookkeeping::new(run, &state, observer);

    let (mut episode_return, mut episode_len) = (0.0, 0);
    let mut obs = env.reset(Some(episode_reset_seed(cfg.seed, state.episodes)))?;
    while state.env_steps < cfg.total_steps {
        let exploration_rate = learner.exploration_rate(state.env_steps, cfg.total_steps);
        let (action, stored) = learner.act(&obs, state.env_steps, cfg.total_steps, &mut rng)?;
        let step = env.step(&action)?;
        buffer.push(&obs, &stored, step.reward, &step.obs, step.terminated);
        state.env_steps += 1;
        for _ in 0..learner.gradient_steps_due(state.env_steps) {
            // `batch_size` transitions drawn uniformly with replacement.
            buffer.sample(learner.batch_size(), &mut rng, &mut batch);
            state.window.add(&learner.train_on(&batch, &mut rng)?);
        }
        learner.after_step(state.env_steps);

        episode_return += step.reward;
        episode_len += 1;
        let episode_over = step.terminated || step.truncated;
        if episode_over {
            state.finish_episode(episode_return, episode_len);
            (episode_return, episode_len) = (0.0, 0);
        }
        books.after_steps(&mut state, 1, &learner, exploration_rate)?;
        // Checkpoints at episode ends: the next episode starts from a seeded reset.
        if episode_over && books.checkpoint_due(&state) {
            books.checkpoint(&mut state, &rng, &learner, Some(&buffer))?;
        }
        obs = if episode_over {
            env.reset(Some(episode_reset_seed(cfg.seed, state.episodes)))?
        } else {
            step.obs
        };
    }
    books.finish(&mut state, &learner)
}
