//! What every experiment has besides its learner (env, demonstrations, K, seed, threads,
//! normalization), and how it and a learner make the run's `config.toml`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::Error;
use crate::learner::{Labels, Learner, Section, section_name};
use crate::normalize::NormalizationConfig;

/// What every experiment has besides its learner.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Setup {
    /// Gymnasium env id (`py:MODULE:ID` for a Gymnasium env in Python).
    pub env: String,
    /// A Python env's keyword arguments, as JSON: see [`Setup::with_env_kwargs`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env_kwargs: Option<String>,
    /// The demonstrations: a Minari dataset folder.
    pub demos: PathBuf,
    /// Use only the first this many demonstrations (default: all).
    pub demonstrations: Option<usize>,
    /// `K`: how many of them keep their actions (`D0`).
    pub labeled: usize,
    pub seed: u64,
    /// Worker threads for rollouts and network fits (default: all cores). Results do not depend
    /// on it.
    pub threads: Option<usize>,
    /// Write TensorBoard event files into the run directory's `tb/` as the run goes (default:
    /// on). Like `threads`, it changes nothing of the results.
    #[serde(
        default = "bco_run::tensorboard::on_by_default",
        skip_serializing_if = "bco_run::tensorboard::is_default"
    )]
    pub tensorboard: bool,
    pub normalization: NormalizationConfig,
}

impl Setup {
    /// A setup with defaults for everything but what the command line must say.
    pub fn new(env: &str, demos: &Path, labeled: usize, seed: u64) -> Self {
        Self {
            env: env.to_string(),
            env_kwargs: None,
            demos: demos.to_path_buf(),
            demonstrations: None,
            labeled,
            seed,
            threads: None,
            tensorboard: true,
            normalization: NormalizationConfig::default(),
        }
    }

    /// The run's `config.toml`: `algo`, this setup, then the learner's section; the layout
    /// `bco run` reads.
    pub fn config_toml(&self, learner: &dyn Learner) -> Result<String, Error> {
        Ok(toml_text(&self.config_table(learner)?))
    }

    fn config_table(&self, learner: &dyn Learner) -> Result<toml::Table, Error> {
        let mut table = toml::Table::new();
        table.insert("algo".into(), learner.name().into());
        let toml::Value::Table(setup) = self.section_value()? else {
            return Err(Error::Config("cannot write config: not a table".into()));
        };
        table.extend(setup);
        table.insert(section_name(learner.name()), learner.section_value()?);
        Ok(table)
    }

    /// The config as it decides the results: everything but `threads` and `tensorboard`.
    pub fn comparable(&self, learner: &dyn Learner) -> Result<String, Error> {
        Ok(keys(self.config_table(learner)?, learner).1)
    }

    /// What must match for a run directory to resume: everything but `threads` and
    /// `tensorboard` (results do not depend on them) and the learner's growable keys.
    pub fn resume_key(&self, learner: &dyn Learner) -> Result<String, Error> {
        Ok(keys(self.config_table(learner)?, learner).0)
    }

    /// This setup with the keyword arguments the env is made with recorded (an env registered
    /// at run time, such as a Gymnasium env in Python: its id alone does not say what it is),
    /// so that the run directory's config says which env ran and a resume on an env made
    /// otherwise is refused. Kwargs given that differ from the env's are an error.
    pub fn with_env_kwargs(&self) -> Result<Setup, Error> {
        Ok(Setup {
            env_kwargs: bco_run::env_kwargs(&self.env, self.env_kwargs.as_deref())?,
            ..self.clone()
        })
    }

    /// Check ranges and that the env exists, with `learner`'s own checks.
    pub fn validate(&self, learner: &dyn Learner) -> Result<(), Error> {
        let spec = bco_envs::spec(&self.env)?;
        if learner.labels() == Labels::Required && self.labeled == 0 {
            return Err(Error::Config(format!(
                "{} needs at least one labeled demonstration: set labeled (--labeled) to 1 or more",
                learner.name()
            )));
        }
        if self.normalization.episodes == 0 {
            return Err(Error::Config(
                "normalization.episodes must be at least 1".into(),
            ));
        }
        self.normalization.noise()?;
        check_seed(self.seed)?;
        if let Some(n) = self.threads {
            bco_demos::threads::check(n)
                .map_err(|e| Error::Config(format!("threads (--threads): {e}")))?;
        }
        learner.validate()?;
        check_devices(&learner.section_value()?, &section_name(learner.name()))?;
        // Refused here, not after the first iteration's training.
        bco_demos::rollout::check_evaluation_count(self.normalization.episodes)
            .map_err(|e| Error::Config(format!("normalization.episodes: {e}")))?;
        bco_demos::rollout::check_evaluation_count(learner.eval_episodes()).map_err(|e| {
            Error::Config(format!(
                "{}: eval_episodes (--eval-episodes): {e}",
                learner.name()
            ))
        })?;
        let env = spec.make()?;
        // The expert of normalized reward is run after the run directory is written: a name
        // it cannot run would leave a run that the corrected config may not resume.
        if self.normalization.expert != "demos" {
            bco_demos::policy::by_name(
                &self.normalization.expert,
                &self.env,
                env.action_space(),
                self.normalization.noise()?,
            )
            .map_err(|e| {
                Error::Config(format!(
                    "normalization.expert (--expert) = {:?}: {e}, or `demos` (the \
                     demonstrations' mean return)",
                    self.normalization.expert
                ))
            })?;
        }
        learner.check_env(env.as_ref())
    }
}

/// Every `device` key of a learner's section (its nets', its PPO's) names a device of this
/// build: the device is otherwise first made when training starts, after the run directory is
/// written.
fn check_devices(value: &toml::Value, at: &str) -> Result<(), Error> {
    let toml::Value::Table(table) = value else {
        return Ok(());
    };
    for (key, v) in table {
        match v {
            toml::Value::String(name) if key == "device" => {
                bco_nn::select_device(name)
                    .map_err(|e| Error::Config(format!("[{at}] device = {name:?}: {e}")))?;
            }
            toml::Value::Table(_) => check_devices(v, &format!("{at}.{key}"))?,
            _ => {}
        }
    }
    Ok(())
}

/// The largest seed a config holds: TOML's integers are 64-bit signed.
pub const MAX_SEED: u64 = i64::MAX as u64;

/// A seed a config can record, or an error that says the bound.
pub fn check_seed(seed: u64) -> Result<(), Error> {
    if seed > MAX_SEED {
        return Err(Error::Config(format!(
            "seed = {seed} is past {MAX_SEED}, the largest integer a TOML config holds; give a \
             smaller seed"
        )));
    }
    Ok(())
}

/// A config table's resume key and comparable text ([`Setup::resume_key`],
/// [`Setup::comparable`]).
pub(crate) fn keys(mut table: toml::Table, learner: &dyn Learner) -> (String, String) {
    table.remove("threads");
    table.remove("tensorboard");
    let comparable = toml_text(&table);
    if let Some(toml::Value::Table(section)) = table.get_mut(&section_name(learner.name())) {
        for key in learner.growable() {
            section.remove(*key);
        }
    }
    (toml_text(&table), comparable)
}

fn toml_text(table: &toml::Table) -> String {
    // Serializing a table of plain values cannot fail.
    toml::to_string_pretty(table).unwrap_or_default()
}
