//! [`ValueDice::update`](super::ValueDice)'s gradients: both networks' forward and backward
//! passes through bco's MLP kernel ([`bco_nn::kernel`]), the gradient penalty's double
//! backward and the orthogonal regularization's gradient in plain Rust on buffers allocated
//! once per learner, the work split over the pool's threads in halves (the same bits on any
//! count); [`bco_nn::Adam`] then steps both networks. The tests hold the same
//! objective through burn's autodiff and compare: the same losses and gradients to about 1e-6
//! relative.
//!
//! Why: on the flex backend a third of burn's update went to copies, element-wise passes and
//! the autodiff graph around the ~600 M multiply-adds of the products; here gemm's
//! microkernel takes about 81% of a HalfCheetah-sized update (docs/benchmarks.md).
//!
//! Notation: `b` rows per batch, `s` state and `a` action widths; the layers as the kernel
//! has them.

use bco_nn::FlushSubnormals;
use bco_nn::kernel::{
    LayerGrad, Parallelism, activations, backward, forward, input_gradient, layer_grads, product,
    relu_slope, step_down, weight_gradients,
};
use bco_nn::mlp::{Activation, Dense};

/// Value-DICE's networks: ReLU MLPs.
const RELU: Activation = Activation::Relu;
use bco_rl::Batch;

use super::update::{EPS, LOG_STD_MAX, LOG_STD_MIN, Losses, weighted_softmax};

/// The update's coefficients, as f32 (the burn path's scalars).
pub(super) struct Coefficients {
    pub gamma: f32,
    pub r: f32,
    pub gradient_penalty: f32,
    pub orthogonal_regularization: f32,
}

/// The buffers of one learner's updates, for batches of `b` rows.
pub(super) struct CpuUpdate {
    b: usize,
    s: usize,
    a: usize,
    /// `acts[0]` a network's input rows, `acts[k]` layer `k - 1`'s output (after its ReLU).
    /// The actor on `3b` rows, nu on `5b`.
    actor_acts: Vec<Vec<f32>>,
    nu_acts: Vec<Vec<f32>>,
    /// The actor's squashing, `3b x a`: `tanh` of the log-std output, the std, the action.
    tanh_ls: Vec<f32>,
    std: Vec<f32>,
    pi: Vec<f32>,
    /// d objective / d (nu's action inputs), `5b x a`.
    d_act: Vec<f32>,
    /// The backward passes (nu's on `5b` rows, then the actor's): `grad` holds the gradient
    /// at nu's last hidden layer, which both sides of the middle phase read, and the actor's
    /// side goes on in the other two.
    grad: Vec<f32>,
    grad_below: Vec<f32>,
    grad_spare: Vec<f32>,
    /// The orthogonal regularization's gradient per actor layer (before its coefficient), and
    /// W^T W.
    ortho: Vec<Vec<f32>>,
    gram: Vec<f32>,
    /// The gradient penalty's own buffers (it runs beside the actor's side).
    penalty: Penalty,
    /// The threads the update runs on (the same bits on any number: the halves of
    /// [`CpuUpdate::gradients`], and gemm splits only the output's tiles, [`bco_nn::cpu_fit`]).
    pub par: Parallelism,
    /// This update's gradients, layer by layer.
    pub actor_grads: Vec<LayerGrad>,
    pub nu_grads: Vec<LayerGrad>,
}

/// [`forward`] on two threads, each on half the rows, when `split` is given (a row's
/// outputs depend on its own inputs only, and a product's sums on its inner dimension only,
/// so the numbers are those of one pass over all the rows).
fn forward_halves(
    split: Option<Parallelism>,
    layers: &[Dense],
    acts: &mut [Vec<f32>],
    rows: usize,
    upto: usize,
) {
    let Some(side_par) = split else {
        return forward(Parallelism::None, layers, RELU, acts, rows, upto);
    };
    let half = rows / 2;
    let widths = std::iter::once(layers[0].in_dim).chain(layers.iter().map(|l| l.out_dim));
    let (mut top, mut bottom): (Vec<&mut [f32]>, Vec<&mut [f32]>) = acts
        .iter_mut()
        .zip(widths)
        .map(|(v, d)| v.split_at_mut(half * d))
        .unzip();
    FlushSubnormals::join(
        || forward(side_par, layers, RELU, &mut top, half, upto),
        || forward(side_par, layers, RELU, &mut bottom, rows - half, upto),
    );
}

