//! Fitting a [`Net`] with burn: Adam on minibatches, a held-out validation split, early stopping
//! with the best weights kept.

use bco_envs::EnvRng;
use burn::module::{Module, Param, ParamId};
use burn::nn::Linear;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData, activation};
use rand::Rng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use super::cpu_fit::{CpuMlp, Loss};
use super::mlp::{Activation, Dense, Head, Net, Standardizer};
use super::{NnError, select_device};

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
    /// The threads a fit on the CPU device may use: `Some(1)` keeps it on the calling thread;
    /// `Some(n)` gives it a pool of `n`; `None` uses rayon's current pool (the global one, of
    /// all cores, unless called inside another). Its large products are split over them (see
    /// [`crate::cpu_fit`]), and the bits do not depend on the count, so config files do not
    /// hold it: `bco`'s `--threads` sets it with the rollouts' threads. Other devices ignore
    /// it.
    #[serde(skip)]
    pub threads: Option<usize>,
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
            threads: None,
        }
    }
}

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

    fn check(&self) -> Result<(), String> {
        let bad = |s: String| Err(s);
        if self.batch_size == 0 {
            return bad("batch_size must be at least 1".into());
        }
        if !(self.validation_fraction >= 0.0 && self.validation_fraction < 1.0) {
            return bad(format!(
                "validation_fraction must lie in [0, 1), got {}",
                self.validation_fraction
            ));
        }
        if !(self.min_delta >= 0.0 && self.min_delta.is_finite()) {
            return bad(format!(
                "min_delta must be >= 0 and finite, got {}",
                self.min_delta
            ));
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return bad(format!(
                "learning_rate must be positive and finite, got {}",
                self.learning_rate
            ));
        }
        check_hidden("hidden", &self.hidden)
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
    fn head(&self) -> Result<Head, NnError> {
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
                for (k, (&lo, &hi)) in low.iter().zip(high).enumerate() {
                    if lo.is_nan() || hi.is_nan() || lo > hi {
                        return bad(format!("bounds of output {k} are [{lo}, {hi}]"));
                    }
                }
                Ok(Head::Continuous {
                    dim: *dim,
                    low: low.clone(),
                    high: high.clone(),
                })
            }
        }
    }

    fn len(&self) -> Option<usize> {
        match self {
            Targets::Discrete { labels, .. } => Some(labels.len()),
            Targets::Continuous { dim, values, .. } => values
                .len()
                .is_multiple_of(*dim)
                .then_some(values.len() / dim),
        }
    }

    /// Targets as float rows: one-hot for labels, the values for a regression.
    fn rows(&self) -> Vec<f32> {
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

/// How a [`Net::fit`] went.
#[derive(Clone, Debug, PartialEq, Serialize)]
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
}

/// Where a [`Net::fit_observed`] is, after an epoch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpochProgress {
    pub epoch: usize,
    pub max_epochs: usize,
    pub train_loss: f64,
    pub val_loss: Option<f64>,
}

/// One layer's parameter gradients ([`BurnMlp::param_grads`]).
pub struct LayerGrads {
    pub weight: (ParamId, Tensor<2>),
    pub bias: Option<(ParamId, Tensor<1>)>,
}

impl LayerGrads {
    pub fn register_in(self, grads: &mut GradientsParams) {
        grads.register(self.weight.0, self.weight.1);
        if let Some((id, g)) = self.bias {
            grads.register(id, g);
        }
    }
}

/// The burn twin of [`Net`]'s layers, for training.
#[derive(Module, Debug)]
pub struct BurnMlp {
    layers: Vec<Linear>,
    #[module(skip)]
    activation: Activation,
}

impl BurnMlp {
    pub fn from_dense(layers: &[Dense], device: &Device) -> Self {
        let layers = layers
            .iter()
            .map(|l| Linear {
                weight: Param::from_data(
                    TensorData::new(l.w.clone(), [l.in_dim, l.out_dim]),
                    device,
                ),
                bias: Some(Param::from_data(
                    TensorData::new(l.b.clone(), [l.out_dim]),
                    device,
                )),
            })
            .collect();
        Self {
            layers,
            activation: Activation::Relu,
        }
    }

