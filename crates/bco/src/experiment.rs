//! One experiment from one config: which learner, on which env and demonstrations, with which
//! seed; resolved, validated, run in a run directory, resumed if interrupted.
//!
//! The same config is what `bco run CONFIG.toml` reads and what `bco train ...` builds from
//! its flags; the resolved version (every default filled in) is written to the run directory.
//! [`run_learner`] runs any [`Learner`], the built-in ones of [`learners!`] or a user's own.

use std::path::{Path, PathBuf};
use std::sync::LazyLock;

use serde::{Deserialize, Serialize};

use crate::Error;
use crate::algo::{Demonstrations, Observer, State};
use crate::bc::BcConfig;
use crate::bco::BcoConfig;
use crate::bco_star::BcoStarConfig;
use crate::evaluation::Evaluator;
use crate::gail::{Gaifo, Gail};
use crate::learner::{Labels, Learner, section_name};
use crate::normalize::{self, NormalizationConfig};
use crate::ppo::PpoRunConfig;
use crate::run::RunDir;
pub use crate::setup::Setup;
use crate::value_dice::ValueDiceConfig;
use bco_run::run_error;

/// The built-in learners: one line each (its `Algo` variant, `--algo` name and aliases, its
/// config section and type). The macro writes [`Algo`], the sections of [`ExperimentConfig`]
/// and the one `match` that picks the learner.
macro_rules! learners {
    ($( $(#[$doc:meta])* $variant:ident, $name:literal $(| $alias:literal)*, $field:ident: $ty:ty; )*) => {
        /// The learners `bco train --algo` knows.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
        pub enum Algo {
            $( #[serde(rename = $name)] $variant, )*
        }

        impl Algo {
            /// Every built-in learner, in `--algo`'s order.
            pub const ALL: &[Algo] = &[$(Algo::$variant),*];

            pub fn name(self) -> &'static str {
                match self {
                    $( Algo::$variant => $name, )*
                }
            }
        }

        impl std::str::FromStr for Algo {
            type Err = Error;
            fn from_str(s: &str) -> Result<Self, Error> {
                match s {
                    $( $name $(| $alias)* => Ok(Algo::$variant), )*
                    other => Err(Error::Config(format!(
                        "unknown algorithm `{other}`; known: {}",
                        Algo::ALL.iter().map(|a| a.name()).collect::<Vec<_>>().join(", ")
                    ))),
                }
            }
        }

        /// An experiment. In TOML every key is checked: an unknown key is an error.
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct ExperimentConfig {
            pub algo: Algo,
            /// Gymnasium env id (`py:MODULE:ID` for a Gymnasium env in Python).
            pub env: String,
            /// A Python env's keyword arguments, as JSON (`env.spec.kwargs`), recorded when the
            /// run starts: a resume with an env made otherwise is refused.
            #[serde(default, skip_serializing_if = "Option::is_none")]
            pub env_kwargs: Option<String>,
            /// The demonstrations: a Minari dataset folder.
            pub demos: PathBuf,
            /// Use only the first this many demonstrations (default: all).
            pub demonstrations: Option<usize>,
            /// `K`: how many of them keep their actions (`D0`). BCO uses none.
            pub labeled: usize,
            pub seed: u64,
            /// Worker threads for rollouts and network fits (default: all cores). Results do
            /// not depend on it.
            pub threads: Option<usize>,
            /// TensorBoard event files in the run directory's `tb/` (default: on). Results do
            /// not depend on it.
            #[serde(
                default = "bco_run::tensorboard::on_by_default",
                skip_serializing_if = "bco_run::tensorboard::is_default"
            )]
            pub tensorboard: bool,
            #[serde(default)]
            pub normalization: NormalizationConfig,
            $( $(#[$doc])* pub $field: Option<$ty>, )*
        }

        /// Every section's defaults, for a config whose chosen section is not filled in.
        struct Defaults {
            $( $field: $ty, )*
        }

        static DEFAULTS: LazyLock<Defaults> = LazyLock::new(|| Defaults {
            $( $field: <$ty>::default(), )*
        });

        impl ExperimentConfig {
            /// Fill the chosen learner's section with defaults and drop the others, so that
            /// the run directory records exactly what ran.
            pub fn resolved(mut self) -> Self {
                $( let $field = self.$field.take(); )*
                match self.algo {
                    $( Algo::$variant => self.$field = Some($field.unwrap_or_default()), )*
                }
                self
            }

            /// The sections of learners other than the chosen one that the config fills in.
            fn other_sections(&self) -> Vec<&'static str> {
                let mut others = Vec::new();
                $( if self.$field.is_some() && self.algo != Algo::$variant {
                    others.push(stringify!($field));
                } )*
                others
            }

            /// A config with defaults for everything but what the command line must say.
            pub fn new(algo: Algo, env: &str, demos: &Path, labeled: usize, seed: u64) -> Self {
                let s = Setup::new(env, demos, labeled, seed);
                Self {
                    algo,
                    env: s.env,
                    env_kwargs: s.env_kwargs,
                    demos: s.demos,
                    demonstrations: s.demonstrations,
                    labeled: s.labeled,
                    seed: s.seed,
                    threads: s.threads,
                    tensorboard: s.tensorboard,
                    normalization: s.normalization,
                    $( $field: None, )*
                }
                .resolved()
            }

            /// The chosen learner (its section, or its defaults when the section is empty).
            pub fn learner(&self) -> &dyn Learner {
                match self.algo {
                    $( Algo::$variant => self.$field.as_ref().unwrap_or(&DEFAULTS.$field), )*
                }
            }

            /// The chosen learner, to change (its section is filled in first).
            pub fn learner_mut(&mut self) -> &mut dyn Learner {
                match self.algo {
                    $( Algo::$variant => self.$field.get_or_insert_with(Default::default), )*
                }
            }
        }
    };
}

learners! {
    Bc, "bc", bc: BcConfig;
    Bco, "bco", bco: BcoConfig;
    BcoStar, "bco-star" | "bco*", bco_star: BcoStarConfig;
    Gail, "gail", gail: Gail;
    Gaifo, "gaifo", gaifo: Gaifo;
    ValueDice, "value-dice" | "valuedice", value_dice: ValueDiceConfig;
    /// PPO on the environment's reward (the demonstrations only set the expert's level of
    /// normalized reward).
    Ppo, "ppo", ppo: PpoRunConfig;
}

impl std::fmt::Display for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl ExperimentConfig {
    /// Everything but the learner.
    pub fn setup(&self) -> Setup {
        Setup {
            env: self.env.clone(),
            env_kwargs: self.env_kwargs.clone(),
            demos: self.demos.clone(),
            demonstrations: self.demonstrations,
            labeled: self.labeled,
            seed: self.seed,
            threads: self.threads,
            tensorboard: self.tensorboard,
            normalization: self.normalization.clone(),
        }
    }

    /// Parse TOML, naming the file and the key on error.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self, Error> {
        let config: Self =
            toml::from_str(text).map_err(|e| run_error(origin, format!("invalid config: {e}")))?;
        // A section for another learner would be silently dropped: say so instead.
        if let Some(other) = config.other_sections().first() {
            return Err(run_error(
                origin,
                format!(
                    "invalid config: it has a [{other}] section, but algo = \"{}\" reads only \
                     [{}]; move its keys there, or set algo to the learner that section is for",
                    config.algo,
                    section_name(config.algo.name())
                ),
            ));
        }
        Ok(config.resolved())
    }

    /// The resolved config as `config.toml` holds it.
    pub fn to_toml(&self) -> String {
        self.setup().config_toml(self.learner()).unwrap_or_default()
    }

    /// Check ranges and that the env exists.
    pub fn validate(&self) -> Result<(), Error> {
        self.setup().validate(self.learner())
    }

    /// What to tell the user where the learner rounds its step budget up (PPO, GAIL and
    /// GAIfO take whole iterations of rollouts): the steps it will take.
    pub fn rounding_note(&self) -> Option<String> {
        match self.algo {
            Algo::Gail => self.gail.as_ref().and_then(|c| c.0.rounding_note("gail")),
            Algo::Gaifo => self.gaifo.as_ref().and_then(|c| c.0.rounding_note("gaifo")),
            Algo::Ppo => self.ppo.as_ref().and_then(|c| c.rounding_note()),
            _ => None,
        }
    }
}

