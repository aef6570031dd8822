//! Errors of the networks, each naming the problem (and, where there is one, the fix).

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum NnError {
    #[error("no training data: at least one sample is needed")]
    EmptyData,

    #[error("input dimension must be at least 1, got 0")]
    ZeroInputDim,

    #[error("{len} input values are not a whole number of samples of dimension {in_dim}")]
    InputLength { len: usize, in_dim: usize },

    #[error("{inputs} input samples but {targets} targets")]
    TargetCount { inputs: usize, targets: usize },

    #[error("{what} of sample {sample}, component {component}, is {value} (NaN or infinite)")]
    NonFinite {
        what: &'static str,
        sample: usize,
        component: usize,
        value: f32,
    },

    #[error("label {label} of sample {sample} is out of range for {n} classes")]
    LabelOutOfRange {
        sample: usize,
        label: usize,
        n: usize,
    },

    #[error("bad targets: {0}")]
    BadTargets(String),

    #[error("bad network config: {0}")]
    BadConfig(String),

    #[error("bad consistency loss: {0}")]
    BadConsistency(String),

    #[error("cannot warm-start from this network: {0}")]
    InitMismatch(String),

    #[error("unknown device {name:?}; available in this build: {available}")]
    UnknownDevice { name: String, available: String },

    #[error("training backend failed: {0}")]
    Backend(String),

    #[error("{path}: could not read network: {why}", path = path.display())]
    Read { path: PathBuf, why: String },

    #[error("{path}: not a valid bco network file: {why}", path = path.display())]
    Corrupt { path: PathBuf, why: String },

    #[error("{path}: not a usable optimizer state: {why}", path = path.display())]
    OptimizerState { path: PathBuf, why: String },

    #[error("{path}: could not write network: {why}", path = path.display())]
    Write { path: PathBuf, why: String },

    #[error(
        "{path}: not written: the network's {tensor} holds {value} at index {index}: its \
         training diverged; lower the learning rate or the loss coefficients (ent_coef, \
         vf_coef, ...). What the run committed before is kept",
        path = path.display()
    )]
    Diverged {
        path: PathBuf,
        tensor: String,
        index: usize,
        value: f32,
    },
}

/// An [`NnError::NonFinite`] naming `what` at the first NaN or infinite value of `values`
/// (`[samples][dim]`), if there is one.
pub(crate) fn check_finite(what: &'static str, values: &[f32], dim: usize) -> Result<(), NnError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(NnError::NonFinite {
            what,
            sample: i / dim,
            component: i % dim,
            value: values[i],
        }),
        None => Ok(()),
    }
}
