//! The CPU kernel of bco's one MLP (ReLU or tanh hidden layers, `x W + b`, `W` stored
//! `[in][out]` row-major as [`Dense`] keeps it): the forward pass keeping every layer's
//! activations, the backward pass into each layer's parameter gradients, the gradient at a
//! layer's input, all on buffers kept from call to call ([`Pass`]). [`Net::fit`](crate::Net::fit)'s
//! training step ([`crate::cpu_fit`]) and every learner's update (SAC, DQN, PPO, GAIL's
//! discriminator, Value-DICE) call these; a learner writes only its loss and the gradient at the
//! outputs, and steps with [`Adam`](crate::Adam).
//!
//! Every product goes through [`product`], the gemm crate that burn-flex calls (gemm 0.19,
//! the same strides: `x W`, `x^T g`, `g W^T`); the bias and the ReLU are fused into one pass
//! over each product. For a layer with input `X` and gradient `G` at its output:
//! `dW = X^T G`, `db = sum_rows G`, and `dX = G W^T` (times the ReLU's slope `X > 0` below a
//! hidden layer).
//!
//! Threads: with `Parallelism::None` every product runs on the calling thread; with
//! `Parallelism::Rayon(n)` the large products (above gemm's threading threshold of
//! 48 x 48 x 256 multiply-adds) are split over rayon's pool. gemm 0.19 splits only the
//! output's tiles among threads: the blocking over the inner dimension (`kc`), hence every
//! tile's sums and their order, is chosen from the shapes alone, and packing an operand copies
//! it without arithmetic. So the bits do not depend on the thread count (tested:
//! `a_fit_gives_the_same_bits_on_one_and_two_threads`).

#[cfg(feature = "record-products")]
use std::cell::RefCell;

use crate::mlp::{Activation, Dense};

/// How many threads [`product`] splits a product over.
pub use gemm::Parallelism;

/// `g *= (a > 0)`: the ReLU's slope at its output `a`, written as a select that the compiler
/// vectorizes (a conditional store compiled to a branch per element: 12% of a fit).
#[inline(always)]
fn relu_slope_elements(g: &mut [f32], a: &[f32]) {
    for (g, &a) in g.iter_mut().zip(a) {
        *g = if a > 0.0 { *g } else { 0.0 };
    }
}

/// [`relu_slope_elements`] compiled for AVX2 (the same operations, 8 lanes).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn relu_slope_avx2(g: &mut [f32], a: &[f32]) {
    relu_slope_elements(g, a)
}

/// `g *= (a > 0)`, on AVX2 where the CPU has it (the same bits either way: a select).
pub fn relu_slope(g: &mut [f32], a: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked on the line above).
        unsafe { relu_slope_avx2(g, a) };
        return;
    }
    relu_slope_elements(g, a)
}

/// One matrix product as [`product`] takes it: `out (m x n) = A (m x k) B (k x n)` with each
/// operand's (row, column) strides (`(1, rows)` reads a row-major matrix transposed).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Product {
    pub m: usize,
    pub k: usize,
    pub n: usize,
    pub a_strides: (usize, usize),
    pub b_strides: (usize, usize),
}

impl Product {
    pub fn multiply_adds(&self) -> usize {
        self.m * self.k * self.n
    }
}

#[cfg(feature = "record-products")]
thread_local! {
    static RECORDED: RefCell<Option<Vec<Product>>> = const { RefCell::new(None) };
}

/// Run `f` and list the products [`product`] ran on this thread meanwhile, in order: what the
/// bound benchmarks time (an update that did nothing but its products). With the feature
/// `record-products` only (the tests'), so that no product pays for the check otherwise.
#[cfg(feature = "record-products")]
pub fn record_products<R>(f: impl FnOnce() -> R) -> (R, Vec<Product>) {
    RECORDED.with(|r| *r.borrow_mut() = Some(Vec::new()));
    let out = f();
    let products = RECORDED.with(|r| r.borrow_mut().take()).unwrap_or_default();
    (out, products)
}