    /// As [`BurnMlp::from_dense`], with parameter ids `first_id, first_id + 1, ...` (weight,
    /// bias, layer by layer) instead of random ones, so that an optimizer state saved with one
    /// run's modules loads into another's (burn keys optimizer state by parameter id).
    pub fn from_dense_with_ids(layers: &[Dense], device: &Device, first_id: u64) -> Self {
        fn param<const D: usize>(data: TensorData, id: u64, device: &Device) -> Param<Tensor<D>> {
            let t = Tensor::from_data(data, device);
            let t = if device.is_autodiff() {
                t.require_grad()
            } else {
                t
            };
            Param::initialized(ParamId::from(id), t)
        }
        let layers = layers
            .iter()
            .enumerate()
            .map(|(k, l)| Linear {
                weight: param(
                    TensorData::new(l.w.clone(), [l.in_dim, l.out_dim]),
                    first_id + 2 * k as u64,
                    device,
                ),
                bias: Some(param(
                    TensorData::new(l.b.clone(), [l.out_dim]),
                    first_id + 2 * k as u64 + 1,
                    device,
                )),
            })
            .collect();
        Self {
            layers,
            activation: Activation::Relu,
        }
    }

    /// `self * (1 - tau) + source * tau`, parameter by parameter (a target network's Polyak
    /// update); both must have the same shape, and `source` is read without gradients.
    pub fn polyak(self, source: &BurnMlp, tau: f32) -> Self {
        // `consume`: a weight nobody else holds is updated in place.
        fn mix<const D: usize>(
            t: Param<Tensor<D>>,
            s: &Param<Tensor<D>>,
            tau: f32,
        ) -> Param<Tensor<D>> {
            let (id, t, _) = t.consume();
            let v = t.mul_scalar(1.0 - tau) + s.val().detach().mul_scalar(tau);
            Param::initialized(id, v)
        }
        let layers = self
            .layers
            .into_iter()
            .zip(&source.layers)
            .map(|(t, s)| Linear {
                weight: mix(t.weight, &s.weight, tau),
                bias: match (t.bias, &s.bias) {
                    (Some(tb), Some(sb)) => Some(mix(tb, sb, tau)),
                    _ => None,
                },
            })
            .collect();
        Self {
            layers,
            activation: Activation::Relu,
        }
    }

    /// The same layers with another hidden-layer nonlinearity.
    pub fn with_activation(mut self, activation: Activation) -> Self {
        self.activation = activation;
        self
    }

    /// The parameter ids given by [`BurnMlp::from_dense_with_ids`] from `first_id`.
    pub fn param_ids(&self, first_id: u64) -> Vec<(ParamId, crate::helpers::ParamRank)> {
        (0..self.layers.len() as u64)
            .flat_map(|k| {
                [
                    (
                        ParamId::from(first_id + 2 * k),
                        crate::helpers::ParamRank::Two,
                    ),
                    (
                        ParamId::from(first_id + 2 * k + 1),
                        crate::helpers::ParamRank::One,
                    ),
                ]
            })
            .collect()
    }

    pub fn forward(&self, mut x: Tensor<2>) -> Tensor<2> {
        for k in 0..self.layers.len() {
            x = self.layer_forward(k, x);
        }
        x
    }

    /// Layer `k`, with the hidden-layer nonlinearity after it unless it is the last.
    fn layer_forward(&self, k: usize, x: Tensor<2>) -> Tensor<2> {
        let x = self.layers[k].forward(x);
        if k + 1 == self.layers.len() {
            return x;
        }
        match self.activation {
            Activation::Relu => activation::relu(x),
            Activation::Tanh => x.tanh(),
        }
    }

    /// [`BurnMlp::forward`] keeping what each layer took in (`inputs[k]` entered layer `k`),
    /// for a backward pass written out with [`BurnMlp::param_grads`] and
    /// [`BurnMlp::grad_below`]. Call it on a copy without autodiff ([`Module::valid`]).
    pub fn forward_keeping_inputs(&self, mut x: Tensor<2>) -> (Vec<Tensor<2>>, Tensor<2>) {
        let mut inputs = Vec::with_capacity(self.layers.len());
        for k in 0..self.layers.len() {
            inputs.push(x.clone());
            x = self.layer_forward(k, x);
        }
        (inputs, x)
    }

