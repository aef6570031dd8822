//! The run directory: what an experiment leaves behind, and how it resumes.
//!
//! ```text
//! RUN/config.toml                  the resolved config
//! RUN/progress.csv                 one row per finished iteration
//! RUN/summary.json                 the outcome, written at the end
//! RUN/policy.safetensors           the latest policy (`bco eval --policy`, `--expert PATH`)
//! RUN/policy_best.safetensors      the policy of the best normalized reward
//! RUN/inverse_model.safetensors    the latest inverse dynamics model
//! RUN/checkpoints/state.json       where to resume (written last in each iteration)
//! RUN/checkpoints/iteration-K/     the nets a resume starts from (the last committed K)
//! RUN/interactions/                the learner's rollouts, a Minari dataset
//! RUN/tb/events.out.tfevents.*     TensorBoard's curves (`tensorboard --logdir RUN`)
//! ```
//!
//! The layout is an expert's (`bco_rl::run`) with the learner's own files added. Every file is
//! written atomically, and `checkpoints/state.json` only after the rest of its iteration, so an
//! interrupted run resumes from its last finished iteration with nothing half-written.

use std::path::{Path, PathBuf};

use bco_demos::{Dataset, checksum};
use serde::{Deserialize, Serialize};

use bco_run::tensorboard::{Events, EventsCommitted};
use bco_run::{Reopen, RunCore, STATE, run_error};

use crate::Error;
use crate::algo::{Commit, Observer, State};
use crate::evaluation::IterationRecord;
use crate::learner::{Labels, Learner};
use crate::normalize::Normalization;
use crate::setup::Setup;
use bco_nn::Net;

/// An experiment's folder, open (and locked against a second process) while this lives.
#[derive(Debug)]
pub struct RunDir {
    pub path: PathBuf,
    _core: RunCore,
    /// TensorBoard's event file, written as the run commits.
    events: std::sync::Mutex<Events>,
}

/// `state.json`'s state: where to resume ([`bco_run::commit`] adds the SHA-256 of the resume
/// folder's nets, the learner's own state and `progress.csv`'s committed rows).
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Resume {
    next_iteration: usize,
    env_steps: usize,
    eval_steps: usize,
    /// Episodes of `interactions/` that belong to the committed iterations: a kill after the
    /// dataset was saved but before this file leaves more, which a resume drops.
    interaction_episodes: usize,
}

/// The folder of the nets a resume starts from, as of committed iteration `k`: written before
/// `state.json`, so that a kill between the two leaves the previous iteration's folder whole.
fn resume_dir(run: &RunDir, k: usize) -> PathBuf {
    run.path
        .join(bco_run::CHECKPOINTS)
        .join(format!("iteration-{k}"))
}

/// `summary.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Summary {
    pub algo: String,
    pub env: String,
    pub seed: u64,
    pub labeled: usize,
    /// The demonstrations the learner was given, labeled ones included.
    pub demonstrations: usize,
    pub iterations: usize,
    pub env_steps: usize,
    pub eval_steps: usize,
    pub normalization: Normalization,
    pub last: Option<IterationRecord>,
    pub best: Option<IterationRecord>,
    pub seconds: f64,
}

impl RunDir {
    pub fn progress_path(&self) -> PathBuf {
        self.path.join("progress.csv")
    }
    /// The commit record, in the checkpoint folder as an expert's is.
    fn state_path(&self) -> PathBuf {
        self.path.join(bco_run::CHECKPOINTS).join(STATE)
    }
    /// A network the run puts out (`policy`, `policy_best`, `inverse_model`), at the top of
    /// the run directory as an expert's policies are.
    pub fn output(&self, name: &str) -> PathBuf {
        self.path.join(format!("{name}.safetensors"))
    }
    fn interactions_path(&self) -> PathBuf {
        self.path.join("interactions")
    }

