//! [`Net::fit`](crate::Net::fit)'s training step on the CPU, in plain Rust: the loss and its
//! gradient over the MLP kernel ([`crate::kernel`]: the forward and backward passes) and Adam,
//! on buffers allocated once per fit.
//!
//! Why not burn here: at the paper's sizes (300-200, batch 128) a step is about 24 M
//! multiply-adds, 0.5 ms of gemm, and burn's autodiff on the flex backend added nearly as much
//! again around it: a fresh zeroed buffer for every tensor (copied into a 16-byte aligned
//! one), the graph, separate passes for the bias and the ReLU, a scalar `mask_fill` for the
//! ReLU's backward pass, `log_softmax` in five passes. The kernel runs the same products
//! through the same gemm crate that burn-flex calls and fuses the bias and the ReLU, and Adam
//! steps with [`Adam`]. Other devices (`cuda`,
//! `tch`) keep burn's autodiff ([`crate::BurnMlp`]).
//!
//! The products are the same bits as burn's; the loss gradient is written as
//! `(softmax - onehot) / B` (cross-entropy) and `2 (out - y) / (dim B)` (MSE) rather than
//! taken by autodiff through burn's operations, and the losses are summed in f64, so fits
//! differ from the burn path's in the last bits (the tests compare both on the same data).
//!
//! Threads: on a pool of one thread ([`bco_demos::threads`]) every product runs on the calling
//! thread; with more, the large ones are split over rayon's current pool, the same bits on any
//! count ([`crate::kernel`]).

use crate::adam::Adam;
use crate::consistency::{self, UnlabeledBatch};
use crate::kernel::{self, LayerGrad, Parallelism};
use crate::mlp::{Activation, Dense};

/// The fitted nets' hidden layers: the paper's ReLU MLPs.
const RELU: Activation = Activation::Relu;

/// The loss a fit minimizes, per sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Loss {
    /// Cross-entropy of the softmax of the outputs against a class label.
    CrossEntropy,
    /// Mean over the outputs of the squared error.
    Mse,
}

/// A ReLU MLP being trained with Adam on the CPU.
pub(crate) struct CpuMlp {
    layers: Vec<Dense>,
    adam: Adam,
    /// This step's gradients.
    grads: Vec<LayerGrad>,
    loss: Loss,
    /// `acts[k]`: the input of layer `k` for the rows in flight (`acts[0]` the batch itself),
    /// `acts[L]` the outputs; room for `rows` rows.
    acts: Vec<Vec<f32>>,
    /// The gradient at a layer's output, and the one passed below it.
    grad: Vec<f32>,
    grad_below: Vec<f32>,
    /// The consistency loss's targets: the clean unlabeled rows' outputs, kept between steps.
    target: Vec<f32>,
    rows: usize,
    /// The threads the products run on.
    par: Parallelism,
}

impl CpuMlp {
    /// From initial weights, with buffers for up to `rows` rows per forward pass, its products
    /// on `par`'s threads.
    pub fn new(layers: &[Dense], loss: Loss, rows: usize, epsilon: f32, par: Parallelism) -> Self {
        let widest = layers.iter().map(|l| l.out_dim).max().unwrap_or(0);
        Self {
            layers: layers.to_vec(),
            adam: Adam::for_layers(epsilon, layers),
            grads: kernel::layer_grads(layers),
            loss,
            acts: kernel::activations(layers, rows),
            grad: vec![0.0; rows * widest],
            grad_below: vec![0.0; rows * widest],
            target: Vec::new(),
            rows,
            par,
        }
    }

    pub fn to_dense(&self) -> Vec<Dense> {
        self.layers.clone()
    }

    /// Take `other`'s weights (same shapes); the Adam state stays as it is.
    pub fn copy_weights_from(&mut self, other: &CpuMlp) {
        for (l, o) in self.layers.iter_mut().zip(&other.layers) {
            l.w.copy_from_slice(&o.w);
            l.b.copy_from_slice(&o.b);
        }
    }

    fn in_dim(&self) -> usize {
        self.layers[0].in_dim
    }

