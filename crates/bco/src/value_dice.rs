//! Value-DICE (Kostrikov, Nachum & Tompson 2019): off-policy distribution matching for
//! continuous actions, as the authors' release (`google-research/value_dice`) implements it.
//!
//! A network `nu(s, a)` and a tanh-Gaussian actor `pi` play one saddle-point objective,
//!
//! ```text
//! J(pi, nu) = log E_mix[exp(nu(s, a) - gamma nu(s', a'))] - E_lin[...]
//!   E_mix = (1 - r) expert (s, a, s') + r replay (s, a, s'),     a' ~ pi(.|s')
//!   E_lin = (1 - r) (1 - gamma) E_expert[nu(s0, a0)] + r E_replay[nu(s, a) - gamma nu(s', a')],
//!           a0 ~ pi(.|s0), s0 = the expert batch's states
//! ```
//!
//! (`r` = replay regularization; the log-sum-exp's gradient is taken with its softmax weights
//! held fixed, as the release does). `nu` descends `J` plus a gradient penalty (WGAN-GP style,
//! `(|grad_x nu| - 1)^2` on interpolations of expert and replay inputs, coefficient 10); the
//! actor ascends it, with orthogonal regularization of its weights. Per environment step,
//! after `start_training_steps`, `updates_per_step` such updates, each on a batch of expert
//! transitions and a batch of the agent's replay buffer. The agent acts with its mean action
//! plus Gaussian noise (uniformly at random for the first `random_steps`).
//!
//! Absorbing states: every state gets an indicator dimension (0); an episode that ends by
//! termination (not by the time limit) leads to the absorbing state (zeros, indicator 1), which
//! leads to itself: the expert data gets one such transition per terminated episode, the
//! replay buffer up to `absorbing_per_episode`. States are standardized with the expert's
//! statistics (`std + 1e-3`), actions scaled to `[-1, 1]`.
//!
//! Value-DICE learns from demonstrations with actions: the `K` labeled ones. The policy it
//! leaves is an ordinary network file over raw observations (the standardizer and the dropped
//! indicator folded in); it acts with `tanh(mean)` mapped onto the action box. Every
//! `steps_per_iteration` environment steps the policy is evaluated (a row of `progress.csv`)
//! and the learner saved in `checkpoints/learner/iter-K/`, from which an interrupted run
//! resumes.

use std::path::Path;
use std::time::Instant;

use bco_demos::{Actions, Dataset};
use bco_envs::{Action, Env, PhysicalState, Space};
use burn::module::{Module, ParamId};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand::seq::SliceRandom;
use rand_distr::{Distribution, Normal, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::algo::{self, Commit, Demonstrations, Stage, State, stage_rng};
use crate::evaluation::Evaluator;
use crate::learner::{Budget, Labels, Learner, wrong_budget};
use bco_nn::mlp::{Dense, STD_FLOOR, Standardizer};
use bco_nn::tensor2;
use bco_nn::train::{BurnMlp, FitPool, read};
use bco_nn::{FitReport, Head, Net, select_device};
use bco_rl::run::episode_reset_seed;
use bco_rl::{Batch, ReplayBuffer};

mod cpu;

pub use cpu::{Product, update_products};

/// Value-DICE's hyperparameters; the defaults are those of the authors' release
/// (`train_eval.py` and `value_dice.py`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ValueDiceConfig {
    /// Hidden ReLU layers of `nu` and of the actor (256, 256).
    pub hidden: Vec<usize>,
    /// Adam's learning rate for `nu` (1e-3) and for the actor (1e-5).
    pub nu_learning_rate: f64,
    pub actor_learning_rate: f64,
    /// Expert and replay transitions per update (256 each).
    pub batch_size: usize,
    pub discount: f64,
    /// `r`: the weight of the agent's replay data in the objective (0.1).
    pub replay_regularization: f64,
    /// Coefficient of `nu`'s gradient penalty (10).
    pub gradient_penalty: f64,
    /// Coefficient of the actor's orthogonal regularization (1e-4).
    pub orthogonal_regularization: f64,
    /// Updates per environment step (5).
    pub updates_per_step: usize,
    /// Environment steps in all (`max_timesteps`, 1e5).
    pub total_steps: usize,
    /// Uniformly random actions for this many first steps (2000).
    pub random_steps: usize,
    /// Updates start once this many steps are taken (1000).
    pub start_training_steps: usize,
    /// Standard deviation of the Gaussian noise on the mean action while acting (0.1, in the
    /// `[-1, 1]` action scale).
    pub exploration_noise: f64,
    /// Absorbing-to-absorbing transitions added to the replay buffer after a terminated
    /// episode (10, fewer where the time limit would have come first).
    pub absorbing_per_episode: usize,
    /// Standardize states with the expert's statistics (true).
    pub normalize_states: bool,
    /// Leave the state dimensions that the expert's data never vary (std under bco's
    /// `STD_FLOOR`) unscaled, only shifted by their mean, instead of the release's scale
    /// `1 / (0 + 1e-3) = 1000` (false: the release's rule). That rule is harmless where such
    /// a dimension is constant for every policy, as the release's Ant-v2 contact forces were
    /// (always 0 with MuJoCo 2.0: openai/gym issue 1541). In Ant-v5 they are real: 54 of its
    /// 105 dimensions are 0 in the SAC expert's episodes and up to 1 in a falling agent's,
    /// 1000 once standardized. bco's other learners floor such a std to 1 as well. On Ant it
    /// did not make Value-DICE learn (docs/results/comparison).
    pub unscaled_constant_states: bool,
    /// Environment steps between evaluations (`eval_interval`, 1000).
    pub steps_per_iteration: usize,
    /// Evaluation episodes (the release's 10).
    pub eval_episodes: usize,
    /// The burn device to train on.
    pub device: String,
}

impl Default for ValueDiceConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            nu_learning_rate: 1e-3,
            actor_learning_rate: 1e-5,
            batch_size: 256,
            discount: 0.99,
            replay_regularization: 0.1,
            gradient_penalty: 10.0,
            orthogonal_regularization: 1e-4,
            updates_per_step: 5,
            total_steps: 100_000,
            random_steps: 2_000,
            start_training_steps: 1_000,
            exploration_noise: 0.1,
            absorbing_per_episode: 10,
            normalize_states: true,
            unscaled_constant_states: false,
            steps_per_iteration: 1_000,
            eval_episodes: 10,
            device: "cpu".into(),
        }
    }
}