    /// Create `path` for `learner` with `setup`, or reopen it: a run directory with the same
    /// config resumes from its last finished iteration; one with another config is refused
    /// (the learner's growable keys aside: BCO*'s `max_iterations` may grow).
    /// `keys_of` gives the resume key and the comparable text ([`Setup::resume_key`],
    /// [`Setup::comparable`]) of the config a run directory holds.
    pub fn open(
        path: &Path,
        setup: &Setup,
        learner: &dyn Learner,
        keys_of: impl FnOnce(&str, &Path) -> Result<(String, String), Error>,
        demos: &Dataset,
    ) -> Result<(RunDir, Option<State>), Error> {
        let text = setup.config_toml(learner)?;
        let wanted = setup.resume_key(learner)?;
        let config_path = path.join(bco_run::CONFIG);
        let (core, opened) = RunCore::open(path, &text, "run", |existing| {
            let (key, same) = keys_of(existing, &config_path)?;
            if key != wanted {
                return Err(run_error(
                    path,
                    "holds a run with a different config (see its config.toml); use another --out, or the same config to resume it (BCO*'s max_iterations may grow)",
                ));
            }
            // More iterations: the run goes on, and its config says so from now on.
            Ok(if same == setup.comparable(learner)? {
                Reopen::Same
            } else {
                Reopen::Grown
            })
        })?;
        let run = RunDir {
            path: path.to_path_buf(),
            _core: core,
            events: std::sync::Mutex::new(Events::off()),
        };
        let resumed = match opened {
            bco_run::Opened::Fresh => None,
            bco_run::Opened::Existing => run.load_state(demos)?,
        };
        if setup.tensorboard {
            let events = match &resumed {
                Some((state, committed)) => {
                    Events::resume(path, committed.as_ref(), || Ok(state.records.clone()))?
                }
                None => Events::create(path)?,
            };
            *run.events() = events;
        }
        Ok((run, resumed.map(|(state, _)| state)))
    }

    fn events(&self) -> std::sync::MutexGuard<'_, Events> {
        // A poisoned lock only means a panic elsewhere; the file's state is whole.
        self.events.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The state after the last finished iteration, if any, and what its commit record keeps
    /// of the TensorBoard event file.
    fn load_state(
        &self,
        demos: &Dataset,
    ) -> Result<Option<(State, Option<EventsCommitted>)>, Error> {
        if self.path.join(STATE).exists() {
            return Err(run_error(
                &self.path,
                "holds state.json at its top, a layout this bco does not resume; choose another --out to start afresh",
            ));
        }
        let Some(record) =
            bco_run::commit::read::<Resume>(&self.state_path(), &self.path, "resume state")?
        else {
            return Ok(None);
        };
        let resume = record.state;
        if let Some(committed) = &record.progress {
            committed.keep(&self.progress_path(), &self.state_path())?;
        }
        let mut state = State::new(demos);
        state.next_iteration = resume.next_iteration;
        state.env_steps = resume.env_steps;
        state.eval_steps = resume.eval_steps;
        state.records = read_progress(&self.progress_path())?;
        state.records.truncate(resume.next_iteration);
        if state.records.len() != resume.next_iteration {
            return Err(run_error(
                &self.progress_path(),
                format!(
                    "has {} rows but state.json says {} iterations finished; the run directory is damaged",
                    state.records.len(),
                    resume.next_iteration
                ),
            ));
        }
        // The nets of the last committed iteration (a run without its folder: the checkpoints).
        let committed = resume
            .next_iteration
            .checked_sub(1)
            .map(|k| resume_dir(self, k))
            .filter(|d| d.is_dir());
        self.remove_uncommitted(resume.next_iteration);
        let load = |name: &str| -> Result<Option<Net>, Error> {
            let p = match &committed {
                Some(dir) => dir.join(format!("{name}.safetensors")),
                None => self.output(name),
            };
            let loaded = p.exists().then(|| Net::load(&p)).transpose()?;
            Ok(loaded.map(|(net, _)| net))
        };
        state.policy = load("policy")?;
        state.inverse = load("inverse_model")?;
        // The best policy is not a resume's input, but a damaged one would stay: say so now.
        let best = self.output("policy_best");
        if best.exists() {
            Net::load(&best).map_err(|e| {
                run_error(
                    &best,
                    format!("is damaged ({e}); restore it from a backup, or delete it to go on without it (the run writes a new one at its next best iteration)"),
                )
            })?;
        }
        // A save of the dataset killed between its two renames leaves only `.data.old`; the
        // load puts it back.
        let interactions = self.interactions_path();
        let saved = interactions.join(bco_demos::minari::DATA_DIR).exists()
            || interactions.join(bco_demos::minari::OLD_DIR).exists();
        if saved {
            state.interactions = bco_demos::minari::load(&interactions)?;
            let n = resume.interaction_episodes;
            if state.interactions.episodes.len() < n {
                return Err(run_error(
                    &interactions,
                    format!(
                        "holds {} episodes but state.json says {n}; the run directory is damaged",
                        state.interactions.episodes.len()
                    ),
                ));
            }
            // Rollouts saved by an iteration that was not committed: it runs again.
            state.interactions.episodes.truncate(n);
        }
        Ok(Some((state, record.tensorboard)))
    }

