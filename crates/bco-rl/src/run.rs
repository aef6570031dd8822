//! The expert run directory: what `bco expert train` leaves behind, and how it resumes.
//!
//! ```text
//! RUN/config.toml                  the resolved config
//! RUN/progress.csv                 a row every `log_interval` environment steps
//! RUN/policy.safetensors           the latest actor (`bco eval --policy`, `--expert PATH`)
//! RUN/policy_best.safetensors      the actor of the best periodic evaluation
//! RUN/summary.json                 the final evaluation, written at the end
//! RUN/checkpoint/                  weights, optimizer states, replay buffer (SAC, DQN), state.json
//! ```
//!
//! A checkpoint is taken at the first episode end after every `checkpoint_freq` steps (and
//! at the end): episodes start from seeded resets, so nothing of the environment needs
//! saving (PPO's: at the end of that iteration, with each environment's state). It is written whole into `checkpoint.tmp/` and then swapped in by renames, so an
//! interruption at any moment leaves one complete checkpoint. Running the same command again
//! goes on from it; `progress.csv` is cut back to the checkpoint's step. A larger
//! `total_steps` with an otherwise equal config extends a finished run.

use std::collections::VecDeque;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use bco_demos::checksum::{self, Manifest};
use bco_demos::rollout::{RolloutConfig, evaluate};
use bco_envs::{EnvRng, seeded_rng};
use serde::{Deserialize, Serialize};

use super::ReplayBuffer;
use crate::Error;
use bco_nn::{Net, NetPolicy};
pub use bco_run::{Observer, Quiet};
use bco_run::{Reopen, RunCore, Stage, run_error, stage_rng};

/// The expert trainers `bco expert train --algo` knows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ExpertAlgo {
    /// Soft Actor-Critic: continuous (Box) actions; the default when a config names none.
    #[default]
    Sac,
    /// DQN: discrete actions.
    Dqn,
    /// PPO: both.
    Ppo,
}

impl std::str::FromStr for ExpertAlgo {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        match s {
            "sac" => Ok(Self::Sac),
            "dqn" => Ok(Self::Dqn),
            "ppo" => Ok(Self::Ppo),
            other => Err(Error::Config(format!(
                "unknown expert algorithm {other:?}; known: sac (continuous actions), dqn (discrete), ppo (both)"
            ))),
        }
    }
}

impl std::fmt::Display for ExpertAlgo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Sac => "sac",
            Self::Dqn => "dqn",
            Self::Ppo => "ppo",
        })
    }
}

/// The loop's settings of an expert run (its `config.toml` less the algorithm's section), what
/// the run directory and the loops need of the config.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSettings {
    pub algo: ExpertAlgo,
    pub env: String,
    pub seed: u64,
    pub total_steps: u64,
    pub eval_freq: u64,
    pub eval_episodes: usize,
    pub checkpoint_freq: u64,
    pub log_interval: u64,
}

