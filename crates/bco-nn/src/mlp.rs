//! The trained network as plain data, and its forward pass.

use bco_envs::Action;
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// What a network's outputs mean.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Head {
    /// `n` logits of a softmax classifier; the action is their argmax.
    Discrete { n: usize },
    /// `dim` regression outputs, clipped to `[low, high]` componentwise.
    Continuous {
        dim: usize,
        low: Vec<f32>,
        high: Vec<f32>,
    },
    /// A tanh-squashed Gaussian over a `dim`-dimensional box `[low, high]` (SAC's actor): the
    /// `2 * dim` outputs are the mean and the log standard deviation of the Gaussian before the
    /// squashing. The action is the squashed mean, `tanh(mean)` mapped from `[-1, 1]` onto the
    /// box ([`squash`]); [`sample_squashed`] draws from the distribution.
    TanhGaussian {
        dim: usize,
        low: Vec<f32>,
        high: Vec<f32>,
    },
}

impl Head {
    /// One unbounded output: a value or Q network (critics, PPO's value net, discriminators).
    pub fn value() -> Head {
        Head::Continuous {
            dim: 1,
            low: vec![f32::NEG_INFINITY],
            high: vec![f32::INFINITY],
        }
    }

    /// Number of network outputs.
    pub fn out_dim(&self) -> usize {
        match self {
            Head::Discrete { n } => *n,
            Head::Continuous { dim, .. } => *dim,
            Head::TanhGaussian { dim, .. } => 2 * dim,
        }
    }

    /// Turn raw network outputs into an action.
    pub fn action(&self, out: &[f32]) -> Action {
        match self {
            Head::Discrete { .. } => Action::Discrete(argmax(out)),
            Head::Continuous { low, high, .. } => Action::Continuous(
                out.iter()
                    .zip(low.iter().zip(high))
                    .map(|(&y, (&lo, &hi))| y.max(lo).min(hi))
                    .collect(),
            ),
            Head::TanhGaussian { dim, low, high } => {
                Action::Continuous(squash(out[..*dim].iter().map(|m| m.tanh()), low, high))
            }
        }
    }
}

/// Map values in `[-1, 1]` onto the box `[low, high]` (Stable-Baselines3's `unscale_action`):
/// `low + (y + 1) / 2 * (high - low)`.
pub fn squash(y: impl Iterator<Item = f32>, low: &[f32], high: &[f32]) -> Vec<f32> {
    y.zip(low.iter().zip(high))
        .map(|(y, (&lo, &hi))| lo + 0.5 * (y + 1.0) * (hi - lo))
        .collect()
}

/// Index of the largest value; the first one on ties (as `numpy.argmax`).
pub fn argmax(v: &[f32]) -> usize {
    (1..v.len()).fold(0, |best, i| if v[i] > v[best] { i } else { best })
}

/// One fully connected layer, `y = x W + b`, with `W` stored row-major as `[in_dim][out_dim]`
/// so that the forward pass is a sequence of contiguous `axpy`s, which vectorize without
/// reassociating any sum: each output is `b + x_i0 w_i0 + x_i1 w_i1 + ...`, added left to right
/// over the nonzero inputs in order, whatever path computes it.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    pub in_dim: usize,
    pub out_dim: usize,
    /// `[in_dim * out_dim]`, row `i` = the weights from input `i`.
    pub w: Vec<f32>,
    /// `[out_dim]`.
    pub b: Vec<f32>,
}

impl Dense {
    /// The weights and the bias, as the optimizer steps them.
    pub fn parts_mut(&mut self) -> [&mut [f32]; 2] {
        [&mut self.w, &mut self.b]
    }

    /// `out = x W + b` for one sample. `nz` is scratch space.
    ///
    /// Exact zeros in `x` (half the units after a ReLU) are skipped: that changes nothing but
    /// the sign of a zero sum, which ReLU and the next layer treat alike. The nonzero inputs
    /// are taken four at a time, so that each pass over `out` adds four weight rows while it
    /// is in registers (the additions stay in order: `((o + a0 w0) + a1 w1) + ...`).
    #[inline]
    fn forward_one(&self, x: &[f32], out: &mut [f32], nz: &mut Vec<(f32, usize)>) {
        let n = self.out_dim;
        nz.clear();
        nz.extend(
            x.iter()
                .enumerate()
                .filter(|(_, v)| **v != 0.0)
                .map(|(i, &v)| (v, i)),
        );
        out.copy_from_slice(&self.b);
        let row = |i: usize| &self.w[i * n..(i + 1) * n];
        let mut quads = nz.chunks_exact(4);
        for q in &mut quads {
            let [(a0, i0), (a1, i1), (a2, i2), (a3, i3)] = [q[0], q[1], q[2], q[3]];
            for ((((o, &w0), &w1), &w2), &w3) in out
                .iter_mut()
                .zip(row(i0))
                .zip(row(i1))
                .zip(row(i2))
                .zip(row(i3))
            {
                *o = *o + a0 * w0 + a1 * w1 + a2 * w2 + a3 * w3;
            }
        }
        for &(a, i) in quads.remainder() {
            for (o, &w) in out.iter_mut().zip(row(i)) {
                *o += a * w;
            }
        }
    }
}

