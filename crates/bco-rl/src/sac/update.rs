//! One gradient step (the module doc's steps 1-6): the squashed Gaussian's draws and their
//! backward pass, the losses' gradients through the networks on bco's MLP kernel, the
//! entropy coefficient's Adam, and the work shared between two threads.

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::Sac;
use crate::pair::Pair;
use crate::run::StepLosses;
use crate::{Batch, HALF_LOG_2PI};
use bco_nn::kernel::{self, LayerGrad, Pass};
use bco_nn::mlp::Dense;
use bco_nn::{LOG_STD_MAX, LOG_STD_MIN};

/// Every product of a step runs on the thread that calls it; the step's halves are what run
/// side by side ([`both`]).
const ONE: kernel::Parallelism = kernel::Parallelism::None;
/// SAC's networks: ReLU MLPs.
const RELU: bco_nn::Activation = bco_nn::Activation::Relu;

/// Adam on one scalar, the log entropy coefficient, in f64 (PyTorch's formula): kept in the
/// checkpoint's JSON scalars, where [`bco_nn::Adam`] is f32 and a file of its own.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ScalarAdam {
    m: f64,
    v: f64,
    t: i32,
}

impl ScalarAdam {
    fn step(&mut self, x: &mut f64, grad: f64, lr: f64) {
        let (b1, b2, eps) = (0.9, 0.999, 1e-8);
        self.t += 1;
        self.m = b1 * self.m + (1.0 - b1) * grad;
        self.v = b2 * self.v + (1.0 - b2) * grad * grad;
        let m_hat = self.m / (1.0 - b1.powi(self.t));
        let v_hat = self.v / (1.0 - b2.powi(self.t));
        *x -= lr * m_hat / (v_hat.sqrt() + eps);
    }
}

fn normals(n: usize, rng: &mut impl Rng) -> Vec<f32> {
    (0..n).map(|_| rng.sample(StandardNormal)).collect()
}

/// `1 + 1e-6`, the tanh correction's (SB3's epsilon).
const ONE_PLUS_EPS: f32 = 1.000_001;

/// Reparameterized draws from the actor's outputs (each row: means, then log stds) with the
/// noise `eps` (`[B, A]`, row-major): the squashed actions and each row's log-probability.
///
/// Written out in plain loops, with its backward pass ([`Draws::backward`]), rather than as
/// burn operations: on `[256, 6]` tensors the dozen small kernels and the autodiff graph
/// through them took 0.35 ms of a 4 ms gradient step on two threads; the loops take 70 us a
/// draw, nearly all of it glibc's exp, tanh and log (a test checks both passes against burn's
/// autodiff).
pub(super) struct Draws {
    act_dim: usize,
    /// `tanh(u)`, `u = mean + std * eps` (`[B, A]`).
    pub(super) actions: Vec<f32>,
    /// `log N(u; mean, std) - log(1 - tanh(u)^2 + 1e-6)` summed over a row (SB3's
    /// `TanhBijector` correction; `[B]`).
    pub(super) log_prob: Vec<f32>,
    /// `exp(clamp(log_std))` (`[B, A]`), for the backward pass.
    std: Vec<f32>,
}

impl Draws {
    pub(super) fn new(out: &[f32], eps: &[f32], act_dim: usize) -> Self {
        let rows = eps.len() / act_dim;
        let mut draws = Self {
            act_dim,
            actions: vec![0.0; eps.len()],
            log_prob: vec![0.0; rows],
            std: vec![0.0; eps.len()],
        };
        for r in 0..rows {
            let (mean, log_std) = out[r * 2 * act_dim..(r + 1) * 2 * act_dim].split_at(act_dim);
            let mut log_prob = 0.0f32;
            for j in 0..act_dim {
                let i = r * act_dim + j;
                let log_std = log_std[j].clamp(LOG_STD_MIN, LOG_STD_MAX);
                let std = log_std.exp();
                let a = (mean[j] + std * eps[i]).tanh();
                // log N(u; mean, std) = -eps^2 / 2 - log std - log sqrt(2 pi).
                log_prob +=
                    -0.5 * eps[i] * eps[i] - log_std - HALF_LOG_2PI - (ONE_PLUS_EPS - a * a).ln();
                draws.actions[i] = a;
                draws.std[i] = std;
            }
            draws.log_prob[r] = log_prob;
        }
        draws
    }