/// `out[m][n] = a[m][k] b[k][n]`, each matrix given by its slice and (row, column) strides
/// (`(1, rows)` reads a row-major matrix transposed), `out` row-major, on `par`'s threads (the
/// same bits whatever the thread count: see the module documentation); listed while
/// `record_products` runs (feature `record-products`).
pub fn product(
    out: &mut [f32],
    (m, k, n): (usize, usize, usize),
    a: &[f32],
    (a_rs, a_cs): (usize, usize),
    b: &[f32],
    (b_rs, b_cs): (usize, usize),
    par: Parallelism,
) {
    #[cfg(feature = "record-products")]
    RECORDED.with(|r| {
        if let Some(v) = r.borrow_mut().as_mut() {
            v.push(Product {
                m,
                k,
                n,
                a_strides: (a_rs, a_cs),
                b_strides: (b_rs, b_cs),
            });
        }
    });
    if m == 0 || n == 0 {
        return;
    }
    assert!(out.len() >= m * n, "product: output too short");
    if k == 0 {
        out[..m * n].fill(0.0);
        return;
    }
    assert!(
        (m - 1) * a_rs + (k - 1) * a_cs < a.len(),
        "product: lhs too short"
    );
    assert!(
        (k - 1) * b_rs + (n - 1) * b_cs < b.len(),
        "product: rhs too short"
    );
    // SAFETY: the asserts above keep every index gemm reads (`i * rs + j * cs` for i < rows,
    // j < cols) inside `a` and `b`, and every one it writes inside `out`; the three slices
    // cannot alias (one is borrowed mutably). `read_dst = false`: `out` is only written
    // (dst = 0 * dst + 1 * a b, the arguments burn-flex passes).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            out.as_mut_ptr(),
            1,
            n as isize,
            false,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            0.0f32,
            1.0f32,
            false,
            false,
            false,
            par,
        );
    }
}

/// One layer's parameter gradients.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LayerGrad {
    pub w: Vec<f32>,
    pub b: Vec<f32>,
}

/// Zeroed gradients shaped as `layers`.
pub fn layer_grads(layers: &[Dense]) -> Vec<LayerGrad> {
    layers
        .iter()
        .map(|l| LayerGrad {
            w: vec![0.0; l.w.len()],
            b: vec![0.0; l.out_dim],
        })
        .collect()
}

/// Activation buffers for `rows` rows: `acts[0]` the inputs, `acts[k]` layer `k - 1`'s output.
pub fn activations(layers: &[Dense], rows: usize) -> Vec<Vec<f32>> {
    std::iter::once(layers.first().map_or(0, |l| l.in_dim))
        .chain(layers.iter().map(|l| l.out_dim))
        .map(|d| vec![0f32; rows * d])
        .collect()
}

/// Layers `0..upto` on the `rows` rows of `acts[0]`, each output kept in `acts[k + 1]`: the
/// product, then the bias and (hidden layers) the nonlinearity in one pass.
pub fn forward<A: AsRef<[f32]> + AsMut<[f32]>>(
    par: Parallelism,
    layers: &[Dense],
    activation: Activation,
    acts: &mut [A],
    rows: usize,
    upto: usize,
) {
    let last = layers.len() - 1;
    for (k, l) in layers.iter().enumerate().take(upto) {
        let (below, above) = acts.split_at_mut(k + 1);
        let (x, out) = (below[k].as_ref(), above[0].as_mut());
        let (i, o) = (l.in_dim, l.out_dim);
        product(out, (rows, i, o), x, (i, 1), &l.w, (o, 1), par);
        for row in out[..rows * o].chunks_exact_mut(o) {
            if k < last && activation == Activation::Tanh {
                for (v, &b) in row.iter_mut().zip(&l.b) {
                    *v = (*v + b).tanh();
                }
            } else if k < last {
                for (v, &b) in row.iter_mut().zip(&l.b) {
                    *v = (*v + b).max(0.0);
                }
            } else {
                for (v, &b) in row.iter_mut().zip(&l.b) {
                    *v += b;
                }
            }
        }
    }
}

