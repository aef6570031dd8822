//! [`Net::fit`](crate::Net::fit)'s training step on the CPU, in plain Rust: the ReLU MLP's
//! forward pass, the loss and its gradient, the backward pass and Adam, on buffers allocated
//! once per fit.
//!
//! Why not burn here: at the paper's sizes (300-200, batch 128) a step is about 24 M
//! multiply-adds, 0.5 ms of gemm, and burn's autodiff on the flex backend added nearly as much
//! again around it: a fresh zeroed buffer for every tensor (copied into a 16-byte aligned
//! one), the graph, separate passes for the bias and the ReLU, a scalar `mask_fill` for the
//! ReLU's backward pass, `log_softmax` in five passes. This runs the same products through the
//! same gemm crate that burn-flex calls (gemm 0.19, same strides: `x W`, `x^T g`, `g W^T`),
//! fuses the bias and the ReLU into one pass over each product, and steps Adam with
//! [`FusedAdam`](crate::adam::FusedAdam)'s arithmetic. Other devices (`cuda`, `tch`) keep
//! burn's autodiff ([`crate::train`]).
//!
//! The products are the same bits as burn's; the loss gradient is written as
//! `(softmax - onehot) / B` (cross-entropy) and `2 (out - y) / (dim B)` (MSE) rather than
//! taken by autodiff through burn's operations, and the losses are summed in f64, so fits
//! differ from the burn path's in the last bits (the tests compare both on the same data).
//!
//! Threads: with one thread (`NetConfig::threads = Some(1)`) every product runs on the calling
//! thread (`Parallelism::None`). With more, the large products (above gemm's threading
//! threshold of 48 x 48 x 256 multiply-adds: the 128 x 300 x 200 ones, not the output layer's)
//! are split over rayon's pool (`Parallelism::Rayon`). gemm 0.19 splits only the output's
//! tiles among threads: the blocking over the inner dimension (`kc`), hence every tile's sums
//! and their order, is chosen from the shapes alone, and packing an operand copies it without
//! arithmetic. So the bits do not depend on the thread count (tested:
//! `a_fit_gives_the_same_bits_on_one_and_two_threads`).

use crate::mlp::Dense;

/// How many threads [`matmul_on`] splits a product over.
pub use gemm::Parallelism;

/// `out[m][n] = a[m][k] b[k][n]`, each matrix given by its slice and (row, column) strides,
/// `out` row-major. One thread.
pub fn matmul(
    out: &mut [f32],
    mkn: (usize, usize, usize),
    a: &[f32],
    a_strides: (usize, usize),
    b: &[f32],
    b_strides: (usize, usize),
) {
    matmul_on(
        out,
        mkn,
        a,
        a_strides,
        b,
        b_strides,
        gemm::Parallelism::None,
    )
}

/// [`matmul`] on `par`'s threads (the same bits whatever the thread count: see the module
/// documentation).
#[allow(clippy::too_many_arguments)]
pub fn matmul_on(
    out: &mut [f32],
    (m, k, n): (usize, usize, usize),
    a: &[f32],
    (a_rs, a_cs): (usize, usize),
    b: &[f32],
    (b_rs, b_cs): (usize, usize),
    par: gemm::Parallelism,
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(out.len() >= m * n, "matmul: output too short");
    if k == 0 {
        out[..m * n].fill(0.0);
        return;
    }
    assert!(
        (m - 1) * a_rs + (k - 1) * a_cs < a.len(),
        "matmul: lhs too short"
    );
    assert!(
        (k - 1) * b_rs + (n - 1) * b_cs < b.len(),
        "matmul: rhs too short"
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

fn relu_slope(g: &mut [f32], a: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked on the line above).
        unsafe { relu_slope_avx2(g, a) };
        return;
    }
    relu_slope_elements(g, a)
}

/// The loss a fit minimizes, per sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Loss {
    /// Cross-entropy of the softmax of the outputs against a class label.
    CrossEntropy,
    /// Mean over the outputs of the squared error.
    Mse,
}

/// One layer's parameters and Adam moments.
struct Layer {
    in_dim: usize,
    out_dim: usize,
    w: Vec<f32>,
    b: Vec<f32>,
    m_w: Vec<f32>,
    v_w: Vec<f32>,
    m_b: Vec<f32>,
    v_b: Vec<f32>,
    /// This step's gradients.
    g_w: Vec<f32>,
    g_b: Vec<f32>,
}