    /// No layers: a stand-in for a module taken out of its place for a moment.
    pub fn empty() -> Self {
        Self {
            layers: Vec::new(),
            activation: Activation::Relu,
        }
    }

    pub fn num_layers(&self) -> usize {
        self.layers.len()
    }

    /// Layer `k`'s parameter gradients, given what it took in (`input`) and the gradient at
    /// its output: `d weight = input^T grad` and `d bias = grad` summed over the rows, each
    /// with its parameter id. The very operations burn's autodiff runs for a `Linear`
    /// (`linear_weight_backward`, `linear_bias_backward`), so the same bits.
    pub fn param_grads(&self, k: usize, input: Tensor<2>, grad: &Tensor<2>) -> LayerGrads {
        let layer = &self.layers[k];
        let out = grad.dims()[1];
        LayerGrads {
            weight: (layer.weight.id, input.swap_dims(0, 1).matmul(grad.clone())),
            bias: layer
                .bias
                .as_ref()
                .map(|b| (b.id, grad.clone().sum_dim(0).reshape([out]))),
        }
    }

    /// The gradient at the output of layer `k - 1` (`below`, after its ReLU) from the gradient
    /// at layer `k`'s output: `grad weight^T` (burn's `linear_x_backward`), times the ReLU's
    /// slope (1 where `below > 0`, else 0). burn's own ReLU backward gives the same values,
    /// its zeros signed `+0` where this may give `-0`, which no sum or Adam step tells apart;
    /// a multiply because flex's `mask_fill` and `sign` are scalar loops (6% of a SAC step).
    /// ReLU networks only.
    pub fn grad_below(&self, k: usize, below: &Tensor<2>, grad: Tensor<2>) -> Tensor<2> {
        debug_assert_eq!(self.activation, Activation::Relu);
        let g = grad.matmul(self.layers[k].weight.val().swap_dims(0, 1));
        g * below.clone().greater_elem(0.0).float()
    }

    /// The same layers, the output layer without a bias (Value-DICE's nu network; a saved
    /// copy carries a zero bias there).
    pub fn without_output_bias(mut self) -> Self {
        if let Some(last) = self.layers.last_mut() {
            last.bias = None;
        }
        self
    }

    /// The layers' weight matrices `[in, out]`, first to last.
    pub fn weights(&self) -> Vec<Tensor<2>> {
        self.layers.iter().map(|l| l.weight.val()).collect()
    }

    /// `d f(x) / dx` row by row for a ReLU network with one output, as a differentiable
    /// function of the weights: `W_0 diag(m_0) W_1 ... diag(m_{L-2}) w_{L-1}`, with the ReLU
    /// masks `m` (where a pre-activation is positive) held constant. That is what double
    /// backpropagation computes (ReLU's second derivative is zero almost everywhere); burn
    /// 0.22's autodiff has no double backward, so gradient penalties are built from this.
    /// `x` is treated as a constant.
    pub fn input_gradient(&self, x: Tensor<2>) -> Tensor<2> {
        debug_assert_eq!(self.activation, Activation::Relu);
        let last = self.layers.len() - 1;
        let rows = x.dims()[0];
        // The masks, from a forward pass that builds no graph.
        let mut masks = Vec::with_capacity(last);
        let mut h = x.detach();
        for layer in &self.layers[..last] {
            let mut pre = h.matmul(layer.weight.val().detach());
            if let Some(b) = &layer.bias {
                pre = pre + b.val().detach().unsqueeze::<2>();
            }
            masks.push(pre.clone().greater_elem(0.0).float());
            h = activation::relu(pre);
        }
        // Back from the output: g = d f / d (input of layer k).
        let mut g = Tensor::<2>::ones([rows, 1], &h.device());
        for k in (0..=last).rev() {
            g = g.matmul(self.layers[k].weight.val().transpose());
            if k > 0 {
                g = g * masks[k - 1].clone();
            }
        }
        g
    }

    pub fn to_dense(&self) -> Result<Vec<Dense>, NnError> {
        self.layers
            .iter()
            .map(|l| {
                let [in_dim, out_dim] = l.weight.dims();
                let w = read(l.weight.val())?;
                let b = match &l.bias {
                    Some(b) => read(b.val())?,
                    None => vec![0.0; out_dim],
                };
                Ok(Dense {
                    in_dim,
                    out_dim,
                    w,
                    b,
                })
            })
            .collect()
    }
}

