//! One experiment from one config: which algorithm, on which env and demonstrations, with
//! which seed; resolved, validated, run in a run directory, resumed if interrupted.
//!
//! The same config is what `bco run CONFIG.toml` reads and what `bco train ...` builds from
//! its flags; the resolved version (every default filled in) is written to the run directory.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::Error;
use crate::algo::{Demonstrations, Observer, State};
use crate::bc::BcConfig;
use crate::bco::BcoConfig;
use crate::bco_star::BcoStarConfig;
use crate::evaluation::Evaluator;
use crate::gail::{AdversarialConfig, Input, PpoRunConfig};
use crate::normalize::{self, NormalizationConfig};
use crate::run::RunDir;
use crate::value_dice::ValueDiceConfig;

/// The learners `bco train --algo` knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    Bc,
    Bco,
    BcoStar,
    Gail,
    Gaifo,
    ValueDice,
    Ppo,
}

impl std::str::FromStr for Algo {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        match s {
            "bc" => Ok(Algo::Bc),
            "bco" => Ok(Algo::Bco),
            "bco-star" | "bco*" => Ok(Algo::BcoStar),
            "gail" => Ok(Algo::Gail),
            "gaifo" => Ok(Algo::Gaifo),
            "value-dice" | "valuedice" => Ok(Algo::ValueDice),
            "ppo" => Ok(Algo::Ppo),
            other => Err(Error::Config(format!(
                "unknown algorithm `{other}`; known: bc, bco, bco-star, gail, gaifo, value-dice, ppo"
            ))),
        }
    }
}

impl std::fmt::Display for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Algo::Bc => "bc",
            Algo::Bco => "bco",
            Algo::BcoStar => "bco-star",
            Algo::Gail => "gail",
            Algo::Gaifo => "gaifo",
            Algo::ValueDice => "value-dice",
            Algo::Ppo => "ppo",
        })
    }
}

/// An experiment. In TOML every key is checked: an unknown key is an error.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    pub algo: Algo,
    /// Gymnasium env id.
    pub env: String,
    /// The demonstrations: a Minari dataset folder.
    pub demos: PathBuf,
    /// Use only the first this many demonstrations (default: all).
    pub demonstrations: Option<usize>,
    /// `K`: how many of them keep their actions (`D0`). BCO uses none.
    pub labeled: usize,
    pub seed: u64,
    /// Rollout worker threads (default: all cores). Results do not depend on it.
    pub threads: Option<usize>,
    #[serde(default)]
    pub normalization: NormalizationConfig,
    pub bc: Option<BcConfig>,
    pub bco: Option<BcoConfig>,
    pub bco_star: Option<BcoStarConfig>,
    pub gail: Option<AdversarialConfig>,
    pub gaifo: Option<AdversarialConfig>,
    pub value_dice: Option<ValueDiceConfig>,
    /// PPO on the environment's reward (the demonstrations only set the expert's level of
    /// normalized reward).
    pub ppo: Option<PpoRunConfig>,
}

impl ExperimentConfig {
    /// A config with defaults for everything but what the command line must say.
    pub fn new(algo: Algo, env: &str, demos: &Path, labeled: usize, seed: u64) -> Self {
        Self {
            algo,
            env: env.to_string(),
            demos: demos.to_path_buf(),
            demonstrations: None,
            labeled,
            seed,
            threads: None,
            normalization: NormalizationConfig::default(),
            bc: None,
            bco: None,
            bco_star: None,
            gail: None,
            gaifo: None,
            value_dice: None,
            ppo: None,
        }
        .resolved()
    }

