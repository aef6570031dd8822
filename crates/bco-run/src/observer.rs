//! The one observer of every training run: told what is happening (for progress bars and
//! logs), never needed for the results.

use bco_nn::EpochProgress;

use crate::Error;

/// A committed unit of a run's progress: a learner's finished iteration, a row of an expert
/// run's `progress.csv`.
pub trait Row {
    /// Environment steps the run had taken when this row was committed.
    fn env_steps(&self) -> u64;
    /// One line for a person: what the row says.
    fn describe(&self) -> String;
    /// The row itself, for an observer that knows its type (`ProgressRow`, `IterationRecord`).
    fn as_any(&self) -> &dyn std::any::Any;
}

/// What a training run reports as it goes. Every method has a default that does nothing.
/// `Send`, so that a run can move onto the pool of threads it installs.
pub trait Observer: Send {
    /// A row is committed to the run directory (it is on disk: a kill from here on resumes
    /// after it). An error stops the run (the tests use it to simulate an interruption).
    fn committed(&mut self, _row: &dyn Row) -> Result<(), Error> {
        Ok(())
    }
    /// What the run is doing now.
    fn status(&mut self, _message: &str) {}
    /// A network fit (`what`: "policy", "inverse dynamics model") finished an epoch.
    fn epoch(&mut self, _what: &str, _progress: &EpochProgress) {}
    /// Environment steps taken out of `total` (experts).
    fn steps(&mut self, _done: u64, _total: u64) {}
    /// Polled after every environment step of an expert run: `true` stops training at once
    /// with [`Error::Interrupted`] (as a killed process would; the run resumes from its last
    /// checkpoint).
    fn interrupted(&mut self) -> bool {
        false
    }
}

/// An observer that shows nothing.
pub struct Quiet;

impl Observer for Quiet {}
