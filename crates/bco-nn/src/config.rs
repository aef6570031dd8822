//! What a fit is asked for and what it reports: [`NetConfig`] (the paper's defaults) with the
//! bounds every net of bco has, the [`Targets`], the [`FitReport`].

use serde::{Deserialize, Serialize};

use crate::NnError;
use crate::mlp::Head;

/// Hyperparameters of [`Net::fit`]. The defaults are the paper's (Robertson & Walter 2020,
/// following Torabi et al.'s BCO): two hidden layers of 300 and 200 ReLU units, Adam at 1e-3,
/// minibatches of 128.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetConfig {
    /// Widths of the ReLU hidden layers; empty = a linear model.
    pub hidden: Vec<usize>,
    /// Adam's learning rate (betas 0.9, 0.999 and epsilon 1e-8, as PyTorch's defaults).
    pub learning_rate: f64,
    pub batch_size: usize,
    /// Fraction of the samples held out, at random, for validation (in `[0, 1)`). The weights
    /// of the lowest validation loss are kept. 0, or fewer than [`MIN_SAMPLES_FOR_VALIDATION`]
    /// samples, trains on everything for `max_epochs` and keeps the last weights.
    pub validation_fraction: f64,
    pub max_epochs: usize,
    /// Stop once the validation loss has not improved by more than `min_delta` for this many
    /// epochs in a row (0 acts as 1: stop at the first epoch without improvement).
    pub patience: usize,
    /// The smallest drop of the validation loss that resets the patience count (as Keras'
    /// `EarlyStopping(min_delta)`): without it, a loss creeping from 1e-7 to 1e-8 keeps a
    /// converged fit running to `max_epochs`. The best weights are kept whatever the drop.
    pub min_delta: f64,
    /// The burn device to train on; see [`select_device`].
    pub device: String,
}

impl Default for NetConfig {
    fn default() -> Self {
        Self {
            hidden: vec![300, 200],
            learning_rate: 1e-3,
            batch_size: 128,
            validation_fraction: 0.3,
            max_epochs: 500,
            patience: 20,
            min_delta: 1e-4,
            device: "cpu".to_string(),
        }
    }
}

/// The largest minibatch a config may ask for: a fit holds a batch's activations and
/// gradients for every layer, and a million rows is past any use a batch has here.
pub const MAX_BATCH_SIZE: usize = 1 << 20;

/// The most hidden activations one minibatch may hold (batch size times hidden units): 2 GiB of
/// `f32` activations, as much again of gradients.
pub const MAX_BATCH_ACTIVATIONS: usize = 1 << 29;

/// The most epochs a fit may be asked for.
pub const MAX_EPOCHS: usize = 1_000_000;

/// The widest hidden layer a config may ask for.
pub const MAX_HIDDEN_WIDTH: usize = 65_536;

/// The most hidden layers a config may ask for.
pub const MAX_HIDDEN_LAYERS: usize = 256;

/// The most weights between hidden layers (the sum of `hidden[k] * hidden[k + 1]`, biases
/// aside): 2^28, a gigabyte of float32 before Adam's two moments.
pub const MAX_HIDDEN_PARAMETERS: usize = 1 << 28;

/// Check hidden-layer widths, `key` naming them in errors (`hidden`, `disc_hidden`): none 0,
/// none above [`MAX_HIDDEN_WIDTH`], at most [`MAX_HIDDEN_LAYERS`] of them and at most
/// [`MAX_HIDDEN_PARAMETERS`] weights between them (a width of `u64::MAX` would otherwise
/// overflow the allocation of its weights). An empty list (a linear model) passes.
pub fn check_hidden(key: &str, hidden: &[usize]) -> Result<(), String> {
    if let Some(k) = hidden.iter().position(|&h| h == 0) {
        return Err(format!(
            "{key}[{k}] has width 0 ({key} = {hidden:?}); use an empty list for a linear model"
        ));
    }
    if let Some((k, h)) = hidden
        .iter()
        .enumerate()
        .find(|(_, h)| **h > MAX_HIDDEN_WIDTH)
    {
        return Err(format!(
            "{key}[{k}] = {h} is wider than the {MAX_HIDDEN_WIDTH} units a hidden layer may have"
        ));
    }
    if hidden.len() > MAX_HIDDEN_LAYERS {
        return Err(format!(
            "{key} has {} layers, more than {MAX_HIDDEN_LAYERS}",
            hidden.len()
        ));
    }
    // Each product is below 2^32 (widths are at most 2^16), the sum of at most 256 of them
    // below 2^40: no overflow on 64-bit targets; saturating for others.
    let weights = hidden
        .windows(2)
        .map(|w| w[0].saturating_mul(w[1]))
        .fold(0usize, usize::saturating_add);
    if weights > MAX_HIDDEN_PARAMETERS {
        return Err(format!(
            "{key} = {hidden:?} has {weights} weights between its hidden layers, more than \
             {MAX_HIDDEN_PARAMETERS}; use narrower or fewer layers"
        ));
    }
    Ok(())
}

/// Below this many samples there is no validation split (see
/// [`NetConfig::validation_fraction`]).
pub const MIN_SAMPLES_FOR_VALIDATION: usize = 10;

impl NetConfig {
    /// Check the hyperparameters (the device name is checked when training starts);
    /// `section` is where a config file holds them (`bco_star.policy_net`), which the error
    /// names.
    pub fn validate(&self, section: &str) -> Result<(), NnError> {
        self.check()
            .map_err(|why| NnError::BadConfig(format!("[{section}] {why}")))
    }

