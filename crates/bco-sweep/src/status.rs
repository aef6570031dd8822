//! Where each run of a sweep stands, from its run directory (and, for Slurm, the queue).

use std::path::{Path, PathBuf};

use bco::experiment::ExperimentConfig;
use bco::learner::Budget;

use crate::Plan;
use crate::plan::{PlannedRun, comparable};

/// What a run directory says about a planned run.
#[derive(Clone, Debug, PartialEq)]
pub enum Local {
    /// Finished with the planned config (`summary.json` written): never redone.
    Done,
    /// Begun (None: no iteration committed yet); running it resumes.
    Partial(Option<RunProgress>),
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
    let wanted = comparable(&run.config);
    if comparable(&existing) == wanted {
        return if finished(&run.dir) {
            Local::Done
        } else {
            Local::Partial(progress(run))
        };
    }
    // A growable budget (BCO*'s max_iterations) that grows: the run goes on.
    if let (Some(Budget::Iterations(old)), Some(Budget::Iterations(new))) =
        (existing.learner().budget(), run.config.learner().budget())
        && old < new
    {
        let mut grown = existing.clone();
        if grown
            .learner_mut()
            .set_budget(Budget::Iterations(new))
            .is_ok()
            && comparable(&grown) == wanted
        {
            return Local::Partial(progress(run));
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

/// Whether the run in `dir` finished: it writes `summary.json` last (`bco sweep status`'s
/// "done", when its config is the planned one).
pub fn finished(dir: &Path) -> bool {
    dir.join("summary.json").exists()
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

/// How far a begun run is, from its `progress.csv` and its planned budget.
#[derive(Clone, Debug, PartialEq)]
pub struct RunProgress {
    /// Iterations committed (iteration 0 included).
    pub iterations: usize,
    /// Env steps at the last committed iteration, and the budget's, for step budgets.
    pub env_steps: Option<(usize, usize)>,
    /// The last committed iteration and the budget's, for iteration budgets.
    pub of_iterations: Option<(usize, usize)>,
    /// Seconds spent on the committed iterations.
    pub seconds: f64,
}

impl RunProgress {
    /// The fraction of the budget done, where the budget says it.
    pub fn fraction(&self) -> Option<f64> {
        let (done, all) = self.env_steps.or(self.of_iterations)?;
        (all > 0).then(|| done as f64 / all as f64)
    }

    /// The time the rest should take at the pace so far (None before any of the budget is
    /// done). A guess: BCO\*'s iterations grow slower as its interactions grow.
    pub fn seconds_left(&self) -> Option<f64> {
        let f = self.fraction()?;
        (f > 0.0).then(|| self.seconds * (1.0 - f).max(0.0) / f)
    }

    /// One line for `bco sweep status`.
    pub fn describe(&self) -> String {
        let mut text = match (self.env_steps, self.of_iterations) {
            (Some((done, all)), _) => format!("{done} of {all} env steps"),
            (None, Some((done, all))) => format!("iteration {done} of {all}"),
            (None, None) => format!("{} committed", counted(self.iterations, "iteration")),
        };
        text.push_str(&format!(", {} so far", duration(self.seconds)));
        if let Some(left) = self.seconds_left() {
            text.push_str(&format!(", about {} left", duration(left)));
        }
        text
    }
}

/// A begun run's progress (None when nothing is committed yet). Read only for begun runs:
/// `status` of a large, mostly finished sweep reads no `progress.csv` of a finished run.
fn progress(run: &PlannedRun) -> Option<RunProgress> {
    let rows = bco::run::read_progress(&run.dir.join("progress.csv")).ok()?;
    let last = rows.last()?;
    let (mut env_steps, mut of_iterations) = (None, None);
    match run.config.learner().budget() {
        Some(Budget::EnvSteps(all)) => env_steps = Some((last.env_steps, all)),
        Some(Budget::Iterations(all)) => of_iterations = Some((last.iteration, all)),
        None => {}
    }
    Some(RunProgress {
        iterations: rows.len(),
        env_steps,
        of_iterations,
        seconds: rows.iter().map(|r| r.seconds).sum(),
    })
}

/// `n` of `noun`, singular for one: "1 row", "45 rows".
pub fn counted(n: usize, noun: &str) -> String {
    if n == 1 {
        format!("1 {noun}")
    } else {
        format!("{n} {noun}s")
    }
}

/// Seconds as indicatif shows elapsed time (`01:05:30`), as the sweep's progress bar does.
fn duration(seconds: f64) -> String {
    indicatif::FormattedDuration(std::time::Duration::from_secs_f64(seconds.max(0.0).round()))
        .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(env_steps: Option<(usize, usize)>, of_iterations: Option<(usize, usize)>) -> RunProgress {
        RunProgress {
            iterations: 3,
            env_steps,
            of_iterations,
            seconds: 600.0,
        }
    }

    #[test]
    fn the_time_left_follows_the_pace_so_far() {
        let steps = at(Some((20_000, 100_000)), None);
        assert_eq!(steps.seconds_left(), Some(2400.0));
        assert_eq!(
            steps.describe(),
            "20000 of 100000 env steps, 00:10:00 so far, about 00:40:00 left"
        );
        let iterations = at(None, Some((2, 10)));
        assert_eq!(iterations.seconds_left(), Some(2400.0));
        assert!(iterations.describe().starts_with("iteration 2 of 10, "));
        // Iteration 0 only (BCO*'s first policy): no pace yet, no guess.
        let first = at(None, Some((0, 10)));
        assert_eq!(first.seconds_left(), None);
        assert_eq!(first.describe(), "iteration 0 of 10, 00:10:00 so far");
        let unbounded = at(None, None);
        assert_eq!(
            unbounded.describe(),
            "3 iterations committed, 00:10:00 so far"
        );
        assert_eq!(duration(3.0 * 3600.0 + 5.0 * 60.0 + 30.0), "03:05:30");
    }
}