    /// The gradient at the actor's outputs `out` (`[B, 2A]`) of a loss whose gradient is
    /// `d_actions` at the actions and `d_log_prob` at each row's log-probability.
    pub(super) fn backward(
        &self,
        out: &[f32],
        eps: &[f32],
        d_actions: &[f32],
        d_log_prob: &[f32],
    ) -> Vec<f32> {
        let a_dim = self.act_dim;
        let mut d_out = vec![0.0; out.len()];
        for (r, &d_lp) in d_log_prob.iter().enumerate() {
            for j in 0..a_dim {
                let i = r * a_dim + j;
                let a = self.actions[i];
                // log pi has -log(1 + 1e-6 - a^2): d/da = 2a / (1 + 1e-6 - a^2); tanh's
                // slope is 1 - a^2.
                let d_a = d_actions[i] + d_lp * 2.0 * a / (ONE_PLUS_EPS - a * a);
                let d_u = d_a * (1.0 - a * a);
                let row = r * 2 * a_dim;
                d_out[row + j] = d_u;
                // log std reaches u through std (d u / d log std = std * eps) and log pi
                // directly (-1); nothing passes the clamp outside its bounds.
                let raw = out[row + a_dim + j];
                if (LOG_STD_MIN..=LOG_STD_MAX).contains(&raw) {
                    d_out[row + a_dim + j] = d_u * eps[i] * self.std[i] - d_lp;
                }
            }
        }
        d_out
    }
}

/// The kernel's passes of a gradient step, their buffers kept from step to step.
#[derive(Default)]
pub(super) struct Passes {
    /// `pi(.|s)`, kept for the actor's backward pass, and `pi(.|s')`.
    actor: Pass,
    actor_next: Pass,
    /// `Q_i(s, a)`, kept for the critics' backward passes.
    critics: [Pass; 2],
    /// `Q'_i(s', a')`.
    targets: [Pass; 2],
    /// `Q_i(s, a~)` through the updated critics, for the actor's loss.
    frozen: [Pass; 2],
}

/// A ReLU network's parameter gradients from the gradient `d_out` at its outputs, after
/// `pass`'s forward pass, each layer's weight gradient on `pair` beside the gradient passed
/// down to the layer below (the kernel's [`kernel::backward`] split over two threads: the same
/// products, so the same bits).
pub(super) fn split_backward<'p>(
    pair: Option<&Pair>,
    layers: &[Dense],
    pass: &'p mut Pass,
    rows: usize,
    d_out: &[f32],
) -> &'p [LayerGrad] {
    pass.start_backward(layers, rows, d_out);
    let Pass {
        acts,
        grads,
        grad,
        below,
        ..
    } = pass;
    for k in (1..layers.len()).rev() {
        let (l, input, g, grads_k) = (&layers[k], &acts[k], &*grad, &mut grads[k]);
        both(
            pair,
            || kernel::input_gradient(ONE, l, RELU, input, g, rows, below),
            || kernel::weight_gradients(ONE, l, input, g, rows, grads_k),
        );
        std::mem::swap(grad, below);
    }
    kernel::weight_gradients(ONE, &layers[0], &acts[0], grad, rows, &mut grads[0]);
    grads
}

/// Each row of `x` (`[rows, a]`) after the same row of `obs` (`[rows, o]`): a critic's input.
pub(super) fn beside(obs: &[f32], o: usize, x: &[f32], a: usize) -> Vec<f32> {
    obs.chunks_exact(o)
        .zip(x.chunks_exact(a))
        .flat_map(|(s, x)| s.iter().chain(x).copied())
        .collect()
}