/// A layer's parameter gradients from its input and the gradient `g` at its output (`rows`
/// rows): `dW = X^T G` (the transposed view of the row-major input), `db = sum_rows G`.
pub fn weight_gradients(
    par: Parallelism,
    l: &Dense,
    input: &[f32],
    g: &[f32],
    rows: usize,
    lg: &mut LayerGrad,
) {
    let (i, o) = (l.in_dim, l.out_dim);
    product(&mut lg.w, (i, rows, o), input, (1, i), g, (o, 1), par);
    lg.b.fill(0.0);
    for row in g[..rows * o].chunks_exact(o) {
        for (gb, &v) in lg.b.iter_mut().zip(row) {
            *gb += v;
        }
    }
}

/// The gradient at a layer's input, which is a hidden layer's output: `G W^T` times the
/// nonlinearity's slope there (ReLU: 1 where its output was positive; tanh: `1 - a^2`), into
/// `below`.
pub fn input_gradient(
    par: Parallelism,
    l: &Dense,
    activation: Activation,
    input: &[f32],
    g: &[f32],
    rows: usize,
    below: &mut [f32],
) {
    let (i, o) = (l.in_dim, l.out_dim);
    product(below, (rows, o, i), g, (o, 1), &l.w, (1, o), par);
    let (below, input) = (&mut below[..rows * i], &input[..rows * i]);
    match activation {
        Activation::Relu => relu_slope(below, input),
        Activation::Tanh => {
            for (g, &a) in below.iter_mut().zip(input) {
                *g *= 1.0 - a * a;
            }
        }
    }
}

/// One step of a backward pass through a layer above a hidden one: its parameter gradients,
/// then the gradient at its input, which `grad` holds on return (`grad_below` is scratch).
#[allow(clippy::too_many_arguments)]
pub fn step_down(
    par: Parallelism,
    l: &Dense,
    activation: Activation,
    input: &[f32],
    rows: usize,
    grad: &mut Vec<f32>,
    grad_below: &mut Vec<f32>,
    lg: &mut LayerGrad,
) {
    weight_gradients(par, l, input, grad, rows, lg);
    input_gradient(par, l, activation, input, grad, rows, grad_below);
    std::mem::swap(grad, grad_below);
}

/// The backward pass from `grad` (d loss / d outputs, `rows` rows) to every layer's
/// parameters, written into `grads`, from the activations [`forward`] kept; on return `grad`
/// holds the gradient at layer 0's output (below it, the inputs' gradient is `grad W_0^T`).
#[allow(clippy::too_many_arguments)]
pub fn backward(
    par: Parallelism,
    layers: &[Dense],
    activation: Activation,
    acts: &[Vec<f32>],
    rows: usize,
    grad: &mut Vec<f32>,
    grad_below: &mut Vec<f32>,
    grads: &mut [LayerGrad],
) {
    for k in (1..layers.len()).rev() {
        step_down(
            par,
            &layers[k],
            activation,
            &acts[k],
            rows,
            grad,
            grad_below,
            &mut grads[k],
        );
    }
    weight_gradients(par, &layers[0], &acts[0], grad, rows, &mut grads[0]);
}

/// One network's forward pass keeping its activations, and its backward pass into parameter
/// gradients, on buffers kept from call to call (an update allocates them at its first step,
/// again only when the shapes change).
#[derive(Clone, Debug, Default)]
pub struct Pass {
    /// The hidden layers' nonlinearity (ReLU unless set).
    pub activation: Activation,
    /// `acts[0]` the inputs, `acts[k]` layer `k - 1`'s outputs ([`activations`]).
    pub acts: Vec<Vec<f32>>,
    /// Each layer's parameter gradients from the last [`Pass::backward`].
    pub grads: Vec<LayerGrad>,
    /// The gradient passed down the layers, and its scratch twin.
    pub grad: Vec<f32>,
    pub below: Vec<f32>,
}

