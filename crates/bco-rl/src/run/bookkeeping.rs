//! The bookkeeping both training loops share, and what it needs of a learner.

use std::path::Path;
use std::time::Instant;

use bco_envs::EnvRng;

use super::{ExpertRun, ExpertSummary, LoopState};
use crate::{Error, Observer, ReplayBuffer};
use bco_nn::Net;

/// What the expert run needs of an expert learner (SAC, DQN; PPO with its workers); the
/// imitation learners have their own trait, `bco::learner::Learner`.
pub trait ExpertLearner {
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
        learner: &impl ExpertLearner,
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
            bco_run::progress::append(&self.run.progress_path(), &row)?;
            self.run.events().row(&row)?;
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
        learner: &impl ExpertLearner,
        buffer: Option<&ReplayBuffer>,
    ) -> Result<(), Error> {
        let every = self.run.config.checkpoint_freq;
        state.seconds = self.seconds();
        state.set_rng(rng);
        // Saved with the next one's step: a run resumed from this checkpoint takes its next
        // checkpoint where the uninterrupted run does (not again at the next episode end).
        state.next_checkpoint = (state.env_steps / every + 1) * every;
        self.run.save_checkpoint(learner, buffer, state)?;
        self.observer
            .status(&format!("checkpoint at step {}", state.env_steps));
        Ok(())
    }

    /// The end of training: the final actor, its evaluation, `summary.json`.
    pub fn finish(
        self,
        state: &mut LoopState,
        learner: &impl ExpertLearner,
    ) -> Result<ExpertSummary, Error> {
        state.seconds = self.seconds();
        self.run.finish(&learner.policy()?, state)
    }
}