pub fn read<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, NnError> {
    t.into_data()
        .try_into_vec::<f32>()
        .map_err(|e| NnError::Backend(format!("reading a tensor: {e:?}")))
}

/// Sum over the samples of the per-sample loss: cross-entropy of the logits against one-hot
/// rows, or the mean over the outputs of the squared error.
fn loss_sum(out: Tensor<2>, y: Tensor<2>, discrete: bool) -> Tensor<1> {
    if discrete {
        (activation::log_softmax(out, 1) * y).sum().neg()
    } else {
        let [_, dim] = y.dims();
        let d = out - y;
        (d.clone() * d).sum().div_scalar(dim as f32)
    }
}

/// PyTorch's default `nn.Linear` initialization: weights and biases `U(-k, k)`,
/// `k = 1/sqrt(fan_in)`.
pub fn init_layers(dims: &[usize], rng: &mut EnvRng) -> Vec<Dense> {
    dims.windows(2)
        .map(|d| {
            let (in_dim, out_dim) = (d[0], d[1]);
            let k = 1.0 / (in_dim as f32).sqrt();
            let mut draw = |len: usize| -> Vec<f32> {
                (0..len)
                    .map(|_| k * (2.0 * rng.random::<f32>() - 1.0))
                    .collect()
            };
            let w = draw(in_dim * out_dim);
            let b = draw(out_dim);
            Dense {
                in_dim,
                out_dim,
                w,
                b,
            }
        })
        .collect()
}

fn check_data(inputs: &[f32], in_dim: usize, targets: &Targets) -> Result<usize, NnError> {
    if in_dim == 0 {
        return Err(NnError::ZeroInputDim);
    }
    if !inputs.len().is_multiple_of(in_dim) {
        return Err(NnError::InputLength {
            len: inputs.len(),
            in_dim,
        });
    }
    let n = inputs.len() / in_dim;
    if n == 0 {
        return Err(NnError::EmptyData);
    }
    let Some(m) = targets.len() else {
        if let Targets::Continuous { dim, values, .. } = targets {
            return Err(NnError::BadTargets(format!(
                "{} target values are not a whole number of rows of dim {dim}",
                values.len()
            )));
        }
        unreachable!("only continuous targets can have a ragged length");
    };
    if m != n {
        return Err(NnError::TargetCount {
            inputs: n,
            targets: m,
        });
    }
    if let Some(i) = inputs.iter().position(|v| !v.is_finite()) {
        return Err(NnError::NonFinite {
            what: "input",
            sample: i / in_dim,
            component: i % in_dim,
            value: inputs[i],
        });
    }
    match targets {
        Targets::Discrete { n: classes, labels } => {
            if let Some(s) = labels.iter().position(|&l| l >= *classes) {
                return Err(NnError::LabelOutOfRange {
                    sample: s,
                    label: labels[s],
                    n: *classes,
                });
            }
        }
        Targets::Continuous { dim, values, .. } => {
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return Err(NnError::NonFinite {
                    what: "target",
                    sample: i / dim,
                    component: i % dim,
                    value: values[i],
                });
            }
        }
    }
    Ok(n)
}

/// Gather rows `idx` of `x` (`[rows][dim]`) into a tensor `[idx.len()][dim]`.
fn gather(x: &[f32], dim: usize, idx: &[usize], device: &Device) -> Tensor<2> {
    let mut v = Vec::with_capacity(idx.len() * dim);
    for &i in idx {
        v.extend_from_slice(&x[i * dim..(i + 1) * dim]);
    }
    Tensor::from_data(TensorData::new(v, [idx.len(), dim]), device)
}

/// Rows per forward pass when computing the validation loss.
const VAL_CHUNK: usize = 4096;

