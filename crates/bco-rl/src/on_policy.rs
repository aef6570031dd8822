//! The on-policy training loop (SB3's `OnPolicyAlgorithm`), PPO's: each iteration rolls the
//! policy out in the vectorised workers, learns from the rollout, then does the run's
//! bookkeeping; checkpoints are taken between iterations, with each environment's state.

use std::path::Path;

use bco_envs::EnvRng;
use bco_nn::Net;

use crate::expert::ExpertAlgorithm;
use crate::ppo::{Ppo, PpoConfig};
use crate::run::{Bookkeeping, ExpertLearner, ExpertRun, ExpertSummary};
use crate::workers::Workers;
use crate::{Error, Observer};

impl ExpertAlgorithm for PpoConfig {
    fn validate(&self) -> Result<(), Error> {
        PpoConfig::validate(self)
    }

    /// Train PPO for `run.config.env` until `run.config.total_steps` environment steps
    /// (counted over all `n_envs` environments), going on from the run's last checkpoint if it
    /// has one.
    ///
    /// A resumed run equals the uninterrupted one exactly on classic control; on MuJoCo the
    /// solver's warm start is not restored, so the episodes in progress differ in the last
    /// bits.
    fn train(&self, run: &ExpertRun, observer: &mut dyn Observer) -> Result<ExpertSummary, Error> {
        self.validate()?;
        let spec = &run.config;
        let probe = bco_envs::make(&spec.env)?;
        let action_space = probe.action_space().clone();
        let obs_dim = probe.observation_space().flat_dim();
        drop(probe);

        let load = |dir: &Path, v: serde_json::Value| {
            let (ppo, saved) = Ppo::load_from(self, &spec.env, dir, v, obs_dim, &action_space)?;
            if saved.n_envs() != self.n_envs {
                return Err(Error::Config(format!(
                    "ppo: the checkpoint has {} environments, the config asks for {}",
                    saved.n_envs(),
                    self.n_envs
                )));
            }
            Ok((ppo, Workers::restore(&spec.env, saved, spec.seed)?))
        };
        let fresh = |rng: &mut EnvRng| {
            let ppo = Ppo::new(self, obs_dim, &action_space, rng)?;
            Ok((ppo, Workers::new(&spec.env, self.n_envs, spec.seed)?))
        };
        let ((mut ppo, mut workers), _, mut state) =
            run.resume_or_start(None, load, fresh, observer)?;
        let mut rng = state.rng();
        let mut books = Bookkeeping::new(run, &state, observer).with_row_at_end();

        while state.env_steps < spec.total_steps {
            // 1. Rollouts; 2.-3. GAE and the epochs, on the environment's rewards.
            let rollout = workers.collect(&ppo, self.n_steps, &mut rng, &mut |ret, len| {
                state.finish_episode(ret, len)
            })?;
            let steps = rollout.rewards.len() as u64;
            state.env_steps += steps;
            let (policy_loss, value_loss, _entropy) =
                ppo.learn(&rollout, &rollout.rewards, &mut rng)?;
            state
                .window
                .add(&[("critic_loss", value_loss), ("actor_loss", policy_loss)]);

            // Bookkeeping between iterations: a row, an evaluation, a checkpoint when due.
            let learner = PpoWithWorkers(&ppo, &workers);
            books.after_steps(&mut state, steps, &learner, None)?;
            if books.checkpoint_due(&state) {
                books.checkpoint(&mut state, &rng, &learner, None)?;
            }
        }
        books.finish(&mut state, &PpoWithWorkers(&ppo, &workers))
    }
}

/// PPO with the environments it steps: what the run's bookkeeping evaluates and checkpoints.
struct PpoWithWorkers<'a>(&'a Ppo, &'a Workers);

impl ExpertLearner for PpoWithWorkers<'_> {
    fn policy(&self) -> Result<Net, Error> {
        self.0.policy()
    }
    fn gradient_steps(&self) -> u64 {
        self.0.gradient_steps
    }
    fn save_to(&self, dir: &Path, meta: &serde_json::Value) -> Result<serde_json::Value, Error> {
        let workers = self.1.snapshot(self.0.gradient_steps)?;
        self.0.save_to(dir, meta, &workers)
    }
}
