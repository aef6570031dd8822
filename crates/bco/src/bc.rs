//! Behavioral cloning: supervised learning of the policy on labeled demonstrations.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::Error;
use crate::algo::{self, Commit, Demonstrations, Stage, State, stage_rng};
use crate::evaluation::Evaluator;
use crate::learner::{Budget, Labels, Learner, train_by, wrong_budget};
use bco_nn::NetConfig;

/// BC's hyperparameters, with the paper's defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BcConfig {
    /// Evaluation episodes.
    pub eval_episodes: usize,
    /// The policy network: two ReLU layers of 300 and 200, 30% validation.
    pub policy_net: NetConfig,
}

impl Default for BcConfig {
    fn default() -> Self {
        Self {
            eval_episodes: 50,
            policy_net: NetConfig::default(),
        }
    }
}

impl Learner for BcConfig {
    fn name(&self) -> &'static str {
        "bc"
    }
    fn validate(&self) -> Result<(), Error> {
        if self.eval_episodes == 0 {
            return Err(Error::Config("bc: eval_episodes must be at least 1".into()));
        }
        Ok(self.policy_net.validate("bc.policy_net")?)
    }
    fn budget(&self) -> Option<Budget> {
        None
    }
    fn set_budget(&mut self, budget: Budget) -> Result<(), Error> {
        Err(wrong_budget(self, budget))
    }
    fn eval_episodes(&self) -> usize {
        self.eval_episodes
    }
    fn set_eval_episodes(&mut self, n: usize) {
        self.eval_episodes = n;
    }
    fn labels(&self) -> Labels {
        Labels::Required
    }
    train_by!(train);
}

/// Fit the policy on the labeled demonstrations `D0` and evaluate it (one iteration, no
/// environment interaction).
pub fn train(
    config: &BcConfig,
    demos: &Demonstrations,
    evaluator: &Evaluator,
    seed: u64,
    mut state: State,
    observer: &mut dyn Commit,
) -> Result<State, Error> {
    config.validate()?;
    if state.next_iteration > 0 {
        return Ok(state);
    }
    let start = Instant::now();
    observer.status("policy");
    let mut rng = stage_rng(seed, Stage::PolicyFit, 0);
    let policy = algo::fit_policy(&[&demos.labeled], &config.policy_net, &mut rng, observer)?;
    algo::finish_iteration(&mut state, evaluator, observer, policy, None, start)?;
    observer.iteration_done(&state)?;
    Ok(state)
}
