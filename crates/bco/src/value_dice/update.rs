//! One Value-DICE update: `nu`, the actor and their optimizers, the objective's gradients
//! (by hand on the CPU, [`super::cpu`]; through burn's autodiff on other devices) and the
//! Adam steps.

use burn::module::{Module, ParamId};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand_distr::StandardNormal;

use super::ValueDiceConfig;
use super::cpu;
use crate::Error;
use bco_nn::mlp::Dense;
use bco_nn::select_device;
use bco_nn::tensor2;
use bco_nn::{BurnMlp, FitPool, read};
use bco_rl::Batch;

/// The release's bounds on the actor's log standard deviation (reached through a tanh).
pub(super) const LOG_STD_MIN: f32 = -5.0;
pub(super) const LOG_STD_MAX: f32 = 2.0;
/// NumPy's float32 epsilon, added to the input gradient before its norm (as the release).
pub(super) const EPS: f32 = f32::EPSILON;

pub(super) const ACTOR_IDS: u64 = 7_000;
pub(super) const NU_IDS: u64 = 8_000;

/// What one update reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct Losses {
    /// `J(pi, nu)`, without the penalties.
    pub(super) objective: f64,
    pub(super) gradient_penalty: f64,
}

/// `nu`, the actor, their optimizers.
pub(super) struct ValueDice {
    pub(super) cfg: ValueDiceConfig,
    /// State width (observation + absorbing indicator) and action width.
    pub(super) state_dim: usize,
    pub(super) act_dim: usize,
    pub(super) ad: Device,
    pub(super) plain: Device,
    pub(super) actor: BurnMlp,
    pub(super) nu: BurnMlp,
    pub(super) actor_optim: ModuleOptimizer,
    pub(super) nu_optim: ModuleOptimizer,
    /// The CPU update's buffers (made at the first update on the flex device).
    pub(super) cpu: Option<cpu::CpuUpdate>,
}