impl ValueDiceConfig {
    pub fn validate(&self) -> Result<(), Error> {
        let bad = |s: &str| Err(Error::Config(format!("value-dice: {s}")));
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("hidden must list at least one positive width, e.g. [256, 256]");
        }
        // The bounds every net of bco has (widths, depth, parameters): a clear error, not an
        // allocation failure.
        if let Err(why) = bco_nn::train::check_hidden("hidden", &self.hidden) {
            return bad(&why);
        }
        for (name, lr) in [
            ("nu_learning_rate", self.nu_learning_rate),
            ("actor_learning_rate", self.actor_learning_rate),
        ] {
            if !(lr > 0.0 && lr.is_finite()) {
                return Err(Error::Config(format!(
                    "value-dice: {name} must be positive"
                )));
            }
        }
        if self.batch_size == 0 || self.steps_per_iteration == 0 || self.eval_episodes == 0 {
            return bad("batch_size, steps_per_iteration and eval_episodes must be at least 1");
        }
        if !(0.0..1.0).contains(&self.discount) {
            return bad("discount must lie in [0, 1)");
        }
        if !(0.0..=1.0).contains(&self.replay_regularization) {
            return bad("replay_regularization must lie in [0, 1]");
        }
        if !(self.gradient_penalty >= 0.0 && self.orthogonal_regularization >= 0.0) {
            return bad("gradient_penalty and orthogonal_regularization must not be negative");
        }
        if !(self.exploration_noise >= 0.0 && self.exploration_noise.is_finite()) {
            return bad("exploration_noise must not be negative");
        }
        Ok(())
    }
}

/// The release's bounds on the actor's log standard deviation (reached through a tanh).
const LOG_STD_MIN: f32 = -5.0;
const LOG_STD_MAX: f32 = 2.0;
/// NumPy's float32 epsilon, added to the input gradient before its norm (as the release).
const EPS: f32 = f32::EPSILON;

const ACTOR_IDS: u64 = 7_000;
const NU_IDS: u64 = 8_000;

/// What one update reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Losses {
    /// `J(pi, nu)`, without the penalties.
    objective: f64,
    gradient_penalty: f64,
}

/// `nu`, the actor, their optimizers.
struct ValueDice {
    cfg: ValueDiceConfig,
    /// State width (observation + absorbing indicator) and action width.
    state_dim: usize,
    act_dim: usize,
    ad: Device,
    plain: Device,
    actor: BurnMlp,
    nu: BurnMlp,
    actor_optim: ModuleOptimizer,
    nu_optim: ModuleOptimizer,
    /// The CPU update's buffers (made at the first update on the flex device) and threads.
    cpu: Option<cpu::CpuUpdate>,
    pool: FitPool,
}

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
fn reverse_gradient(t: Tensor<2>) -> Tensor<2> {
    t.clone().detach().mul_scalar(2.0) - t
}

