//! One Value-DICE update: `nu`, the actor and their optimizers, the objective's gradients on
//! bco's MLP kernel ([`super::cpu`]) and the Adam steps.

use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::Device;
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
    pub(super) plain: Device,
    pub(super) actor: BurnMlp,
    pub(super) nu: BurnMlp,
    pub(super) actor_optim: ModuleOptimizer,
    pub(super) nu_optim: ModuleOptimizer,
    /// The CPU update's buffers (made at the first update on the flex device).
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
    /// gradients on bco's MLP kernel ([`cpu`]), then both Adam steps on the device.
    pub(super) fn update(
        &mut self,
        expert: &Batch,
        replay: &Batch,
        rng: &mut impl Rng,
    ) -> Result<Losses, Error> {
        let _flush = bco_nn::FlushSubnormals::new();
        let (losses, nu_grads, actor_grads) = self.gradients(expert, replay, rng)?;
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

    /// One update's losses and the gradients of `nu` and of the actor ([`cpu::CpuUpdate`]),
    /// from these draws: the actor's `3b x a` noise, then the penalty's `b` weights. The
    /// networks' weights are read from the device and the gradients handed back to it, so
    /// that the optimizers step where the weights live (the tests hold the same objective
    /// through burn's autodiff, the reference this is checked against).
    pub(super) fn gradients(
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
        Ok((
            losses,
            self.nu.gradients(&cpu.nu_grads, &self.plain),
            self.actor.gradients(&cpu.actor_grads, &self.plain),
        ))
    }
}