/// `acc += c * add`.
fn add_scaled(acc: &mut [f32], c: f32, add: &[f32]) {
    for (a, &v) in acc.iter_mut().zip(add) {
        *a += c * v;
    }
}

/// The orthogonal regularization's gradient per layer, sum over layers of
/// |(W^T W) o (1 - I)|^2 before its coefficient: with M = (W^T W) o (1 - I) (symmetric), it
/// is 4 W M; `out[k]` gets W M.
fn orthogonal(par: Parallelism, layers: &[Dense], gram: &mut [f32], out: &mut [Vec<f32>]) {
    for (l, out) in layers.iter().zip(out) {
        let (i, o) = (l.in_dim, l.out_dim);
        product(gram, (o, i, o), &l.w, (1, o), &l.w, (o, 1), par);
        for d in 0..o {
            gram[d * o + d] = 0.0;
        }
        product(out, (i, o, o), &l.w, (o, 1), gram, (o, 1), par);
    }
}

/// The gradient penalty's buffers, on its `2b` interpolated rows.
struct Penalty {
    /// nu's input rows and its hidden layers' outputs.
    acts: Vec<Vec<f32>>,
    /// The input gradient, layer by layer: `g[k]` = d nu / d (input of layer `k`), `g[0]`
    /// the gradient at the inputs.
    g: Vec<Vec<f32>>,
    grad: Vec<f32>,
    grad_below: Vec<f32>,
    /// The penalty's gradient per nu layer's weights (before its coefficient).
    dw: Vec<Vec<f32>>,
}

/// The interpolated inputs of the penalty: `[(expert state, expert action), (replay state,
/// replay action)]` for the `(s, a)` half and then for the `(s', pi(s'))` half.
type Mixed<'a> = [[(&'a [f32], &'a [f32]); 2]; 2];

impl Penalty {
    fn new(nu: &[Dense], b: usize, widest: usize) -> Self {
        let hidden = &nu[..nu.len() - 1];
        Self {
            acts: activations(hidden, 2 * b),
            // The same widths: each layer's input.
            g: activations(hidden, 2 * b),
            grad: vec![0.0; 2 * b * widest],
            grad_below: vec![0.0; 2 * b * widest],
            dw: nu.iter().map(|l| vec![0.0; l.w.len()]).collect(),
        }
    }