impl Net {
    /// Train a network on `inputs` (`[samples][in_dim]`) and `targets`.
    ///
    /// Inputs are standardized with the mean and std of the training split (or, on a warm
    /// start, `init`'s standardizer, unchanged). With a validation split (see
    /// [`NetConfig::validation_fraction`]) the returned weights are those of the lowest
    /// validation loss, counting the initial weights as epoch 0; without one, the last.
    ///
    /// `init = Some(prev)` warm-starts from `prev`'s weights and standardizer: it must have
    /// this `in_dim`, `cfg.hidden` and the targets' kind and size (a continuous head takes the
    /// bounds of `targets`). The optimizer state starts afresh.
    ///
    /// Deterministic given `rng`; see the [module documentation](super) for what is drawn.
    pub fn fit(
        inputs: &[f32],
        in_dim: usize,
        targets: &Targets,
        cfg: &NetConfig,
        init: Option<&Net>,
        rng: &mut EnvRng,
    ) -> Result<(Net, FitReport), NnError> {
        Self::fit_observed(inputs, in_dim, targets, cfg, init, rng, &mut |_| {})
    }

    /// [`Net::fit`], telling `on_epoch` about each finished epoch (for progress bars).
    pub fn fit_observed(
        inputs: &[f32],
        in_dim: usize,
        targets: &Targets,
        cfg: &NetConfig,
        init: Option<&Net>,
        rng: &mut EnvRng,
        on_epoch: &mut dyn FnMut(&EpochProgress),
    ) -> Result<(Net, FitReport), NnError> {
        Self::fit_with(inputs, in_dim, targets, cfg, init, rng, on_epoch, false)
    }

