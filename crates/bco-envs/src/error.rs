//! Errors an environment reports: each names the problem and what to do about it.

/// What went wrong when making, stepping or setting an environment.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum EnvError {
    #[error("unknown environment id `{id}`; known ids: {}", known.join(", "))]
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
}