/// The actor's reparameterized draws at `states` with noise `eps`: `tanh(mu + std * eps)`, the
/// log std squashed into `[LOG_STD_MIN, LOG_STD_MAX]` by a tanh (the release's `Actor`).
pub(super) fn sample_actions(
    actor: &BurnMlp,
    states: Tensor<2>,
    eps: Tensor<2>,
    act_dim: usize,
) -> Tensor<2> {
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

/// `w_i exp(x_i) / sum_j w_j exp(x_j)` (the release's `weighted_softmax`), shifted by the
/// largest `x` of positive weight (the release shifts by the largest of all, which divides 0
/// by 0 when that one has weight 0 and the others underflow).
pub(super) fn weighted_softmax(x: &[f32], w: &[f32]) -> Vec<f32> {
    let max = x
        .iter()
        .zip(w)
        .filter(|(_, w)| **w > 0.0)
        .map(|(x, _)| *x)
        .fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f64> = x
        .iter()
        .zip(w)
        .map(|(&x, &w)| {
            if w > 0.0 {
                w as f64 * ((x - max) as f64).exp()
            } else {
                0.0
            }
        })
        .collect();
    let total: f64 = e.iter().sum();
    e.iter().map(|v| (v / total) as f32).collect()
}

impl ValueDice {
    pub(super) fn new(
        cfg: &ValueDiceConfig,
        state_dim: usize,
        act_dim: usize,
        rng: &mut bco_envs::EnvRng,
    ) -> Result<Self, Error> {
        let dims = |input: usize, out: usize| -> Vec<usize> {
            std::iter::once(input)
                .chain(cfg.hidden.iter().copied())
                .chain([out])
                .collect()
        };
        // Keras' `orthogonal` initializer (gain 1) everywhere, zero biases.
        let init = |dims: Vec<usize>, rng: &mut bco_envs::EnvRng| -> Vec<Dense> {
            dims.windows(2)
                .map(|d| bco_nn::orthogonal(d[0], d[1], 1.0, rng))
                .collect()
        };
        let actor = init(dims(state_dim, 2 * act_dim), rng);
        let nu = init(dims(state_dim + act_dim, 1), rng);
        Self::from_parts(cfg, act_dim, &actor, &nu, Vec::new(), Vec::new())
    }

    pub(super) fn from_parts(
        cfg: &ValueDiceConfig,
        act_dim: usize,
        actor: &[Dense],
        nu: &[Dense],
        actor_optim: Vec<u8>,
        nu_optim: Vec<u8>,
    ) -> Result<Self, Error> {
        let state_dim = actor.first().map_or(0, |l| l.in_dim);
        if nu.first().map(|l| l.in_dim) != Some(state_dim + act_dim)
            || actor.last().map(|l| l.out_dim) != Some(2 * act_dim)
        {
            return Err(Error::Config(
                "value-dice: the saved networks do not fit this env; remove the run directory to start again".into(),
            ));
        }
        let plain = select_device(&cfg.device)?;
        let ad = plain.clone().autodiff();
        // Keras' Adam: epsilon 1e-7.
        Ok(Self {
            cfg: cfg.clone(),
            state_dim,
            act_dim,
            actor: BurnMlp::from_dense_with_ids(actor, &ad, ACTOR_IDS),
            nu: BurnMlp::from_dense_with_ids(nu, &ad, NU_IDS).without_output_bias(),
            actor_optim: bco_nn::adam(1e-7, actor_optim)?,
            nu_optim: bco_nn::adam(1e-7, nu_optim)?,
            cpu: None,
            ad,
            plain,
        })
    }

    /// The actor's mean action `tanh(mu)` at one (standardized) state.
    pub(super) fn mean_action(&self, state: &[f32]) -> Result<Vec<f32>, Error> {
        let x = tensor2(state.to_vec(), 1, self.state_dim, &self.plain);
        let out = read(self.actor.valid().forward(x))?;
        Ok(out[..self.act_dim].iter().map(|m| m.tanh()).collect())
    }

    /// One update of `nu` and of the actor on an expert batch and a replay batch: the
    /// gradients by hand on the CPU (flex) device ([`cpu`]), through burn's autodiff
    /// elsewhere; then both Adam steps.
    pub(super) fn update(
        &mut self,
        expert: &Batch,
        replay: &Batch,
        rng: &mut impl Rng,
    ) -> Result<Losses, Error> {
        let _flush = bco_nn::FlushSubnormals::new();
        let (losses, nu_grads, actor_grads) = if self.plain == Device::flex() {
            self.cpu_gradients(expert, replay, rng)?
        } else {
            self.burn_gradients(expert, replay, rng)?
        };
        self.step(nu_grads, actor_grads);
        Ok(losses)
    }

    /// The optimizers' steps with these gradients.
    pub(super) fn step(&mut self, nu_grads: GradientsParams, actor_grads: GradientsParams) {
        // The optimizers get the only handles, so that they update the weights in place.
        let nu = std::mem::replace(&mut self.nu, BurnMlp::empty());
        let actor = std::mem::replace(&mut self.actor, BurnMlp::empty());
        let (nu_lr, actor_lr) = (self.cfg.nu_learning_rate, self.cfg.actor_learning_rate);
        let (nu_optim, actor_optim) = (&mut self.nu_optim, &mut self.actor_optim);
        let nu_step = || nu_optim.step(nu_lr, nu, nu_grads);
        let actor_step = || actor_optim.step(actor_lr, actor, actor_grads);
        // Two independent element-wise steps: on the CPU (flex) device, side by side on two
        // threads or more (the same numbers: each weight's step is its own). Other devices
        // queue them in turn.
        let pool = FitPool::current();
        let side_by_side = !matches!(pool, FitPool::Calling) && self.plain == Device::flex();
        (self.nu, self.actor) = if side_by_side {
            pool.run(|| rayon::join(nu_step, actor_step))
        } else {
            (nu_step(), actor_step())
        };
    }

    pub(super) fn coefficients(&self) -> cpu::Coefficients {
        cpu::Coefficients {
            gamma: self.cfg.discount as f32,
            r: self.cfg.replay_regularization as f32,
            gradient_penalty: self.cfg.gradient_penalty as f32,
            orthogonal_regularization: self.cfg.orthogonal_regularization as f32,
        }
    }

    /// [`ValueDice::burn_gradients`]' losses and gradients, by hand ([`cpu::CpuUpdate`]) from
    /// the same draws: the actor's `3b x a` noise, then the penalty's `b` weights.
    pub(super) fn cpu_gradients(
        &mut self,
        expert: &Batch,
        replay: &Batch,
        rng: &mut impl Rng,
    ) -> Result<(Losses, GradientsParams, GradientsParams), Error> {
        let (b, a) = (expert.size, self.act_dim);
        if replay.size != b {
            return Err(Error::Config(format!(
                "value-dice: an expert batch of {b} and a replay batch of {}",
                replay.size
            )));
        }
        let noise: Vec<f32> = (0..3 * b * a).map(|_| rng.sample(StandardNormal)).collect();
        let alpha: Vec<f32> = (0..b).map(|_| rng.random::<f32>()).collect();
        let actor = self.actor.to_dense()?;
        let nu = self.nu.to_dense()?;
        if !self.cpu.as_ref().is_some_and(|c| c.fits(&actor, &nu, b)) {
            self.cpu = None;
        }
        let coefficients = self.coefficients();
        let cpu = self
            .cpu
            .get_or_insert_with(|| cpu::CpuUpdate::new(&actor, &nu, b, a));
        // With several threads (`--threads`, all cores by default) the update's halves run
        // side by side on the pool, from one of its workers (cpu.rs).
        let pool = FitPool::current();
        cpu.par = pool.parallelism();
        // The worker that runs it flushes subnormals as the caller does (`update`).
        let losses = pool.run(|| {
            let _flush = bco_nn::FlushSubnormals::new();
            cpu.gradients(&actor, &nu, expert, replay, &noise, &alpha, &coefficients)
        });
        let params =
            |grads: &[bco_nn::kernel::LayerGrad], layers: &[Dense], first_id: u64, output_bias| {
                let mut params = GradientsParams::new();
                for (k, (g, l)) in grads.iter().zip(layers).enumerate() {
                    let id = first_id + 2 * k as u64;
                    let w = tensor2(g.w.clone(), l.in_dim, l.out_dim, &self.plain);
                    params.register(ParamId::from(id), w);
                    if output_bias || k + 1 < layers.len() {
                        let b = TensorData::new(g.b.clone(), [l.out_dim]);
                        params.register(
                            ParamId::from(id + 1),
                            Tensor::<1>::from_data(b, &self.plain),
                        );
                    }
                }
                params
            };
        Ok((
            losses,
            params(&cpu.nu_grads, &nu, NU_IDS, false),
            params(&cpu.actor_grads, &actor, ACTOR_IDS, true),
        ))
    }

    /// One update's losses and the gradients of `nu` and of the actor, through burn's
    /// autodiff.
    pub(super) fn burn_gradients(
        &mut self,
        expert: &Batch,
        replay: &Batch,
        rng: &mut impl Rng,
    ) -> Result<(Losses, GradientsParams, GradientsParams), Error> {
        let (b, s, a) = (expert.size, self.state_dim, self.act_dim);
        let (gamma, r) = (
            self.cfg.discount as f32,
            self.cfg.replay_regularization as f32,
        );
        let ad = &self.ad;
        let t = |v: &[f32], cols: usize| tensor2(v.to_vec(), b, cols, ad);
        let (e_s, e_a, e_next) = (
            t(&expert.obs, s),
            t(&expert.actions, a),
            t(&expert.next_obs, s),
        );
        let (r_s, r_a, r_next) = (
            t(&replay.obs, s),
            t(&replay.actions, a),
            t(&replay.next_obs, s),
        );

        // The actor's actions at the expert's next states, the replay's next states and the
        // initial states (the expert batch's states), in one forward pass.
        let noise: Vec<f32> = (0..3 * b * a).map(|_| rng.sample(StandardNormal)).collect();
        let pi = sample_actions(
            &self.actor,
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
        let nu = self.nu.forward(Tensor::cat(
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
        let grad = self.nu.input_gradient(inter).add_scalar(EPS);
        let penalty = (grad.square().sum_dim(1).sqrt().sub_scalar(1.0))
            .square()
            .mean();

        // The actor's orthogonal regularization: sum over layers of |W^T W - diag|^2.
        let mut orthogonal = Tensor::<2>::zeros([1, 1], ad);
        for w in self.actor.weights() {
            let n = w.dims()[1];
            let off_diagonal = Tensor::<2>::eye(n, ad).neg().add_scalar(1.0);
            let prod = w.clone().transpose().matmul(w) * off_diagonal;
            orthogonal = orthogonal + prod.square().sum().reshape([1, 1]);
        }

        let objective_value = read(objective.clone().detach())?[0] as f64;
        let penalty_value = read(penalty.clone().detach())?[0] as f64;
        let total = objective.reshape([1, 1])
            + penalty
                .reshape([1, 1])
                .mul_scalar(self.cfg.gradient_penalty as f32)
            + orthogonal.mul_scalar(self.cfg.orthogonal_regularization as f32);
        let mut grads = total.backward();
        let nu_grads = GradientsParams::from_module(&mut grads, &self.nu);
        let actor_grads = GradientsParams::from_module(&mut grads, &self.actor);
        let losses = Losses {
            objective: objective_value,
            gradient_penalty: penalty_value,
        };
        Ok((losses, nu_grads, actor_grads))
    }
}