impl Pass {
    /// The forward pass through `layers` on the first `rows` rows of `input`; returns the
    /// outputs.
    pub fn forward(
        &mut self,
        par: Parallelism,
        layers: &[Dense],
        input: &[f32],
        rows: usize,
    ) -> &[f32] {
        let shaped = self.acts.len() == layers.len() + 1
            && self.acts[0].len() == rows * layers[0].in_dim
            && layers
                .iter()
                .zip(&self.acts[1..])
                .all(|(l, a)| a.len() == rows * l.out_dim);
        if !shaped {
            self.acts = activations(layers, rows);
        }
        let n = self.acts[0].len();
        self.acts[0].copy_from_slice(&input[..n]);
        forward(
            par,
            layers,
            self.activation,
            &mut self.acts,
            rows,
            layers.len(),
        );
        self.outputs()
    }

    /// The outputs of the last [`Pass::forward`].
    pub fn outputs(&self) -> &[f32] {
        self.acts.last().map_or(&[], |a| a.as_slice())
    }

    /// The gradient buffers sized for `layers` on `rows` rows, `grad` starting with `d_out`
    /// (the gradient at the outputs).
    pub fn start_backward(&mut self, layers: &[Dense], rows: usize, d_out: &[f32]) {
        let shaped = self.grads.len() == layers.len()
            && layers
                .iter()
                .zip(&self.grads)
                .all(|(l, g)| g.w.len() == l.w.len());
        if !shaped {
            self.grads = layer_grads(layers);
        }
        let widest = layers
            .iter()
            .map(|l| l.in_dim.max(l.out_dim))
            .max()
            .unwrap_or(0);
        for buffer in [&mut self.grad, &mut self.below] {
            buffer.resize(rows * widest, 0.0);
        }
        self.grad[..d_out.len()].copy_from_slice(d_out);
    }

    /// Every layer's parameter gradients from `d_out`, after [`Pass::forward`] on the same
    /// layers and rows ([`backward`]).
    pub fn backward(
        &mut self,
        par: Parallelism,
        layers: &[Dense],
        rows: usize,
        d_out: &[f32],
    ) -> &[LayerGrad] {
        self.start_backward(layers, rows, d_out);
        let Self {
            activation,
            acts,
            grads,
            grad,
            below,
        } = self;
        backward(par, layers, *activation, acts, rows, grad, below, grads);
        &self.grads
    }
}

/// Scale `grads` so that their global L2 norm is at most `max_norm` (PyTorch's
/// `clip_grad_norm_`, which Stable-Baselines3 applies: the coefficient
/// `max_norm / (norm + 1e-6)` where it is below 1).
pub fn clip_grad_norm<'a>(grads: impl IntoIterator<Item = &'a mut [f32]>, max_norm: f64) {
    let mut grads: Vec<&mut [f32]> = grads.into_iter().collect();
    let norm = grads
        .iter()
        .flat_map(|g| g.iter())
        .map(|&g| (g as f64) * (g as f64))
        .sum::<f64>()
        .sqrt();
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        let coef = coef as f32;
        for g in &mut grads {
            g.iter_mut().for_each(|v| *v *= coef);
        }
    }
}

impl LayerGrad {
    /// The weight and bias gradients.
    pub fn parts(&mut self) -> [&mut [f32]; 2] {
        [&mut self.w, &mut self.b]
    }

    /// The weight and bias gradients, as the optimizer reads them.
    pub fn slices(&self) -> [&[f32]; 2] {
        [&self.w, &self.b]
    }
}
