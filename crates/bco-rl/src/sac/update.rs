//! One gradient step (the module doc's steps 1-6): the squashed Gaussian's draws and their
//! backward pass, the networks' written-out backward passes, the entropy coefficient's Adam,
//! and the work shared between two threads.

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::Tensor;
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::{Sac, TwinCritic};
use crate::pair::Pair;
use crate::{Batch, Error};
use bco_nn::{BurnMlp, LOG_STD_MAX, LOG_STD_MIN, LayerGrads, read, tensor2};

/// Adam on one scalar, the log entropy coefficient. Written out (PyTorch's formula) because
/// a one-number burn module would cost a module, an optimizer record and a device round trip
/// per step for what is five lines of arithmetic.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ScalarAdam {
    pub m: f64,
    pub v: f64,
    pub t: i32,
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

/// Losses of one gradient step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Losses {
    pub critic: f64,
    pub actor: f64,
    /// The entropy coefficient used in this step.
    pub ent_coef: f64,
    pub ent_coef_loss: f64,
}

fn normals(n: usize, rng: &mut impl Rng) -> Vec<f32> {
    (0..n).map(|_| rng.sample(StandardNormal)).collect()
}

/// `log(sqrt(2 pi))`.
pub(super) const HALF_LOG_2PI: f32 = 0.918_938_5;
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

/// A ReLU network's parameter gradients, layer by layer, from the gradient `d_out` at its
/// outputs, by hand ([`BurnMlp::param_grads`], [`BurnMlp::grad_below`]: the same operations,
/// so the same bits, as burn's autodiff) so that each layer's weight gradient can run on
/// `pair` beside the gradient passed down to the layer below. `inputs` are what
/// [`BurnMlp::forward_keeping_inputs`] kept. Plain tensors, not [`GradientsParams`], so that a
/// helper thread can compute them; [`LayerGrads::register_in`] files them.
pub(super) fn mlp_backward(
    pair: Option<&Pair>,
    net: &BurnMlp,
    inputs: &[Tensor<2>],
    d_out: Tensor<2>,
) -> Vec<LayerGrads> {
    let mut layers = Vec::with_capacity(net.num_layers());
    let mut g = d_out;
    for k in (1..net.num_layers()).rev() {
        let (below, layer) = both(
            pair,
            || net.grad_below(k, &inputs[k], g.clone()),
            || net.param_grads(k, inputs[k].clone(), &g),
        );
        layers.push(layer);
        g = below;
    }
    layers.push(net.param_grads(0, inputs[0].clone(), &g));
    layers
}

/// [`mlp_backward`]'s gradients filed for an optimizer step.
pub(super) fn gradients(layers: Vec<LayerGrads>) -> GradientsParams {
    let mut grads = GradientsParams::new();
    for layer in layers {
        layer.register_in(&mut grads);
    }
    grads
}

impl Sac {
    /// One gradient step on `batch` (actions scaled to `[-1, 1]`); the noise comes from `rng`.
    pub fn update(&mut self, batch: &Batch, rng: &mut impl Rng) -> Result<Losses, Error> {
        let n = batch.size * self.act_dim;
        let (eps, eps_next) = (normals(n, rng), normals(n, rng));
        self.gradient_step(batch, eps, eps_next)
    }