/// Compare configs on what changes results (`threads` and `tensorboard` do not).
pub fn comparable(config: &ExperimentConfig) -> String {
    config
        .setup()
        .comparable(config.learner())
        .unwrap_or_default()
}

/// The resume key and the comparable text of a run directory's `config.toml`. A built-in
/// learner's config is read as [`ExperimentConfig`] (defaults filled in, so that a
/// `config.toml` without a newer key still resumes); any other learner's is
/// compared as written, less `threads`, `tensorboard` and `learner`'s growable keys.
fn keys_of(text: &str, learner: &dyn Learner, path: &Path) -> Result<(String, String), Error> {
    if let Ok(existing) = ExperimentConfig::from_toml(text, path) {
        let setup = existing.setup();
        refuse_shrinking(&existing.learner().section_value()?, learner, path)?;
        return Ok((
            setup.resume_key(existing.learner())?,
            setup.comparable(existing.learner())?,
        ));
    }
    let table: toml::Table =
        toml::from_str(text).map_err(|e| run_error(path, format!("invalid config: {e}")))?;
    if let Some(section) = table.get(&section_name(learner.name())) {
        refuse_shrinking(section, learner, path)?;
    }
    Ok(crate::setup::keys(table, learner))
}

/// A growable key (BCO*'s `max_iterations`) may grow on resume, never shrink: the run's data
/// already holds the iterations of the larger value.
fn refuse_shrinking(
    existing: &toml::Value,
    learner: &dyn Learner,
    path: &Path,
) -> Result<(), Error> {
    let wanted = learner.section_value()?;
    for key in learner.growable() {
        let value = |v: &toml::Value| v.get(*key).and_then(toml::Value::as_integer);
        if let (Some(old), Some(new)) = (value(existing), value(&wanted))
            && new < old
        {
            return Err(run_error(
                path.parent().unwrap_or(path),
                format!(
                    "holds a run with {key} = {old}; it may grow but not shrink (asked: {new}); use another --out for the smaller run"
                ),
            ));
        }
    }
    Ok(())
}

