//! Where each run of a sweep stands, from its run directory (and, for Slurm, the queue).

use std::path::{Path, PathBuf};

use bco::experiment::ExperimentConfig;
use bco::learner::Budget;

use crate::plan::{PlannedRun, comparable};
use crate::{Plan, SweepError};

/// What a run directory says about a planned run.
#[derive(Clone, Debug, PartialEq)]
pub enum Local {
    /// Finished with the planned config (`summary.json` written): never redone.
    Done,
    /// Begun: this many iterations committed (0: nothing yet); running it resumes.
    Partial(usize),
    /// Not begun.
    Fresh,
    /// Holds another config: running it is refused.
    Conflict(String),
}

/// A run's state for `bco sweep status`.
#[derive(Clone, Debug, PartialEq)]
pub enum State {
    Done,
    Running,
    Pending,
    /// With the last error line (a local run's error, a Slurm task's log).
    Failed(String),
    Conflict(String),
}

impl State {
    pub fn word(&self) -> &'static str {
        match self {
            State::Done => "done",
            State::Running => "running",
            State::Pending => "pending",
            State::Failed(_) => "failed",
            State::Conflict(_) => "conflict",
        }
    }
}

/// The run directory's state for `run`.
pub fn local(run: &PlannedRun) -> Local {
    let config_path = run.dir.join("config.toml");
    let Ok(text) = std::fs::read_to_string(&config_path) else {
        return Local::Fresh;
    };
    let existing = match ExperimentConfig::from_toml(&text, &config_path) {
        Ok(c) => c,
        Err(e) => return Local::Conflict(e.to_string()),
    };
    let iterations = bco::run::read_progress(&run.dir.join("progress.csv"))
        .map(|r| r.len())
        .unwrap_or(0);
    let wanted = comparable(&run.config);
    if comparable(&existing) == wanted {
        return if run.dir.join("summary.json").exists() {
            Local::Done
        } else {
            Local::Partial(iterations)
        };
    }
    // A growable budget (BCO*'s max_iterations) that grows: the run goes on.
    if let (Some(Budget::Iterations(old)), Some(Budget::Iterations(new))) =
        (existing.learner().budget(), run.config.learner().budget())
        && old < new
    {
        let mut grown = existing.clone();
        if grown.set_budget(Budget::Iterations(new)).is_ok() && comparable(&grown) == wanted {
            return Local::Partial(iterations);
        }
    }
    Local::Conflict(format!(
        "{} holds a run of another config: remove it, or change the sweep's root",
        run.dir.display()
    ))
}

/// Where a failed local run's error is kept (removed when the run succeeds).
pub fn error_file(plan: &Plan, run: &PlannedRun) -> PathBuf {
    plan.sweep_dir()
        .join("errors")
        .join(format!("{}.txt", run.name.replace('/', "__")))
}

/// The last non-empty line of a text file.
pub fn last_line(path: &Path) -> Option<String> {
    let text = std::fs::read_to_string(path).ok()?;
    text.lines()
        .rev()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .map(String::from)
}

/// Every run's state: the run directory first (done, conflict), then the Slurm queue for
/// runs submitted (see [`crate::slurm::queue_states`]), then whether a process holds the run
/// directory's lock (running here), then a local run's recorded error.
pub fn states(plan: &Plan) -> Result<Vec<(State, Local)>, SweepError> {
    let queue = crate::slurm::queue_states(plan)?;
    Ok(plan
        .runs
        .iter()
        .map(|run| {
            let local = local(run);
            let state = match &local {
                Local::Done => State::Done,
                Local::Conflict(why) => State::Conflict(why.clone()),
                Local::Partial(_) | Local::Fresh => match queue.get(&run.index) {
                    Some(s) => s.clone(),
                    // A local `bco sweep run` (or a `bco run` of its own) holds the folder.
                    None if bco_run::in_use(&run.dir).is_some() => State::Running,
                    None => match last_line(&error_file(plan, run)) {
                        Some(line) => State::Failed(line),
                        None => State::Pending,
                    },
                },
            };
            (state, local)
        })
        .collect())
}