    fn out_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].out_dim
    }

    /// Copy rows `idx` of `x` (`[samples][in_dim]`) into the input buffer.
    fn load_rows(&mut self, x: &[f32], idx: &[usize]) {
        let d = self.in_dim();
        for (dst, &i) in self.acts[0].chunks_exact_mut(d).zip(idx) {
            dst.copy_from_slice(&x[i * d..(i + 1) * d]);
        }
    }

    /// The forward pass of the `rows` rows in `acts[0]`.
    fn forward(&mut self, rows: usize) {
        let layers = self.layers.len();
        kernel::forward(self.par, &self.layers, RELU, &mut self.acts, rows, layers);
    }

    /// The summed loss of the `rows` outputs in `acts[L]` against targets `y` (class labels as
    /// floats in one column for cross-entropy, `out_dim` values for MSE), rows `idx` of `y`;
    /// with `scale = Some(s)`, writes `s * d loss_sum / d out` into `self.grad`.
    fn loss(&mut self, y: &[f32], idx: &[usize], scale: Option<f32>) -> f64 {
        let n = self.out_dim();
        let out = &self.acts[self.layers.len()][..idx.len() * n];
        let mut total = 0f64;
        let mut grads = self.grad.chunks_exact_mut(n);
        for (o, &i) in out.chunks_exact(n).zip(idx) {
            let g = grads.next();
            match self.loss {
                Loss::CrossEntropy => {
                    let label = y[i] as usize;
                    let max = o.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    let sum: f32 = o.iter().map(|&v| (v - max).exp()).sum();
                    let log_sum = sum.ln();
                    total -= f64::from(o[label] - max - log_sum);
                    if let (Some(g), Some(s)) = (g, scale) {
                        for (j, (g, &v)) in g.iter_mut().zip(o).enumerate() {
                            let p = (v - max - log_sum).exp();
                            *g = (p - f32::from(u8::from(j == label))) * s;
                        }
                    }
                }
                Loss::Mse => {
                    let t = &y[i * n..(i + 1) * n];
                    let sq: f32 = o.iter().zip(t).map(|(&v, &t)| (v - t) * (v - t)).sum();
                    total += f64::from(sq / n as f32);
                    if let (Some(g), Some(s)) = (g, scale) {
                        let f = 2.0 / n as f32 * s;
                        for ((g, &v), &t) in g.iter_mut().zip(o).zip(t) {
                            *g = (v - t) * f;
                        }
                    }
                }
            }
        }
        total
    }

    /// One Adam step on the minibatch `idx` of `(x, y)`; returns its summed loss.
    pub fn step(&mut self, x: &[f32], y: &[f32], idx: &[usize], lr: f32) -> f64 {
        let rows = idx.len();
        debug_assert!(rows <= self.rows);
        self.load_rows(x, idx);
        self.forward(rows);
        let loss = self.loss(y, idx, Some(1.0 / rows as f32));
        self.backward_and_step(rows, lr);
        loss
    }

    /// [`CpuMlp::step`] with the consistency loss ([`crate::consistency`]) on `u` weighted by
    /// `weight`: the labeled and the perturbed rows go through one forward and one backward
    /// pass. Returns the summed supervised and consistency losses.
    pub fn step_consistent(
        &mut self,
        x: &[f32],
        y: &[f32],
        idx: &[usize],
        u: &UnlabeledBatch,
        weight: f32,
        lr: f32,
    ) -> (f64, f64) {
        let (rows, d, n) = (idx.len(), self.in_dim(), self.out_dim());
        debug_assert!(rows + u.rows <= self.rows);
        // The clean rows' outputs: the targets, constants of the step.
        self.acts[0][..u.rows * d].copy_from_slice(&u.clean);
        self.forward(u.rows);
        let top = self.layers.len();
        let mut target = std::mem::take(&mut self.target);
        target.clear();
        target.extend_from_slice(&self.acts[top][..u.rows * n]);
        self.load_rows(x, idx);
        self.acts[0][rows * d..(rows + u.rows) * d].copy_from_slice(&u.perturbed);
        self.forward(rows + u.rows);
        let supervised = self.loss(y, idx, Some(1.0 / rows as f32));
        let out = &self.acts[top][rows * n..(rows + u.rows) * n];
        let unlabeled = consistency::loss_and_grad(
            out,
            &target,
            n,
            self.loss == Loss::CrossEntropy,
            weight / u.rows as f32,
            &mut self.grad[rows * n..(rows + u.rows) * n],
        );
        self.target = target;
        self.backward_and_step(rows + u.rows, lr);
        (supervised, unlabeled)
    }

    /// Back from the outputs of the `rows` rows in flight (`self.grad` holds d loss / d
    /// outputs), then one Adam step.
    fn backward_and_step(&mut self, rows: usize, lr: f32) {
        kernel::backward(
            self.par,
            &self.layers,
            RELU,
            &self.acts,
            rows,
            &mut self.grad,
            &mut self.grad_below,
            &mut self.grads,
        );
        self.adam
            .step_layers(lr as f64, &mut self.layers, &self.grads);
    }

    /// The summed loss over rows `idx` of `(x, y)`, in forward passes of at most
    /// `self.rows` rows.
    pub fn loss_sum(&mut self, x: &[f32], y: &[f32], idx: &[usize]) -> f64 {
        let mut total = 0f64;
        for chunk in idx.chunks(self.rows) {
            self.load_rows(x, chunk);
            self.forward(chunk.len());
            total += self.loss(y, chunk, None);
        }
        total
    }
}
