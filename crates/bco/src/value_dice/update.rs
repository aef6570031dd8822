//! One Value-DICE update: `nu`, the actor and their optimizers, the objective's gradients on
//! bco's MLP kernel ([`super::cpu`]) and the Adam steps.

use rand::Rng;
use rand_distr::StandardNormal;

use super::{ValueDiceConfig, cpu};
use crate::Error;
use bco_nn::kernel::{LayerGrad, Parallelism, Pass};
use bco_nn::mlp::Dense;
use bco_nn::{Adam, FitPool};
use bco_rl::Batch;

/// The release's bounds on the actor's log standard deviation (reached through a tanh).
pub(super) const LOG_STD_MIN: f32 = -5.0;
pub(super) const LOG_STD_MAX: f32 = 2.0;
/// NumPy's float32 epsilon, added to the input gradient before its norm (as the release).
pub(super) const EPS: f32 = f32::EPSILON;

/// Keras' Adam epsilon (the release's optimizers).
pub(super) const EPSILON: f32 = 1e-7;

/// The lengths of the slices the actor's Adam and `nu`'s step: every one of the actor's,
/// every one of `nu`'s but its output bias.
pub(super) fn param_sizes(actor: &[Dense], nu: &[Dense]) -> [Vec<usize>; 2] {
    let nu_slices = (2 * nu.len()).saturating_sub(1);
    [
        bco_nn::adam::slice_sizes(actor).collect(),
        bco_nn::adam::slice_sizes(nu).take(nu_slices).collect(),
    ]
}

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
    pub(super) actor: Vec<Dense>,
    /// `nu`'s output layer has no bias: it stays 0, and its Adam steps every slice but that.
    pub(super) nu: Vec<Dense>,
    pub(super) actor_adam: Adam,
    pub(super) nu_adam: Adam,
    /// The update's buffers (made at the first update).
    pub(super) cpu: Option<cpu::CpuUpdate>,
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
        // Keras' `orthogonal` initializer (gain 1) everywhere, zero biases.
        let init = |input: usize, out: usize, rng: &mut bco_envs::EnvRng| -> Vec<Dense> {
            bco_nn::layer_dims(input, &cfg.hidden, out)
                .windows(2)
                .map(|d| bco_nn::orthogonal(d[0], d[1], 1.0, rng))
                .collect()
        };
        let actor = init(state_dim, 2 * act_dim, rng);
        let nu = init(state_dim + act_dim, 1, rng);
        Self::from_parts(cfg, act_dim, &actor, &nu, None)
    }

    pub(super) fn from_parts(
        cfg: &ValueDiceConfig,
        act_dim: usize,
        actor: &[Dense],
        nu: &[Dense],
        adams: Option<[Adam; 2]>,
    ) -> Result<Self, Error> {
        let state_dim = actor.first().map_or(0, |l| l.in_dim);
        if nu.first().map(|l| l.in_dim) != Some(state_dim + act_dim)
            || actor.last().map(|l| l.out_dim) != Some(2 * act_dim)
        {
            return Err(Error::Config(
                "value-dice: the saved networks do not fit this env; remove the run directory to start again".into(),
            ));
        }
        let [actor_adam, nu_adam] = adams.unwrap_or_else(|| {
            let [a, n] = param_sizes(actor, nu);
            [Adam::new(EPSILON, a), Adam::new(EPSILON, n)]
        });
        let mut nu = nu.to_vec();
        if let Some(last) = nu.last_mut() {
            last.b.fill(0.0);
        }
        Ok(Self {
            cfg: cfg.clone(),
            state_dim,
            act_dim,
            actor: actor.to_vec(),
            nu,
            actor_adam,
            nu_adam,
            cpu: None,
        })
    }

    /// The actor's mean action `tanh(mu)` at one (standardized) state.
    pub(super) fn mean_action(&self, state: &[f32]) -> Vec<f32> {
        Pass::default().forward(Parallelism::None, &self.actor, state, 1)[..self.act_dim]
            .iter()
            .map(|m| m.tanh())
            .collect()
    }

    /// One update of `nu` and of the actor on an expert batch and a replay batch: the
    /// gradients on bco's MLP kernel ([`cpu`]), then both Adam steps on the device.
    pub(super) fn update(
        &mut self,
        expert: &Batch,
        replay: &Batch,
        rng: &mut impl Rng,
    ) -> Result<Losses, Error> {
        let _flush = bco_nn::FlushSubnormals::new();
        let losses = self.gradients(expert, replay, rng)?;
        if let Some(cpu) = self.cpu.take() {
            self.step(&cpu.nu_grads, &cpu.actor_grads);
            self.cpu = Some(cpu);
        }
        Ok(losses)
    }

    /// The optimizers' steps with these gradients (`nu`'s output bias's is not used).
    pub(super) fn step(&mut self, nu_grads: &[LayerGrad], actor_grads: &[LayerGrad]) {
        let (nu_lr, actor_lr) = (self.cfg.nu_learning_rate, self.cfg.actor_learning_rate);
        let (nu, nu_adam) = (&mut self.nu, &mut self.nu_adam);
        let nu_slices = (2 * nu.len()).saturating_sub(1);
        let mut nu_step = || {
            let params = nu.iter_mut().flat_map(Dense::parts_mut).take(nu_slices);
            let grads = nu_grads.iter().flat_map(LayerGrad::slices);
            nu_adam.step(nu_lr, params, grads.take(nu_slices));
        };
        let (actor, actor_adam) = (&mut self.actor, &mut self.actor_adam);
        let mut actor_step = || actor_adam.step_layers(actor_lr, actor, actor_grads);
        // Two independent element-wise steps, side by side on two threads or more (the same
        // numbers: each weight's step is its own).
        let pool = FitPool::current();
        if matches!(pool, FitPool::Calling) {
            nu_step();
            actor_step();
        } else {
            pool.run(|| rayon::join(nu_step, actor_step));
        }
    }

    /// One update's losses, and the gradients of `nu` and of the actor left in
    /// [`cpu::CpuUpdate`], from these draws: the actor's `3b x a` noise, then the penalty's
    /// `b` weights (the tests hold the same objective through burn's autodiff, the reference
    /// this is checked against).
    pub(super) fn gradients(
        &mut self,
        expert: &Batch,
        replay: &Batch,
        rng: &mut impl Rng,
    ) -> Result<Losses, Error> {
        let (b, a) = (expert.size, self.act_dim);
        if replay.size != b {
            return Err(Error::Config(format!(
                "value-dice: an expert batch of {b} and a replay batch of {}",
                replay.size
            )));
        }
        let noise: Vec<f32> = (0..3 * b * a).map(|_| rng.sample(StandardNormal)).collect();
        let alpha: Vec<f32> = (0..b).map(|_| rng.random::<f32>()).collect();
        let (actor, nu) = (&self.actor, &self.nu);
        if !self.cpu.as_ref().is_some_and(|c| c.fits(actor, nu, b)) {
            self.cpu = None;
        }
        let coefficients = cpu::Coefficients {
            gamma: self.cfg.discount as f32,
            r: self.cfg.replay_regularization as f32,
            gradient_penalty: self.cfg.gradient_penalty as f32,
            orthogonal_regularization: self.cfg.orthogonal_regularization as f32,
        };
        let cpu = self
            .cpu
            .get_or_insert_with(|| cpu::CpuUpdate::new(actor, nu, b, a));
        // With several threads (`--threads`, all cores by default) the update's halves run
        // side by side on the pool, from one of its workers (cpu.rs).
        let pool = FitPool::current();
        cpu.par = pool.parallelism();
        Ok(pool.run(|| cpu.gradients(actor, nu, expert, replay, &noise, &alpha, &coefficients)))
    }

    /// The last gradients [`ValueDice::gradients`] left: `nu`'s, the actor's.
    #[cfg(test)]
    pub(super) fn last_gradients(&self) -> Option<(&[LayerGrad], &[LayerGrad])> {
        let cpu = self.cpu.as_ref()?;
        Some((&cpu.nu_grads, &cpu.actor_grads))
    }
}
