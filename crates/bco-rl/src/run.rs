//! The expert run directory: what `bco expert train` leaves behind, and how it resumes.
//!
//! ```text
//! RUN/config.toml                  the resolved config
//! RUN/progress.csv                 a row every `log_interval` environment steps
//! RUN/policy.safetensors           the latest actor (`bco eval --policy`, `--expert PATH`)
//! RUN/policy_best.safetensors      the actor of the best periodic evaluation
//! RUN/summary.json                 the final evaluation, written at the end
//! RUN/checkpoint/                  weights, optimizer states, replay buffer, state.json
//! ```
//!
//! A checkpoint is taken at the first episode end after every `checkpoint_freq` steps (and
//! at the end): episodes start from seeded resets, so nothing of the environment needs
//! saving. It is written whole into `checkpoint.tmp/` and then swapped in by renames, so an
//! interruption at any moment leaves one complete checkpoint. Running the same command again
//! goes on from it; `progress.csv` is cut back to the checkpoint's step. A larger
//! `total_steps` with an otherwise equal config extends a finished run.

use std::collections::VecDeque;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use bco_demos::rollout::{RolloutConfig, evaluate};
use bco_envs::{EnvRng, seeded_rng};
use serde::{Deserialize, Serialize};

use super::ReplayBuffer;
use super::dqn::DqnConfig;
use super::ppo::PpoConfig;
use super::sac::SacConfig;
use crate::Error;
use crate::nn::{Net, NetPolicy};

/// `config.toml` of an expert run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExpertConfig {
    /// `sac` (continuous actions), `dqn` (discrete) or `ppo` (both).
    pub algo: String,
    pub env: String,
    pub seed: u64,
    pub total_steps: u64,
    /// Environment steps between deterministic evaluations (a multiple of `log_interval`).
    pub eval_freq: u64,
    pub eval_episodes: usize,
    /// Environment steps between checkpoints (taken at the next episode end).
    pub checkpoint_freq: u64,
    /// Environment steps between rows of `progress.csv`.
    pub log_interval: u64,
    pub sac: SacConfig,
    pub dqn: DqnConfig,
    pub ppo: PpoConfig,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        Self {
            algo: "sac".into(),
            env: String::new(),
            seed: 0,
            total_steps: 1_000_000,
            eval_freq: 10_000,
            eval_episodes: 10,
            checkpoint_freq: 50_000,
            log_interval: 1_000,
            sac: SacConfig::default(),
            dqn: DqnConfig::default(),
            ppo: PpoConfig::default(),
        }
    }
}

impl ExpertConfig {
    pub fn validate(&self) -> Result<(), Error> {
        let bad = |s: String| Err(Error::Config(s));
        if !["sac", "dqn", "ppo"].contains(&self.algo.as_str()) {
            return bad(format!(
                "unknown expert algorithm {:?}; known: sac (continuous actions), dqn (discrete), ppo (both)",
                self.algo
            ));
        }
        bco_envs::spec(&self.env)?;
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
        match self.algo.as_str() {
            "sac" => self.sac.validate(),
            "ppo" => self.ppo.validate(),
            _ => self.dqn.validate(),
        }
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    pub fn from_toml(text: &str, path: &Path) -> Result<Self, Error> {
        toml::from_str(text).map_err(|e| Error::Run {
            path: path.to_path_buf(),
            why: format!("malformed expert config: {e}"),
        })
    }
}

/// The network file `dir/name`, checked to take `in_dim` inputs (the observations of `env`).
pub(crate) fn checkpoint_net(
    dir: &Path,
    name: &str,
    in_dim: usize,
    env: &str,
) -> Result<Net, Error> {
    let path = dir.join(name);
    let net = Net::load(&path)?.0;
    if net.in_dim() != in_dim {
        return Err(run_error(
            &path,
            format!(
                "takes {} inputs, but {env} has {in_dim}; delete the checkpoint to start afresh",
                net.in_dim()
            ),
        ));
    }
    Ok(net)
}

/// The reset seed of episode `episode` of a training run seeded with `seed`.
pub fn episode_reset_seed(seed: u64, episode: u64) -> u64 {
    bco_demos::rollout::episode_seeds(seed, episode).0
}

/// What one gradient step reports: the TD loss (SAC's critics, DQN's Q-network) and, for
/// SAC, the actor's loss and the entropy coefficient.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepLosses {
    pub critic: f64,
    pub actor: Option<f64>,
    pub ent_coef: Option<f64>,
    pub ent_coef_loss: Option<f64>,
}