    /// [`Net::fit_observed`]; `burn_on_cpu` trains on the CPU through burn's autodiff instead
    /// of [`crate::cpu_fit`] (the tests compare the two).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn fit_with(
        inputs: &[f32],
        in_dim: usize,
        targets: &Targets,
        cfg: &NetConfig,
        init: Option<&Net>,
        rng: &mut EnvRng,
        on_epoch: &mut dyn FnMut(&EpochProgress),
        burn_on_cpu: bool,
    ) -> Result<(Net, FitReport), NnError> {
        let _flush = crate::FlushSubnormals::new();
        cfg.check().map_err(NnError::BadConfig)?;
        let head = targets.head()?;
        let n = check_data(inputs, in_dim, targets)?;
        let out_dim = head.out_dim();
        if let Some(prev) = init {
            check_init(prev, in_dim, &cfg.hidden, &head)?;
        }
        let device = select_device(&cfg.device)?;
        let discrete = matches!(head, Head::Discrete { .. });

        // The split.
        let mut order: Vec<usize> = (0..n).collect();
        order.shuffle(rng);
        let n_val = if n < MIN_SAMPLES_FOR_VALIDATION {
            0
        } else {
            ((n as f64 * cfg.validation_fraction).round() as usize).min(n - 1)
        };
        let (val_idx, train_idx) = order.split_at(n_val);
        let mut train_idx = train_idx.to_vec();

        let standardizer = match init {
            Some(prev) => prev.standardizer.clone(),
            None => Standardizer::fit(inputs, in_dim, train_idx.iter().copied()),
        };
        let mut x = vec![0f32; inputs.len()];
        for (row, out) in inputs.chunks_exact(in_dim).zip(x.chunks_exact_mut(in_dim)) {
            standardizer.apply(row, out);
        }
        let y = targets.rows();

        let layers = match init {
            Some(prev) => prev.layers.clone(),
            None => {
                let dims: Vec<usize> = std::iter::once(in_dim)
                    .chain(cfg.hidden.iter().copied())
                    .chain([out_dim])
                    .collect();
                init_layers(&dims, rng)
            }
        };

        let mut trainer = if device == Device::flex() && !burn_on_cpu {
            // The plain-Rust step (crate::cpu_fit): labels go in as one float per sample.
            let (loss, y) = match targets {
                Targets::Discrete { labels, .. } => (
                    Loss::CrossEntropy,
                    labels.iter().map(|&l| l as f32).collect(),
                ),
                Targets::Continuous { .. } => (Loss::Mse, y),
            };
            let rows = cfg.batch_size.max(n_val.min(VAL_CHUNK));
            let pool = FitPool::new(cfg.threads);
            let par = pool.parallelism();
            // A second net for validating one epoch's weights while the next epoch trains,
            // where there is a second thread to do it on.
            let validator = (n_val > 0 && !matches!(pool, FitPool::Calling))
                .then(|| CpuMlp::new(&layers, loss, n_val.min(VAL_CHUNK), 1e-8, par));
            Trainer::Cpu {
                mlp: CpuMlp::new(&layers, loss, rows, 1e-8, par),
                y,
                pool,
                validator,
            }
        } else {
            let ad = device.clone().autodiff();
            // The validation set, uploaded once to the plain (no-autodiff) device.
            let val_chunks: Vec<(Tensor<2>, Tensor<2>)> = val_idx
                .chunks(VAL_CHUNK)
                .map(|c| {
                    (
                        gather(&x, in_dim, c, &device),
                        gather(&y, out_dim, c, &device),
                    )
                })
                .collect();
            Trainer::Burn {
                model: BurnMlp::from_dense(&layers, &ad),
                optim: super::adam::FusedAdam::module_optimizer(1e-8),
                ad,
                val_chunks,
                y,
            }
        };
        let val_loss = |trainer: &mut Trainer| -> Result<f64, NnError> {
            Ok(trainer.val_loss_sum(&x, val_idx, discrete)? / n_val as f64)
        };

        let validating = n_val > 0;
        let mut report = FitReport {
            epochs: 0,
            best_epoch: 0,
            best_val_loss: None,
            final_train_loss: None,
            stopped_early: false,
            train_samples: train_idx.len(),
            val_samples: n_val,
            val_losses: Vec::new(),
            train_losses: Vec::new(),
        };
        let mut best_layers = layers;
        if validating {
            let v = val_loss(&mut trainer)?;
            report.val_losses.push(v);
            report.best_val_loss = Some(v);
        }
        let patience = cfg.patience.max(1);
        let mut since_best = 0;
        // The loss of the last improvement by more than `min_delta`.
        let mut anchor = report.best_val_loss.unwrap_or(f64::INFINITY);
        // The next epoch's summed training loss when it was trained while this one's weights
        // were validated (`Trainer::validate_while_training`).
        let mut trained_ahead: Option<f64> = None;
        for epoch in 1..=cfg.max_epochs {
            let train_sum = match trained_ahead.take() {
                Some(sum) => sum,
                None => {
                    train_idx.shuffle(rng);
                    trainer.epoch(
                        &x,
                        in_dim,
                        out_dim,
                        &train_idx,
                        cfg.batch_size,
                        cfg.learning_rate,
                        discrete,
                    )?
                }
            };
            let train_loss = train_sum / train_idx.len() as f64;
            report.train_losses.push(train_loss);
            report.final_train_loss = Some(train_loss);
            report.epochs = epoch;
            tracing::trace!(epoch, train_loss, "nn epoch");
            if !validating {
                on_epoch(&EpochProgress {
                    epoch,
                    max_epochs: cfg.max_epochs,
                    train_loss,
                    val_loss: None,
                });
                continue;
            }
            // With a second thread, this epoch's weights are validated while the next epoch
            // trains: its shuffle is drawn first, as the sequential loop would draw it next,
            // and undone below if this epoch ends the fit. The numbers are those of validating
            // and then training.
            let rng_before_next =
                (epoch < cfg.max_epochs && trainer.can_train_ahead()).then(|| {
                    let before = rng.clone();
                    train_idx.shuffle(rng);
                    before
                });
            let v = if rng_before_next.is_some() {
                let (v, next) = trainer.validate_while_training(
                    &x,
                    val_idx,
                    &train_idx,
                    cfg.batch_size,
                    cfg.learning_rate,
                );
                trained_ahead = Some(next);
                v / n_val as f64
            } else {
                val_loss(&mut trainer)?
            };
            on_epoch(&EpochProgress {
                epoch,
                max_epochs: cfg.max_epochs,
                train_loss,
                val_loss: Some(v),
            });
            report.val_losses.push(v);
            if report.best_val_loss.is_none_or(|b| v < b) {
                report.best_val_loss = Some(v);
                report.best_epoch = epoch;
                best_layers = if rng_before_next.is_some() {
                    trainer.validated_weights()
                } else {
                    trainer.to_dense()?
                };
            }
            if v < anchor - cfg.min_delta {
                anchor = v;
                since_best = 0;
            } else {
                since_best += 1;
                if since_best >= patience {
                    report.stopped_early = epoch < cfg.max_epochs;
                    // The epoch trained ahead is dropped, its shuffle with it.
                    if let Some(before) = rng_before_next {
                        *rng = before;
                    }
                    break;
                }
            }
        }
        if !validating {
            report.best_epoch = report.epochs;
            if report.epochs > 0 {
                best_layers = trainer.to_dense()?;
            }
        }
        tracing::debug!(
            epochs = report.epochs,
            best_epoch = report.best_epoch,
            best_val_loss = report.best_val_loss,
            "nn fit done"
        );
        let net = Net {
            layers: best_layers,
            standardizer,
            head,
            activation: Activation::Relu,
        };
        Ok((net, report))
    }
}