    /// Parse TOML, naming the file and the key on error.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self, Error> {
        let config: Self = toml::from_str(text).map_err(|e| Error::Run {
            path: origin.to_path_buf(),
            why: format!("invalid config: {e}"),
        })?;
        Ok(config.resolved())
    }

    pub fn to_toml(&self) -> String {
        // Serializing plain config structs cannot fail.
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// Fill the chosen algorithm's section with defaults and drop the others, so that the
    /// run directory records exactly what ran.
    pub fn resolved(mut self) -> Self {
        let (bc, bco, star) = (self.bc.take(), self.bco.take(), self.bco_star.take());
        let (gail, gaifo, vd) = (self.gail.take(), self.gaifo.take(), self.value_dice.take());
        let ppo = self.ppo.take();
        match self.algo {
            Algo::Bc => self.bc = Some(bc.unwrap_or_default()),
            Algo::Bco => self.bco = Some(bco.unwrap_or_default()),
            Algo::BcoStar => self.bco_star = Some(star.unwrap_or_default()),
            Algo::Gail => self.gail = Some(gail.unwrap_or_default()),
            Algo::Gaifo => self.gaifo = Some(gaifo.unwrap_or_default()),
            Algo::ValueDice => self.value_dice = Some(vd.unwrap_or_default()),
            Algo::Ppo => self.ppo = Some(ppo.unwrap_or_default()),
        }
        self
    }

    /// Check ranges and that the env exists.
    pub fn validate(&self) -> Result<(), Error> {
        bco_envs::spec(&self.env)?;
        if !matches!(self.algo, Algo::Bco | Algo::Gaifo | Algo::Ppo) && self.labeled == 0 {
            return Err(Error::Config(format!(
                "{} needs at least one labeled demonstration: set labeled (--labeled) to 1 or more",
                self.algo
            )));
        }
        if self.normalization.episodes == 0 {
            return Err(Error::Config(
                "normalization.episodes must be at least 1".into(),
            ));
        }
        self.normalization.noise()?;
        match self.algo {
            Algo::Bc => self.bc.clone().unwrap_or_default().validate(),
            Algo::Bco => self.bco.clone().unwrap_or_default().validate(),
            Algo::BcoStar => self.bco_star.clone().unwrap_or_default().validate(),
            Algo::Gail => self.gail.clone().unwrap_or_default().validate(),
            Algo::Gaifo => self.gaifo.clone().unwrap_or_default().validate(),
            Algo::ValueDice => self.value_dice.clone().unwrap_or_default().validate(),
            Algo::Ppo => self.ppo.clone().unwrap_or_default().validate(),
        }
    }

    fn eval_episodes(&self) -> usize {
        match self.algo {
            Algo::Bc => self.bc.as_ref().map_or(50, |c| c.eval_episodes),
            Algo::Bco => self.bco.as_ref().map_or(50, |c| c.eval_episodes),
            Algo::BcoStar => self.bco_star.as_ref().map_or(50, |c| c.eval_episodes),
            Algo::Gail => self.gail.as_ref().map_or(50, |c| c.eval_episodes),
            Algo::Gaifo => self.gaifo.as_ref().map_or(50, |c| c.eval_episodes),
            Algo::ValueDice => self.value_dice.as_ref().map_or(10, |c| c.eval_episodes),
            Algo::Ppo => self.ppo.as_ref().map_or(50, |c| c.eval_episodes),
        }
    }

    /// Set the environment-step budget of an algorithm that has one (GAIL, GAIfO, Value-DICE,
    /// PPO: `bco train --steps`); the others' budgets are iterations.
    pub fn set_total_steps(&mut self, n: usize) -> Result<(), Error> {
        match self.algo {
            Algo::Gail => self.gail.get_or_insert_with(Default::default).total_steps = n,
            Algo::Gaifo => self.gaifo.get_or_insert_with(Default::default).total_steps = n,
            Algo::ValueDice => {
                self.value_dice
                    .get_or_insert_with(Default::default)
                    .total_steps = n
            }
            Algo::Ppo => self.ppo.get_or_insert_with(Default::default).total_steps = n,
            Algo::Bc | Algo::Bco | Algo::BcoStar => {
                return Err(Error::Config(format!(
                    "{} has no environment-step budget: use --max-iterations",
                    self.algo
                )));
            }
        }
        Ok(())
    }

    /// Set the chosen algorithm's evaluation episodes (`bco train --eval-episodes`).
    pub fn set_eval_episodes(&mut self, n: usize) {
        match self.algo {
            Algo::Bc => self.bc.get_or_insert_with(Default::default).eval_episodes = n,
            Algo::Bco => self.bco.get_or_insert_with(Default::default).eval_episodes = n,
            Algo::BcoStar => {
                self.bco_star
                    .get_or_insert_with(Default::default)
                    .eval_episodes = n
            }
            Algo::Gail => self.gail.get_or_insert_with(Default::default).eval_episodes = n,
            Algo::Gaifo => {
                self.gaifo
                    .get_or_insert_with(Default::default)
                    .eval_episodes = n
            }
            Algo::ValueDice => {
                self.value_dice
                    .get_or_insert_with(Default::default)
                    .eval_episodes = n
            }
            Algo::Ppo => self.ppo.get_or_insert_with(Default::default).eval_episodes = n,
        }
    }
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
    config.validate()?;
    let mut dataset = bco_demos::minari::load(&config.demos)?;
    let spec = bco_envs::spec(&config.env)?;
    dataset.check_env(spec.make().as_ref())?;
    if let Some(n) = config.demonstrations {
        if n > dataset.episodes.len() {
            return Err(Error::Config(format!(
                "demonstrations = {n} but {} holds only {} episodes",
                config.demos.display(),
                dataset.episodes.len()
            )));
        }
        dataset.episodes.truncate(n);
    }
    let demos = match config.algo {
        Algo::Bco | Algo::Ppo => Demonstrations::all_unlabeled(&dataset),
        Algo::Gaifo if config.labeled == 0 => Demonstrations::all_unlabeled(&dataset),
        Algo::Bc | Algo::BcoStar | Algo::Gail | Algo::Gaifo | Algo::ValueDice => {
            Demonstrations::split(&dataset, config.labeled)?
        }
    };

    let (run, resumed) = RunDir::open(out, config, &dataset)?;
    let mut state = resumed.unwrap_or_else(|| State::new(&dataset));
    state.learner_dir = Some(run.path.join("checkpoints").join("learner"));

    observer.status("normalization constants");
    let demos_return = crate::data::mean_return(&dataset);
    let normalization = normalize::constants(
        &config.env,
        &config.normalization,
        demos_return,
        config.threads,
    )?;
    let evaluator = Evaluator {
        env_id: config.env.clone(),
        episodes: config.eval_episodes(),
        // Evaluation episodes start from seeds apart from everything the learner draws.
        seed: config.seed.wrapping_add(1_000_003),
        threads: config.threads,
        normalization: normalization.clone(),
    };
    let mut persist = run.observer(observer, config);
    let state = match config.algo {
        Algo::Bc => crate::bc::train(
            &config.bc.clone().unwrap_or_default(),
            &demos,
            &evaluator,
            config.seed,
            state,
            &mut persist,
        )?,
        Algo::Bco => crate::bco::train(
            &config.bco.clone().unwrap_or_default(),
            &demos,
            &evaluator,
            config.seed,
            state,
            &mut persist,
        )?,
        Algo::BcoStar => crate::bco_star::train(
            &config.bco_star.clone().unwrap_or_default(),
            &demos,
            &evaluator,
            config.seed,
            state,
            &mut persist,
        )?,
        Algo::Gail | Algo::Gaifo => {
            let (cfg, input) = match config.algo {
                Algo::Gail => (config.gail.clone(), Input::StateAction),
                _ => (config.gaifo.clone(), Input::StateNextState),
            };
            crate::gail::train(
                &cfg.unwrap_or_default(),
                input,
                &demos,
                &evaluator,
                config.seed,
                state,
                &mut persist,
            )?
        }
        Algo::Ppo => crate::gail::train_ppo(
            &config.ppo.clone().unwrap_or_default(),
            &evaluator,
            config.seed,
            state,
            &mut persist,
        )?,
        Algo::ValueDice => crate::value_dice::train(
            &config.value_dice.clone().unwrap_or_default(),
            &demos,
            &evaluator,
            config.seed,
            state,
            &mut persist,
        )?,
    };
    run.write_summary(config, &normalization, &state)?;
    Ok(Outcome { state, run })
}