/// Losses summed over the gradient steps since the last row.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Window {
    steps: u64,
    critic: f64,
    actor: Option<f64>,
    ent_coef: Option<f64>,
    ent_coef_loss: Option<f64>,
}

impl Window {
    pub fn add(&mut self, l: &StepLosses) {
        let add = |sum: &mut Option<f64>, v: Option<f64>| {
            if let Some(v) = v {
                *sum = Some(sum.unwrap_or(0.0) + v);
            }
        };
        self.steps += 1;
        self.critic += l.critic;
        add(&mut self.actor, l.actor);
        add(&mut self.ent_coef, l.ent_coef);
        add(&mut self.ent_coef_loss, l.ent_coef_loss);
    }
}

/// One row of `progress.csv`. Loss columns are means over the row's gradient steps (empty
/// before learning starts); evaluation columns are filled every `eval_freq` steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProgressRow {
    pub env_steps: u64,
    pub episodes: u64,
    pub gradient_steps: u64,
    /// Mean return and length of the last 100 training episodes (SB3's `ep_rew_mean`).
    pub ep_return_mean: Option<f64>,
    pub ep_length_mean: Option<f64>,
    pub critic_loss: Option<f64>,
    pub actor_loss: Option<f64>,
    pub ent_coef: Option<f64>,
    pub ent_coef_loss: Option<f64>,
    /// DQN: the probability of a random action at this step.
    pub exploration_rate: Option<f64>,
    /// Deterministic evaluation: mean and (population) std of `eval_episodes` returns.
    pub eval_return_mean: Option<f64>,
    pub eval_return_std: Option<f64>,
    /// Environment steps per second over this row's interval (learning included).
    pub steps_per_second: f64,
    /// Wall time of the run so far, resumptions added up.
    pub seconds: f64,
}

/// The training loop's counters, saved with each checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoopState {
    pub env_steps: u64,
    pub episodes: u64,
    pub next_checkpoint: u64,
    pub seconds: f64,
    pub best_eval: Option<f64>,
    pub window: Window,
    recent: VecDeque<(f64, usize)>,
    /// The loop generator: its seed and position (in 32-bit words, as a decimal string).
    rng_seed: u64,
    rng_word_pos: String,
}

const RECENT: usize = 100;

impl LoopState {
    pub fn new(seed: u64, checkpoint_freq: u64) -> Self {
        Self {
            env_steps: 0,
            episodes: 0,
            next_checkpoint: checkpoint_freq,
            seconds: 0.0,
            best_eval: None,
            window: Window::default(),
            recent: VecDeque::new(),
            rng_seed: seed ^ 0x5AC0_5AC0_5AC0_5AC0,
            rng_word_pos: "0".into(),
        }
    }

    /// The loop generator, where it was when this state was saved.
    pub fn rng(&self) -> EnvRng {
        let mut rng = seeded_rng(self.rng_seed);
        rng.set_word_pos(self.rng_word_pos.parse().unwrap_or(0));
        rng
    }

    pub fn set_rng(&mut self, rng: &EnvRng) {
        self.rng_word_pos = rng.get_word_pos().to_string();
    }

    pub fn finish_episode(&mut self, ret: f64, len: usize) {
        self.episodes += 1;
        if self.recent.len() == RECENT {
            self.recent.pop_front();
        }
        self.recent.push_back((ret, len));
    }