    /// Remove every resume folder but the committed iteration's: later ones were written by
    /// an iteration a kill stopped before its commit, earlier ones by a kill right after it.
    /// The same for a learner's own state (`checkpoints/learner/iter-K/`, GAIL's and
    /// Value-DICE's).
    fn remove_uncommitted(&self, next_iteration: usize) {
        let checkpoints = self.path.join(bco_run::CHECKPOINTS);
        for (dir, prefix) in [
            (checkpoints.clone(), "iteration-"),
            (checkpoints.join("learner"), "iter-"),
        ] {
            let Ok(entries) = std::fs::read_dir(dir) else {
                continue;
            };
            for entry in entries.flatten() {
                let name = entry.file_name().to_string_lossy().into_owned();
                let k = name
                    .strip_prefix(prefix)
                    .and_then(|k| k.parse::<usize>().ok());
                if k.is_some_and(|k| k + 1 != next_iteration) {
                    let _ = std::fs::remove_dir_all(entry.path());
                }
            }
        }
    }

    /// What the learner commits its iterations to: it persists each, then tells `inner`.
    pub fn observer<'a>(
        &'a self,
        inner: &'a mut dyn Observer,
        setup: &'a Setup,
        learner: &'a dyn Learner,
    ) -> Persist<'a> {
        Persist {
            run: self,
            inner,
            setup,
            algo: learner.name(),
            failed: None,
        }
    }

    /// Write `summary.json`; `demonstrations` is how many the learner was given (the
    /// dataset's episodes, or the first `setup.demonstrations` of them).
    pub fn write_summary(
        &self,
        setup: &Setup,
        demonstrations: usize,
        learner: &dyn Learner,
        normalization: &Normalization,
        state: &State,
    ) -> Result<Summary, Error> {
        let summary = Summary {
            algo: learner.name().to_string(),
            env: setup.env.clone(),
            seed: setup.seed,
            labeled: match learner.labels() {
                Labels::Unused => 0,
                Labels::Required | Labels::Optional => setup.labeled,
            },
            demonstrations,
            iterations: state.records.len(),
            env_steps: state.env_steps,
            eval_steps: state.eval_steps,
            normalization: normalization.clone(),
            last: state.records.last().cloned(),
            best: state.best().cloned(),
            seconds: state.records.iter().map(|r| r.seconds).sum(),
        };
        let path = self.path.join("summary.json");
        let text = serde_json::to_string_pretty(&summary).map_err(|e| run_error(&path, e))?;
        bco_demos::atomic::write_bytes(&path, text.as_bytes())?;
        Ok(summary)
    }
}

/// Read `progress.csv` ([`bco_run::progress`]: the shared columns by name, the others as the
/// learner's metrics).
pub fn read_progress(path: &Path) -> Result<Vec<IterationRecord>, Error> {
    bco_run::progress::read(path)
}