/// What an experiment returns.
pub struct Outcome {
    pub state: State,
    pub run: RunDir,
}

/// Run (or resume) `config` in the run directory `out`.
pub fn run(
    config: &ExperimentConfig,
    out: &Path,
    observer: &mut dyn Observer,
) -> Result<Outcome, Error> {
    run_learner(&config.setup(), config.learner(), out, observer)
}

/// Run (or resume) any learner in the run directory `out`: validate everything, load and
/// split the demonstrations as the learner uses them, open the run directory (resuming from
/// its last finished iteration), measure the normalization constants, train, and write the
/// summary. It all runs on a pool of the setup's `threads` ([`bco_demos::threads`]).
pub fn run_learner(
    setup: &Setup,
    learner: &dyn Learner,
    out: &Path,
    observer: &mut dyn Observer,
) -> Result<Outcome, Error> {
    let setup = &setup.with_env_kwargs()?;
    setup.validate(learner)?;
    bco_demos::threads::install(setup.threads, || {
        train_learner(setup, learner, out, observer)
    })
}

/// [`run_learner`] on the pool it installed.
fn train_learner(
    setup: &Setup,
    learner: &dyn Learner,
    out: &Path,
    observer: &mut dyn Observer,
) -> Result<Outcome, Error> {
    let mut dataset = bco_demos::minari::load(&setup.demos)?;
    let spec = bco_envs::spec(&setup.env)?;
    dataset.check_env(spec.make()?.as_ref())?;
    if let Some(n) = setup.demonstrations {
        if n > dataset.episodes.len() {
            return Err(Error::Config(format!(
                "demonstrations = {n} but {} holds only {} episodes",
                setup.demos.display(),
                dataset.episodes.len()
            )));
        }
        dataset.episodes.truncate(n);
    }
    let demos = match learner.labels() {
        Labels::Unused => Demonstrations::all_unlabeled(&dataset),
        Labels::Optional if setup.labeled == 0 => Demonstrations::all_unlabeled(&dataset),
        Labels::Optional | Labels::Required => Demonstrations::split(&dataset, setup.labeled)?,
    };

    // Before the run directory: constants that cannot be measured (an expert no better
    // than the random policy) refuse the config with nothing written (they are cached once
    // measured).
    observer.status("normalization constants");
    let demos_return = crate::data::mean_return(&dataset);
    let normalization = normalize::constants(&setup.env, &setup.normalization, demos_return)?;

    let keys = |text: &str, path: &Path| keys_of(text, learner, path);
    let (run, resumed) = RunDir::open(out, setup, learner, keys, &dataset)?;
    let mut state = resumed.unwrap_or_else(|| State::new(&dataset));
    state.learner_dir = Some(run.path.join(bco_run::CHECKPOINTS).join("learner"));

    let evaluator = Evaluator {
        env_id: setup.env.clone(),
        episodes: learner.eval_episodes(),
        // Evaluation episodes start from seeds apart from everything the learner draws.
        seed: setup.seed.wrapping_add(1_000_003),
        normalization: normalization.clone(),
    };
    let mut persist = run.observer(observer, setup, learner);
    let state = learner.train(&demos, &evaluator, setup.seed, state, &mut persist)?;
    run.write_summary(
        setup,
        dataset.episodes.len(),
        learner,
        &normalization,
        &state,
    )?;
    Ok(Outcome { state, run })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A section of another learner is an error naming it and the section the config's learner
    /// reads, not a section silently dropped.
    #[test]
    fn another_learners_section_is_refused() {
        let text = "algo = \"bco-star\"\nenv = \"MountainCar-v0\"\ndemos = \"d\"\nlabeled = 2\n\
                    seed = 0\n\n[bc]\neval_episodes = 500\n";
        let e = ExperimentConfig::from_toml(text, Path::new("c.toml"))
            .expect_err("refused")
            .to_string();
        assert!(e.contains("[bc]") && e.contains("[bco_star]"), "{e}");
        let own = text.replace("[bc]", "[bco_star]");
        let c = ExperimentConfig::from_toml(&own, Path::new("c.toml")).expect(&own);
        assert_eq!(c.learner().eval_episodes(), 500);
    }

    /// config.toml is composed from the setup and the learner's section; it must read back
    /// as the same config for every built-in learner.
    #[test]
    fn every_learners_config_toml_reads_back_as_itself() {
        for &algo in Algo::ALL {
            let mut c = ExperimentConfig::new(algo, "MountainCar-v0", Path::new("d"), 2, 7);
            c.threads = Some(3);
            c.normalization.epsilon = Some(0.01);
            let text = c.to_toml();
            let back = ExperimentConfig::from_toml(&text, Path::new("config.toml")).expect(&text);
            assert_eq!(back, c, "{algo}:\n{text}");
            let derived = toml::to_string_pretty(&c).expect("serialize");
            assert_eq!(text, derived, "{algo}: the composed text is serde's layout");
        }
    }
}
