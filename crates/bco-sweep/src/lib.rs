//! Sweeps: a grid of experiments from one TOML file (base configs, axes to cross, shared
//! inputs made once, an output root), planned into runs whose directories follow from their
//! coordinates, and run the same way on one machine ([`local`]: N runs side by side) or on a
//! Slurm cluster ([`slurm`]: one array task per run), with their [`status`] and report.
//!
//! ```no_run
//! let plan = bco_sweep::Plan::load("sweeps/mountaincar.toml".as_ref())?;
//! for run in &plan.runs {
//!     println!("{} {}", run.index, run.dir.display());
//! }
//! # Ok::<(), bco_sweep::SweepError>(())
//! ```
//!
//! A run directory is a `bco run` run directory: a run interrupted anywhere resumes from its
//! last finished iteration, a finished one is skipped, and a directory holding another config
//! is refused, whichever machine runs it.

pub mod local;
pub mod plan;
pub mod slurm;
pub mod spec;
pub mod status;

pub use plan::{Plan, PlannedInput, PlannedRun};
pub use spec::SweepFile;

use std::path::PathBuf;

/// What can go wrong with a sweep: each names the file, the key or the run, and the fix.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("cannot read the sweep file {path}: {why}", path = .path.display())]
    Read { path: PathBuf, why: String },
    #[error("{path}: {why}", path = .path.display())]
    Invalid { path: PathBuf, why: String },
    #[error(transparent)]
    Bco(#[from] bco::Error),
    #[error(transparent)]
    Data(#[from] bco_demos::DataError),
    #[error(transparent)]
    Report(#[from] bco_report::ReportError),
    #[error("{0}")]
    Slurm(String),
    #[error("{path}: {why}", path = .path.display())]
    Io { path: PathBuf, why: String },
}

impl SweepError {
    pub(crate) fn invalid(path: &std::path::Path, why: impl std::fmt::Display) -> Self {
        Self::Invalid {
            path: path.to_path_buf(),
            why: why.to_string(),
        }
    }

    pub(crate) fn io(path: &std::path::Path, why: impl std::fmt::Display) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            why: why.to_string(),
        }
    }
}

/// The folder under the sweep's root that holds the sweep's own files: Slurm scripts, job
/// ids, logs, the errors of failed local runs.
pub const SWEEP_DIR: &str = "sweep";

/// What `bco sweep report` draws: the runs with at least one finished iteration (with
/// `finished_only`, the finished runs), loaded for `bco report` (in plan order;
/// `bco_report::group` groups them by experiment), the names of the runs not begun and of the
/// unfinished runs that `finished_only` leaves out, and the begun runs left out, with why.
pub struct ReportRuns {
    pub runs: Vec<bco_report::Run>,
    pub not_begun: Vec<String>,
    pub unfinished: Vec<String>,
    pub left_out: Vec<(PathBuf, String)>,
}

/// Sorts the plan's runs for `bco sweep report` (see [`ReportRuns`]).
pub fn report_runs(plan: &Plan, finished_only: bool) -> ReportRuns {
    let mut out = ReportRuns {
        runs: Vec::new(),
        not_begun: Vec::new(),
        unfinished: Vec::new(),
        left_out: Vec::new(),
    };
    for run in &plan.runs {
        // A run not begun has no config yet: one line for them all, not one each.
        if !run.dir.join("config.toml").exists() {
            out.not_begun.push(run.name.clone());
            continue;
        }
        // A begun run's partial curve would be mixed into its group's means.
        if finished_only && !status::finished(&run.dir) {
            out.unfinished.push(run.name.clone());
            continue;
        }
        match bco_report::Run::load(&run.dir) {
            Ok(r) => out.runs.push(r),
            Err(e) => out.left_out.push((run.dir.clone(), e.to_string())),
        }
    }
    out
}

/// Every run's state: the run directory first (done, conflict), then the Slurm queue for
/// runs submitted (see [`slurm::queue_states`]), then whether a process holds the run
/// directory's lock (running here), then a local run's recorded error.
pub fn states(plan: &Plan) -> Result<Vec<(status::State, status::Local)>, SweepError> {
    let queue = slurm::queue_states(plan)?;
    Ok(plan
        .runs
        .iter()
        .map(|run| {
            let local = status::local(run);
            let state = match &local {
                status::Local::Done => status::State::Done,
                status::Local::Conflict(why) => status::State::Conflict(why.clone()),
                status::Local::Partial(_) | status::Local::Fresh => match queue.get(&run.index) {
                    Some(s) => s.clone(),
                    // A local `bco sweep run` (or a `bco run` of its own) holds the folder.
                    None if bco_run::in_use(&run.dir).is_some() => status::State::Running,
                    None => match status::last_line(&status::error_file(plan, run)) {
                        Some(line) => status::State::Failed(line),
                        None => status::State::Pending,
                    },
                },
            };
            (state, local)
        })
        .collect())
}