/// `target <- (1 - tau) target + tau source`, weight by weight (a target network's Polyak
/// update; the same f32 operations as burn's `t * (1 - tau) + s * tau`).
pub fn polyak(target: &mut [Dense], source: &[Dense], tau: f32) {
    for (t, s) in target.iter_mut().zip(source) {
        for (t, &s) in t.w.iter_mut().zip(&s.w).chain(t.b.iter_mut().zip(&s.b)) {
            *t = *t * (1.0 - tau) + s * tau;
        }
    }
}

/// The nonlinearity after each hidden layer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// The paper's networks, SAC's and DQN's.
    #[default]
    Relu,
    /// Stable-Baselines3's actor-critic policies (PPO).
    Tanh,
}

impl Activation {
    #[inline]
    pub fn apply(self, v: &mut [f32]) {
        match self {
            Activation::Relu => v.iter_mut().for_each(|x| *x = x.max(0.0)),
            Activation::Tanh => v.iter_mut().for_each(|x| *x = x.tanh()),
        }
    }
}

/// Per-input standardization, `(x - mean) / std`, with the statistics of the training split.
#[derive(Clone, Debug, PartialEq)]
pub struct Standardizer {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

/// Standard deviations below this are treated as 1 (a constant input is only centered).
pub const STD_FLOOR: f64 = 1e-6;

impl Standardizer {
    /// Mean and (population) standard deviation of each column of `x` (`[rows][dim]`),
    /// computed in f64; a std under [`STD_FLOOR`] becomes 1.
    pub fn fit(x: &[f32], dim: usize, rows: impl Iterator<Item = usize> + Clone) -> Self {
        let mut count = 0usize;
        let mut sum = vec![0f64; dim];
        for r in rows.clone() {
            count += 1;
            for (s, &v) in sum.iter_mut().zip(&x[r * dim..(r + 1) * dim]) {
                *s += v as f64;
            }
        }
        let n = count.max(1) as f64;
        let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
        let mut sq = vec![0f64; dim];
        for r in rows {
            for ((s, &v), m) in sq.iter_mut().zip(&x[r * dim..(r + 1) * dim]).zip(&mean) {
                let d = v as f64 - m;
                *s += d * d;
            }
        }
        let std = sq
            .iter()
            .map(|s| {
                let sd = (s / n).sqrt();
                if sd.is_finite() && sd >= STD_FLOOR {
                    sd as f32
                } else {
                    1.0
                }
            })
            .collect();
        Self {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std,
        }
    }

    #[inline]
    pub fn apply(&self, x: &[f32], out: &mut [f32]) {
        for ((o, &v), (&m, &s)) in out.iter_mut().zip(x).zip(self.mean.iter().zip(&self.std)) {
            *o = (v - m) / s;
        }
    }

    /// Every row of `x` (`[rows][dim]`) standardized.
    pub fn apply_rows(&self, x: &[f32], dim: usize) -> Vec<f32> {
        let mut out = vec![0f32; x.len()];
        for (row, o) in x.chunks_exact(dim).zip(out.chunks_exact_mut(dim)) {
            self.apply(row, o);
        }
        out
    }
}

/// A trained multilayer perceptron: input standardizer, hidden layers (ReLU or tanh), linear output
/// layer, and the [`Head`] that turns outputs into actions.
///
/// Plain data (`Clone + Send + Sync`); see the [module documentation](super) for why inference
/// does not go through burn.
#[derive(Clone, Debug, PartialEq)]
pub struct Net {
    pub layers: Vec<Dense>,
    pub standardizer: Standardizer,
    pub head: Head,
    pub activation: Activation,
}

/// Buffers of one forward pass.
struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
    nz: Vec<(f32, usize)>,
}

impl Scratch {
    fn new(net: &Net) -> Self {
        let width = net.widest();
        Self {
            a: vec![0.0; width],
            b: vec![0.0; width],
            nz: Vec::with_capacity(width),
        }
    }
}

impl Net {
    /// A network over raw inputs (an identity standardizer), as RL trains them.
    pub fn plain(layers: Vec<Dense>, head: Head) -> Net {
        let in_dim = layers.first().map_or(0, |l| l.in_dim);
        Net {
            layers,
            standardizer: Standardizer {
                mean: vec![0.0; in_dim],
                std: vec![1.0; in_dim],
            },
            head,
            activation: Activation::Relu,
        }
    }

    /// The same network with another hidden-layer nonlinearity.
    pub fn with_activation(mut self, activation: Activation) -> Net {
        self.activation = activation;
        self
    }

    pub fn activation(&self) -> Activation {
        self.activation
    }