    pub(crate) fn check(&self) -> Result<(), String> {
        if !(1..=MAX_BATCH_SIZE).contains(&self.batch_size) {
            return Err(format!(
                "batch_size = {} is outside 1 ..= {MAX_BATCH_SIZE}",
                self.batch_size
            ));
        }
        // No epochs is a fit that keeps the initial weights (what a best epoch of 0 means).
        if self.max_epochs > MAX_EPOCHS {
            return Err(format!(
                "max_epochs = {} is past {MAX_EPOCHS}",
                self.max_epochs
            ));
        }
        if !(self.validation_fraction >= 0.0 && self.validation_fraction < 1.0) {
            return Err(format!(
                "validation_fraction must lie in [0, 1), got {:?}",
                self.validation_fraction
            ));
        }
        if !(self.min_delta >= 0.0 && self.min_delta.is_finite()) {
            return Err(format!(
                "min_delta must be >= 0 and finite, got {:?}",
                self.min_delta
            ));
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return Err(format!(
                "learning_rate must be positive and finite, got {:?}",
                self.learning_rate
            ));
        }
        check_hidden("hidden", &self.hidden)?;
        let units = self.hidden.iter().sum::<usize>().max(1);
        let activations = self.batch_size.saturating_mul(units);
        if activations > MAX_BATCH_ACTIVATIONS {
            return Err(format!(
                "batch_size = {} with {units} hidden units holds {activations} activations a \
                 batch, past the limit of {MAX_BATCH_ACTIVATIONS} (a fit keeps them and their \
                 gradients: 4 GiB); ask for a smaller batch or narrower layers",
                self.batch_size,
            ));
        }
        Ok(())
    }
}

/// What a network is trained to output.
#[derive(Clone, Debug, PartialEq)]
pub enum Targets {
    /// Class labels in `0..n`, one per sample: a softmax classifier, cross-entropy loss.
    Discrete { n: usize, labels: Vec<usize> },
    /// `dim` values per sample (`values` is `[samples][dim]`): a regressor, mean squared error
    /// on the values as given; predictions are clipped to `[low, high]`.
    Continuous {
        dim: usize,
        values: Vec<f32>,
        low: Vec<f32>,
        high: Vec<f32>,
    },
}

impl Targets {
    /// The head, after checking the targets' own consistency.
    pub(crate) fn head(&self) -> Result<Head, NnError> {
        let bad = |s: String| Err(NnError::BadTargets(s));
        match self {
            Targets::Discrete { n, .. } => {
                if *n == 0 {
                    return bad("a discrete head needs at least 1 class, got n = 0".into());
                }
                Ok(Head::Discrete { n: *n })
            }
            Targets::Continuous { dim, low, high, .. } => {
                if *dim == 0 {
                    return bad("a continuous head needs at least 1 output, got dim = 0".into());
                }
                if low.len() != *dim || high.len() != *dim {
                    return bad(format!(
                        "bounds have {} (low) and {} (high) values for dim = {dim}",
                        low.len(),
                        high.len()
                    ));
                }
                check_bounds(low, high).map_err(NnError::BadTargets)?;
                Ok(Head::Continuous {
                    dim: *dim,
                    low: low.clone(),
                    high: high.clone(),
                })
            }
        }
    }

    /// The number of samples; an error where the values are not whole rows.
    pub(crate) fn samples(&self) -> Result<usize, NnError> {
        match self {
            Targets::Discrete { labels, .. } => Ok(labels.len()),
            Targets::Continuous { dim, values, .. } if values.len().is_multiple_of(*dim) => {
                Ok(values.len() / dim)
            }
            Targets::Continuous { dim, values, .. } => Err(NnError::BadTargets(format!(
                "{} target values are not a whole number of rows of dim {dim}",
                values.len()
            ))),
        }
    }

    /// Targets as float rows: one-hot for labels, the values for a regression.
    pub(crate) fn rows(&self) -> Vec<f32> {
        match self {
            Targets::Discrete { n, labels } => {
                let mut y = vec![0f32; labels.len() * n];
                for (row, &l) in y.chunks_exact_mut(*n).zip(labels) {
                    row[l] = 1.0;
                }
                y
            }
            Targets::Continuous { values, .. } => values.clone(),
        }
    }
}

/// An error naming the first output whose bounds hold a NaN or are the wrong way round.
pub(crate) fn check_bounds(low: &[f32], high: &[f32]) -> Result<(), String> {
    for (k, (&lo, &hi)) in low.iter().zip(high).enumerate() {
        if lo.is_nan() || hi.is_nan() || lo > hi {
            return Err(format!("bounds of output {k} are [{lo}, {hi}]"));
        }
    }
    Ok(())
}

/// How a [`Net::fit`] went.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FitReport {
    /// Epochs trained (at most `max_epochs`).
    pub epochs: usize,
    /// The epoch whose weights were kept: 0 = the initial weights (nothing improved on them),
    /// `epochs` when there is no validation split.
    pub best_epoch: usize,
    /// Validation loss of the kept weights; `None` without a validation split.
    pub best_val_loss: Option<f64>,
    /// Mean training loss over the last epoch; `None` if no epoch ran.
    pub final_train_loss: Option<f64>,
    /// Training stopped because of `patience`, before `max_epochs`.
    pub stopped_early: bool,
    pub train_samples: usize,
    pub val_samples: usize,
    /// Validation loss before training (index 0) and after each epoch; empty without a
    /// validation split.
    pub val_losses: Vec<f64>,
    /// Mean training loss of each epoch (over the minibatches as they were trained).
    pub train_losses: Vec<f64>,
    /// With a consistency loss ([`crate::consistency`]): its mean over each epoch's unlabeled
    /// rows, unweighted; empty without.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub consistency_losses: Vec<f64>,
}

/// Where a [`Net::fit_observed`] is, after an epoch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpochProgress {
    pub epoch: usize,
    pub max_epochs: usize,
    pub train_loss: f64,
    pub val_loss: Option<f64>,
}
