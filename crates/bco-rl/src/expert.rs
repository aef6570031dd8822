//! What an expert trainer is to the run loop: its config section, checked, and how it trains.
//! A trainer is one file whose config implements [`ExpertAlgorithm`] and one line in the list
//! of [`crate::config`] (`experts!`), which makes its `--algo` name, its `[section]` of
//! `config.toml` and its place in [`crate::train`].

use bco_envs::Space;

use crate::Error;
use crate::run::{ExpertRun, ExpertSummary, Observer};

/// An expert trainer's config section (`[sac]`, `[dqn]`, `[ppo]`).
pub trait ExpertAlgorithm: Send + Sync {
    /// Refuse an env whose action space the trainer cannot act in, naming those that can.
    fn check_action_space(&self, _env: &str, _space: &Space) -> Result<(), Error> {
        Ok(())
    }
    /// Check every key's range.
    fn validate(&self) -> Result<(), Error>;
    /// `--learning-starts`: the random steps before learning starts, where there are any.
    fn set_learning_starts(&mut self, _steps: usize) -> Result<(), Error> {
        Err(Error::Config(
            "does not take --learning-starts (an on-policy learner learns from its first rollout)"
                .into(),
        ))
    }
    /// Train in `run` until `run.config.total_steps` environment steps, going on from the
    /// run's last checkpoint if it has one; the final deterministic evaluation.
    fn train(&self, run: &ExpertRun, observer: &mut dyn Observer) -> Result<ExpertSummary, Error>;
}

/// The checks every expert trainer's config makes of its networks and learning rate: positive
/// widths within the bounds every net of bco has (a clear error, not an allocation failure),
/// a positive finite learning rate.
pub(crate) fn check_net(algo: &str, hidden: &[usize], learning_rate: f64) -> Result<(), Error> {
    let bad = |s: &str| Err(Error::Config(format!("{algo}: {s}")));
    if hidden.contains(&0) {
        return bad("hidden layer widths must be positive");
    }
    if let Err(why) = bco_nn::check_hidden("hidden", hidden) {
        return bad(&why);
    }
    if !(learning_rate > 0.0 && learning_rate.is_finite()) {
        return bad("learning_rate must be positive");
    }
    Ok(())
}
