//! Errors about demonstrations and their files, each naming the problem and the fix.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{path}: no dataset here ({why}); make one with `bco demos collect --out {path}`", path = path.display())]
    NotFound { path: PathBuf, why: String },

    #[error("{path}: unreadable or corrupt dataset: {why}", path = path.display())]
    Corrupt { path: PathBuf, why: String },

    #[error("{path}: damaged: {why}", path = path.display())]
    Damaged { path: PathBuf, why: String },

    #[error("{path}: could not write: {why}", path = path.display())]
    Write { path: PathBuf, why: String },

    /// A count past one of bco's bounds: the message names the bound and what to do.
    #[error("{0}")]
    Limit(String),

    #[error("episode {episode}: {what}")]
    Inconsistent { episode: usize, what: String },

    #[error(
        "episode {episode}, step {step}: {field} contain NaN or infinity; regenerate or clean the dataset"
    )]
    NonFinite {
        episode: usize,
        step: usize,
        field: &'static str,
    },

    #[error("episode {episode} has no actions, but a labeled episode needs them")]
    MissingActions { episode: usize },

    #[error(
        "asked for {wanted} labeled episodes but the dataset has only {have}; use --labeled {have} or fewer, or collect more episodes"
    )]
    TooFewEpisodes { wanted: usize, have: usize },

    #[error(
        "the demonstrations' {what} is {dataset} but {env_id}'s is {env}: these demonstrations are not of this environment"
    )]
    EnvMismatch {
        what: String,
        dataset: String,
        env: String,
        env_id: String,
    },

    #[error(transparent)]
    Env(#[from] bco_envs::EnvError),
}