    /// The penalty P = mean_rows (|d nu / d x + EPS| - 1)^2 on `mixed`'s rows blended by
    /// `alpha`, and its gradient in nu's weights (into `dw`). Its inputs are constants: no
    /// actor gradient.
    fn gradients(
        &mut self,
        par: Parallelism,
        nu: &[Dense],
        mixed: &Mixed,
        alpha: &[f32],
        (b, s, a): (usize, usize, usize),
    ) -> f64 {
        let sa = s + a;
        let x = &mut self.acts[0];
        for (k, [(es, ea), (rs, ra)]) in mixed.iter().enumerate() {
            for i in 0..b {
                let (al, om) = (alpha[i], 1.0 - alpha[i]);
                let row = &mut x[(k * b + i) * sa..(k * b + i + 1) * sa];
                for j in 0..s {
                    row[j] = es[i * s + j] * al + rs[i * s + j] * om;
                }
                for j in 0..a {
                    row[s + j] = ea[i * a + j] * al + ra[i * a + j] * om;
                }
            }
        }
        // The ReLU masks from a forward pass through the hidden layers (mask of layer k:
        // acts[k + 1] > 0), then the input gradient, a chain of masked transposed products
        // (BurnMlp::input_gradient): g_L = 1, u_k = g_{k+1} W_k^T, g_k = u_k o m_{k-1}.
        let rows = 2 * b;
        let last = nu.len() - 1;
        forward(par, nu, RELU, &mut self.acts, rows, last);
        let w_last = &nu[last].w;
        for (row, m) in self.g[last]
            .chunks_exact_mut(w_last.len())
            .zip(self.acts[last].chunks_exact(w_last.len()))
        {
            row.copy_from_slice(w_last);
            relu_slope(row, m);
        }
        for k in (0..last).rev() {
            let (i, o) = (nu[k].in_dim, nu[k].out_dim);
            let (below, above) = self.g.split_at_mut(k + 1);
            product(
                &mut below[k],
                (rows, o, i),
                &above[0],
                (o, 1),
                &nu[k].w,
                (1, o),
                par,
            );
            if k > 0 {
                relu_slope(&mut below[k][..rows * i], &self.acts[k][..rows * i]);
            }
        }
        // P = mean_rows (|g_0 + EPS| - 1)^2; dP/dg_0 = (2 / rows)(n - 1) (g_0 + EPS) / n.
        let mut penalty = 0f64;
        let d = &mut self.grad[..rows * sa];
        for (drow, grow) in d.chunks_exact_mut(sa).zip(self.g[0].chunks_exact(sa)) {
            let sq: f32 = grow.iter().map(|&v| (v + EPS) * (v + EPS)).sum();
            let n = sq.sqrt();
            penalty += ((n - 1.0) * (n - 1.0)) as f64;
            let f = 2.0 * (n - 1.0) / rows as f32 / n;
            for (dv, &v) in drow.iter_mut().zip(grow) {
                *dv = (v + EPS) * f;
            }
        }
        // Back through the chain, masks held: with D_k = dP/du_k, dW_k = D_k^T g_{k+1}
        // (g_L = 1: dW_last = D_last's column sums), D_{k+1} = (D_k W_k) o m_k. The biases only
        // set the masks: no penalty gradient.
        for (k, l) in nu.iter().enumerate() {
            let (i, o) = (l.in_dim, l.out_dim);
            let dk = &self.grad[..rows * i];
            if k < last {
                product(
                    &mut self.dw[k],
                    (i, rows, o),
                    dk,
                    (1, i),
                    &self.g[k + 1],
                    (o, 1),
                    par,
                );
                product(
                    &mut self.grad_below,
                    (rows, i, o),
                    dk,
                    (i, 1),
                    &l.w,
                    (o, 1),
                    par,
                );
                relu_slope(
                    &mut self.grad_below[..rows * o],
                    &self.acts[k + 1][..rows * o],
                );
                std::mem::swap(&mut self.grad, &mut self.grad_below);
            } else {
                // One output: W_last is [i][1].
                let sums = &mut self.dw[k][..i];
                sums.fill(0.0);
                for row in dk.chunks_exact(i) {
                    for (s, &v) in sums.iter_mut().zip(row) {
                        *s += v;
                    }
                }
            }
        }
        penalty / rows as f64
    }
}

impl CpuUpdate {
    /// Buffers for batches of `b` rows and networks shaped as `actor` and `nu`.
    pub fn new(actor: &[Dense], nu: &[Dense], b: usize, act_dim: usize) -> Self {
        let s = actor[0].in_dim;
        let widest = actor
            .iter()
            .chain(nu)
            .flat_map(|l| [l.in_dim, l.out_dim])
            .max()
            .unwrap_or(0);
        let gram = actor
            .iter()
            .map(|l| l.out_dim * l.out_dim)
            .max()
            .unwrap_or(0);
        Self {
            b,
            s,
            a: act_dim,
            actor_acts: activations(actor, 3 * b),
            nu_acts: activations(nu, 5 * b),
            tanh_ls: vec![0.0; 3 * b * act_dim],
            std: vec![0.0; 3 * b * act_dim],
            pi: vec![0.0; 3 * b * act_dim],
            d_act: vec![0.0; 5 * b * act_dim],
            grad: vec![0.0; 5 * b * widest],
            grad_below: vec![0.0; 5 * b * widest],
            grad_spare: vec![0.0; 5 * b * widest],
            ortho: actor.iter().map(|l| vec![0.0; l.w.len()]).collect(),
            gram: vec![0.0; gram],
            penalty: Penalty::new(nu, b, widest),
            par: Parallelism::None,
            actor_grads: layer_grads(actor),
            nu_grads: layer_grads(nu),
        }
    }