    /// The row for now; empties the loss window.
    pub fn row(
        &mut self,
        gradient_steps: u64,
        exploration_rate: Option<f64>,
        eval: Option<(f64, f64)>,
        seconds: f64,
        steps_per_second: f64,
    ) -> ProgressRow {
        let w = std::mem::take(&mut self.window);
        let mean = |x: f64| (w.steps > 0).then(|| x / w.steps as f64);
        let mean_of = |x: Option<f64>| x.and_then(mean);
        let n = self.recent.len();
        ProgressRow {
            env_steps: self.env_steps,
            episodes: self.episodes,
            gradient_steps,
            ep_return_mean: (n > 0)
                .then(|| self.recent.iter().map(|r| r.0).sum::<f64>() / n as f64),
            ep_length_mean: (n > 0)
                .then(|| self.recent.iter().map(|r| r.1 as f64).sum::<f64>() / n as f64),
            critic_loss: mean(w.critic),
            actor_loss: mean_of(w.actor),
            ent_coef: mean_of(w.ent_coef),
            ent_coef_loss: mean_of(w.ent_coef_loss),
            exploration_rate,
            eval_return_mean: eval.map(|e| e.0),
            eval_return_std: eval.map(|e| e.1),
            steps_per_second,
            seconds,
        }
    }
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

/// What the expert run needs of a learner (SAC, DQN).
pub trait Learner {
    /// The policy it would act with now, deterministically.
    fn policy(&self) -> Result<Net, Error>;
    fn gradient_steps(&self) -> u64;
    /// Write its files into a checkpoint folder; returns its scalars for `state.json`.
    fn save_to(&self, dir: &Path, meta: &serde_json::Value) -> Result<serde_json::Value, Error>;
}

/// A training loop's bookkeeping after each environment step: the episode's return, the
/// rows of `progress.csv` with their periodic evaluations, the observer, and checkpoints at
/// episode ends.
pub struct Bookkeeping {
    clock: Instant,
    seconds_before: f64,
    last_row: (u64, f64),
    episode_return: f64,
    episode_len: usize,
}

impl Bookkeeping {
    pub fn new(state: &LoopState) -> Self {
        Self {
            clock: Instant::now(),
            seconds_before: state.seconds,
            last_row: (state.env_steps, 0.0),
            episode_return: 0.0,
            episode_len: 0,
        }
    }

    /// Wall time of the run, resumptions added up.
    pub fn seconds(&self) -> f64 {
        self.seconds_before + self.clock.elapsed().as_secs_f64()
    }

