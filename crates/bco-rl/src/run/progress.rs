//! `progress.csv`: the losses of each row's gradient steps, the loop's counters that make a
//! row, and the file itself (appended to, and cut back on a resume).

use std::collections::VecDeque;
use std::path::Path;

use bco_demos::checksum;
use bco_envs::{EnvRng, seeded_rng};
use serde::{Deserialize, Serialize};

use super::ExpertRun;
use crate::Error;
use bco_run::run_error;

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

impl ExpertRun {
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

    /// Keep the first `lines` lines of `progress.csv`, the header and rows a checkpoint
    /// recorded (`record` holds their SHA-256, `digest`): rows appended after it are done
    /// again. Lines that differ from the recorded ones are an error naming the file.
    pub(super) fn keep_progress_lines(
        &self,
        lines: usize,
        digest: &str,
        record: &Path,
    ) -> Result<(), Error> {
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

    /// Keep the rows of `progress.csv` up to `env_steps` (a checkpoint that does not record the
    /// file's lines).
    pub(super) fn truncate_progress(&self, env_steps: u64) -> Result<(), Error> {
        let path = self.progress_path();
        if !path.exists() {
            return Ok(());
        }
        // Rows are read by column name and written in today's columns, so that a file without
        // the newer columns goes on as one consistent file.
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
}