/// The network file `dir/name`, checked to take `in_dim` inputs (the observations of `env`).
pub fn checkpoint_net(dir: &Path, name: &str, in_dim: usize, env: &str) -> Result<Net, Error> {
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

/// A learner's scalars (what its `save_to` returned) from checkpoint folder `dir`.
pub fn checkpoint_scalars<T: serde::de::DeserializeOwned>(
    dir: &Path,
    scalars: serde_json::Value,
    algo: &str,
) -> Result<T, Error> {
    serde_json::from_value(scalars)
        .map_err(|e| run_error(dir, format!("corrupt {algo} state: {e}")))
}

/// The file `dir/name` of a checkpoint folder, whole (an optimizer record).
pub fn checkpoint_bytes(dir: &Path, name: &str) -> Result<Vec<u8>, Error> {
    let path = dir.join(name);
    std::fs::read(&path).map_err(|e| run_error(&path, e))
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

impl bco_run::Row for ProgressRow {
    fn env_steps(&self) -> u64 {
        self.env_steps
    }
    fn describe(&self) -> String {
        let ret = self
            .ep_return_mean
            .map_or("-".into(), |r| format!("{r:.1}"));
        match self.eval_return_mean {
            Some(e) => format!(
                "step {}: return {ret} (last 100), eval {e:.1}",
                self.env_steps
            ),
            None => format!("step {}: return {ret} (last 100)", self.env_steps),
        }
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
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

/// What the expert run needs of a learner (SAC, DQN; PPO with its workers).
pub trait Learner {
    /// The policy it would act with now, deterministically.
    fn policy(&self) -> Result<Net, Error>;
    fn gradient_steps(&self) -> u64;
    /// Write its files into a checkpoint folder; returns its scalars for `state.json`.
    fn save_to(&self, dir: &Path, meta: &serde_json::Value) -> Result<serde_json::Value, Error>;
}

/// The bookkeeping both training loops share (the off-policy one after each environment step,
/// the on-policy one after each iteration): the rows of `progress.csv` with their periodic
/// evaluations, the observer, checkpoints, and the end of the run.
pub struct Bookkeeping<'a> {
    run: &'a ExpertRun,
    observer: &'a mut dyn Observer,
    clock: Instant,
    seconds_before: f64,
    last_row: (u64, f64),
    /// Also a row when the run reaches `total_steps` between multiples of `log_interval`.
    row_at_end: bool,
}

impl<'a> Bookkeeping<'a> {
    /// The books of `run`, going on from `state`.
    pub fn new(run: &'a ExpertRun, state: &LoopState, observer: &'a mut dyn Observer) -> Self {
        Self {
            run,
            observer,
            clock: Instant::now(),
            seconds_before: state.seconds,
            last_row: (state.env_steps, 0.0),
            row_at_end: false,
        }
    }

    /// Write a last row when the run ends between multiples of `log_interval` (the
    /// on-policy loop, whose iterations may step past them).
    pub fn with_row_at_end(mut self) -> Self {
        self.row_at_end = true;
        self
    }

    /// Wall time of the run, resumptions added up.
    pub fn seconds(&self) -> f64 {
        self.seconds_before + self.clock.elapsed().as_secs_f64()
    }

    /// Account for `advanced` environment steps (already counted in `state.env_steps`, their
    /// finished episodes in `state`'s), after the learner's updates: a row of `progress.csv`
    /// when they crossed a multiple of `log_interval`, with an evaluation when they crossed
    /// one of `eval_freq`; then the observer. An interruption is an error.
    pub fn after_steps(
        &mut self,
        state: &mut LoopState,
        advanced: u64,
        learner: &impl Learner,
        exploration_rate: Option<f64>,
    ) -> Result<(), Error> {
        let cfg = &self.run.config;
        let crossed = |every: u64| (state.env_steps - advanced) / every != state.env_steps / every;
        let seconds = self.seconds();
        if crossed(cfg.log_interval) || (self.row_at_end && state.env_steps >= cfg.total_steps) {
            let eval = if crossed(cfg.eval_freq) {
                Some(self.run.evaluate(&learner.policy()?, state)?)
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
            self.run.append_row(&row)?;
            self.observer.committed(&row)?;
        }
        self.observer.steps(state.env_steps, cfg.total_steps);
        if self.observer.interrupted() {
            return Err(Error::Interrupted(state.env_steps));
        }
        Ok(())
    }

    /// Whether a checkpoint is due: `checkpoint_freq` steps since the last one, or the end.
    /// The loops ask where one may be taken (an episode end; between iterations).
    pub fn checkpoint_due(&self, state: &LoopState) -> bool {
        state.env_steps >= state.next_checkpoint || state.env_steps >= self.run.config.total_steps
    }

    /// Take a checkpoint: the learner, its replay buffer if it has one, the loop's state with
    /// the loop generator `rng`.
    pub fn checkpoint(
        &mut self,
        state: &mut LoopState,
        rng: &EnvRng,
        learner: &impl Learner,
        buffer: Option<&ReplayBuffer>,
    ) -> Result<(), Error> {
        let every = self.run.config.checkpoint_freq;
        state.seconds = self.seconds();
        state.set_rng(rng);
        // Saved with the next one's step: a run resumed from this checkpoint takes its next
        // checkpoint where the uninterrupted run does (not again at the next episode end).
        state.next_checkpoint = (state.env_steps / every + 1) * every;
        self.run.save_checkpoint(
            |dir, meta| learner.save_to(dir, meta),
            &learner.policy()?,
            buffer,
            state,
        )?;
        self.observer
            .status(&format!("checkpoint at step {}", state.env_steps));
        Ok(())
    }

    /// The end of training: the final actor, its evaluation, `summary.json`.
    pub fn finish(
        self,
        state: &mut LoopState,
        learner: &impl Learner,
    ) -> Result<ExpertSummary, Error> {
        state.seconds = self.seconds();
        self.run.finish(&learner.policy()?, state)
    }
}

/// An expert run directory, opened.
#[derive(Debug)]
pub struct ExpertRun {
    pub path: PathBuf,
    pub config: RunSettings,
    /// Threads for evaluation episodes and for SAC's twin critics (`None`: every core); the
    /// numbers do not depend on it.
    pub threads: Option<usize>,
    /// The folder's lock, held while the run is open.
    _core: RunCore,
}

/// The checkpoint's file names.
const STATE: &str = "state.json";
const REPLAY: &str = "replay.safetensors";

/// `checkpoint/state.json`: the loop's state and the learner's own (scalars, file names),
/// sealed with its own SHA-256 (`bco_demos::checksum::seal_json`).
#[derive(Serialize, Deserialize)]
struct Saved {
    state: LoopState,
    learner: serde_json::Value,
    /// The SHA-256 of every other file of the checkpoint folder (nets, optimizer records, the
    /// replay buffer), checked before a resume reads any of them. Older runs have none.
    #[serde(default, skip_serializing_if = "Manifest::is_empty")]
    files: Manifest,
    /// `progress.csv` as of the checkpoint: its lines (header and rows) and their SHA-256.
    /// A resume keeps exactly these lines (older runs: the rows up to the checkpoint's step).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    progress_sha256: Option<(usize, String)>,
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
            threads: None,
            _core: core,
        })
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
            "algo": self.config.algo.to_string(),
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
        bco_demos::failpoint::hit("expert progress: a row appended");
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
        Ok(evaluate(
            || bco_envs::make(&env),
            &policy,
            &rollout,
            &|_| {},
        )?)
    }

    /// Write a checkpoint: the learner's files (`write_learner` puts them in the folder it
    /// is given), the replay buffer (an off-policy learner's) and the loop state into
    /// `checkpoint.tmp/`, then swapped in for `checkpoint/`; and the latest actor as
    /// `policy.safetensors`.
    pub fn save_checkpoint(
        &self,
        write_learner: impl FnOnce(&Path, &serde_json::Value) -> Result<serde_json::Value, Error>,
        policy: &Net,
        buffer: Option<&ReplayBuffer>,
        state: &LoopState,
    ) -> Result<(), Error> {
        let dir = self.checkpoint_dir();
        let tmp = self.path.join("checkpoint.tmp");
        let old = self.path.join("checkpoint.old");
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp).map_err(|e| run_error(&tmp, e))?;
        let meta = self.metadata(state.env_steps);
        let learner = write_learner(&tmp, &meta)?;
        if let Some(buffer) = buffer {
            buffer.save(&tmp.join(REPLAY))?;
        }
        let progress = match std::fs::read(self.progress_path()) {
            Ok(bytes) => {
                let lines = bytes.iter().filter(|&&b| b == b'\n').count();
                checksum::lines_digest(&bytes, lines).map(|(_, digest)| (lines, digest))
            }
            Err(_) => None,
        };
        let json = serde_json::to_string_pretty(&Saved {
            state: state.clone(),
            learner,
            files: checksum::manifest(&tmp, checksum::files_under(&tmp, ""))?,
            progress_sha256: progress,
        })
        .map_err(|e| run_error(&tmp, e))?;
        let json = checksum::seal_json(&json);
        bco_demos::atomic::write_bytes(&tmp.join(STATE), json.as_bytes())?;
        // The swap: at every moment `checkpoint/` or `checkpoint.old/` is complete.
        let _ = std::fs::remove_dir_all(&old);
        if dir.exists() {
            std::fs::rename(&dir, &old).map_err(|e| run_error(&dir, e))?;
            bco_demos::failpoint::hit("expert checkpoint: old moved to checkpoint.old");
        }
        std::fs::rename(&tmp, &dir).map_err(|e| run_error(&dir, e))?;
        bco_demos::failpoint::hit("expert checkpoint: new in place");
        let _ = std::fs::remove_dir_all(&old);
        bco_demos::failpoint::hit("expert checkpoint: checkpoint.old removed");
        policy.save(&self.policy_path(), &meta)?;
        Ok(())
    }

    /// Where training goes on from: the last checkpoint's learner, replay buffer and loop
    /// state, or (no checkpoint yet) a fresh learner and loop state. `replay`: the replay
    /// buffer's observation and action widths (`None`: the learner has none, and a checkpoint's
    /// `replay.safetensors` is ignored); `load` rebuilds the learner from a checkpoint folder
    /// and the JSON it returned when saving; `fresh` draws a new one's weights from the
    /// generator of the seed's policy stage.
    pub fn resume_or_start<L>(
        &self,
        replay: Option<(usize, usize)>,
        load: impl FnOnce(&Path, serde_json::Value) -> Result<L, Error>,
        fresh: impl FnOnce(&mut EnvRng) -> Result<L, Error>,
        observer: &mut dyn Observer,
    ) -> Result<(L, Option<ReplayBuffer>, LoopState), Error> {
        if let Some(resumed) = self.load_checkpoint(replay, load)? {
            observer.status(&format!("resuming at step {}", resumed.2.env_steps));
            return Ok(resumed);
        }
        // No checkpoint: rows a killed start appended before its first one are redone.
        let progress = self.progress_path();
        if progress.exists() {
            std::fs::remove_file(&progress).map_err(|e| run_error(&progress, e))?;
        }
        let mut init_rng = stage_rng(self.config.seed, Stage::PolicyFit, 0);
        let learner = fresh(&mut init_rng)?;
        let state = LoopState::new(self.config.seed, self.config.checkpoint_freq);
        Ok((learner, None, state))
    }

    /// The last checkpoint, if any: `read_learner` rebuilds the learner from the folder and
    /// the JSON it returned when saving; the replay buffer is read when `replay` gives its
    /// widths. Cuts `progress.csv` back to the checkpoint's step.
    fn load_checkpoint<L>(
        &self,
        replay: Option<(usize, usize)>,
        read_learner: impl FnOnce(&Path, serde_json::Value) -> Result<L, Error>,
    ) -> Result<Option<(L, Option<ReplayBuffer>, LoopState)>, Error> {
        let mut dir = self.checkpoint_dir();
        let _ = std::fs::remove_dir_all(self.path.join("checkpoint.tmp"));
        if dir.join(STATE).exists() {
            // Interrupted after the swap, before the old one was removed.
            let _ = std::fs::remove_dir_all(self.path.join("checkpoint.old"));
        } else {
            // Interrupted between the two renames of a swap.
            dir = self.path.join("checkpoint.old");
            if !dir.join(STATE).exists() {
                return Ok(None);
            }
        }
        let state_path = dir.join(STATE);
        let corrupt = |why: String| {
            run_error(
                &state_path,
                format!(
                    "corrupt checkpoint state: {why}; delete the run directory (or choose another --out) to start afresh"
                ),
            )
        };
        let text = std::fs::read_to_string(&state_path).map_err(|e| corrupt(e.to_string()))?;
        let text = checksum::unseal_json(&text).map_err(corrupt)?;
        let saved: Saved = serde_json::from_str(&text).map_err(|e| corrupt(e.to_string()))?;
        checksum::verify(&dir, &saved.files, &state_path)?;
        // The best actor is not a resume's input, but a damaged one would stay: say so now.
        let best = self.best_policy_path();
        if best.exists() {
            Net::load(&best).map_err(|e| {
                run_error(
                    &best,
                    format!(
                        "is damaged ({e}); restore it from a backup, or delete it to go on without it (the run writes a new one at its next best evaluation)"
                    ),
                )
            })?;
        }
        let learner = read_learner(&dir, saved.learner)?;
        let buffer = replay
            .map(|(obs_dim, act_dim)| ReplayBuffer::load(&dir.join(REPLAY), obs_dim, act_dim))
            .transpose()?;
        match &saved.progress_sha256 {
            Some((lines, digest)) => self.keep_progress_lines(*lines, digest, &state_path)?,
            None => self.truncate_progress(saved.state.env_steps)?,
        }
        Ok(Some((learner, buffer, saved.state)))
    }

    /// A network file of a checkpoint folder, checked to take `in_dim` inputs.
    pub fn checkpoint_net(&self, dir: &Path, name: &str, in_dim: usize) -> Result<Net, Error> {
        checkpoint_net(dir, name, in_dim, &self.config.env)
    }

    /// Keep the first `lines` lines of `progress.csv`, the header and rows a checkpoint
    /// recorded (`record` holds their SHA-256, `digest`): rows appended after it are done
    /// again. Lines that differ from the recorded ones are an error naming the file.
    fn keep_progress_lines(&self, lines: usize, digest: &str, record: &Path) -> Result<(), Error> {
        let path = self.progress_path();
        let bytes = std::fs::read(&path).unwrap_or_default();
        match checksum::lines_digest(&bytes, lines) {
            Some((end, d)) if d == digest => {
                if end < bytes.len() {
                    bco_demos::atomic::write_bytes(&path, &bytes[..end])?;
                }
                Ok(())
            }
            _ => Err(run_error(
                &path,
                format!(
                    "damaged: its first {lines} lines are not the ones {} records; restore the file from a backup, or delete the run directory (or choose another --out) to start afresh",
                    record.display()
                ),
            )),
        }
    }

    /// Keep the rows of `progress.csv` up to `env_steps` (a checkpoint of an older bco).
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
        let mut bytes = json.into_bytes();
        bytes.write_all(b"\n").ok();
        bco_demos::atomic::write_bytes(&self.summary_path(), &bytes)?;
        Ok(summary)
    }
}

/// Evaluation episodes use reset seeds of their own, apart from the training episodes'.
const EVAL_SEED_OFFSET: u64 = 1_000_003;