    /// Account for one environment step (already counted in `state.env_steps`), after the
    /// learner's updates. Returns whether the episode is over: the caller resets the env.
    #[allow(clippy::too_many_arguments)]
    pub fn after_step(
        &mut self,
        run: &ExpertRun,
        state: &mut LoopState,
        learner: &impl Learner,
        buffer: &ReplayBuffer,
        rng: &EnvRng,
        step: &bco_envs::Step,
        exploration_rate: Option<f64>,
        observer: &mut dyn ExpertObserver,
    ) -> Result<bool, Error> {
        let cfg = &run.config;
        self.episode_return += step.reward;
        self.episode_len += 1;
        let episode_over = step.terminated || step.truncated;
        if episode_over {
            state.finish_episode(self.episode_return, self.episode_len);
            self.episode_return = 0.0;
            self.episode_len = 0;
        }
        let seconds = self.seconds();
        if state.env_steps.is_multiple_of(cfg.log_interval) {
            let eval = if state.env_steps.is_multiple_of(cfg.eval_freq) {
                Some(run.evaluate(&learner.policy()?, state)?)
            } else {
                None
            };
            let now = self.clock.elapsed().as_secs_f64();
            let interval = (state.env_steps - self.last_row.0) as f64;
            let steps_per_second = interval / (now - self.last_row.1).max(1e-9);
            self.last_row = (state.env_steps, now);
            let row = state.row(
                learner.gradient_steps(),
                exploration_rate,
                eval,
                seconds,
                steps_per_second,
            );
            run.append_row(&row)?;
            observer.row(&row);
        }
        observer.step(state.env_steps, cfg.total_steps);
        if observer.interrupted() {
            return Err(Error::Interrupted(state.env_steps));
        }
        if episode_over
            && (state.env_steps >= state.next_checkpoint || state.env_steps >= cfg.total_steps)
        {
            state.seconds = seconds;
            state.set_rng(rng);
            run.save_checkpoint(
                |dir, meta| learner.save_to(dir, meta),
                &learner.policy()?,
                buffer,
                state,
            )?;
            state.next_checkpoint =
                (state.env_steps / cfg.checkpoint_freq + 1) * cfg.checkpoint_freq;
            observer.status(&format!("checkpoint at step {}", state.env_steps));
        }
        Ok(episode_over)
    }
}

/// What a training loop reports as it goes (progress bars).
pub trait ExpertObserver {
    fn step(&mut self, _env_steps: u64, _total: u64) {}
    /// Polled after every step: `true` stops training at once with [`Error::Interrupted`]
    /// (as a killed process would; the run resumes from its last checkpoint).
    fn interrupted(&mut self) -> bool {
        false
    }
    fn row(&mut self, _row: &ProgressRow) {}
    fn status(&mut self, _message: &str) {}
}

/// An observer that shows nothing.
pub struct Quiet;
impl ExpertObserver for Quiet {}

/// An expert run directory, opened.
#[derive(Debug)]
pub struct ExpertRun {
    pub path: PathBuf,
    pub config: ExpertConfig,
    /// Threads for evaluation episodes and for SAC's twin critics (`None`: every core); the
    /// numbers do not depend on it.
    pub threads: Option<usize>,
}

fn run_error(path: &Path, why: impl std::fmt::Display) -> Error {
    Error::Run {
        path: path.to_path_buf(),
        why: why.to_string(),
    }
}

/// The checkpoint's file names.
const STATE: &str = "state.json";
const REPLAY: &str = "replay.safetensors";

/// `checkpoint/state.json`: the loop's state and the learner's own (scalars, file names).
#[derive(Serialize, Deserialize)]
struct Saved {
    state: LoopState,
    learner: serde_json::Value,
}

/// What to compare when reopening: everything but `total_steps`, which may grow.
fn comparable(c: &ExpertConfig) -> ExpertConfig {
    ExpertConfig {
        total_steps: 0,
        ..c.clone()
    }
}

impl ExpertRun {
    /// Create `path` for `config`, or reopen it to resume: it must hold a run of the same
    /// config (`total_steps` aside).
    pub fn open(path: &Path, config: &ExpertConfig) -> Result<Self, Error> {
        config.validate()?;
        let run = Self {
            path: path.to_path_buf(),
            config: config.clone(),
            threads: None,
        };
        let config_path = run.config_path();
        match std::fs::read_to_string(&config_path) {
            Ok(text) => {
                let existing = ExpertConfig::from_toml(&text, &config_path)?;
                if comparable(&existing) != comparable(config) {
                    return Err(run_error(
                        path,
                        "holds an expert run with a different config (see its config.toml); use another --out, or the same settings to resume it",
                    ));
                }
            }
            Err(_) => {
                if path.is_dir() && std::fs::read_dir(path).is_ok_and(|mut d| d.next().is_some()) {
                    return Err(run_error(
                        path,
                        "exists and is not an expert run directory (no config.toml); choose another --out",
                    ));
                }
                std::fs::create_dir_all(path).map_err(|e| run_error(path, e))?;
            }
        }
        bco_demos::atomic::write_bytes(&config_path, config.to_toml().as_bytes())?;
        Ok(run)
    }

    pub fn config_path(&self) -> PathBuf {
        self.path.join("config.toml")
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
    fn checkpoint_dir(&self) -> PathBuf {
        self.path.join("checkpoint")
    }

    fn metadata(&self, env_steps: u64) -> serde_json::Value {
        serde_json::json!({
            "algo": self.config.algo,
            "env_id": self.config.env,
            "seed": self.config.seed,
            "env_steps": env_steps,
            "role": "expert policy",
        })
    }

    /// Append a row to `progress.csv` (with the header when the file is new).
    pub fn append_row(&self, row: &ProgressRow) -> Result<(), Error> {
        let path = self.progress_path();
        let fresh = !path.exists();
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| run_error(&path, e))?;
        let mut w = csv::WriterBuilder::new()
            .has_headers(fresh)
            .from_writer(file);
        w.serialize(row).map_err(|e| run_error(&path, e))?;
        w.flush().map_err(|e| run_error(&path, e))?;
        Ok(())
    }

