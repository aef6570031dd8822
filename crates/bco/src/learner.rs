//! The one shape of every imitation learner (BC, BCO, BCO*, GAIL, GAIfO, Value-DICE, PPO on the
//! reward): its config section implements [`Learner`], and [`crate::experiment::run_learner`]
//! runs any `Learner` in a run directory. Adding a learner is its file (config struct at the
//! top, `impl Learner`, `train`) plus its line in [`crate::experiment`]'s `learners!` list.

use serde::Serialize;

use crate::Error;
use crate::algo::{Commit, Demonstrations, State};
use crate::evaluation::Evaluator;

/// What a learner's budget counts: `bco train --max-iterations` or `--steps`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Budget {
    /// Iterations after iteration 0 (BCO*, BCO(alpha)).
    Iterations(usize),
    /// Environment steps in all (GAIL, GAIfO, Value-DICE, PPO).
    EnvSteps(usize),
}

impl Budget {
    /// The command-line flag that sets a budget of this kind.
    pub fn flag(&self) -> &'static str {
        match self {
            Budget::Iterations(_) => "--max-iterations",
            Budget::EnvSteps(_) => "--steps",
        }
    }
}

/// How a learner uses the labeled demonstrations `D0` (`labeled`, `--labeled K`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Labels {
    /// It learns from `K >= 1` labeled demonstrations (BC, BCO*, GAIL, Value-DICE).
    Required,
    /// It may use them (GAIfO's optional BC warm start); `K = 0` is all observation-only.
    Optional,
    /// It never sees an action of the demonstrations (BCO, PPO): `K` is ignored.
    Unused,
}

/// A learner's config serialized as its TOML section (every `Serialize` config has it).
pub trait Section {
    fn section_value(&self) -> Result<toml::Value, Error>;
}

impl<T: Serialize> Section for T {
    fn section_value(&self) -> Result<toml::Value, Error> {
        toml::Value::try_from(self).map_err(|e| Error::Config(format!("cannot write config: {e}")))
    }
}

/// An imitation learner, implemented by its config (the paper's defaults in `Default`).
pub trait Learner: Section + Send + Sync {
    /// Its name: `bco train --algo NAME`, `algo = "NAME"` in a config; its TOML section is the
    /// name with `_` for `-` (`bco-star`: `[bco_star]`).
    fn name(&self) -> &'static str;
    /// Check ranges; an error names the key and what it must be.
    fn validate(&self) -> Result<(), Error>;
    /// Its budget, or `None` for a learner of one fixed iteration (BC).
    fn budget(&self) -> Option<Budget>;
    /// Set its budget; one of the other kind (or any, for BC) is an error naming the flag it
    /// takes instead.
    fn set_budget(&mut self, budget: Budget) -> Result<(), Error>;
    /// Keys of its section that may grow on resume (a finished run goes on to the new value,
    /// to the numbers one run with that value gives).
    fn growable(&self) -> &'static [&'static str] {
        &[]
    }
    /// Evaluation episodes per iteration.
    fn eval_episodes(&self) -> usize;
    fn set_eval_episodes(&mut self, n: usize);
    /// How it uses `D0`.
    fn labels(&self) -> Labels;
    /// Whether it can learn on `env` (its spaces), checked before anything is created.
    fn check_env(&self, _env: &dyn bco_envs::Env) -> Result<(), Error> {
        Ok(())
    }
    /// Train from `state` (fresh, or restored from a run directory) until the budget is
    /// spent; `commit` persists every finished iteration.
    fn train(
        &self,
        demos: &Demonstrations,
        evaluator: &Evaluator,
        seed: u64,
        state: State,
        commit: &mut dyn Commit,
    ) -> Result<State, Error>;
}

/// The budget and evaluation accessors of an `impl Learner` whose budget is `Budget::$kind`
/// kept in the field `$budget` and whose evaluation episodes are the field `$eval` (paths
/// from `self`, `0.total_steps` for a newtype): what every learner but BC has, written once.
///
/// ```ignore
/// impl Learner for BcoStarConfig {
///     budget_and_eval_episodes!(Iterations, max_iterations; eval_episodes);
///     ...
/// }
/// ```
macro_rules! budget_and_eval_episodes {
    ($kind:ident, $($budget:tt).+ ; $($eval:tt).+) => {
        fn budget(&self) -> Option<$crate::learner::Budget> {
            Some($crate::learner::Budget::$kind(self.$($budget).+))
        }
        fn set_budget(&mut self, budget: $crate::learner::Budget) -> Result<(), $crate::Error> {
            match budget {
                $crate::learner::Budget::$kind(n) => self.$($budget).+ = n,
                other => return Err($crate::learner::wrong_budget(self, other)),
            }
            Ok(())
        }
        fn eval_episodes(&self) -> usize {
            self.$($eval).+
        }
        fn set_eval_episodes(&mut self, n: usize) {
            self.$($eval).+ = n;
        }
    };
}
pub(crate) use budget_and_eval_episodes;

/// The `train` of an `impl Learner` that hands everything to the learner's own
/// `train(config, demos, evaluator, seed, state, commit)`, written once.
macro_rules! train_by {
    ($train:path) => {
        fn train(
            &self,
            demos: &$crate::algo::Demonstrations,
            evaluator: &$crate::evaluation::Evaluator,
            seed: u64,
            state: $crate::algo::State,
            commit: &mut dyn $crate::algo::Commit,
        ) -> Result<$crate::algo::State, $crate::Error> {
            $train(self, demos, evaluator, seed, state, commit)
        }
    };
}
pub(crate) use train_by;

/// The error for a budget a learner does not take.
pub fn wrong_budget(learner: &dyn Learner, given: Budget) -> Error {
    let hint = match learner.budget() {
        Some(own) => format!("its budget is {}", own.flag()),
        None => "it runs one iteration and has no budget".to_string(),
    };
    Error::Config(format!(
        "{} does not take {}: {hint}",
        learner.name(),
        given.flag()
    ))
}

/// The TOML section of a learner's name.
pub fn section_name(name: &str) -> String {
    name.replace('-', "_")
}