/// The training step of [`Net::fit`]: plain Rust on the CPU ([`crate::cpu_fit`]), burn's
/// autodiff on other devices.
enum Trainer {
    Cpu {
        mlp: CpuMlp,
        /// Class labels as floats, or the regression targets' rows.
        y: Vec<f32>,
        pool: FitPool,
        /// With more than one thread: the net that validates a copy of `mlp`'s weights while
        /// `mlp` trains on.
        validator: Option<CpuMlp>,
    },
    Burn {
        model: BurnMlp,
        optim: burn::optim::ModuleOptimizer,
        ad: Device,
        val_chunks: Vec<(Tensor<2>, Tensor<2>)>,
        /// The targets as float rows (one-hot for labels).
        y: Vec<f32>,
    },
}

impl Trainer {
    /// One epoch of Adam over the minibatches of `train_idx` (in that order); the summed
    /// training loss.
    #[allow(clippy::too_many_arguments)]
    fn epoch(
        &mut self,
        x: &[f32],
        in_dim: usize,
        out_dim: usize,
        train_idx: &[usize],
        batch_size: usize,
        lr: f64,
        discrete: bool,
    ) -> Result<f64, NnError> {
        match self {
            Trainer::Cpu { mlp, y, pool, .. } => {
                Ok(pool.run(|| cpu_epoch(mlp, x, y, train_idx, batch_size, lr)))
            }
            Trainer::Burn {
                model,
                optim,
                ad,
                y,
                ..
            } => {
                let mut acc: Option<Tensor<1>> = None;
                for batch in train_idx.chunks(batch_size) {
                    let xb = gather(x, in_dim, batch, ad);
                    let yb = gather(y, out_dim, batch, ad);
                    let sum = loss_sum(model.forward(xb), yb, discrete);
                    let loss = sum.clone().div_scalar(batch.len() as f32);
                    let grads = GradientsParams::from_grads(loss.backward(), &*model);
                    let taken = std::mem::replace(model, BurnMlp::empty());
                    *model = optim.step(lr, taken, grads);
                    let sum = sum.detach();
                    acc = Some(match acc {
                        Some(a) => a + sum,
                        None => sum,
                    });
                }
                Ok(match acc {
                    Some(a) => read(a)?.first().copied().unwrap_or(f32::NAN) as f64,
                    None => f64::NAN,
                })
            }
        }
    }

    /// The summed loss over the validation rows `val_idx`.
    fn val_loss_sum(
        &mut self,
        x: &[f32],
        val_idx: &[usize],
        discrete: bool,
    ) -> Result<f64, NnError> {
        match self {
            Trainer::Cpu { mlp, y, pool, .. } => Ok(pool.run(|| mlp.loss_sum(x, y, val_idx))),
            Trainer::Burn {
                model, val_chunks, ..
            } => {
                let model = model.valid();
                let mut total = 0f64;
                for (vx, vy) in val_chunks.iter() {
                    let s = read(loss_sum(model.forward(vx.clone()), vy.clone(), discrete))?;
                    total += s.first().copied().unwrap_or(f32::NAN) as f64;
                }
                Ok(total)
            }
        }
    }

    /// Whether [`Trainer::validate_while_training`] can run (the CPU trainer on more than one
    /// thread).
    fn can_train_ahead(&self) -> bool {
        matches!(
            self,
            Trainer::Cpu {
                validator: Some(_),
                ..
            }
        )
    }