/// `w_i exp(x_i) / sum_j w_j exp(x_j)` (the release's `weighted_softmax`), shifted by the
/// largest `x` of positive weight (the release shifts by the largest of all, which divides 0
/// by 0 when that one has weight 0 and the others underflow).
fn weighted_softmax(x: &[f32], w: &[f32]) -> Vec<f32> {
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
    fn new(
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

    fn from_parts(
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
            pool: FitPool::new(None),
            ad,
            plain,
        })
    }

    /// The actor's mean action `tanh(mu)` at one (standardized) state.
    fn mean_action(&self, state: &[f32]) -> Result<Vec<f32>, Error> {
        let x = tensor2(state.to_vec(), 1, self.state_dim, &self.plain);
        let out = read(self.actor.valid().forward(x))?;
        Ok(out[..self.act_dim].iter().map(|m| m.tanh()).collect())
    }

    /// One update of `nu` and of the actor on an expert batch and a replay batch: the
    /// gradients by hand on the CPU (flex) device ([`cpu`]), through burn's autodiff
    /// elsewhere; then both Adam steps.
    fn update(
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
    fn step(&mut self, nu_grads: GradientsParams, actor_grads: GradientsParams) {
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
        let side_by_side = !matches!(self.pool, FitPool::Calling) && self.plain == Device::flex();
        (self.nu, self.actor) = if side_by_side {
            self.pool.run(|| rayon::join(nu_step, actor_step))
        } else {
            (nu_step(), actor_step())
        };
    }

    fn coefficients(&self) -> cpu::Coefficients {
        cpu::Coefficients {
            gamma: self.cfg.discount as f32,
            r: self.cfg.replay_regularization as f32,
            gradient_penalty: self.cfg.gradient_penalty as f32,
            orthogonal_regularization: self.cfg.orthogonal_regularization as f32,
        }
    }

    /// [`ValueDice::burn_gradients`]' losses and gradients, by hand ([`cpu::CpuUpdate`]) from
    /// the same draws: the actor's `3b x a` noise, then the penalty's `b` weights.
    fn cpu_gradients(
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
        cpu.par = self.pool.parallelism();
        // The worker that runs it flushes subnormals as the caller does (`update`).
        let losses = self.pool.run(|| {
            let _flush = bco_nn::FlushSubnormals::new();
            cpu.gradients(&actor, &nu, expert, replay, &noise, &alpha, &coefficients)
        });
        let params = |grads: &[cpu::LayerGrad], layers: &[Dense], first_id: u64, output_bias| {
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
    fn burn_gradients(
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

/// Standardization with the expert's statistics and the absorbing indicator: what the
/// learner's networks see.
struct States {
    obs_dim: usize,
    shift: Vec<f32>,
    scale: Vec<f32>,
}

impl States {
    /// The release's `shift = -mean`, `scale = 1 / (std + 1e-3)` over the expert's states;
    /// with `unscaled_constant`, scale 1 where the std is under `STD_FLOOR`.
    fn fit(expert: &[&Dataset], obs_dim: usize, normalize: bool, unscaled_constant: bool) -> Self {
        let rows: Vec<f32> = expert
            .iter()
            .flat_map(|d| d.episodes.iter())
            .flat_map(|e| e.observations[..e.len() * obs_dim].iter().copied())
            .collect();
        let n = rows.len() / obs_dim.max(1);
        let (shift, scale) = if normalize && n > 0 {
            let st = Standardizer::fit(&rows, obs_dim, 0..n);
            // Standardizer::fit floors a vanishing std to 1; the release adds 1e-3 instead.
            let std: Vec<f64> = (0..obs_dim)
                .map(|k| {
                    let m = st.mean[k] as f64;
                    let var = (0..n)
                        .map(|r| (rows[r * obs_dim + k] as f64 - m).powi(2))
                        .sum::<f64>()
                        / n as f64;
                    var.sqrt()
                })
                .collect();
            (
                st.mean.iter().map(|m| -m).collect(),
                std.iter()
                    .map(|&s| {
                        if unscaled_constant && s < STD_FLOOR {
                            1.0
                        } else {
                            (1.0 / (s + 1e-3)) as f32
                        }
                    })
                    .collect(),
            )
        } else {
            (vec![0.0; obs_dim], vec![1.0; obs_dim])
        };
        Self {
            obs_dim,
            shift,
            scale,
        }
    }

    fn state_dim(&self) -> usize {
        self.obs_dim + 1
    }

    /// A non-absorbing state: standardized, indicator 0.
    fn state(&self, obs: &[f32]) -> Vec<f32> {
        let mut s: Vec<f32> = obs
            .iter()
            .zip(self.shift.iter().zip(&self.scale))
            .map(|(&o, (&sh, &sc))| (o + sh) * sc)
            .collect();
        s.push(0.0);
        s
    }

    /// The absorbing state: zeros, indicator 1.
    fn absorbing(&self) -> Vec<f32> {
        let mut s = vec![0.0; self.obs_dim];
        s.push(1.0);
        s
    }
}

/// `[low, high]` onto `[-1, 1]` (the release's action normalization).
fn unsquash(a: &[f32], low: &[f32], high: &[f32]) -> Vec<f32> {
    a.iter()
        .zip(low.iter().zip(high))
        .map(|(&a, (&lo, &hi))| 2.0 * (a - lo) / (hi - lo) - 1.0)
        .collect()
}

/// The expert's transitions in the learner's terms, with one absorbing transition after each
/// episode that ended by termination.
fn expert_transitions(
    demos: &Dataset,
    states: &States,
    low: &[f32],
    high: &[f32],
) -> Result<ReplayBuffer, Error> {
    let (o, a) = (states.obs_dim, low.len());
    let total: usize = demos.episodes.iter().map(|e| e.len() + 1).sum();
    let mut buffer = ReplayBuffer::new(states.state_dim(), a, total.max(1));
    for e in &demos.episodes {
        let Some(Actions::Continuous { dim, values }) = &e.actions else {
            return Err(Error::Config(
                "value-dice needs demonstrations with continuous actions: set labeled to the number of demonstrations".into(),
            ));
        };
        if *dim != a {
            return Err(Error::Config(format!(
                "value-dice: the demonstrations' actions have {dim} dimensions, the env's {a}"
            )));
        }
        for t in 0..e.len() {
            let terminal = e.terminations.get(t).copied().unwrap_or(false);
            let next = if terminal {
                states.absorbing()
            } else {
                states.state(e.observation(t + 1, o))
            };
            let action = unsquash(&values[t * a..(t + 1) * a], low, high);
            buffer.push(
                &states.state(e.observation(t, o)),
                &action,
                0.0,
                &next,
                false,
            );
            if terminal {
                let zeros = vec![0.0; a];
                buffer.push(&states.absorbing(), &zeros, 0.0, &states.absorbing(), false);
            }
        }
    }
    if buffer.is_empty() {
        return Err(Error::Config(
            "value-dice: the demonstrations hold no transitions".into(),
        ));
    }
    Ok(buffer)
}

/// Expert batches: successive random permutations of the expert transitions, `batch_size`
/// at a time across permutation boundaries (the release's `repeat().shuffle(n).batch(b)`).
struct ExpertStream {
    order: Vec<usize>,
    next: usize,
}

impl ExpertStream {
    fn new(n: usize) -> Self {
        Self {
            order: (0..n).collect(),
            next: n,
        }
    }

    fn batch(&mut self, data: &ReplayBuffer, size: usize, rng: &mut impl Rng, out: &mut Batch) {
        let rows: Vec<usize> = (0..size)
            .map(|_| {
                if self.next == self.order.len() {
                    self.order.shuffle(rng);
                    self.next = 0;
                }
                self.next += 1;
                self.order[self.next - 1]
            })
            .collect();
        data.gather(&rows, out);
    }
}

/// Store one of the agent's steps `(s, a, next observation)`, taken after `elapsed` steps of
/// its episode: a terminated step leads to the absorbing state, followed by up to
/// `absorbing_per_episode` absorbing-to-absorbing transitions with random actions (fewer
/// where the time limit `max_steps` would have come first: the release's rule).
fn store_step(
    replay: &mut ReplayBuffer,
    states: &States,
    (s, a, next_obs): (&[f32], &[f32], &[f32]),
    terminated: bool,
    elapsed: usize,
    (absorbing_per_episode, max_steps): (usize, usize),
    rng: &mut impl Rng,
) {
    let next = if terminated {
        states.absorbing()
    } else {
        states.state(next_obs)
    };
    replay.push(s, a, 0.0, &next, false);
    if terminated {
        for k in 0..absorbing_per_episode {
            if k + elapsed < max_steps {
                let random: Vec<f32> = (0..a.len())
                    .map(|_| rng.random_range(-1.0f32..=1.0))
                    .collect();
                replay.push(
                    &states.absorbing(),
                    &random,
                    0.0,
                    &states.absorbing(),
                    false,
                );
            }
        }
    }
}

/// Where the agent's own environment is between iterations.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Agent {
    /// The env's physical state and the observation there; `None` between episodes.
    env: Option<(PhysicalState, Vec<f32>)>,
    /// Steps of the episode in progress.
    elapsed: usize,
    /// Episodes begun.
    episodes: u64,
    gradient_steps: u64,
}

/// The learner, saved at the end of iteration `i` into `dir/iter-i/` (written as
/// `iter-i.tmp/`, then renamed: a folder is whole or absent).
fn save_learner(
    dir: &Path,
    i: usize,
    vd: &ValueDice,
    replay: &ReplayBuffer,
    agent: &Agent,
) -> Result<(), Error> {
    let err = |p: &Path, e: std::io::Error| Error::Run {
        path: p.to_path_buf(),
        why: e.to_string(),
    };
    let tmp = dir.join(format!("iter-{i}.tmp"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| err(&tmp, e))?;
    let meta = serde_json::json!({"role": "value-dice learner state", "iteration": i});
    // The actor over the learner's states and the [-1, 1] action scale.
    let head = Head::TanhGaussian {
        dim: vd.act_dim,
        low: vec![-1.0; vd.act_dim],
        high: vec![1.0; vd.act_dim],
    };
    Net::plain(vd.actor.to_dense()?, head).save(&tmp.join("actor.safetensors"), &meta)?;
    Net::plain(vd.nu.to_dense()?, Head::value()).save(&tmp.join("nu.safetensors"), &meta)?;
    for (name, optim) in [
        ("actor_optim.bpk", &vd.actor_optim),
        ("nu_optim.bpk", &vd.nu_optim),
    ] {
        bco_demos::atomic::write_bytes(&tmp.join(name), &bco_nn::adam_bytes(optim)?)?;
    }
    replay.save(&tmp.join("replay.safetensors"))?;
    let text = serde_json::to_string(agent)
        .map_err(|e| Error::Config(format!("value-dice state: {e}")))?;
    bco_demos::atomic::write_bytes(&tmp.join("agent.json"), text.as_bytes())?;
    let done = dir.join(format!("iter-{i}"));
    let _ = std::fs::remove_dir_all(&done);
    std::fs::rename(&tmp, &done).map_err(|e| err(&done, e))
}

/// What [`save_learner`] wrote for iteration `i`.
fn load_learner(
    dir: &Path,
    i: usize,
    cfg: &ValueDiceConfig,
    act_dim: usize,
) -> Result<(ValueDice, ReplayBuffer, Agent), Error> {
    let folder = dir.join(format!("iter-{i}"));
    let missing = |why: String| Error::Run {
        path: folder.clone(),
        why: format!(
            "cannot resume the value-dice run ({why}); remove the run directory to start again"
        ),
    };
    let bytes = |name: &str| std::fs::read(folder.join(name)).map_err(|e| missing(e.to_string()));
    let (actor, _) = Net::load(&folder.join("actor.safetensors"))?;
    let (nu, _) = Net::load(&folder.join("nu.safetensors"))?;
    let vd = ValueDice::from_parts(
        cfg,
        act_dim,
        &actor.layers,
        &nu.layers,
        bytes("actor_optim.bpk")?,
        bytes("nu_optim.bpk")?,
    )?;
    let replay = ReplayBuffer::load(&folder.join("replay.safetensors"), vd.state_dim, act_dim)?;
    let text = String::from_utf8(bytes("agent.json")?).map_err(|e| missing(e.to_string()))?;
    let agent: Agent = serde_json::from_str(&text).map_err(|e| missing(e.to_string()))?;
    Ok((vd, replay, agent))
}

/// The actor as a policy over raw observations: the standardization folded into the
/// network's standardizer and the absorbing indicator's input row dropped (it is 0 on every
/// state an environment returns).
fn export_policy(vd: &ValueDice, states: &States, low: &[f32], high: &[f32]) -> Result<Net, Error> {
    let mut layers = vd.actor.to_dense()?;
    let first = &mut layers[0];
    first.w.truncate(states.obs_dim * first.out_dim);
    first.in_dim = states.obs_dim;
    let mut net = Net::plain(
        layers,
        Head::TanhGaussian {
            dim: vd.act_dim,
            low: low.to_vec(),
            high: high.to_vec(),
        },
    );
    net.standardizer = Standardizer {
        mean: states.shift.iter().map(|s| -s).collect(),
        std: states.scale.iter().map(|s| 1.0 / s).collect(),
    };
    Ok(net)
}

impl Learner for ValueDiceConfig {
    fn name(&self) -> &'static str {
        "value-dice"
    }
    fn validate(&self) -> Result<(), Error> {
        ValueDiceConfig::validate(self)
    }
    fn budget(&self) -> Option<Budget> {
        Some(Budget::EnvSteps(self.total_steps))
    }
    fn set_budget(&mut self, budget: Budget) -> Result<(), Error> {
        match budget {
            Budget::EnvSteps(n) => self.total_steps = n,
            other => return Err(wrong_budget(self, other)),
        }
        Ok(())
    }
    fn eval_episodes(&self) -> usize {
        self.eval_episodes
    }
    fn set_eval_episodes(&mut self, n: usize) {
        self.eval_episodes = n;
    }
    fn labels(&self) -> Labels {
        Labels::Required
    }
    fn check_env(&self, env: &dyn bco_envs::Env) -> Result<(), Error> {
        match env.action_space() {
            Space::Box { .. } => Ok(()),
            other => Err(Error::Config(format!(
                "value-dice needs a continuous (Box) action space; {} has {other:?}; use gail for discrete actions",
                env.id()
            ))),
        }
    }
    fn train(
        &self,
        demos: &Demonstrations,
        evaluator: &Evaluator,
        seed: u64,
        state: State,
        commit: &mut dyn Commit,
    ) -> Result<State, Error> {
        train(self, demos, evaluator, seed, state, commit)
    }
}

/// Train Value-DICE from the labeled demonstrations.
pub fn train(
    config: &ValueDiceConfig,
    demos: &Demonstrations,
    evaluator: &Evaluator,
    seed: u64,
    mut state: State,
    observer: &mut dyn Commit,
) -> Result<State, Error> {
    config.validate()?;
    let iterations = config.total_steps.div_ceil(config.steps_per_iteration);
    if state.next_iteration >= iterations {
        return Ok(state);
    }
    let mut env = bco_envs::make(&evaluator.env_id)?;
    let (low, high) = match env.action_space() {
        Space::Box { low, high, .. } => (low.clone(), high.clone()),
        other => {
            return Err(Error::Config(format!(
                "value-dice needs a continuous (Box) action space; {} has {other:?}; use gail for discrete actions",
                evaluator.env_id
            )));
        }
    };
    let act_dim = low.len();
    let obs_dim = env.observation_space().flat_dim();
    let max_steps = env.max_episode_steps().unwrap_or(usize::MAX);
    let states = States::fit(
        &[&demos.labeled],
        obs_dim,
        config.normalize_states,
        config.unscaled_constant_states,
    );
    let expert = expert_transitions(&demos.labeled, &states, &low, &high)?;

    let (mut vd, mut replay, mut agent) = match (state.next_iteration, &state.learner_dir) {
        (0, _) => {
            let mut init = stage_rng(seed, Stage::PolicyFit, 0);
            let vd = ValueDice::new(config, states.state_dim(), act_dim, &mut init)?;
            // The release keeps room for twice the steps (absorbing transitions).
            let replay = ReplayBuffer::new(states.state_dim(), act_dim, 2 * config.total_steps);
            let agent = Agent {
                env: None,
                elapsed: 0,
                episodes: 0,
                gradient_steps: 0,
            };
            (vd, replay, agent)
        }
        (k, Some(dir)) => {
            observer.status(&format!("resuming at iteration {k}"));
            load_learner(dir, k - 1, config, act_dim)?
        }
        (_, None) => {
            return Err(Error::Config(
                "value-dice: an interrupted run resumes only from a run directory".into(),
            ));
        }
    };
    vd.pool = FitPool::new(evaluator.threads);
    let mut obs = match &agent.env {
        Some((physical, obs)) => {
            env.set_state(physical)?;
            Some(obs.clone())
        }
        None => None,
    };
    let noise = Normal::new(0.0, config.exploration_noise as f32)
        .map_err(|e| Error::Config(format!("value-dice: exploration_noise: {e}")))?;
    let (mut e_batch, mut r_batch) = (Batch::default(), Batch::default());

    while state.next_iteration < iterations {
        let start = Instant::now();
        let i = state.next_iteration;
        // Each iteration draws from a generator of its own, so that a resumed run draws what
        // an uninterrupted one would.
        let mut rng = stage_rng(seed, Stage::Rollouts, i);
        let mut stream = ExpertStream::new(expert.len());
        let (mut objective, mut penalty, mut updates) = (0.0, 0.0, 0usize);
        let end = ((i + 1) * config.steps_per_iteration).min(config.total_steps);
        observer.status(&format!("iteration {i}: acting and learning"));
        while state.env_steps < end {
            let current = match obs.take() {
                Some(o) => o,
                None => {
                    agent.elapsed = 0;
                    agent.episodes += 1;
                    env.reset(Some(episode_reset_seed(seed, agent.episodes - 1)))?
                }
            };
            let s = states.state(&current);
            // Act: at random at first, then the mean action plus Gaussian noise.
            let scaled: Vec<f32> = if state.env_steps < config.random_steps {
                (0..act_dim)
                    .map(|_| rng.random_range(-1.0f32..=1.0))
                    .collect()
            } else {
                vd.mean_action(&s)?
                    .iter()
                    .map(|m| (m + noise.sample(&mut rng)).clamp(-1.0, 1.0))
                    .collect()
            };
            let step = env.step(&Action::Continuous(bco_nn::squash(
                scaled.iter().copied(),
                &low,
                &high,
            )))?;
            state.env_steps += 1;
            store_step(
                &mut replay,
                &states,
                (&s, &scaled, &step.obs),
                step.terminated,
                agent.elapsed,
                (config.absorbing_per_episode, max_steps),
                &mut rng,
            );
            agent.elapsed += 1;
            if state.env_steps.is_multiple_of(100) {
                observer.status(&format!(
                    "iteration {i}: {} of {} environment steps",
                    state.env_steps, config.total_steps
                ));
            }
            let over = step.terminated || step.truncated || agent.elapsed >= max_steps;
            obs = (!over).then_some(step.obs);

            if state.env_steps >= config.start_training_steps {
                for _ in 0..config.updates_per_step {
                    stream.batch(&expert, config.batch_size, &mut rng, &mut e_batch);
                    replay.sample(config.batch_size, &mut rng, &mut r_batch);
                    let l = vd.update(&e_batch, &r_batch, &mut rng)?;
                    agent.gradient_steps += 1;
                    objective += l.objective;
                    penalty += l.gradient_penalty;
                    updates += 1;
                }
            }
        }
        let k = updates.max(1) as f64;
        tracing::debug!(
            iteration = i,
            objective = objective / k,
            gradient_penalty = penalty / k,
            "value-dice updates"
        );
        let fit = FitReport {
            epochs: updates,
            best_epoch: 0,
            best_val_loss: None,
            final_train_loss: (updates > 0).then_some(objective / k),
            stopped_early: false,
            train_samples: expert.len(),
            val_samples: 0,
            val_losses: Vec::new(),
            train_losses: Vec::new(),
        };
        agent.env = match &obs {
            Some(o) => Some((env.state()?, o.clone())),
            None => None,
        };
        if let Some(dir) = &state.learner_dir {
            save_learner(dir, i, &vd, &replay, &agent)?;
        }
        algo::finish_iteration(
            &mut state,
            evaluator,
            observer,
            (export_policy(&vd, &states, &low, &high)?, fit),
            None,
            start,
        )?;
        algo::commit_learner_iteration(&state, observer)?;
    }
    Ok(state)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hidden_widths_are_bounded_as_every_net_is() {
        let config = ValueDiceConfig {
            hidden: vec![bco_nn::train::MAX_HIDDEN_WIDTH + 1],
            ..Default::default()
        };
        let e = config.validate().unwrap_err().to_string();
        assert!(e.contains("value-dice") && e.contains("hidden[0]"), "{e}");
    }

    /// A learner at HalfCheetah's sizes (18 state inputs with the indicator, 6 actions,
    /// 256-256) whose orthogonal initial weights are perturbed and biases made nonzero, so that
    /// the orthogonal regularization (zero at an orthogonal matrix) and the biases' paths count.
    fn perturbed_learner(cfg: &ValueDiceConfig) -> ValueDice {
        perturbed_learner_of(cfg, 18, 6)
    }

    fn perturbed_learner_of(cfg: &ValueDiceConfig, s: usize, a: usize) -> ValueDice {
        let mut rng = bco_envs::seeded_rng(11);
        let vd = ValueDice::new(cfg, s, a, &mut rng).expect("learner");
        let perturb = |layers: Vec<Dense>, rng: &mut bco_envs::EnvRng| -> Vec<Dense> {
            layers
                .into_iter()
                .map(|mut l| {
                    for w in &mut l.w {
                        *w += 0.02 * rng.sample::<f32, _>(StandardNormal);
                    }
                    for b in &mut l.b {
                        *b = 0.05 * rng.sample::<f32, _>(StandardNormal);
                    }
                    l
                })
                .collect()
        };
        let actor = perturb(vd.actor.to_dense().expect("actor"), &mut rng);
        let nu = perturb(vd.nu.to_dense().expect("nu"), &mut rng);
        ValueDice::from_parts(cfg, a, &actor, &nu, Vec::new(), Vec::new()).expect("learner")
    }

    /// A batch of `b` transitions with standard normal states (absorbing indicator 0 but for
    /// a few absorbing rows) and uniform actions in [-1, 1].
    fn random_batch(b: usize, rng: &mut bco_envs::EnvRng) -> Batch {
        random_batch_of(b, 18, 6, rng)
    }

    fn random_batch_of(b: usize, s: usize, a: usize, rng: &mut bco_envs::EnvRng) -> Batch {
        let states = |rng: &mut bco_envs::EnvRng| -> Vec<f32> {
            (0..b * s)
                .map(|k| {
                    let absorbing = (k / s).is_multiple_of(37);
                    match (k % s == s - 1, absorbing) {
                        (true, true) => 1.0,
                        (false, true) | (true, false) => 0.0,
                        _ => rng.sample(StandardNormal),
                    }
                })
                .collect()
        };
        let obs = states(rng);
        let next_obs = states(rng);
        Batch {
            size: b,
            obs,
            actions: (0..b * a)
                .map(|_| rng.random_range(-1.0f32..=1.0))
                .collect(),
            rewards: vec![0.0; b],
            next_obs,
            terminated: vec![0.0; b],
        }
    }

    /// One update's losses and gradients of a [`perturbed_learner_of`] (`dims`: state and
    /// action widths) on these batches with the draws of `seed`: through burn's autodiff
    /// (`burn`) or by hand.
    fn one_update_gradients(
        cfg: &ValueDiceConfig,
        dims: (usize, usize),
        (expert, replay): (&Batch, &Batch),
        seed: u64,
        burn: bool,
    ) -> (Losses, GradientsParams, GradientsParams) {
        let mut vd = perturbed_learner_of(cfg, dims.0, dims.1);
        let mut rng = bco_envs::seeded_rng(seed);
        let _flush = bco_nn::FlushSubnormals::new();
        if burn {
            vd.burn_gradients(expert, replay, &mut rng)
        } else {
            vd.cpu_gradients(expert, replay, &mut rng)
        }
        .expect("gradients")
    }

    fn hidden_256() -> ValueDiceConfig {
        ValueDiceConfig {
            hidden: vec![256, 256],
            batch_size: 256,
            ..ValueDiceConfig::default()
        }
    }

    /// max |x - y| / max |y| over the two gradients of each of the layers' parameters
    /// (`biases`: how many layers have one), as (weights, biases).
    fn gradient_gap(
        x: &GradientsParams,
        y: &GradientsParams,
        first_id: u64,
        layers: usize,
        biases: usize,
    ) -> (f32, f32) {
        let gap = |a: Vec<f32>, b: Vec<f32>| {
            assert_eq!(a.len(), b.len());
            let scale = b.iter().fold(0f32, |m, v| m.max(v.abs()));
            let diff = a
                .iter()
                .zip(&b)
                .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
            assert!(scale > 0.0, "a zero gradient");
            diff / scale
        };
        let mut out = (0f32, 0f32);
        for k in 0..layers as u64 {
            let id = ParamId::from(first_id + 2 * k);
            let (a, b) = (x.get::<2>(id).expect("w"), y.get::<2>(id).expect("w"));
            out.0 = out
                .0
                .max(gap(read(a).expect("read"), read(b).expect("read")));
            if (k as usize) < biases {
                let id = ParamId::from(first_id + 2 * k + 1);
                let (a, b) = (x.get::<1>(id).expect("b"), y.get::<1>(id).expect("b"));
                out.1 = out
                    .1
                    .max(gap(read(a).expect("read"), read(b).expect("read")));
            }
        }
        out
    }

    /// The hand-written gradients (cpu.rs) against burn's autodiff on the same weights,
    /// batches and draws, every term on: the losses, and each parameter's gradient of both
    /// networks. Each term's own share of the gradients is far above the tolerance (checked
    /// by switching it off), so a wrong term fails this. Observed (2026-12-18): losses within
    /// 6e-8 relative; gradients within 7.3e-7 (nu's weights), 1.8e-7 (nu's biases), 2.3e-7 and
    /// 8.3e-8 (the actor's) of each tensor's largest entry; switching off the penalty moves
    /// nu's gradients by 1.02 of that scale, the orthogonal regularization the actor's by
    /// 0.07.
    #[test]
    fn cpu_gradients_match_burn_autodiff() {
        let cfg = hidden_256();
        let mut data = bco_envs::seeded_rng(3);
        let (expert, replay) = (random_batch(256, &mut data), random_batch(256, &mut data));
        let run = |cfg: &ValueDiceConfig, burn: bool| {
            one_update_gradients(cfg, (18, 6), (&expert, &replay), 5, burn)
        };
        let (burn, burn_nu, burn_actor) = run(&cfg, true);
        let (cpu, cpu_nu, cpu_actor) = run(&cfg, false);
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-3);
        eprintln!("losses: burn {burn:?}, cpu {cpu:?}");
        assert!(
            rel(cpu.objective, burn.objective) < 1e-5,
            "{cpu:?} {burn:?}"
        );
        assert!(rel(cpu.gradient_penalty, burn.gradient_penalty) < 1e-5);
        assert!(burn.gradient_penalty > 1e-2, "{burn:?}");
        let nu_gap = gradient_gap(&cpu_nu, &burn_nu, NU_IDS, 3, 2);
        let actor_gap = gradient_gap(&cpu_actor, &burn_actor, ACTOR_IDS, 3, 3);
        eprintln!("gradient gaps: nu {nu_gap:?}, actor {actor_gap:?}");
        let tolerance = 2e-5;
        for gap in [nu_gap.0, nu_gap.1, actor_gap.0, actor_gap.1] {
            assert!(gap < tolerance, "nu {nu_gap:?}, actor {actor_gap:?}");
        }
        // Each term's share: without the penalty nu's weight gradients move, without the
        // orthogonal regularization the actor's do, both far beyond the tolerance.
        let without = |gp: f64, ortho: f64| ValueDiceConfig {
            gradient_penalty: gp,
            orthogonal_regularization: ortho,
            ..cfg.clone()
        };
        let (_, no_gp_nu, _) = run(&without(0.0, cfg.orthogonal_regularization), false);
        let (_, _, no_ortho_actor) = run(&without(cfg.gradient_penalty, 0.0), false);
        let gp_share = gradient_gap(&no_gp_nu, &burn_nu, NU_IDS, 3, 2).0;
        let ortho_share = gradient_gap(&no_ortho_actor, &burn_actor, ACTOR_IDS, 3, 3).0;
        eprintln!("shares: penalty {gp_share}, orthogonal {ortho_share}");
        assert!(gp_share > 100.0 * tolerance && ortho_share > 100.0 * tolerance);
    }

    /// As [`cpu_gradients_match_burn_autodiff`] at Pendulum's sizes and
    /// configs/pendulum-value-dice.toml's networks (4 state inputs, 1 action, 64-64), every
    /// term on; and with one and three hidden layers, whose nu backward passes the update
    /// splits differently (cpu.rs: the last hidden layer's weight gradients go to the
    /// penalty's side). Observed (2026-12-18, 64-64): gradients within 7.6e-7 of each tensor's
    /// largest entry.
    #[test]
    fn cpu_gradients_match_burn_autodiff_on_small_networks() {
        let mut data = bco_envs::seeded_rng(13);
        let (expert, replay) = (
            random_batch_of(256, 4, 1, &mut data),
            random_batch_of(256, 4, 1, &mut data),
        );
        for hidden in [vec![64, 64], vec![64], vec![32, 64, 48]] {
            let layers = hidden.len() + 1;
            let cfg = ValueDiceConfig {
                hidden,
                ..ValueDiceConfig::default()
            };
            let run = |burn: bool| one_update_gradients(&cfg, (4, 1), (&expert, &replay), 14, burn);
            let ((burn, burn_nu, burn_actor), (cpu, cpu_nu, cpu_actor)) = (run(true), run(false));
            let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-3);
            assert!(
                rel(cpu.objective, burn.objective) < 1e-5,
                "{:?}: {cpu:?} {burn:?}",
                cfg.hidden
            );
            assert!(rel(cpu.gradient_penalty, burn.gradient_penalty) < 1e-5);
            let nu_gap = gradient_gap(&cpu_nu, &burn_nu, NU_IDS, layers, layers - 1);
            let actor_gap = gradient_gap(&cpu_actor, &burn_actor, ACTOR_IDS, layers, layers);
            eprintln!(
                "{:?}: gradient gaps: nu {nu_gap:?}, actor {actor_gap:?}",
                cfg.hidden
            );
            for gap in [nu_gap.0, nu_gap.1, actor_gap.0, actor_gap.1] {
                assert!(
                    gap < 2e-5,
                    "{:?}: nu {nu_gap:?}, actor {actor_gap:?}",
                    cfg.hidden
                );
            }
        }
    }

    /// The hand-written gradients are the same bits whether the update runs on the calling
    /// thread (`--threads 1`) or is split over two or four.
    #[test]
    fn cpu_gradients_do_not_depend_on_the_thread_count() {
        let cfg = hidden_256();
        let mut data = bco_envs::seeded_rng(8);
        let (expert, replay) = (random_batch(256, &mut data), random_batch(256, &mut data));
        let run = |threads: usize| {
            let mut vd = perturbed_learner(&cfg);
            vd.pool = FitPool::new(Some(threads));
            let mut rng = bco_envs::seeded_rng(9);
            let (losses, nu, actor) = vd
                .cpu_gradients(&expert, &replay, &mut rng)
                .expect("gradients");
            let bits = |g: &GradientsParams, first_id: u64, biases: usize| -> Vec<u32> {
                let mut out = Vec::new();
                for k in 0..3u64 {
                    let w = g.get::<2>(ParamId::from(first_id + 2 * k)).expect("w");
                    out.extend(read(w).expect("read").iter().map(|v| v.to_bits()));
                    if (k as usize) < biases {
                        let b = g.get::<1>(ParamId::from(first_id + 2 * k + 1)).expect("b");
                        out.extend(read(b).expect("read").iter().map(|v| v.to_bits()));
                    }
                }
                out
            };
            (losses, bits(&nu, NU_IDS, 2), bits(&actor, ACTOR_IDS, 3))
        };
        // Four: each half's products are split again, over two threads each.
        let one = run(1);
        for threads in [2, 4] {
            let many = run(threads);
            assert_eq!(one.0, many.0, "{threads} threads");
            assert!(
                one.1 == many.1 && one.2 == many.2,
                "gradients differ on {threads} threads"
            );
        }
    }

    /// Five updates (Adam included) from the same weights and draws, by hand and through
    /// burn's autodiff: the same losses and weights. Observed (2026-12-18): losses within
    /// 8e-7 relative; weights within 1.5e-8 of the burn path's, but nu's 256x256 layer's
    /// 5.0e-7 (Adam's first steps divide by small second moments), against 5e-5 (actor) and
    /// 5e-3 (nu) moved by the updates and weight scales of about 0.3.
    #[test]
    fn cpu_updates_match_burn_updates() {
        let cfg = hidden_256();
        let mut data = bco_envs::seeded_rng(4);
        let batches: Vec<(Batch, Batch)> = (0..5)
            .map(|_| (random_batch(256, &mut data), random_batch(256, &mut data)))
            .collect();
        let run = |burn: bool| {
            let mut vd = perturbed_learner(&cfg);
            let mut rng = bco_envs::seeded_rng(6);
            let losses: Vec<Losses> = batches
                .iter()
                .map(|(e, r)| {
                    if burn {
                        let _flush = bco_nn::FlushSubnormals::new();
                        let (l, nu, actor) = vd.burn_gradients(e, r, &mut rng).expect("update");
                        vd.step(nu, actor);
                        l
                    } else {
                        vd.update(e, r, &mut rng).expect("update")
                    }
                })
                .collect();
            let weights = [vd.actor.to_dense(), vd.nu.to_dense()].map(|l| l.expect("dense"));
            (losses, weights)
        };
        let (burn_losses, burn_weights) = run(true);
        let (cpu_losses, cpu_weights) = run(false);
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-3);
        for (c, b) in cpu_losses.iter().zip(&burn_losses) {
            eprintln!("losses: cpu {c:?}, burn {b:?}");
            assert!(rel(c.objective, b.objective) < 1e-5, "{c:?} {b:?}");
            assert!(
                rel(c.gradient_penalty, b.gradient_penalty) < 1e-5,
                "{c:?} {b:?}"
            );
        }
        let initial = perturbed_learner(&cfg);
        let initial = [initial.actor.to_dense(), initial.nu.to_dense()].map(|l| l.expect("dense"));
        for ((cpu, burn), init) in cpu_weights.iter().zip(&burn_weights).zip(&initial) {
            for ((c, b), i) in cpu.iter().zip(burn).zip(init) {
                let scale = b.w.iter().fold(0f32, |m, v| m.max(v.abs()));
                let gap = |x: &[f32], y: &[f32]| {
                    x.iter().zip(y).fold(0f32, |m, (x, y)| m.max((x - y).abs()))
                };
                let (diff, moved) = (gap(&c.w, &b.w), gap(&i.w, &b.w));
                let bias = gap(&c.b, &b.b);
                eprintln!(
                    "layer {}x{}: weights {diff:e} (moved {moved:e}, scale {scale}), biases {bias:e}",
                    b.in_dim, b.out_dim
                );
                assert!(
                    diff < 1e-5 * scale && bias < 1e-5 * scale,
                    "{diff} {bias} {scale}"
                );
                assert!(moved > 100.0 * diff.max(1e-7), "{moved} {diff}");
            }
        }
    }

    #[test]
    fn weighted_softmax_is_the_weighted_normalized_exponential() {
        let p = weighted_softmax(&[0.0, 1.0, 1000.0], &[0.5, 0.5, 0.0]);
        let e = std::f32::consts::E;
        assert!((p[0] - 1.0 / (1.0 + e)).abs() < 1e-6, "{p:?}");
        assert!((p[1] - e / (1.0 + e)).abs() < 1e-6, "{p:?}");
        assert_eq!(p[2], 0.0);
    }

    #[test]
    fn reversed_gradient_keeps_values_and_flips_gradients() {
        let device = select_device("cpu").expect("cpu").autodiff();
        let x = tensor2(vec![1.5, -2.0], 1, 2, &device).require_grad();
        let y = reverse_gradient(x.clone());
        assert_eq!(read(y.clone().detach()).expect("read"), vec![1.5, -2.0]);
        let grads = y.mul_scalar(3.0).sum().backward();
        let g = x.grad(&grads).expect("grad");
        assert_eq!(read(g).expect("read"), vec![-3.0, -3.0]);
    }

    /// Absorbing states: a terminated episode's last transition leads to the absorbing state,
    /// which leads to itself with a zero action; a truncated one bootstraps from its last
    /// observation.
    #[test]
    fn expert_transitions_add_absorbing_states_after_termination_only() {
        let episode = |terminated: bool| bco_demos::Episode {
            seed: None,
            observations: vec![0.0, 1.0, 2.0],
            actions: Some(Actions::Continuous {
                dim: 1,
                values: vec![2.0, -2.0],
            }),
            rewards: vec![0.0, 0.0],
            terminations: vec![false, terminated],
            truncations: vec![false, !terminated],
        };
        let mut demos = bco_demos::Dataset {
            env_id: "Pendulum-v1".into(),
            observation_space: Space::Box {
                low: vec![-10.0],
                high: vec![10.0],
                shape: vec![1],
            },
            action_space: Space::Box {
                low: vec![-2.0],
                high: vec![2.0],
                shape: vec![1],
            },
            episodes: vec![episode(true), episode(false)],
            info: bco_demos::DatasetInfo {
                dataset_id: "test".into(),
                algorithm_name: None,
                author: None,
                description: None,
            },
        };
        let states = States::fit(&[&demos], 1, false, false);
        let buffer = expert_transitions(&demos, &states, &[-2.0], &[2.0]).expect("transitions");
        // 2 + 1 absorbing, then 2.
        assert_eq!(buffer.len(), 5);
        let mut b = Batch::default();
        buffer.gather(&[0, 1, 2, 3, 4], &mut b);
        assert_eq!(
            b.obs,
            vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0]
        );
        assert_eq!(
            b.next_obs,
            vec![1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 2.0, 0.0]
        );
        assert_eq!(b.actions, vec![1.0, -1.0, 0.0, 1.0, -1.0]);
        demos.episodes[0].actions = None;
        assert!(expert_transitions(&demos, &states, &[-2.0], &[2.0]).is_err());
    }

    /// The release's standardization scales a dimension the expert never varies by 1000;
    /// `unscaled_constant_states` leaves it at scale 1 and the others as the release has them.
    #[test]
    fn constant_state_dimensions_are_unscaled_on_request() {
        let episode = bco_demos::Episode {
            seed: None,
            // Two dimensions: the first varies (0, 2, 4), the second is always 0.
            observations: vec![0.0, 0.0, 2.0, 0.0, 4.0, 0.0],
            actions: None,
            rewards: vec![0.0, 0.0],
            terminations: vec![false, false],
            truncations: vec![false, true],
        };
        let demos = bco_demos::Dataset {
            env_id: "test".into(),
            observation_space: Space::Box {
                low: vec![-10.0; 2],
                high: vec![10.0; 2],
                shape: vec![2],
            },
            action_space: Space::Box {
                low: vec![-1.0],
                high: vec![1.0],
                shape: vec![1],
            },
            episodes: vec![episode],
            info: bco_demos::DatasetInfo {
                dataset_id: "test".into(),
                algorithm_name: None,
                author: None,
                description: None,
            },
        };
        // Over the first two observations (the last is only a next state): mean 1, std 1.
        let release = States::fit(&[&demos], 2, true, false);
        let unscaled = States::fit(&[&demos], 2, true, true);
        let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-4);
        // A state the expert never shows: 0.5 in the constant dimension.
        let s = [3.0, 0.5];
        assert!(close(&release.state(&s), &[2.0 / 1.001, 500.0, 0.0]));
        assert!(close(&unscaled.state(&s), &[2.0 / 1.001, 0.5, 0.0]));
    }

    /// The agent's terminated step leads to the absorbing state and 10 absorbing transitions
    /// (fewer near the time limit); a truncated or ordinary step to its next state.
    #[test]
    fn agent_steps_add_absorbing_transitions_after_termination() {
        let states = States {
            obs_dim: 1,
            shift: vec![0.0],
            scale: vec![1.0],
        };
        let mut rng = bco_envs::seeded_rng(0);
        let mut replay = ReplayBuffer::new(2, 1, 100);
        let step = (&[0.5f32, 0.0][..], &[0.1f32][..], &[0.7f32][..]);
        store_step(&mut replay, &states, step, false, 0, (10, 50), &mut rng);
        assert_eq!(replay.len(), 1);
        store_step(&mut replay, &states, step, true, 5, (10, 50), &mut rng);
        assert_eq!(replay.len(), 12);
        // 3 steps before the limit: the transition and 3 absorbing ones.
        store_step(&mut replay, &states, step, true, 47, (10, 50), &mut rng);
        assert_eq!(replay.len(), 16);
        let mut b = Batch::default();
        replay.gather(&(0..16).collect::<Vec<_>>(), &mut b);
        let indicator = |v: &[f32], i: usize| v[2 * i + 1];
        assert_eq!((indicator(&b.next_obs, 0), b.next_obs[0]), (0.0, 0.7));
        for i in [1, 12] {
            assert_eq!(indicator(&b.obs, i), 0.0);
            assert_eq!(&b.next_obs[2 * i..2 * i + 2], &[0.0, 1.0]);
        }
        for i in (2..12).chain(13..16) {
            assert_eq!(&b.obs[2 * i..2 * i + 2], &[0.0, 1.0]);
            assert_eq!(&b.next_obs[2 * i..2 * i + 2], &[0.0, 1.0]);
            assert!(b.actions[i].abs() <= 1.0);
        }
    }

    /// The exported policy acts on raw observations as the actor does on standardized states.
    #[test]
    fn exported_policy_folds_in_the_standardization() {
        let cfg = ValueDiceConfig {
            hidden: vec![8],
            ..ValueDiceConfig::default()
        };
        let states = States {
            obs_dim: 2,
            shift: vec![-1.0, 0.5],
            scale: vec![2.0, 0.25],
        };
        let mut rng = bco_envs::seeded_rng(5);
        let vd = ValueDice::new(&cfg, 3, 1, &mut rng).expect("learner");
        let net = export_policy(&vd, &states, &[-2.0], &[2.0]).expect("export");
        let obs = [0.3f32, -1.7];
        let want = 2.0 * vd.mean_action(&states.state(&obs)).expect("act")[0];
        let Action::Continuous(got) = net.predict_one(&obs) else {
            panic!("continuous action expected");
        };
        assert!((got[0] - want).abs() < 1e-5, "{got:?} vs {want}");
    }
}
