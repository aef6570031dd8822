//! The checkpoint folder: written whole and swapped in, read back to resume; and the
//! helpers the learners read their own files of it with.

use std::path::{Path, PathBuf};

use bco_demos::checksum;
use bco_envs::EnvRng;
use bco_run::commit::{CommitRecord, Committed};
use serde::{Deserialize, Serialize};

use super::{ExpertLearner, ExpertRun, LoopState};
use crate::{Error, Observer, ReplayBuffer};
use bco_nn::Net;
use bco_run::tensorboard::Events;
use bco_run::{CHECKPOINTS, STATE, Stage, run_error, stage_rng};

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

/// The replay buffer's file in the checkpoint folder.
const REPLAY: &str = "replay.safetensors";

/// `checkpoints/state.json`'s state: the loop's and the learner's own (scalars, file names);
/// [`bco_run::commit`] adds the SHA-256 of every other file of the folder (nets, optimizer
/// records, the replay buffer) and `progress.csv`'s lines as of the checkpoint (a resume keeps
/// exactly these; a checkpoint without them: none).
#[derive(Serialize, Deserialize)]
struct Saved {
    state: LoopState,
    learner: serde_json::Value,
}

impl ExpertRun {
    /// Write a checkpoint: the learner's files ([`ExpertLearner::save_to`]), the replay
    /// buffer (an off-policy learner's) and the loop state into `checkpoints.tmp/`, then
    /// swapped in for `checkpoints/`; and the latest actor as `policy.safetensors`.
    pub fn save_checkpoint(
        &self,
        learner: &impl ExpertLearner,
        buffer: Option<&ReplayBuffer>,
        state: &LoopState,
    ) -> Result<(), Error> {
        let [dir, tmp, old] = self.checkpoint_dirs();
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp).map_err(|e| run_error(&tmp, e))?;
        let meta = self.metadata(state.env_steps);
        let scalars = learner.save_to(&tmp, &meta)?;
        if let Some(buffer) = buffer {
            buffer.save(&tmp.join(REPLAY))?;
        }
        let record = CommitRecord {
            state: Saved {
                state: state.clone(),
                learner: scalars,
            },
            files: checksum::manifest(&tmp, checksum::files_under(&tmp, ""))?,
            progress: Committed::of(&self.progress_path()),
            tensorboard: self.events().commit()?,
        };
        bco_run::commit::write(&tmp.join(STATE), &record)?;
        // The swap: at every moment `checkpoints/` or `checkpoints.old/` is complete.
        let _ = std::fs::remove_dir_all(&old);
        if dir.exists() {
            std::fs::rename(&dir, &old).map_err(|e| run_error(&dir, e))?;
            bco_demos::failpoint::hit("expert checkpoint: old moved to checkpoint.old");
        }
        std::fs::rename(&tmp, &dir).map_err(|e| run_error(&dir, e))?;
        bco_demos::failpoint::hit("expert checkpoint: new in place");
        let _ = std::fs::remove_dir_all(&old);
        bco_demos::failpoint::hit("expert checkpoint: checkpoint.old removed");
        learner.policy()?.save(&self.policy_path(), &meta)?;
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
        if self.config.tensorboard {
            *self.events() = Events::create(&self.path)?;
        }
        let learner = fresh(&mut stage_rng(self.config.seed, Stage::PolicyFit, 0))?;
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
        let Some(dir) = self.complete_checkpoint() else {
            return Ok(None);
        };
        let state_path = dir.join(STATE);
        let record = bco_run::commit::read::<Saved>(&state_path, &dir, "checkpoint state")?
            .ok_or_else(|| run_error(&state_path, "cannot be read; delete the run directory (or choose another --out) to start afresh"))?;
        let saved = record.state;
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
        let progress = self.progress_path();
        match &record.progress {
            Some(committed) => committed.keep(&progress, &state_path)?,
            // No file at the commit: every row there now came after it.
            None if progress.exists() => {
                std::fs::remove_file(&progress).map_err(|e| run_error(&progress, e))?
            }
            None => {}
        }
        if self.config.tensorboard {
            *self.events() = Events::resume(&self.path, record.tensorboard.as_ref(), || {
                match progress.exists() {
                    true => bco_run::progress::read::<super::ProgressRow>(&progress),
                    false => Ok(Vec::new()),
                }
            })?;
        }
        Ok(Some((learner, buffer, saved.state)))
    }

    /// The complete checkpoint folder: `checkpoints/`, or `checkpoints.old/` where a save was
    /// interrupted between the two renames of its swap; the half-written `checkpoints.tmp/`
    /// and, once `checkpoints/` is complete, a leftover `checkpoints.old/` are removed.
    fn complete_checkpoint(&self) -> Option<PathBuf> {
        let [dir, tmp, old] = self.checkpoint_dirs();
        let _ = std::fs::remove_dir_all(tmp);
        if dir.join(STATE).exists() {
            // Interrupted after the swap, before the old one was removed.
            let _ = std::fs::remove_dir_all(&old);
            Some(dir)
        } else {
            old.join(STATE).exists().then_some(old)
        }
    }

    /// `checkpoints/`, and the `checkpoints.tmp/` and `checkpoints.old/` of its swap.
    fn checkpoint_dirs(&self) -> [PathBuf; 3] {
        let dir = self.path.join(CHECKPOINTS);
        [
            dir.clone(),
            dir.with_extension("tmp"),
            dir.with_extension("old"),
        ]
    }

    /// A network file of a checkpoint folder, checked to take `in_dim` inputs.
    pub fn checkpoint_net(&self, dir: &Path, name: &str, in_dim: usize) -> Result<Net, Error> {
        checkpoint_net(dir, name, in_dim, &self.config.env)
    }
}