    /// Deterministic evaluation (fixed reset seeds, the same at every evaluation); keeps the
    /// best actor. Returns mean and std.
    pub fn evaluate(&self, policy: &Net, state: &mut LoopState) -> Result<(f64, f64), Error> {
        let stats = self.evaluate_episodes(policy, self.config.eval_episodes)?;
        if state.best_eval.is_none_or(|b| stats.mean > b) {
            state.best_eval = Some(stats.mean);
            policy.save(&self.best_policy_path(), &self.metadata(state.env_steps))?;
        }
        Ok((stats.mean, stats.std))
    }

    fn evaluate_episodes(
        &self,
        policy: &Net,
        episodes: usize,
    ) -> Result<bco_demos::rollout::ReturnStats, Error> {
        let env = self.config.env.clone();
        let policy = NetPolicy::new(policy.clone());
        let rollout = RolloutConfig {
            threads: self.threads,
            ..RolloutConfig::new(episodes, self.config.seed.wrapping_add(EVAL_SEED_OFFSET))
        };
        let make = || bco_envs::make(&env).expect("the env id was checked when the run opened");
        Ok(evaluate(make, &policy, &rollout, &|_| {})?)
    }

    /// Write a checkpoint: the learner's files (`write_learner` puts them in the folder it
    /// is given), the replay buffer and the loop state into `checkpoint.tmp/`, then swapped
    /// in for `checkpoint/`; and the latest actor as `policy.safetensors`.
    pub fn save_checkpoint(
        &self,
        write_learner: impl FnOnce(&Path, &serde_json::Value) -> Result<serde_json::Value, Error>,
        policy: &Net,
        buffer: &ReplayBuffer,
        state: &LoopState,
    ) -> Result<(), Error> {
        let dir = self.checkpoint_dir();
        let tmp = self.path.join("checkpoint.tmp");
        let old = self.path.join("checkpoint.old");
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp).map_err(|e| run_error(&tmp, e))?;
        let meta = self.metadata(state.env_steps);
        let learner = write_learner(&tmp, &meta)?;
        buffer.save(&tmp.join(REPLAY))?;
        let json = serde_json::to_string_pretty(&Saved {
            state: state.clone(),
            learner,
        })
        .map_err(|e| run_error(&tmp, e))?;
        bco_demos::atomic::write_bytes(&tmp.join(STATE), json.as_bytes())?;
        // The swap: at every moment `checkpoint/` or `checkpoint.old/` is complete.
        let _ = std::fs::remove_dir_all(&old);
        if dir.exists() {
            std::fs::rename(&dir, &old).map_err(|e| run_error(&dir, e))?;
        }
        std::fs::rename(&tmp, &dir).map_err(|e| run_error(&dir, e))?;
        let _ = std::fs::remove_dir_all(&old);
        policy.save(&self.policy_path(), &meta)?;
        Ok(())
    }

    /// The last checkpoint, if any: `read_learner` rebuilds the learner from the folder and
    /// the JSON it returned when saving. Cuts `progress.csv` back to the checkpoint's step.
    pub fn load_checkpoint<L>(
        &self,
        obs_dim: usize,
        act_dim: usize,
        read_learner: impl FnOnce(&Path, serde_json::Value) -> Result<L, Error>,
    ) -> Result<Option<(L, ReplayBuffer, LoopState)>, Error> {
        let mut dir = self.checkpoint_dir();
        if !dir.join(STATE).exists() {
            // Interrupted between the two renames of a swap.
            dir = self.path.join("checkpoint.old");
            if !dir.join(STATE).exists() {
                return Ok(None);
            }
        }
        let text = std::fs::read_to_string(dir.join(STATE)).map_err(|e| run_error(&dir, e))?;
        let saved: Saved = serde_json::from_str(&text)
            .map_err(|e| run_error(&dir.join(STATE), format!("corrupt checkpoint state: {e}")))?;
        let learner = read_learner(&dir, saved.learner)?;
        let buffer = ReplayBuffer::load(&dir.join(REPLAY), obs_dim, act_dim)?;
        self.truncate_progress(saved.state.env_steps)?;
        Ok(Some((learner, buffer, saved.state)))
    }