/// A ReLU MLP being trained with Adam on the CPU.
pub(crate) struct CpuMlp {
    layers: Vec<Layer>,
    loss: Loss,
    /// `acts[k]`: the input of layer `k` for the rows in flight (`acts[0]` the batch itself),
    /// `acts[L]` the outputs; room for `rows` rows.
    acts: Vec<Vec<f32>>,
    /// The gradient at a layer's output, and the one passed below it.
    grad: Vec<f32>,
    grad_below: Vec<f32>,
    rows: usize,
    /// Adam steps taken.
    time: usize,
    epsilon: f32,
    /// The threads the products run on.
    par: gemm::Parallelism,
}

impl CpuMlp {
    /// From initial weights, with buffers for up to `rows` rows per forward pass, its products
    /// on `par`'s threads.
    pub fn new(
        layers: &[Dense],
        loss: Loss,
        rows: usize,
        epsilon: f32,
        par: gemm::Parallelism,
    ) -> Self {
        let widest = layers.iter().map(|l| l.out_dim).max().unwrap_or(0);
        let mut acts = vec![vec![0f32; rows * layers.first().map_or(0, |l| l.in_dim)]];
        acts.extend(layers.iter().map(|l| vec![0f32; rows * l.out_dim]));
        Self {
            layers: layers
                .iter()
                .map(|l| Layer {
                    in_dim: l.in_dim,
                    out_dim: l.out_dim,
                    w: l.w.clone(),
                    b: l.b.clone(),
                    m_w: vec![0.0; l.w.len()],
                    v_w: vec![0.0; l.w.len()],
                    m_b: vec![0.0; l.b.len()],
                    v_b: vec![0.0; l.b.len()],
                    g_w: vec![0.0; l.w.len()],
                    g_b: vec![0.0; l.b.len()],
                })
                .collect(),
            loss,
            acts,
            grad: vec![0.0; rows * widest],
            grad_below: vec![0.0; rows * widest],
            rows,
            time: 0,
            epsilon,
            par,
        }
    }

    pub fn to_dense(&self) -> Vec<Dense> {
        self.layers
            .iter()
            .map(|l| Dense {
                in_dim: l.in_dim,
                out_dim: l.out_dim,
                w: l.w.clone(),
                b: l.b.clone(),
            })
            .collect()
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

    /// The forward pass of the `rows` rows in `acts[0]`: each layer's product, then its bias
    /// and (hidden layers) ReLU in one pass over it.
    fn forward(&mut self, rows: usize) {
        let last = self.layers.len() - 1;
        for (k, l) in self.layers.iter().enumerate() {
            let (below, above) = self.acts.split_at_mut(k + 1);
            let (x, out) = (&below[k], &mut above[0]);
            matmul_on(
                out,
                (rows, l.in_dim, l.out_dim),
                x,
                (l.in_dim, 1),
                &l.w,
                (l.out_dim, 1),
                self.par,
            );
            let out = &mut out[..rows * l.out_dim];
            if k < last {
                for row in out.chunks_exact_mut(l.out_dim) {
                    for (o, &b) in row.iter_mut().zip(&l.b) {
                        *o = (*o + b).max(0.0);
                    }
                }
            } else {
                for row in out.chunks_exact_mut(l.out_dim) {
                    for (o, &b) in row.iter_mut().zip(&l.b) {
                        *o += b;
                    }
                }
            }
        }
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
                    let mut sq = 0f32;
                    for (&v, &t) in o.iter().zip(t) {
                        sq += (v - t) * (v - t);
                    }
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
        // Back from the outputs: `self.grad` holds d loss / d (layer k's output).
        for k in (0..self.layers.len()).rev() {
            let l = &mut self.layers[k];
            let (i, o) = (l.in_dim, l.out_dim);
            let input = &self.acts[k][..rows * i];
            let g = &self.grad[..rows * o];
            // d W = input^T g: the transposed view of the row-major input.
            matmul_on(&mut l.g_w, (i, rows, o), input, (1, i), g, (o, 1), self.par);
            l.g_b.fill(0.0);
            for row in g.chunks_exact(o) {
                for (gb, &v) in l.g_b.iter_mut().zip(row) {
                    *gb += v;
                }
            }
            if k > 0 {
                // d input = g W^T, times the ReLU's slope (1 where its output was positive).
                let below = &mut self.grad_below;
                matmul_on(below, (rows, o, i), g, (o, 1), &l.w, (1, o), self.par);
                relu_slope(&mut self.grad_below[..rows * i], input);
                std::mem::swap(&mut self.grad, &mut self.grad_below);
            }
        }
        self.time += 1;
        for l in &mut self.layers {
            let (t, e) = (self.time, self.epsilon);
            crate::adam::adam_slices(&mut l.w, &l.g_w, &mut l.m_w, &mut l.v_w, t, lr, e);
            crate::adam::adam_slices(&mut l.b, &l.g_b, &mut l.m_b, &mut l.v_b, t, lr, e);
        }
        loss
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