/// Write `progress.csv` whole (atomically; [`bco_run::progress`]); returns what was written.
pub fn write_progress(path: &Path, records: &[IterationRecord]) -> Result<Vec<u8>, Error> {
    bco_run::progress::write(path, records)
}

/// Persists each iteration in the run directory, then tells the inner observer.
pub struct Persist<'a> {
    run: &'a RunDir,
    inner: &'a mut dyn Observer,
    setup: &'a Setup,
    algo: &'a str,
    /// A TensorBoard write that failed between two commits, raised at the next.
    failed: Option<Error>,
}

impl Commit for Persist<'_> {
    fn iteration_done(&mut self, state: &State) -> Result<(), Error> {
        if let Some(e) = self.failed.take() {
            return Err(e);
        }
        let run = self.run;
        let iteration = state.next_iteration.saturating_sub(1);
        let demos = &state.interactions;
        let meta = |role: &str| {
            serde_json::json!({
                "role": role,
                "env_id": self.setup.env,
                "observation_space": demos.observation_space,
                "action_space": demos.action_space,
                "algo": self.algo,
                "iteration": iteration,
                "seed": self.setup.seed,
            })
        };
        if let Some(p) = &state.policy {
            p.save(&run.output("policy"), &meta("policy"))?;
            if state.best().map(|b| b.iteration) == Some(iteration) {
                p.save(&run.output("policy_best"), &meta("policy"))?;
            }
        }
        if let Some(m) = &state.inverse {
            m.save(&run.output("inverse_model"), &meta("inverse_model"))?;
        }
        if !state.interactions.episodes.is_empty() {
            bco_demos::minari::save(&state.interactions, &run.interactions_path())?;
        }
        // What the next iteration starts from, in a folder of this iteration's own.
        let resume_from = resume_dir(run, iteration);
        for (name, net) in [("policy", &state.policy), ("inverse_model", &state.inverse)] {
            if let Some(net) = net {
                net.save(
                    &resume_from.join(format!("{name}.safetensors")),
                    &meta(name),
                )?;
            }
        }
        let progress = write_progress(&run.progress_path(), &state.records)?;
        let tensorboard = {
            let mut events = run.events();
            if let Some(record) = state.records.last() {
                events.row(record)?;
            }
            events.commit()?
        };
        let resume_files = [
            checksum::files_under(&run.path, &format!("checkpoints/iteration-{iteration}")),
            checksum::files_under(&run.path, &format!("checkpoints/learner/iter-{iteration}")),
        ];
        // The commit point: everything above is in place.
        let record = bco_run::commit::CommitRecord {
            state: Resume {
                next_iteration: state.next_iteration,
                env_steps: state.env_steps,
                eval_steps: state.eval_steps,
                interaction_episodes: state.interactions.episodes.len(),
            },
            files: checksum::manifest(&run.path, resume_files.into_iter().flatten())?,
            progress: Some(bco_run::commit::Committed::of_written(&progress)),
            tensorboard,
        };
        bco_run::commit::write(&run.state_path(), &record)?;
        if let Some(previous) = iteration.checked_sub(1) {
            let _ = std::fs::remove_dir_all(resume_dir(run, previous));
        }
        match state.records.last() {
            Some(record) => self.inner.committed(record),
            None => Ok(()),
        }
    }
}

impl Observer for Persist<'_> {
    fn status(&mut self, message: &str) {
        self.inner.status(message)
    }

    fn epoch(&mut self, what: &str, progress: &bco_nn::EpochProgress) {
        let written = self
            .run
            .events()
            .epoch(what, progress.train_loss, progress.val_loss);
        if let Err(e) = written {
            self.failed.get_or_insert(e);
        }
        self.inner.epoch(what, progress)
    }

    fn steps(&mut self, done: u64, total: u64) {
        self.inner.steps(done, total)
    }

    fn interrupted(&mut self) -> bool {
        self.inner.interrupted()
    }
}
