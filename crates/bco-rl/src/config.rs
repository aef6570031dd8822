//! The expert run's config (`config.toml`): the loop's settings and the chosen algorithm's
//! section, resolved and checked before a run directory is made; opening a run directory for
//! it. Apart from `run.rs` so that the run directory does not import the algorithms that
//! import it.

use std::path::Path;

use bco_run::{Reopen, run_error};
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::dqn::DqnConfig;
use crate::expert::ExpertAlgorithm;
use crate::ppo::PpoConfig;
use crate::run::{ExpertRun, RunSettings};
use crate::sac::SacConfig;

/// The built-in expert trainers: one line each (its [`ExpertAlgo`] variant, `--algo` name and
/// the actions it takes, its config section and type, which implements [`ExpertAlgorithm`]).
/// The macro writes [`ExpertAlgo`], the sections of [`ExpertConfig`] and the one `match` that
/// picks the trainer.
macro_rules! experts {
    ($($(#[$doc:meta])* $variant:ident, $name:literal ($actions:literal), $field:ident: $config:ty;)+) => {
        /// The expert trainers `bco expert train --algo` knows.
        #[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
        pub enum ExpertAlgo {
            $($(#[$doc])* #[serde(rename = $name)] $variant,)+
        }

        impl ExpertAlgo {
            pub const ALL: &[ExpertAlgo] = &[$(ExpertAlgo::$variant),+];

            pub fn name(self) -> &'static str {
                match self {
                    $(ExpertAlgo::$variant => $name,)+
                }
            }
        }

        impl std::str::FromStr for ExpertAlgo {
            type Err = Error;
            fn from_str(s: &str) -> Result<Self, Error> {
                match s {
                    $($name => Ok(Self::$variant),)+
                    other => Err(Error::Config(format!(
                        "unknown expert algorithm {other:?}; known: {}",
                        [$(concat!($name, " (", $actions, ")")),+].join(", ")
                    ))),
                }
            }
        }

        /// `config.toml` of an expert run: the loop's settings and the chosen algorithm's
        /// section (the others are dropped when it is resolved, so that the file records what
        /// ran).
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
        #[serde(default, deny_unknown_fields)]
        pub struct ExpertConfig {
            pub algo: ExpertAlgo,
            pub env: String,
            /// A Python env's keyword arguments, as JSON (recorded when the run starts: see
            /// `bco_run::env_kwargs`); none for bco's own envs.
            #[serde(default, skip_serializing_if = "Option::is_none")]
            pub env_kwargs: Option<String>,
            pub seed: u64,
            pub total_steps: u64,
            /// Environment steps between deterministic evaluations (a multiple of
            /// `log_interval`).
            pub eval_freq: u64,
            pub eval_episodes: usize,
            /// Environment steps between checkpoints (taken at the next episode end).
            pub checkpoint_freq: u64,
            /// Environment steps between rows of `progress.csv`.
            pub log_interval: u64,
            /// TensorBoard event files in the run directory's `tb/` (default: on). Results do
            /// not depend on it.
            #[serde(skip_serializing_if = "bco_run::tensorboard::is_default")]
            pub tensorboard: bool,
            $(pub $field: Option<$config>,)+
        }

        impl ExpertConfig {
            /// The defaults for `algo` on `env` (the loop's: Stable-Baselines3's and
            /// rl-zoo's).
            pub fn new(algo: ExpertAlgo, env: &str) -> Self {
                Self {
                    algo,
                    env: env.to_string(),
                    env_kwargs: None,
                    seed: 0,
                    total_steps: 1_000_000,
                    eval_freq: 10_000,
                    eval_episodes: 10,
                    checkpoint_freq: 50_000,
                    log_interval: 1_000,
                    tensorboard: bco_run::tensorboard::on_by_default(),
                    $($field: None,)+
                }
                .resolved()
            }

            /// Fill the chosen algorithm's section with its defaults and drop the others.
            pub fn resolved(mut self) -> Self {
                $(let $field = self.$field.take();)+
                match self.algo {
                    $(ExpertAlgo::$variant => self.$field = Some($field.unwrap_or_default()),)+
                }
                self
            }

            /// The chosen algorithm's section (its defaults where the config has none).
            pub fn algorithm(&self) -> &dyn ExpertAlgorithm {
                match self.algo {
                    $(ExpertAlgo::$variant => {
                        static DEFAULT: std::sync::LazyLock<$config> =
                            std::sync::LazyLock::new(Default::default);
                        self.$field.as_ref().unwrap_or(&DEFAULT)
                    })+
                }
            }

            /// The chosen algorithm's section, made from its defaults if the config has none.
            fn algorithm_mut(&mut self) -> &mut dyn ExpertAlgorithm {
                match self.algo {
                    $(ExpertAlgo::$variant => self.$field.get_or_insert_with(Default::default),)+
                }
            }
        }
    };
}

experts! {
    /// Soft Actor-Critic: continuous (Box) actions; the default when a config names none.
    #[default]
    Sac, "sac" ("continuous actions"), sac: SacConfig;
    /// DQN: discrete actions.
    Dqn, "dqn" ("discrete"), dqn: DqnConfig;
    /// PPO: both.
    Ppo, "ppo" ("both"), ppo: PpoConfig;
}

impl std::fmt::Display for ExpertAlgo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Default for ExpertConfig {
    /// SAC's defaults, no env yet: what a config file leaves out.
    fn default() -> Self {
        Self::new(ExpertAlgo::Sac, "")
    }
}

impl ExpertConfig {
    /// Change the algorithm (`--algo` over a config file's): its section starts from its
    /// defaults unless the file has one.
    pub fn with_algo(mut self, algo: ExpertAlgo) -> Self {
        self.algo = algo;
        self.resolved()
    }

    /// Set the random steps before learning starts (`--learning-starts`): SAC's and DQN's.
    pub fn set_learning_starts(&mut self, n: usize) -> Result<(), Error> {
        let algo = self.algo;
        self.algorithm_mut()
            .set_learning_starts(n)
            .map_err(|e| match e {
                Error::Config(why) => Error::Config(format!("{algo} {why}")),
                e => e,
            })
    }

    pub fn validate(&self) -> Result<(), Error> {
        let bad = |s: String| Err(Error::Config(s));
        let env = bco_envs::spec(&self.env)?.make()?;
        // Checked here, before a run directory is made for a config that cannot run.
        self.algorithm()
            .check_action_space(&self.env, env.action_space())?;
        if self.log_interval == 0 || self.eval_freq == 0 || self.checkpoint_freq == 0 {
            return bad("log_interval, eval_freq and checkpoint_freq must be at least 1".into());
        }
        if !self.eval_freq.is_multiple_of(self.log_interval) {
            return bad(format!(
                "eval_freq ({}) must be a multiple of log_interval ({})",
                self.eval_freq, self.log_interval
            ));
        }
        if self.eval_episodes == 0 {
            return bad("eval_episodes must be at least 1".into());
        }
        bco_demos::rollout::check_evaluation_count(self.eval_episodes)
            .map_err(|e| Error::Config(format!("eval_episodes: {e}")))?;
        self.algorithm().validate()
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Parse a config file (the chosen algorithm's section filled in, the others dropped).
    pub fn from_toml(text: &str, path: &Path) -> Result<Self, Error> {
        toml::from_str::<Self>(text)
            .map(Self::resolved)
            .map_err(|e| run_error(path, format!("malformed expert config: {e}")))
    }

    /// The loop's settings.
    pub fn settings(&self) -> RunSettings {
        RunSettings {
            algo: self.algo.name(),
            env: self.env.clone(),
            seed: self.seed,
            total_steps: self.total_steps,
            eval_freq: self.eval_freq,
            eval_episodes: self.eval_episodes,
            checkpoint_freq: self.checkpoint_freq,
            log_interval: self.log_interval,
            tensorboard: self.tensorboard,
        }
    }
}

/// What to compare when reopening: everything but `total_steps`, which may grow, and
/// `tensorboard`, which changes no result.
fn comparable(c: &ExpertConfig) -> ExpertConfig {
    ExpertConfig {
        total_steps: 0,
        tensorboard: true,
        ..c.clone()
    }
}

impl ExpertRun {
    /// Create `path` for `config`, or reopen it to resume: it must hold a run of the same
    /// config (`total_steps` aside).
    pub fn open(path: &Path, config: &ExpertConfig) -> Result<Self, Error> {
        let mut config = config.clone().resolved();
        config.env_kwargs = bco_run::env_kwargs(&config.env, config.env_kwargs.as_deref())?;
        let config = &config;
        config.validate()?;
        let config_path = path.join(bco_run::CONFIG);
        ExpertRun::create(path, config.settings(), &config.to_toml(), |text| {
            let existing = ExpertConfig::from_toml(text, &config_path)?;
            if existing.total_steps > config.total_steps {
                return Err(run_error(
                    path,
                    format!(
                        "holds an expert run of {} steps; total_steps may grow but not shrink (asked: {}); use another --out for the shorter run",
                        existing.total_steps, config.total_steps
                    ),
                ));
            }
            if comparable(&existing) != comparable(config) {
                return Err(run_error(
                    path,
                    "holds an expert run with a different config (see its config.toml); use another --out, or the same settings to resume it",
                ));
            }
            Ok(if existing == *config {
                Reopen::Same
            } else {
                Reopen::Grown
            })
        })
    }
}

#[cfg(test)]
mod width_tests {
    use super::*;

    /// Every expert's networks have the bounds bco-nn's have: a width past the limit is a
    /// clear error naming the key, before anything is allocated.
    #[test]
    fn an_experts_hidden_widths_are_bounded_as_every_net_is() {
        let huge = vec![64, bco_nn::MAX_HIDDEN_WIDTH + 1];
        let (mut sac, mut dqn, mut ppo) = (
            SacConfig::default(),
            DqnConfig::default(),
            PpoConfig::default(),
        );
        (sac.hidden, dqn.hidden, ppo.hidden) = (huge.clone(), huge.clone(), huge);
        let errors = [sac.validate(), dqn.validate(), ppo.validate()];
        for (algo, e) in ["sac", "dqn", "ppo"].iter().zip(errors) {
            let e = e.expect_err(algo).to_string();
            assert!(e.contains(algo) && e.contains("hidden[1]"), "{e}");
        }
    }
}
