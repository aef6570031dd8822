//! The expert run directory: what `bco expert train` leaves behind, and how it resumes.
//!
//! ```text
//! RUN/config.toml                  the resolved config
//! RUN/progress.csv                 a row every `log_interval` environment steps
//! RUN/policy.safetensors           the latest actor (`bco eval --policy`, `--expert PATH`)
//! RUN/policy_best.safetensors      the actor of the best periodic evaluation
//! RUN/summary.json                 the final evaluation, written at the end
//! RUN/checkpoints/                 weights, optimizer states, replay buffer (SAC, DQN), state.json
//! RUN/tb/events.out.tfevents.*     TensorBoard's curves, in Stable-Baselines3's tags
//! ```
//!
//! A checkpoint is taken at the first episode end after every `checkpoint_freq` steps (and
//! at the end): episodes start from seeded resets, so nothing of the environment needs
//! saving (PPO's: at the end of that iteration, with each environment's state). It is written whole into `checkpoints.tmp/` and then swapped in by renames, so an
//! interruption at any moment leaves one complete checkpoint. Running the same command again
//! goes on from it; `progress.csv` is cut back to the checkpoint's step. A larger
//! `total_steps` with an otherwise equal config extends a finished run.

mod bookkeeping;
mod checkpoint;
mod progress;

use std::path::{Path, PathBuf};

use bco_demos::rollout::{RolloutConfig, evaluate};
use serde::{Deserialize, Serialize};

use crate::Error;
use bco_nn::{Net, NetPolicy};
use bco_run::tensorboard::Events;
pub use bco_run::{Observer, Quiet};
use bco_run::{Reopen, RunCore, run_error};

pub use bookkeeping::{Bookkeeping, ExpertLearner};
pub use checkpoint::{checkpoint_net, checkpoint_scalars};
pub use progress::{LoopState, ProgressRow, StepLosses, Window};

/// The loop's settings of an expert run (its `config.toml` less the algorithm's section), what
/// the run directory and the loops need of the config.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSettings {
    /// The algorithm's `--algo` name.
    pub algo: &'static str,
    pub env: String,
    pub seed: u64,
    pub total_steps: u64,
    pub eval_freq: u64,
    pub eval_episodes: usize,
    pub checkpoint_freq: u64,
    pub log_interval: u64,
    /// Write TensorBoard event files (`tb/`).
    pub tensorboard: bool,
}

/// The reset seed of episode `episode` of a training run seeded with `seed`.
pub fn episode_reset_seed(seed: u64, episode: u64) -> u64 {
    bco_demos::rollout::episode_seeds(seed, episode).0
}

/// `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExpertSummary {
    pub algo: String,
    pub env: String,
    pub seed: u64,
    pub env_steps: u64,
    pub episodes: u64,
    pub seconds: f64,
    /// Deterministic evaluation of the final actor.
    pub final_eval: bco_demos::rollout::ReturnStats,
    pub best_eval: Option<f64>,
}

/// An expert run directory, opened.
#[derive(Debug)]
pub struct ExpertRun {
    pub path: PathBuf,
    pub config: RunSettings,
    /// The folder's lock, held while the run is open.
    _core: RunCore,
    /// TensorBoard's event file, opened when training starts or resumes.
    events: std::sync::Mutex<Events>,
}

impl ExpertRun {
    /// Open `path` for a run of `settings` whose config reads `config_toml`: `compare` is
    /// handed the config an existing run directory holds (see [`RunCore::open`]).
    pub fn create(
        path: &Path,
        settings: RunSettings,
        config_toml: &str,
        compare: impl FnOnce(&str) -> Result<Reopen, Error>,
    ) -> Result<Self, Error> {
        let (core, _) = RunCore::open(path, config_toml, "expert run", compare)?;
        Ok(Self {
            path: path.to_path_buf(),
            config: settings,
            _core: core,
            events: std::sync::Mutex::new(Events::off()),
        })
    }

    fn events(&self) -> std::sync::MutexGuard<'_, Events> {
        // A poisoned lock only means a panic elsewhere; the file's state is whole.
        self.events.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub fn progress_path(&self) -> PathBuf {
        self.path.join("progress.csv")
    }
    pub fn policy_path(&self) -> PathBuf {
        self.path.join("policy.safetensors")
    }
    pub fn best_policy_path(&self) -> PathBuf {
        self.path.join("policy_best.safetensors")
    }
    pub fn summary_path(&self) -> PathBuf {
        self.path.join("summary.json")
    }

    fn metadata(&self, env_steps: u64) -> serde_json::Value {
        serde_json::json!({
            "algo": self.config.algo.to_string(),
            "env_id": self.config.env,
            "seed": self.config.seed,
            "env_steps": env_steps,
            "role": "expert policy",
        })
    }

    /// Deterministic evaluation (fixed reset seeds, the same at every evaluation); keeps the
    /// best actor. Returns mean and std.
    pub fn evaluate(&self, policy: &Net, state: &mut LoopState) -> Result<(f64, f64), Error> {
        let stats = self.evaluate_episodes(policy)?;
        if state.best_eval.is_none_or(|b| stats.mean > b) {
            state.best_eval = Some(stats.mean);
            policy.save(&self.best_policy_path(), &self.metadata(state.env_steps))?;
        }
        Ok((stats.mean, stats.std))
    }

    /// `eval_episodes` episodes of `policy`, acting deterministically.
    fn evaluate_episodes(&self, policy: &Net) -> Result<bco_demos::rollout::ReturnStats, Error> {
        let (env, episodes) = (self.config.env.clone(), self.config.eval_episodes);
        let policy = NetPolicy::new(policy.clone());
        let rollout = RolloutConfig::new(episodes, self.config.seed.wrapping_add(EVAL_SEED_OFFSET));
        Ok(evaluate(
            || bco_envs::make(&env),
            &policy,
            &rollout,
            &|_| {},
        )?)
    }

    /// The end of training: the final actor, its evaluation, `summary.json`.
    pub fn finish(&self, policy: &Net, state: &LoopState) -> Result<ExpertSummary, Error> {
        policy.save(&self.policy_path(), &self.metadata(state.env_steps))?;
        let final_eval = self.evaluate_episodes(policy)?;
        let summary = ExpertSummary {
            algo: self.config.algo.to_string(),
            env: self.config.env.clone(),
            seed: self.config.seed,
            env_steps: state.env_steps,
            episodes: state.episodes,
            seconds: state.seconds,
            final_eval,
            best_eval: state.best_eval,
        };
        let json = serde_json::to_string_pretty(&summary).map_err(|e| run_error(&self.path, e))?;
        bco_demos::atomic::write_bytes(&self.summary_path(), format!("{json}\n").as_bytes())?;
        Ok(summary)
    }
}

/// Evaluation episodes use reset seeds of their own, apart from the training episodes'.
const EVAL_SEED_OFFSET: u64 = 1_000_003;