    /// The summed loss over `val_idx` of the current weights, and the summed training loss of
    /// one epoch over `train_idx` trained from them, side by side: the validation on a copy of
    /// the weights ([`Trainer::validated_weights`] afterwards), on the pool's other thread.
    /// Only where [`Trainer::can_train_ahead`]; otherwise NaNs.
    fn validate_while_training(
        &mut self,
        x: &[f32],
        val_idx: &[usize],
        train_idx: &[usize],
        batch_size: usize,
        lr: f64,
    ) -> (f64, f64) {
        let Trainer::Cpu {
            mlp,
            y,
            pool,
            validator: Some(validator),
        } = self
        else {
            return (f64::NAN, f64::NAN);
        };
        validator.copy_weights_from(mlp);
        let y = &*y;
        let (train, val) = pool.run(|| {
            rayon::join(
                || cpu_epoch(mlp, x, y, train_idx, batch_size, lr),
                || validator.loss_sum(x, y, val_idx),
            )
        });
        (val, train)
    }

    /// The weights the last [`Trainer::validate_while_training`] validated.
    fn validated_weights(&self) -> Vec<Dense> {
        match self {
            Trainer::Cpu {
                validator: Some(v), ..
            } => v.to_dense(),
            _ => Vec::new(),
        }
    }

    fn to_dense(&self) -> Result<Vec<Dense>, NnError> {
        match self {
            Trainer::Cpu { mlp, .. } => Ok(mlp.to_dense()),
            Trainer::Burn { model, .. } => model.to_dense(),
        }
    }
}

/// One epoch of the CPU trainer: Adam on `train_idx`'s minibatches in order; the summed loss.
fn cpu_epoch(
    mlp: &mut CpuMlp,
    x: &[f32],
    y: &[f32],
    train_idx: &[usize],
    batch_size: usize,
    lr: f64,
) -> f64 {
    train_idx
        .chunks(batch_size)
        .map(|batch| mlp.step(x, y, batch, lr as f32))
        .sum()
}

/// Where a CPU fit's epochs run ([`NetConfig::threads`]); Value-DICE's CPU update too.
pub enum FitPool {
    /// On the calling thread, every product too.
    Calling,
    /// On a worker of rayon's current pool, which has `threads` threads.
    Current { threads: usize },
    /// On a pool of its own.
    Own(rayon::ThreadPool),
}

impl FitPool {
    pub fn new(threads: Option<usize>) -> Self {
        match threads {
            None => match rayon::current_num_threads() {
                1 => FitPool::Calling,
                threads => FitPool::Current { threads },
            },
            Some(0 | 1) => FitPool::Calling,
            // A pool that cannot be made (no threads left) costs speed, not results.
            Some(n) => match rayon::ThreadPoolBuilder::new().num_threads(n).build() {
                Ok(pool) => FitPool::Own(pool),
                Err(_) => FitPool::Calling,
            },
        }
    }

    pub fn parallelism(&self) -> gemm::Parallelism {
        match self {
            FitPool::Calling => gemm::Parallelism::None,
            FitPool::Current { threads } => gemm::Parallelism::Rayon(*threads),
            FitPool::Own(pool) => gemm::Parallelism::Rayon(pool.current_num_threads()),
        }
    }

    /// Run `work` (an epoch, a validation pass) on a worker of the pool: gemm's split of a
    /// product then runs one part on the calling worker and leaves the other to be stolen,
    /// rather than waking two workers and blocking this thread on every product.
    pub fn run<R: Send>(&self, work: impl FnOnce() -> R + Send) -> R {
        match self {
            FitPool::Calling => work(),
            FitPool::Current { .. } => rayon::scope(|_| work()),
            FitPool::Own(pool) => pool.install(work),
        }
    }
}

fn check_init(prev: &Net, in_dim: usize, hidden: &[usize], head: &Head) -> Result<(), NnError> {
    let mismatch = |s: String| Err(NnError::InitMismatch(s));
    if prev.in_dim() != in_dim {
        return mismatch(format!(
            "it takes {} inputs, the data has {in_dim}",
            prev.in_dim()
        ));
    }
    if prev.hidden() != hidden {
        return mismatch(format!(
            "its hidden layers are {:?}, the config asks for {hidden:?}",
            prev.hidden()
        ));
    }
    match (&prev.head, head) {
        (Head::Discrete { n: a }, Head::Discrete { n: b }) if a == b => Ok(()),
        (Head::Continuous { dim: a, .. }, Head::Continuous { dim: b, .. }) if a == b => Ok(()),
        (a, b) => mismatch(format!("its head is {a:?}, the targets need {b:?}")),
    }
}
