//! Errors of the learners, each naming the problem and what to do.

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Nn(#[from] bco_nn::NnError),
    #[error(transparent)]
    Data(#[from] bco_demos::DataError),
    #[error(transparent)]
    Env(#[from] bco_envs::EnvError),
    #[error(transparent)]
    Policy(#[from] bco_demos::policy::PolicyError),
    #[error("interrupted at environment step {0}; run the same command again to resume")]
    Interrupted(u64),
    #[error("{path}: {why}", path = path.display())]
    Run {
        path: std::path::PathBuf,
        why: String,
    },
}