/// `(Q(s, a), d sum(Q) / d a)` row by row for a critic on the rows of `sa`, its layers held
/// fixed: the gradient passed down the layers, then through the first layer's rows for the
/// action inputs (those after the `o` observation inputs).
fn value_and_action_slope(
    critic: &[Dense],
    pass: &mut Pass,
    sa: &[f32],
    rows: usize,
    o: usize,
) -> (Vec<f32>, Vec<f32>) {
    let q = pass.forward(ONE, critic, sa, rows).to_vec();
    pass.start_backward(critic, rows, &vec![1.0; rows]);
    let Pass {
        acts, grad, below, ..
    } = pass;
    for k in (1..critic.len()).rev() {
        kernel::input_gradient(ONE, &critic[k], RELU, &acts[k], grad, rows, below);
        std::mem::swap(grad, below);
    }
    let first = &critic[0];
    let (h, a) = (first.out_dim, first.in_dim - o);
    let mut slope = vec![0f32; rows * a];
    let w_actions = &first.w[o * h..];
    kernel::product(
        &mut slope,
        (rows, h, a),
        grad,
        (h, 1),
        w_actions,
        (1, h),
        ONE,
    );
    (q, slope)
}

impl Sac {
    /// One gradient step on `batch` (actions scaled to `[-1, 1]`); the noise comes from `rng`.
    /// Returns the step's losses, and the entropy coefficient it used.
    pub fn update(&mut self, batch: &Batch, rng: &mut impl Rng) -> StepLosses {
        let n = batch.size * self.act_dim;
        let (eps, eps_next) = (normals(n, rng), normals(n, rng));
        let par = self.pair.as_ref();
        let _flush = bco_nn::FlushSubnormals::new();
        let (b, o, a) = (batch.size, self.obs_dim, self.act_dim);
        let sa = beside(&batch.obs, o, &batch.actions, a);
        let (actor, critics) = (&self.weights.actor, &self.weights.critics);
        let Passes {
            actor: actor_pass,
            actor_next,
            critics: [pass_1, pass_2],
            targets: [target_1, target_2],
            frozen: [frozen_1, frozen_2],
        } = &mut self.passes;

        // 1. a~ ~ pi(.|s), reparameterized, and a' ~ pi(.|s') for the target; beside the
        //    actor's forward passes the critics' of step 4 (it needs nothing from steps 1-3),
        //    then the two draws side by side (their exp, tanh and log take 70 us each).
        let ((out, out_next), ()) = both(
            par,
            || {
                let out = actor_pass.forward(ONE, actor, &batch.obs, b);
                (out, actor_next.forward(ONE, actor, &batch.next_obs, b))
            },
            || {
                pass_1.forward(ONE, &critics[0], &sa, b);
                pass_2.forward(ONE, &critics[1], &sa, b);
            },
        );
        let (pi, next) = both(
            par,
            || Draws::new(out, &eps, a),
            || Draws::new(out_next, &eps_next, a),
        );

        // 2. The entropy coefficient this step uses, then its update.
        let scalars = &mut self.scalars;
        let ent_coef = scalars.log_ent_coef.exp();
        let mean_log_prob = pi.log_prob.iter().map(|&l| l as f64).sum::<f64>() / b as f64;
        let ent_coef_loss = -scalars.log_ent_coef * (mean_log_prob + self.target_entropy);
        if self.cfg.learn_ent_coef {
            let grad = -(mean_log_prob + self.target_entropy);
            scalars
                .ent_coef_optim
                .step(&mut scalars.log_ent_coef, grad, self.cfg.learning_rate);
        }

        // 3. The soft Bellman target, without gradients:
        //    y = r + gamma (1 - terminated) (min_i Q'_i(s', a') - alpha log pi(a'|s')).
        let sa_next = beside(&batch.next_obs, o, &next.actions, a);
        let targets = &self.weights.critic_targets;
        let (q1_next, q2_next) = both(
            par,
            || target_1.forward(ONE, &targets[0], &sa_next, b),
            || target_2.forward(ONE, &targets[1], &sa_next, b),
        );
        let (alpha, gamma) = (ent_coef as f32, self.cfg.gamma as f32);
        let y: Vec<f32> = (0..b)
            .map(|r| {
                let (q1, q2) = (q1_next[r], q2_next[r]);
                let min_q = if q2 < q1 { q2 } else { q1 };
                let q_next = min_q - next.log_prob[r] * alpha;
                batch.rewards[r] + (1.0 - batch.terminated[r]) * (q_next * gamma)
            })
            .collect();

        // 4. Critics: 0.5 * sum_i mean (Q_i - y)^2, each critic's half on its own thread (its
        //    gradient is its own term's), then each critic's Adam step on its thread.
        //    d/dQ_i of 0.5 mean (Q_i - y)^2 is (Q_i - y) / B.
        let half_loss = |pass: &mut Pass, layers: &[Dense]| {
            let diff: Vec<f32> = pass.outputs().iter().zip(&y).map(|(q, y)| q - y).collect();
            let mse = diff.iter().map(|d| (d * d) as f64).sum::<f64>() / b as f64;
            let d_q: Vec<f32> = diff.iter().map(|d| d / b as f32).collect();
            pass.backward(ONE, layers, b, &d_q);
            mse
        };
        let (mse1, mse2) = both(
            par,
            || half_loss(pass_1, &critics[0]),
            || half_loss(pass_2, &critics[1]),
        );
        let critic_loss_value = (mse1 + mse2) * 0.5;
        let (lr, [adam_1, adam_2]) = (self.cfg.learning_rate, &mut self.critic_adam);
        let [q1, q2] = &mut self.weights.critics;
        both(
            par,
            || adam_1.step_layers(lr, q1, &pass_1.grads),
            || adam_2.step_layers(lr, q2, &pass_2.grads),
        );

        // 5. Actor: one Adam step on mean(alpha log pi(a~|s) - min_i Q_i(s, a~)) against the
        //    updated critics held fixed. Each critic's dQ_i/da~ on its own thread; then the
        //    loss's gradient at the actions and log-probabilities, and through the draws to
        //    the actor's outputs.
        let frozen = &self.weights.critics;
        let sa_pi = beside(&batch.obs, o, &pi.actions, a);
        let ((q1_pi, slope1), (q2_pi, slope2)) = both(
            par,
            || value_and_action_slope(&frozen[0], frozen_1, &sa_pi, b, o),
            || value_and_action_slope(&frozen[1], frozen_2, &sa_pi, b, o),
        );
        let mut actor_loss_value = 0.0f64;
        let mut d_actions = vec![0.0f32; b * a];
        for r in 0..b {
            // Q_2 where it is strictly lower, as the target's minimum.
            let (min_q, slope) = if q2_pi[r] < q1_pi[r] {
                (q2_pi[r], &slope2)
            } else {
                (q1_pi[r], &slope1)
            };
            actor_loss_value += (alpha * pi.log_prob[r] - min_q) as f64;
            for j in r * a..(r + 1) * a {
                d_actions[j] = -slope[j] / b as f32;
            }
        }
        actor_loss_value /= b as f64;
        let d_out = pi.backward(
            actor_pass.outputs(),
            &eps,
            &d_actions,
            &vec![alpha / b as f32; b],
        );

        // 6. Target critics (beside the actor's Adam step: they need only step 4).
        self.scalars.gradient_steps += 1;
        let update_target = self
            .scalars
            .gradient_steps
            .is_multiple_of(self.cfg.target_update_interval as u64);
        // The actor's backward pass through its layers, each layer's weight gradient beside
        // the gradient passed down.
        let grads = split_backward(par, &self.weights.actor, actor_pass, b, &d_out);
        let (adam, tau) = (&mut self.actor_adam, self.cfg.tau as f32);
        let super::Weights {
            actor,
            critics,
            critic_targets: targets,
        } = &mut self.weights;
        both(
            par,
            || adam.step_layers(lr, actor, grads),
            || {
                if update_target {
                    for (t, s) in targets.iter_mut().zip(critics) {
                        bco_nn::polyak(t, s, tau);
                    }
                }
            },
        );
        vec![
            ("critic_loss", critic_loss_value),
            ("actor_loss", actor_loss_value),
            ("ent_coef", ent_coef),
            ("ent_coef_loss", ent_coef_loss),
        ]
    }
}

/// `(a(), b())`: side by side on `pair` if there is one, each with subnormals flushed (the
/// float modes are per thread); one after the other otherwise.
fn both<RA, RB: Send>(
    pair: Option<&Pair>,
    a: impl FnOnce() -> RA,
    b: impl FnOnce() -> RB + Send,
) -> (RA, RB) {
    match pair {
        Some(pair) => pair.join(a, || {
            let _flush = bco_nn::FlushSubnormals::new();
            b()
        }),
        None => (a(), b()),
    }
}
