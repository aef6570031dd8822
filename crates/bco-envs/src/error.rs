//! Errors an environment reports: each names the problem and what to do about it.

use std::fmt;
use std::sync::Arc;

/// What went wrong when making, stepping or setting an environment.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum EnvError {
    #[error(
        "unknown environment id `{id}`; known ids: {}; a Gymnasium env of your own is \
         `py:MODULE:ID` (bco imports MODULE, then makes ID)",
        known.join(", ")
    )]
    UnknownEnv { id: String, known: Vec<String> },

    #[error("environment `{id}` is not available in this build: {why}")]
    Unavailable { id: String, why: String },

    #[error("action {got} is outside Discrete({n}): use an integer in 0..{n}")]
    ActionOutOfRange { n: usize, got: i64 },

    #[error("{env} takes a {expected} action, got a {got} action")]
    WrongActionKind {
        env: String,
        expected: &'static str,
        got: &'static str,
    },

    #[error("{env} takes actions of length {expected}, got length {got}")]
    WrongActionDim {
        env: String,
        expected: usize,
        got: usize,
    },

    #[error("{env}'s state has {expected} values ({layout}), got {got}")]
    WrongStateLength {
        env: String,
        expected: usize,
        got: usize,
        layout: &'static str,
    },

    #[error("{env}'s state is given as {expected}")]
    WrongStateKind { env: String, expected: &'static str },

    #[error("{env}: step() called before reset(); call reset() (or set_state()) first")]
    ResetNeeded { env: String },

    /// What an env bco does not own raised (a Python exception inside a Gymnasium env),
    /// kept whole so that the Python package raises it again as itself; what it says is the
    /// source's (printed after this by an error chain, as the CLI prints).
    #[error("{env} raised an exception")]
    Foreign {
        env: String,
        #[source]
        error: ForeignError,
    },

    /// The env returned a NaN or an infinity, which no learner can use: the env's fault, said
    /// where it happened.
    #[error(
        "{env} returned a non-finite {what} ({value}) at step {step} of the episode reset with \
         seed {seed}; fix the env (a NaN or infinite reward or observation cannot be learned from)"
    )]
    NotFinite {
        env: String,
        what: &'static str,
        value: f64,
        step: usize,
        seed: u64,
    },

    /// The env cannot do what was asked of it, and why.
    #[error("{env} cannot {what}: {why}")]
    Unsupported {
        env: String,
        what: &'static str,
        why: String,
    },
}

/// An error from outside bco, shared so that [`EnvError`] stays `Clone`.
#[derive(Clone, Debug)]
pub struct ForeignError(pub Arc<dyn std::error::Error + Send + Sync>);

impl ForeignError {
    pub fn new(error: impl std::error::Error + Send + Sync + 'static) -> Self {
        Self(Arc::new(error))
    }
}

impl fmt::Display for ForeignError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

impl std::error::Error for ForeignError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.source()
    }
}

/// Two foreign errors are equal when they are the same error.
impl PartialEq for ForeignError {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}