    /// Input dimension.
    pub fn in_dim(&self) -> usize {
        self.standardizer.mean.len()
    }

    /// Output dimension (`n` logits or `dim` regression outputs).
    pub fn out_dim(&self) -> usize {
        self.head.out_dim()
    }

    /// Widths of the hidden layers (empty for a linear model).
    pub fn hidden(&self) -> Vec<usize> {
        self.layers[..self.layers.len() - 1]
            .iter()
            .map(|l| l.out_dim)
            .collect()
    }

    pub fn head(&self) -> &Head {
        &self.head
    }

    /// The input standardizer: per-input `(mean, std)`, inputs are fed as `(x - mean) / std`.
    pub fn standardizer(&self) -> (&[f32], &[f32]) {
        (&self.standardizer.mean, &self.standardizer.std)
    }

    fn widest(&self) -> usize {
        self.layers
            .iter()
            .map(|l| l.out_dim)
            .chain([self.in_dim()])
            .max()
            .unwrap_or(0)
    }

    /// Raw outputs (logits, or unclipped regression values) of one sample.
    ///
    /// # Panics
    /// If `input.len() != self.in_dim()`.
    pub fn forward_one(&self, input: &[f32]) -> Vec<f32> {
        let (len, in_dim) = (input.len(), self.in_dim());
        assert!(
            len == in_dim,
            "network input has {len} values, but the network takes {in_dim}"
        );
        let mut scratch = Scratch::new(self);
        self.forward_into(input, &mut scratch);
        scratch.a.truncate(self.out_dim());
        scratch.a
    }

    /// Raw outputs of many samples: `inputs` is `[rows][in_dim]`, the result `[rows][out_dim]`.
    /// Row for row bit-identical to [`Net::forward_one`] (it is the same code).
    ///
    /// # Panics
    /// If `inputs.len()` is not a multiple of `self.in_dim()`.
    pub fn forward(&self, inputs: &[f32]) -> Vec<f32> {
        let (len, in_dim) = (inputs.len(), self.in_dim());
        assert!(
            len.is_multiple_of(in_dim),
            "{len} input values are not a whole number of samples of dimension {in_dim}"
        );
        let out_dim = self.out_dim();
        let mut out = Vec::with_capacity(len / in_dim * out_dim);
        let mut scratch = Scratch::new(self);
        for x in inputs.chunks_exact(in_dim) {
            self.forward_into(x, &mut scratch);
            out.extend_from_slice(&scratch.a[..out_dim]);
        }
        out
    }

    /// The forward pass of one sample; the outputs end in `scratch.a[..out_dim]`.
    fn forward_into(&self, input: &[f32], s: &mut Scratch) {
        let in_dim = self.in_dim();
        self.standardizer.apply(input, &mut s.a[..in_dim]);
        let mut dim = in_dim;
        let last = self.layers.len() - 1;
        for (k, layer) in self.layers.iter().enumerate() {
            layer.forward_one(&s.a[..dim], &mut s.b[..layer.out_dim], &mut s.nz);
            dim = layer.out_dim;
            if k < last {
                self.activation.apply(&mut s.b[..dim]);
            }
            std::mem::swap(&mut s.a, &mut s.b);
        }
    }

    /// Actions for many samples (`inputs` is `[rows][in_dim]`): the argmax of the logits for a
    /// discrete head, the outputs clipped to the bounds for a continuous one.
    ///
    /// # Panics
    /// If `inputs.len()` is not a multiple of `self.in_dim()`.
    pub fn predict(&self, inputs: &[f32]) -> Vec<Action> {
        self.forward(inputs)
            .chunks_exact(self.out_dim())
            .map(|o| self.head.action(o))
            .collect()
    }

    /// The action for one sample; the fast path that rollouts call at every step. Identical to
    /// the corresponding element of [`Net::predict`].
    ///
    /// # Panics
    /// If `input.len() != self.in_dim()`.
    pub fn predict_one(&self, input: &[f32]) -> Action {
        self.head.action(&self.forward_one(input))
    }
}

/// Stable-Baselines3's bounds on the actor's log standard deviation.
pub const LOG_STD_MIN: f32 = -20.0;
pub const LOG_STD_MAX: f32 = 2.0;

/// A draw from the tanh-squashed Gaussian whose raw actor outputs are `out` (`dim` means,
/// then `dim` log standard deviations): `tanh(mean + exp(log_std) * eps)`, `eps ~ N(0, 1)`,
/// a point of `[-1, 1]^dim` (map it onto the action box with [`squash`]).
pub fn sample_squashed(out: &[f32], rng: &mut impl Rng) -> Vec<f32> {
    let dim = out.len() / 2;
    (0..dim)
        .map(|k| {
            let eps: f32 = rng.sample(StandardNormal);
            let log_std = out[dim + k].clamp(LOG_STD_MIN, LOG_STD_MAX);
            (out[k] + log_std.exp() * eps).tanh()
        })
        .collect()
}
