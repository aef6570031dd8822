//! PPO on the environment's own reward, as an experiment (`bco train --algo ppo`): GAIL's
//! generator loop ([`crate::gail`]) without a discriminator, so that it too is measured in
//! normalized reward in a run directory and resumes as the other learners do. The
//! demonstrations only set the expert's level of normalized reward.

use serde::{Deserialize, Serialize};

use crate::Error;
use crate::algo::{Commit, Demonstrations, State};
use crate::evaluation::Evaluator;
use crate::gail::{AdversarialConfig, train_generator};
use crate::learner::{Labels, Learner, budget_and_eval_episodes};
use bco_rl::ppo::PpoConfig;

/// PPO on the environment's reward, as an experiment (`bco train --algo ppo`): the generator
/// loop of GAIL without a discriminator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoRunConfig {
    /// Stable-Baselines3's PPO defaults.
    pub ppo: PpoConfig,
    /// Environment steps in all (whole rollouts: rounded up).
    pub total_steps: usize,
    /// Rollouts (of `n_steps * n_envs` steps, each followed by PPO's epochs) between
    /// evaluations.
    pub rounds_per_iteration: usize,
    pub eval_episodes: usize,
}

impl Default for PpoRunConfig {
    fn default() -> Self {
        Self {
            ppo: PpoConfig::default(),
            total_steps: 1_000_000,
            rounds_per_iteration: 10,
            eval_episodes: 50,
        }
    }
}

impl PpoRunConfig {
    /// The generator loop's config: GAIL's, without a discriminator.
    fn as_generator(&self) -> AdversarialConfig {
        AdversarialConfig {
            ppo: self.ppo.clone(),
            total_steps: self.total_steps,
            rounds_per_iteration: self.rounds_per_iteration,
            eval_episodes: self.eval_episodes,
            ..AdversarialConfig::default()
        }
    }

    /// A line saying that `total_steps` is rounded up, and to what, where it is.
    pub fn rounding_note(&self) -> Option<String> {
        self.as_generator().rounding_note("ppo")
    }
}

impl Learner for PpoRunConfig {
    fn name(&self) -> &'static str {
        "ppo"
    }
    fn validate(&self) -> Result<(), Error> {
        // The same checks as GAIL's, named for this config.
        self.as_generator().validate().map_err(|e| match e {
            Error::Config(m) => Error::Config(m.replacen("gail/gaifo", "ppo", 1)),
            other => other,
        })
    }
    budget_and_eval_episodes!(EnvSteps, total_steps; eval_episodes);
    fn labels(&self) -> Labels {
        Labels::Unused
    }
    /// GAIL's generator loop on the environment's reward (the demonstrations define only the
    /// normalized reward's expert level).
    fn train(
        &self,
        _demos: &Demonstrations,
        evaluator: &Evaluator,
        seed: u64,
        state: State,
        commit: &mut dyn Commit,
    ) -> Result<State, Error> {
        train_generator(&self.as_generator(), None, evaluator, seed, state, commit)
    }
}