    /// [`Sac::update`] with its noise drawn.
    fn gradient_step(
        &mut self,
        batch: &Batch,
        eps: Vec<f32>,
        eps_next: Vec<f32>,
    ) -> Result<Losses, Error> {
        let par = self.pair.as_ref();
        let _flush = bco_nn::FlushSubnormals::new();
        let (b, o, a) = (batch.size, self.obs_dim, self.act_dim);
        let plain = &self.plain;
        let obs = tensor2(batch.obs.clone(), b, o, plain);
        let sa = Tensor::cat(
            vec![obs.clone(), tensor2(batch.actions.clone(), b, a, plain)],
            1,
        );
        let next_obs = tensor2(batch.next_obs.clone(), b, o, plain);

        // 1. a~ ~ pi(.|s), reparameterized, and a' ~ pi(.|s') for the target; beside the
        //    actor's forward passes the critics' of step 4 (it needs nothing from steps 1-3),
        //    then the two draws side by side (their exp, tanh and log take 70 us each).
        let (actor_weights, critic_weights) = (self.actor.valid(), self.critic.valid());
        let (actor_plain, critic) = (&actor_weights, &critic_weights);
        //    Every network runs without autodiff, keeping its layers' inputs: the backward
        //    passes are written out (the actor's split between two threads).
        let (actor_side, (q1, q2)) = both(
            par,
            || -> Result<_, Error> {
                let (inputs, out) = actor_plain.forward_keeping_inputs(obs.clone());
                let out_next = actor_plain.forward(next_obs.clone());
                Ok((inputs, read(out)?, read(out_next)?))
            },
            || {
                (
                    critic.q1.forward_keeping_inputs(sa.clone()),
                    critic.q2.forward_keeping_inputs(sa),
                )
            },
        );
        let (actor_inputs, out, out_next) = actor_side?;
        let (pi, next) = both(
            par,
            || Draws::new(&out, &eps, a),
            || Draws::new(&out_next, &eps_next, a),
        );

        // 2. The entropy coefficient this step uses, then its update.
        let ent_coef = self.log_ent_coef.exp();
        let mean_log_prob = pi.log_prob.iter().map(|&l| l as f64).sum::<f64>() / b as f64;
        let ent_coef_loss = -self.log_ent_coef * (mean_log_prob + self.target_entropy);
        if self.cfg.learn_ent_coef {
            let grad = -(mean_log_prob + self.target_entropy);
            self.ent_coef_optim
                .step(&mut self.log_ent_coef, grad, self.cfg.learning_rate);
        }

        // 3. The soft Bellman target, without gradients.
        let sa_next = Tensor::cat(vec![next_obs, tensor2(next.actions, b, a, plain)], 1);
        let target = &self.critic_target;
        let (q1_next, q2_next) = both(
            par,
            || target.q1.forward(sa_next.clone()),
            || target.q2.forward(sa_next.clone()),
        );
        let log_prob_next = tensor2(next.log_prob, b, 1, plain);
        let q_next = q1_next.min_pair(q2_next) - log_prob_next.mul_scalar(ent_coef);
        let reward = tensor2(batch.rewards.clone(), b, 1, plain);
        let not_done = tensor2(batch.terminated.clone(), b, 1, plain)
            .neg()
            .add_scalar(1.0);
        let y = reward + not_done * q_next.mul_scalar(self.cfg.gamma);

        // 4. Critics: 0.5 * sum_i mean (Q_i - y)^2, each critic's half on its own thread (its
        //    gradient is its own term's), then each critic's Adam step on its thread.
        //    d/dQ_i of 0.5 mean (Q_i - y)^2 is (Q_i - y) / B.
        let half_loss = |(inputs, q): (Vec<Tensor<2>>, Tensor<2>), net: &BurnMlp| {
            let _flush = bco_nn::FlushSubnormals::new();
            let diff = q - y.clone();
            let mse = read(diff.clone().square().mean())?[0];
            let layers = mlp_backward(None, net, &inputs, diff.div_scalar(b as f32));
            Ok::<_, Error>((mse, layers))
        };
        let (r1, r2) = both(
            par,
            || half_loss(q1, &critic.q1),
            || half_loss(q2, &critic.q2),
        );
        let ((mse1, layers_1), (mse2, layers_2)) = (r1?, r2?);
        let (grads_1, grads_2) = (gradients(layers_1), gradients(layers_2));
        let critic_loss_value = ((mse1 + mse2) * 0.5) as f64;
        drop(critic_weights);
        // Each optimizer gets the only handle on its critic's weights, so that it updates them
        // in place instead of copying each (a shared tensor is copied on write).
        let TwinCritic { q1, q2 } = std::mem::replace(&mut self.critic, TwinCritic::empty());
        let (lr, [optim_1, optim_2]) = (self.cfg.learning_rate, &mut self.critic_optim);
        let (q1, q2) = both(
            par,
            || optim_1.step(lr, q1, grads_1),
            || optim_2.step(lr, q2, grads_2),
        );
        self.critic = TwinCritic { q1, q2 };

        // 5. Actor: one Adam step on mean(alpha log pi(a~|s) - min_i Q_i(s, a~)) against the
        //    updated critics held fixed. Each critic's dQ_i/da~ on its own thread; then the
        //    loss's gradient at the actions and log-probabilities, and through the draws to
        //    the actor's outputs.
        let frozen = self.critic.valid();
        let sa_pi = Tensor::cat(vec![obs, tensor2(pi.actions.clone(), b, a, plain)], 1);
        let q_and_slope = |net: &BurnMlp| -> Result<(Vec<f32>, Vec<f32>), Error> {
            let _flush = bco_nn::FlushSubnormals::new();
            let (inputs, q) = net.forward_keeping_inputs(sa_pi.clone());
            // d sum(Q) / d a~: passed down the layers, then through the first layer's rows
            // for the action inputs.
            let mut g = Tensor::<2>::ones([b, 1], plain);
            for k in (1..net.num_layers()).rev() {
                g = net.grad_below(k, &inputs[k], g);
            }
            let first = net.weights().swap_remove(0).narrow(0, o, a);
            Ok((read(q)?, read(g.matmul(first.swap_dims(0, 1)))?))
        };
        let (r1, r2) = both(par, || q_and_slope(&frozen.q1), || q_and_slope(&frozen.q2));
        let ((q1_pi, slope1), (q2_pi, slope2)) = (r1?, r2?);
        let alpha = ent_coef as f32;
        let mut actor_loss_value = 0.0f64;
        let mut d_actions = vec![0.0f32; b * a];
        for r in 0..b {
            // `min_pair`'s choice: Q_2 where it is strictly lower.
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
        let d_out = pi.backward(&out, &eps, &d_actions, &vec![alpha / b as f32; b]);

        // 6. Target critics (beside the actor's Adam step: they need only step 4).
        self.gradient_steps += 1;
        let update_target = self
            .gradient_steps
            .is_multiple_of(self.cfg.target_update_interval as u64);
        let (tau, source) = (self.cfg.tau as f32, &self.critic);
        // The actor's backward pass through its layers, each layer's weight gradient beside
        // the gradient passed down.
        let d_out = tensor2(d_out, b, 2 * a, plain);
        let grads = gradients(mlp_backward(par, actor_plain, &actor_inputs, d_out));
        // As the critics': the optimizer and the Polyak update get the only handles.
        drop((actor_inputs, actor_weights));
        let actor = std::mem::replace(&mut self.actor, BurnMlp::empty());
        let (lr, optim) = (self.cfg.learning_rate, &mut self.actor_optim);
        let target = std::mem::replace(&mut self.critic_target, TwinCritic::empty());
        let (new_actor, new_target) = both(
            par,
            || optim.step(lr, actor, grads),
            || {
                if !update_target {
                    return target;
                }
                let source = source.valid();
                TwinCritic {
                    q1: target.q1.polyak(&source.q1, tau),
                    q2: target.q2.polyak(&source.q2, tau),
                }
            },
        );
        self.actor = new_actor;
        self.critic_target = new_target;
        Ok(Losses {
            critic: critic_loss_value,
            actor: actor_loss_value,
            ent_coef,
            ent_coef_loss,
        })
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
