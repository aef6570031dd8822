//! The reference: the same objective through burn's autodiff, what the kernel's gradients
//! (`ValueDice::gradients`, cpu.rs) are checked against.

use super::update::*;
use super::*;
use bco_nn::kernel::LayerGrad;
use bco_nn::{BurnMlp, read, tensor2};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;
use rand_distr::StandardNormal;

/// The actor's reparameterized draws at `states` with noise `eps`: `tanh(mu + std * eps)`, the
/// log std squashed into `[LOG_STD_MIN, LOG_STD_MAX]` by a tanh (the release's `Actor`).
fn sample_actions(actor: &BurnMlp, states: Tensor<2>, eps: Tensor<2>, act_dim: usize) -> Tensor<2> {
    let out = actor.forward(states);
    let mu = out.clone().narrow(1, 0, act_dim);
    let log_std = out
        .narrow(1, act_dim, act_dim)
        .tanh()
        .add_scalar(1.0)
        .mul_scalar(0.5 * (LOG_STD_MAX - LOG_STD_MIN))
        .add_scalar(LOG_STD_MIN);
    (mu + log_std.exp() * eps).tanh()
}

/// The same values, with the gradient reversed on the way back: `nu` descends the objective
/// while the actor ascends it, and one backward pass serves both.
pub(super) fn reverse_gradient(t: Tensor<2>) -> Tensor<2> {
    t.clone().detach().mul_scalar(2.0) - t
}

impl ValueDice {
    /// One update's losses and the gradients of `nu` and of the actor, through burn's
    /// autodiff, from the draws [`ValueDice::gradients`] makes, in its order, layer by layer as
    /// the kernel's.
    pub(super) fn burn_gradients(
        &mut self,
        expert: &Batch,
        replay: &Batch,
        rng: &mut impl Rng,
    ) -> Result<(Losses, Vec<LayerGrad>, Vec<LayerGrad>), Error> {
        let (b, s, a) = (expert.size, self.state_dim, self.act_dim);
        let (gamma, r) = (
            self.cfg.discount as f32,
            self.cfg.replay_regularization as f32,
        );
        let ad = &bco_nn::Device::flex().autodiff();
        let actor = BurnMlp::from_dense(&self.actor, ad);
        let nu_net = BurnMlp::from_dense(&self.nu, ad).without_output_bias();
        let t = |v: &[f32], cols: usize| tensor2(v.to_vec(), b, cols, ad);
        let tensors = |x: &Batch| (t(&x.obs, s), t(&x.actions, a), t(&x.next_obs, s));
        let ((e_s, e_a, e_next), (r_s, r_a, r_next)) = (tensors(expert), tensors(replay));

        // The actor's actions at the expert's next states, the replay's next states and the
        // initial states (the expert batch's states), in one forward pass.
        let noise: Vec<f32> = (0..3 * b * a).map(|_| rng.sample(StandardNormal)).collect();
        let pi = sample_actions(
            &actor,
            Tensor::cat(vec![e_next.clone(), r_next.clone(), e_s.clone()], 0),
            tensor2(noise, 3 * b, a, ad),
            a,
        );
        let (pi_e_next, pi_r_next, pi_init) = (
            pi.clone().narrow(0, 0, b),
            pi.clone().narrow(0, b, b),
            pi.narrow(0, 2 * b, b),
        );

        // nu at the five kinds of input, in one forward pass.
        let sa = |s: &Tensor<2>, a: Tensor<2>| Tensor::cat(vec![s.clone(), a], 1);
        let nu = nu_net.forward(Tensor::cat(
            vec![
                sa(&e_s, reverse_gradient(pi_init)),
                sa(&e_s, e_a.clone()),
                sa(&e_next, reverse_gradient(pi_e_next.clone())),
                sa(&r_s, r_a.clone()),
                sa(&r_next, reverse_gradient(pi_r_next.clone())),
            ],
            0,
        ));
        let part = |k: usize| nu.clone().narrow(0, k * b, b);
        let (nu_init, nu_e, nu_e_next, nu_r, nu_r_next) =
            (part(0), part(1), part(2), part(3), part(4));
        let expert_diff = nu_e - nu_e_next.mul_scalar(gamma);
        let replay_diff = nu_r - nu_r_next.mul_scalar(gamma);

        // The log-sum-exp part, its softmax weights held fixed.
        let diff = Tensor::cat(vec![expert_diff, replay_diff.clone()], 0);
        let x = read(diff.clone().detach())?;
        let w: Vec<f32> = (0..2 * b)
            .map(|i| (if i < b { 1.0 - r } else { r }) / b as f32)
            .collect();
        let softmax = tensor2(weighted_softmax(&x, &w), 2 * b, 1, ad);
        let non_linear = (softmax * diff).sum();
        let linear =
            nu_init.mean().mul_scalar((1.0 - gamma) * (1.0 - r)) + replay_diff.mean().mul_scalar(r);
        let objective = non_linear - linear;

        // Gradient penalty on interpolations of expert and replay inputs (current and next).
        let alpha: Vec<f32> = (0..b).map(|_| rng.random::<f32>()).collect();
        let alpha = tensor2(alpha, b, 1, ad);
        let mix = |e: Tensor<2>, r: Tensor<2>| {
            e * alpha.clone() + r * alpha.clone().neg().add_scalar(1.0)
        };
        let inter = Tensor::cat(
            vec![
                mix(sa(&e_s, e_a), sa(&r_s, r_a)),
                mix(
                    sa(&e_next, pi_e_next.detach()),
                    sa(&r_next, pi_r_next.detach()),
                ),
            ],
            0,
        )
        .detach();
        let grad = nu_net.input_gradient(inter).add_scalar(EPS);
        let penalty = (grad.square().sum_dim(1).sqrt().sub_scalar(1.0))
            .square()
            .mean();

        // The actor's orthogonal regularization: sum over layers of |W^T W - diag|^2.
        let mut orthogonal = Tensor::<2>::zeros([1, 1], ad);
        for w in actor.weights() {
            let n = w.dims()[1];
            let off_diagonal = Tensor::<2>::eye(n, ad).neg().add_scalar(1.0);
            let prod = w.clone().transpose().matmul(w) * off_diagonal;
            orthogonal = orthogonal + prod.square().sum().reshape([1, 1]);
        }

        let losses = Losses {
            objective: read(objective.clone().detach())?[0] as f64,
            gradient_penalty: read(penalty.clone().detach())?[0] as f64,
        };
        let total = objective.reshape([1, 1])
            + penalty
                .reshape([1, 1])
                .mul_scalar(self.cfg.gradient_penalty as f32)
            + orthogonal.mul_scalar(self.cfg.orthogonal_regularization as f32);
        let mut grads = total.backward();
        let mut nu_grads = GradientsParams::from_module(&mut grads, &nu_net);
        let mut actor_grads = GradientsParams::from_module(&mut grads, &actor);
        Ok((
            losses,
            nu_net.layer_grads(&mut nu_grads)?,
            actor.layer_grads(&mut actor_grads)?,
        ))
    }
}