    /// Whether these buffers fit batches of `b` rows and these networks.
    pub fn fits(&self, actor: &[Dense], nu: &[Dense], b: usize) -> bool {
        let shapes = |g: &[LayerGrad], l: &[Dense]| {
            g.len() == l.len() && g.iter().zip(l).all(|(g, l)| g.w.len() == l.w.len())
        };
        self.b == b
            && self.s == actor[0].in_dim
            && shapes(&self.actor_grads, actor)
            && shapes(&self.nu_grads, nu)
    }

    /// The gradients of one update (into `actor_grads`, `nu_grads`; nu's output bias gets
    /// none) and its losses, from the networks' weights, the batches, the actor's noise
    /// (`3b x a` standard normal draws) and the penalty's `b` interpolation weights.
    ///
    /// In two phases, each split in two halves that run side by side on two threads or more
    /// (with more than two, each half's products on half the threads): both networks'
    /// forward passes, on half the rows each; then (after nu's output layer, one column) the
    /// actor's chain (the rest of nu's backward pass but its last hidden layer's weight
    /// gradients, then the actor's backward pass; then the orthogonal regularization) beside
    /// the penalty's side (those weight gradients, then the gradient penalty), each side's
    /// second task left to whichever thread is free first; the penalty's and the
    /// regularization's shares are added in at the end. Why not let
    /// gemm split every product: at these sizes (~35 products of 1-90 M multiply-adds) the
    /// threads meet at every one, and the two sides' products are independent. Every number
    /// is computed by the same operations in the same order on any thread count.
    #[allow(clippy::too_many_arguments)]
    pub fn gradients(
        &mut self,
        actor: &[Dense],
        nu: &[Dense],
        expert: &Batch,
        replay: &Batch,
        noise: &[f32],
        alpha: &[f32],
        c: &Coefficients,
    ) -> Losses {
        let (b, s, a, par) = (self.b, self.s, self.a, self.par);
        let sa = s + a;
        let threads = match par {
            Parallelism::None => 1,
            Parallelism::Rayon(0) => rayon::current_num_threads(),
            Parallelism::Rayon(n) => n,
        };
        // With two threads or more, the work is split in two at each phase, and each half's
        // products run on half the threads (on two, on its own thread alone).
        let side_par = match threads / 2 {
            0 | 1 => Parallelism::None,
            n => Parallelism::Rayon(n),
        };
        let split = (threads > 1).then_some(side_par);

        // The actor on cat(e_next, r_next, e_s), then the release's squashing:
        // log_std = MIN + (MAX - MIN) (tanh(z) + 1) / 2, pi = tanh(mu + exp(log_std) eps).
        let x = &mut self.actor_acts[0];
        for (k, src) in [&expert.next_obs, &replay.next_obs, &expert.obs]
            .into_iter()
            .enumerate()
        {
            x[k * b * s..(k + 1) * b * s].copy_from_slice(&src[..b * s]);
        }
        forward_halves(split, actor, &mut self.actor_acts, 3 * b, actor.len());
        let out = &self.actor_acts[actor.len()];
        let half_range = 0.5 * (LOG_STD_MAX - LOG_STD_MIN);
        for i in 0..3 * b {
            for j in 0..a {
                let (mu, z) = (out[i * 2 * a + j], out[i * 2 * a + a + j]);
                let t = z.tanh();
                let sd = ((t + 1.0) * half_range + LOG_STD_MIN).exp();
                let k = i * a + j;
                self.tanh_ls[k] = t;
                self.std[k] = sd;
                self.pi[k] = (mu + sd * noise[k]).tanh();
            }
        }
        // The actor's rows: pi_e_next, pi_r_next, pi_init.
        let pi_rows = |k: usize| k * b * a..(k + 1) * b * a;
        let (pi_e_next, pi_r_next, pi_init) = (pi_rows(0), pi_rows(1), pi_rows(2));

        // nu on its five blocks: (e_s, pi_init), (e_s, e_a), (e_next, pi_e_next), (r_s, r_a),
        // (r_next, pi_r_next).
        let blocks: [(&[f32], &[f32]); 5] = [
            (&expert.obs, &self.pi[pi_init.clone()]),
            (&expert.obs, &expert.actions),
            (&expert.next_obs, &self.pi[pi_e_next.clone()]),
            (&replay.obs, &replay.actions),
            (&replay.next_obs, &self.pi[pi_r_next.clone()]),
        ];
        let x = &mut self.nu_acts[0];
        for (k, (st, ac)) in blocks.iter().enumerate() {
            for i in 0..b {
                let row = &mut x[(k * b + i) * sa..(k * b + i + 1) * sa];
                row[..s].copy_from_slice(&st[i * s..(i + 1) * s]);
                row[s..].copy_from_slice(&ac[i * a..(i + 1) * a]);
            }
        }
        forward_halves(split, nu, &mut self.nu_acts, 5 * b, nu.len());
        let v = &self.nu_acts[nu.len()];
        let part = |k: usize| &v[k * b..(k + 1) * b];
        let (v_init, v_e, v_e_next, v_r, v_r_next) = (part(0), part(1), part(2), part(3), part(4));

        // J = sum_i p_i diff_i - ((1 - gamma)(1 - r) mean(nu_init) + r mean(replay_diff)),
        // the softmax weights p held fixed (as the release's stop_gradient).
        let (gamma, r) = (c.gamma, c.r);
        let diff: Vec<f32> = v_e
            .iter()
            .zip(v_e_next)
            .chain(v_r.iter().zip(v_r_next))
            .map(|(&v, &next)| v - next * gamma)
            .collect();
        let w: Vec<f32> = (0..2 * b)
            .map(|i| (if i < b { 1.0 - r } else { r }) / b as f32)
            .collect();
        let p = weighted_softmax(&diff, &w);
        let init_weight = (1.0 - gamma) * (1.0 - r);
        let mean = |x: &[f32]| x.iter().map(|&v| v as f64).sum::<f64>() / x.len() as f64;
        let non_linear: f64 = p
            .iter()
            .zip(&diff)
            .map(|(&p, &d)| p as f64 * d as f64)
            .sum();
        let linear = init_weight as f64 * mean(v_init) + r as f64 * mean(&diff[b..]);
        let objective = non_linear - linear;

        // d J / d nu per row.
        let g = &mut self.grad[..5 * b];
        let (bf, rb) = (b as f32, r / b as f32);
        for i in 0..b {
            g[i] = -(init_weight / bf);
            g[b + i] = p[i];
            g[2 * b + i] = -(p[i] * gamma);
            g[3 * b + i] = p[b + i] - rb;
            g[4 * b + i] = -(p[b + i] * gamma) + rb * gamma;
        }

        // nu's output layer (one unit: a few products of one column), before the middle
        // phase; then `grad` holds the gradient at nu's last hidden layer.
        let last = nu.len() - 1;
        step_down(
            side_par,
            &nu[last],
            RELU,
            &self.nu_acts[last],
            5 * b,
            &mut self.grad,
            &mut self.grad_below,
            &mut self.nu_grads[last],
        );

        // The middle phase: tasks that share only read-only inputs, ~235 M multiply-adds a
        // side at HalfCheetah's sizes. The actor's side takes nu's backward pass below its
        // last hidden layer and the actor's (one chain), then the orthogonal regularization;
        // the penalty's side the weight gradients of that hidden layer (the backward pass's
        // largest product, which nothing else waits for) and the gradient penalty. The
        // multiply-adds do not tell the time: on a Zen 3 core the actor's side (chain and
        // regularization) took about 1.65x the penalty's on one thread (docs/benchmarks.md),
        // hence the stealing below.
        let Self {
            nu_acts,
            nu_grads,
            tanh_ls,
            std,
            pi,
            d_act,
            grad,
            grad_below,
            grad_spare,
            ortho,
            gram,
            penalty,
            actor_acts,
            actor_grads,
            ..
        } = self;
        let (pi, tanh_ls, std) = (&pi[..], &tanh_ls[..], &std[..]);
        let hidden = last - 1;
        let (nu_below, nu_hidden) = nu_grads.split_at_mut(hidden);
        let (grad, nu_acts) = (&grad[..], &nu_acts[..]);
        let mut actor_side = || {
            // nu's gradient at layer 0's output.
            let g0: &[f32] = if hidden > 0 {
                let l = &nu[hidden];
                input_gradient(side_par, l, RELU, &nu_acts[hidden], grad, 5 * b, grad_below);
                backward(
                    side_par,
                    &nu[..hidden],
                    RELU,
                    nu_acts,
                    5 * b,
                    grad_below,
                    grad_spare,
                    nu_below,
                );
                grad_below
            } else {
                grad
            };
            // d J / d (nu's action inputs) = G_0 W_0[s.., :]^T.
            let h0 = nu[0].out_dim;
            product(
                d_act,
                (5 * b, h0, a),
                g0,
                (h0, 1),
                &nu[0].w[s * h0..],
                (1, h0),
                side_par,
            );
            // The actor ascends J: the gradient reversal hands it -dJ/d pi, through
            // pi = tanh(u), u = mu + std eps, std = exp(log_std), log_std through tanh(z).
            let out_w = 2 * a;
            let g = &mut grad_spare[..3 * b * out_w];
            for (k, block) in [2usize, 4, 0].into_iter().enumerate() {
                for i in 0..b {
                    for j in 0..a {
                        let q = (k * b + i) * a + j;
                        let d_pi = -d_act[(block * b + i) * a + j];
                        let pi = pi[q];
                        let du = d_pi * (1.0 - pi * pi);
                        let t = tanh_ls[q];
                        let d_log_std = du * noise[q] * std[q];
                        let row = (k * b + i) * out_w;
                        g[row + j] = du;
                        g[row + a + j] = d_log_std * half_range * (1.0 - t * t);
                    }
                }
            }
            backward(
                side_par,
                actor,
                RELU,
                actor_acts,
                3 * b,
                grad_spare,
                grad_below,
                actor_grads,
            );
        };
        let mut orthogonal_regularization = || {
            if c.orthogonal_regularization != 0.0 {
                orthogonal(side_par, actor, gram, ortho);
            }
        };
        let mut nu_hidden_weights = || {
            let (l, input) = (&nu[hidden], &nu_acts[hidden]);
            weight_gradients(side_par, l, input, grad, 5 * b, &mut nu_hidden[0]);
        };
        let mixed: Mixed = [
            [
                (&expert.obs, &expert.actions),
                (&replay.obs, &replay.actions),
            ],
            [
                (&expert.next_obs, &pi[pi_e_next]),
                (&replay.next_obs, &pi[pi_r_next]),
            ],
        ];
        let mut penalty_gradients = || penalty.gradients(side_par, nu, &mixed, alpha, (b, s, a));
        let penalty_value = if threads > 1 {
            // The two sides side by side, each with a second task queued behind its first:
            // the regularization behind the actor's chain, the penalty behind the hidden
            // layer's weight gradients. A thread that ends its own work takes what still
            // waits of the other's (rayon's work stealing), so the sides even out on a core
            // where one runs slower or faster than its multiply-adds say.
            FlushSubnormals::join(
                || FlushSubnormals::join(actor_side, orthogonal_regularization),
                || FlushSubnormals::join(nu_hidden_weights, penalty_gradients).1,
            )
            .1
        } else {
            // The hidden layer's weight gradients first, while its inputs and `grad` are
            // still in cache from the output layer's step.
            nu_hidden_weights();
            actor_side();
            orthogonal_regularization();
            penalty_gradients()
        };

        // Each term's share added in: the penalty's scaled by its coefficient, the orthogonal
        // regularization's gradient 4 W M by its own.
        for (lg, dw) in nu_grads.iter_mut().zip(&penalty.dw) {
            add_scaled(&mut lg.w, c.gradient_penalty, dw);
        }
        if c.orthogonal_regularization != 0.0 {
            for (lg, dw) in actor_grads.iter_mut().zip(ortho.iter()) {
                add_scaled(&mut lg.w, 4.0 * c.orthogonal_regularization, dw);
            }
        }
        Losses {
            objective,
            gradient_penalty: penalty_value,
        }
    }
}