    /// A network file of a checkpoint folder, checked to take `in_dim` inputs.
    pub fn checkpoint_net(&self, dir: &Path, name: &str, in_dim: usize) -> Result<Net, Error> {
        checkpoint_net(dir, name, in_dim, &self.config.env)
    }

    /// Keep the rows of `progress.csv` up to `env_steps`.
    fn truncate_progress(&self, env_steps: u64) -> Result<(), Error> {
        let path = self.progress_path();
        if !path.exists() {
            return Ok(());
        }
        // Rows are read by column name and written in today's columns, so that a run begun
        // by an older bco (fewer columns) goes on in one consistent file.
        let mut reader = csv::Reader::from_path(&path).map_err(|e| run_error(&path, e))?;
        let old: Vec<String> = reader
            .headers()
            .map_err(|e| run_error(&path, e))?
            .iter()
            .map(str::to_string)
            .collect();
        let mut header_only = csv::Writer::from_writer(Vec::new());
        header_only
            .serialize(LoopState::new(0, 1).row(0, None, None, 0.0, 0.0))
            .map_err(|e| run_error(&path, e))?;
        let header_text = header_only.into_inner().map_err(|e| run_error(&path, e))?;
        let header_line = String::from_utf8_lossy(&header_text);
        let columns: Vec<&str> = header_line
            .lines()
            .next()
            .unwrap_or_default()
            .split(',')
            .collect();
        let mut out = csv::Writer::from_writer(Vec::new());
        out.write_record(&columns)
            .map_err(|e| run_error(&path, e))?;
        for record in reader.records() {
            // A torn last line (an interruption mid-write) is dropped with the rest.
            let Ok(record) = record else { break };
            let step = record.get(0).and_then(|f| f.parse::<u64>().ok());
            if step.is_none_or(|s| s > env_steps) {
                continue;
            }
            let field = |c: &str| {
                old.iter()
                    .position(|o| o == c)
                    .and_then(|k| record.get(k))
                    .unwrap_or("")
            };
            out.write_record(columns.iter().map(|c| field(c)))
                .map_err(|e| run_error(&path, e))?;
        }
        let bytes = out.into_inner().map_err(|e| run_error(&path, e))?;
        bco_demos::atomic::write_bytes(&path, &bytes)?;
        Ok(())
    }

    /// The end of training: the final actor, its evaluation, `summary.json`.
    pub fn finish(&self, policy: &Net, state: &LoopState) -> Result<ExpertSummary, Error> {
        policy.save(&self.policy_path(), &self.metadata(state.env_steps))?;
        let final_eval = self.evaluate_episodes(policy, self.config.eval_episodes)?;
        let summary = ExpertSummary {
            algo: self.config.algo.clone(),
            env: self.config.env.clone(),
            seed: self.config.seed,
            env_steps: state.env_steps,
            episodes: state.episodes,
            seconds: state.seconds,
            final_eval,
            best_eval: state.best_eval,
        };
        let json = serde_json::to_string_pretty(&summary).map_err(|e| run_error(&self.path, e))?;
        let mut bytes = json.into_bytes();
        bytes.write_all(b"\n").ok();
        bco_demos::atomic::write_bytes(&self.summary_path(), &bytes)?;
        Ok(summary)
    }
}

/// Evaluation episodes use reset seeds of their own, apart from the training episodes'.
const EVAL_SEED_OFFSET: u64 = 1_000_003;
