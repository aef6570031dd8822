//! Soft Actor-Critic (Haarnoja et al. 2018, with automatic entropy tuning), as
//! Stable-Baselines3 implements it: the experts of the paper's continuous-control experiments.
//!
//! Per environment step, after `learning_starts` uniformly random steps, one gradient step:
//!
//! 1. draw `a~ ~ pi(.|s)` with its log-probability (the reparameterized, tanh-squashed Gaussian);
//! 2. entropy coefficient: `alpha = exp(log_alpha)`, then one Adam step on
//!    `-log_alpha * (log pi(a~|s) + target_entropy)`;
//! 3. target: `y = r + gamma * (1 - terminated) * (min_i Q'_i(s', a') - alpha log pi(a'|s'))`,
//!    `a' ~ pi(.|s')`, from the target critics;
//! 4. critics: one Adam step on `0.5 * sum_i mean (Q_i(s, a) - y)^2` (each critic's Adam on
//!    its own term: the same numbers as SB3's one Adam over both);
//! 5. actor: one Adam step on `mean(alpha log pi(a~|s) - min_i Q_i(s, a~))` (the updated
//!    critics, held fixed);
//! 6. target critics: `Q' <- (1 - tau) Q' + tau Q`.
//!
//! The loop around it (acting, the replay buffer, the run's bookkeeping) is
//! [`crate::off_policy`]'s, which [`Sac`] plugs into.
//!
//! Speed (docs/benchmarks.md, "SAC experts"): the networks (ReLU MLPs) run without autodiff
//! and their backward passes are written out with the operations burn's autodiff runs, so the
//! same bits (tested), which lets the twin critics, and each actor layer's weight and input
//! gradients, run on two threads ([`Sac::set_threads`]).

use burn::module::{Module, ParamGroup};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use bco_envs::{Action, Env, EnvRng, Space};

use crate::off_policy::{self, OffPolicy};
use crate::pair::Pair;
use crate::run::{
    ExpertRun, ExpertSummary, Learner, StepLosses, checkpoint_bytes, checkpoint_scalars,
};
use crate::{Batch, Error, Observer};
use bco_nn::{BurnMlp, LayerGrads, init_layers, read};
use bco_nn::{
    Head, LOG_STD_MAX, LOG_STD_MIN, Net, sample_squashed, select_device, squash, tensor2,
};

/// SAC's hyperparameters; the defaults are Stable-Baselines3's, with rl-zoo's
/// `learning_starts` for HalfCheetah and Ant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// Hidden ReLU layers of the actor and of each critic.
    pub hidden: Vec<usize>,
    /// Adam's learning rate for the actor, the critics and the entropy coefficient.
    pub learning_rate: f64,
    pub buffer_size: usize,
    /// Uniformly random actions for this many environment steps before learning starts
    /// (rl-zoo: 10000 for HalfCheetah and Ant; SB3's own default is 100).
    pub learning_starts: usize,
    pub batch_size: usize,
    /// Polyak coefficient of the target critics.
    pub tau: f64,
    pub gamma: f64,
    /// Gradient steps per environment step (SB3's `train_freq = 1`, `gradient_steps = 1`).
    pub gradient_steps: usize,
    /// Learn the entropy coefficient (SB3's `ent_coef = "auto"`); otherwise it stays at
    /// `ent_coef_init`.
    pub learn_ent_coef: bool,
    pub ent_coef_init: f64,
    /// `None` = `-dim(A)`, SB3's default.
    pub target_entropy: Option<f64>,
    /// Gradient steps between target updates.
    pub target_update_interval: usize,
    /// The burn device to train on ([`select_device`]).
    pub device: String,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            learning_rate: 3e-4,
            buffer_size: 1_000_000,
            learning_starts: 10_000,
            batch_size: 256,
            tau: 0.005,
            gamma: 0.99,
            gradient_steps: 1,
            learn_ent_coef: true,
            ent_coef_init: 1.0,
            target_entropy: None,
            target_update_interval: 1,
            device: "cpu".into(),
        }
    }
}

impl SacConfig {
    pub fn validate(&self) -> Result<(), Error> {
        let bad = |s: &str| Err(Error::Config(format!("sac: {s}")));
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("hidden must list at least one positive width, e.g. [256, 256]");
        }
        // The bounds every net of bco has (widths, depth, parameters): a clear error, not an
        // allocation failure.
        if let Err(why) = bco_nn::check_hidden("hidden", &self.hidden) {
            return bad(&why);
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return bad("learning_rate must be positive");
        }
        if self.batch_size == 0 || self.buffer_size == 0 {
            return bad("batch_size and buffer_size must be at least 1");
        }
        if !(0.0..=1.0).contains(&self.tau) || !(0.0..=1.0).contains(&self.gamma) {
            return bad("tau and gamma must lie in [0, 1]");
        }
        if !(self.ent_coef_init > 0.0 && self.ent_coef_init.is_finite()) {
            return bad("ent_coef_init must be positive");
        }
        if self.target_update_interval == 0 {
            return bad("target_update_interval must be at least 1");
        }
        Ok(())
    }
}

/// Parameter ids of the trained modules (so that saved optimizer states reload; see
/// [`BurnMlp::from_dense_with_ids`]).
const ACTOR_IDS: u64 = 1_000;
const CRITIC_IDS: [u64; 2] = [2_000, 3_000];

/// The twin critics `Q_1, Q_2` of `(s, a)`.
#[derive(Module, Debug)]
struct TwinCritic {
    q1: BurnMlp,
    q2: BurnMlp,
}

impl TwinCritic {
    /// A stand-in while the optimizer holds the critics.
    fn empty() -> Self {
        Self {
            q1: BurnMlp::empty(),
            q2: BurnMlp::empty(),
        }
    }
}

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

/// The learner: actor, critics, target critics, their optimizers, the entropy coefficient.
pub struct Sac {
    cfg: SacConfig,
    obs_dim: usize,
    act_dim: usize,
    low: Vec<f32>,
    high: Vec<f32>,
    target_entropy: f64,
    /// The device every forward and backward pass runs on, without autodiff (the backward
    /// passes are written out); the trained modules live on its autodiff twin, where burn's
    /// optimizers step them.
    plain: Device,
    actor: BurnMlp,
    critic: TwinCritic,
    critic_target: TwinCritic,
    actor_optim: ModuleOptimizer,
    /// One Adam per critic, so that each steps on its own thread (SB3's one Adam over both
    /// critics updates each parameter on its own: the same numbers).
    critic_optim: [ModuleOptimizer; 2],
    pub log_ent_coef: f64,
    pub ent_coef_optim: ScalarAdam,
    /// Gradient steps taken.
    pub gradient_steps: u64,
    /// A second thread for the twin critics ([`Sac::set_threads`]); `None`: one thread.
    pair: Option<Pair>,
}

/// What [`Sac::state`] returns and [`Sac::from_state`] takes: every number needed to go on
/// training exactly where it stopped.
pub struct SacState {
    pub actor: Net,
    pub critics: [Net; 2],
    pub critic_targets: [Net; 2],
    /// burn's optimizer records (burnpack bytes): the actor's, each critic's.
    pub actor_optim: Vec<u8>,
    pub critic_optim: [Vec<u8>; 2],
    pub scalars: SacScalars,
}

/// The small part of [`SacState`], kept as JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SacScalars {
    pub log_ent_coef: f64,
    pub ent_coef_optim: ScalarAdam,
    pub gradient_steps: u64,
}

fn normals(n: usize, rng: &mut impl Rng) -> Vec<f32> {
    (0..n).map(|_| rng.sample(StandardNormal)).collect()
}

/// `log(sqrt(2 pi))`.
const HALF_LOG_2PI: f32 = 0.918_938_5;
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
struct Draws {
    act_dim: usize,
    /// `tanh(u)`, `u = mean + std * eps` (`[B, A]`).
    actions: Vec<f32>,
    /// `log N(u; mean, std) - log(1 - tanh(u)^2 + 1e-6)` summed over a row (SB3's
    /// `TanhBijector` correction; `[B]`).
    log_prob: Vec<f32>,
    /// `exp(clamp(log_std))` (`[B, A]`), for the backward pass.
    std: Vec<f32>,
}

impl Draws {
    fn new(out: &[f32], eps: &[f32], act_dim: usize) -> Self {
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
    fn backward(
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
fn mlp_backward(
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
fn gradients(layers: Vec<LayerGrads>) -> GradientsParams {
    let mut grads = GradientsParams::new();
    for layer in layers {
        layer.register_in(&mut grads);
    }
    grads
}

impl Sac {
    /// A fresh learner for observations of `obs_dim` and actions in the box `[low, high]`;
    /// the weights are drawn from `rng` (PyTorch's default init: actor, then critic 1, 2).
    pub fn new(
        cfg: &SacConfig,
        obs_dim: usize,
        low: &[f32],
        high: &[f32],
        rng: &mut bco_envs::EnvRng,
    ) -> Result<Self, Error> {
        cfg.validate()?;
        let act_dim = low.len();
        let dims = |input: usize, out: usize| -> Vec<usize> {
            std::iter::once(input)
                .chain(cfg.hidden.iter().copied())
                .chain([out])
                .collect()
        };
        let actor = init_layers(&dims(obs_dim, 2 * act_dim), rng);
        let q1 = init_layers(&dims(obs_dim + act_dim, 1), rng);
        let q2 = init_layers(&dims(obs_dim + act_dim, 1), rng);
        let head = Head::TanhGaussian {
            dim: act_dim,
            low: low.to_vec(),
            high: high.to_vec(),
        };
        let critic_net = |layers| Net::plain(layers, Head::value());
        let state = SacState {
            actor: Net::plain(actor, head),
            critics: [critic_net(q1.clone()), critic_net(q2.clone())],
            critic_targets: [critic_net(q1), critic_net(q2)],
            actor_optim: Vec::new(),
            critic_optim: [Vec::new(), Vec::new()],
            scalars: SacScalars {
                log_ent_coef: cfg.ent_coef_init.ln(),
                ent_coef_optim: ScalarAdam::default(),
                gradient_steps: 0,
            },
        };
        Self::from_state(cfg, state)
    }

    /// A learner that goes on from `state` (empty optimizer bytes = fresh optimizers).
    pub fn from_state(cfg: &SacConfig, state: SacState) -> Result<Self, Error> {
        cfg.validate()?;
        let Head::TanhGaussian {
            dim: act_dim,
            low,
            high,
        } = state.actor.head().clone()
        else {
            return Err(Error::Config(
                "sac: the saved actor has no tanh-Gaussian head".into(),
            ));
        };
        let obs_dim = state.actor.in_dim();
        let plain = select_device(&cfg.device)?;
        let ad = plain.clone().autodiff();
        let twin = |nets: &[Net; 2], device: &Device| TwinCritic {
            q1: BurnMlp::from_dense_with_ids(&nets[0].layers, device, CRITIC_IDS[0]),
            q2: BurnMlp::from_dense_with_ids(&nets[1].layers, device, CRITIC_IDS[1]),
        };
        let [saved_1, saved_2] = state.critic_optim;
        Ok(Self {
            cfg: cfg.clone(),
            obs_dim,
            act_dim,
            target_entropy: cfg.target_entropy.unwrap_or(-(act_dim as f64)),
            actor: BurnMlp::from_dense_with_ids(&state.actor.layers, &ad, ACTOR_IDS),
            critic: twin(&state.critics, &ad),
            critic_target: twin(&state.critic_targets, &plain),
            actor_optim: bco_nn::adam(1e-8, state.actor_optim)?,
            critic_optim: [bco_nn::adam(1e-8, saved_1)?, bco_nn::adam(1e-8, saved_2)?],
            log_ent_coef: state.scalars.log_ent_coef,
            ent_coef_optim: state.scalars.ent_coef_optim,
            gradient_steps: state.scalars.gradient_steps,
            pair: None,
            low,
            high,
            plain,
        })
    }

    /// Everything needed to resume.
    pub fn state(&self) -> Result<SacState, Error> {
        let optim_bytes = bco_nn::adam_bytes;
        let critic_nets = |c: &TwinCritic| -> Result<[Net; 2], Error> {
            Ok([
                Net::plain(c.q1.to_dense()?, Head::value()),
                Net::plain(c.q2.to_dense()?, Head::value()),
            ])
        };
        Ok(SacState {
            actor: self.policy()?,
            critics: critic_nets(&self.critic)?,
            critic_targets: critic_nets(&self.critic_target)?,
            actor_optim: optim_bytes(&self.actor_optim)?,
            critic_optim: [
                optim_bytes(&self.critic_optim[0])?,
                optim_bytes(&self.critic_optim[1])?,
            ],
            scalars: SacScalars {
                log_ent_coef: self.log_ent_coef,
                ent_coef_optim: self.ent_coef_optim.clone(),
                gradient_steps: self.gradient_steps,
            },
        })
    }

    /// Write the learner into a checkpoint folder: the networks as network files, burn's
    /// optimizer records; returns the scalars (kept in the checkpoint's `state.json`).
    pub fn save_to(
        &self,
        dir: &std::path::Path,
        meta: &serde_json::Value,
    ) -> Result<serde_json::Value, Error> {
        let s = self.state()?;
        s.actor.save(&dir.join("actor.safetensors"), meta)?;
        for k in 0..2 {
            s.critics[k].save(&dir.join(format!("critic_{}.safetensors", k + 1)), meta)?;
            s.critic_targets[k].save(
                &dir.join(format!("critic_target_{}.safetensors", k + 1)),
                meta,
            )?;
        }
        bco_demos::atomic::write_bytes(&dir.join("actor_optim.bpk"), &s.actor_optim)?;
        for (k, bytes) in s.critic_optim.iter().enumerate() {
            bco_demos::atomic::write_bytes(
                &dir.join(format!("critic_optim_{}.bpk", k + 1)),
                bytes,
            )?;
        }
        serde_json::to_value(&s.scalars).map_err(|e| Error::Config(format!("sac state: {e}")))
    }

    /// Read a learner written by [`Sac::save_to`].
    pub fn load_from(
        cfg: &SacConfig,
        run: &ExpertRun,
        dir: &std::path::Path,
        scalars: serde_json::Value,
        obs_dim: usize,
    ) -> Result<Self, Error> {
        let scalars: SacScalars = checkpoint_scalars(dir, scalars, "SAC")?;
        let net = |name: &str, in_dim: usize| run.checkpoint_net(dir, name, in_dim);
        let bytes = |name: &str| checkpoint_bytes(dir, name);
        let actor = net("actor.safetensors", obs_dim)?;
        let sa = obs_dim + actor.out_dim() / 2;
        let critics = [
            net("critic_1.safetensors", sa)?,
            net("critic_2.safetensors", sa)?,
        ];
        let critic_optim = if dir.join("critic_optim_1.bpk").exists() {
            [bytes("critic_optim_1.bpk")?, bytes("critic_optim_2.bpk")?]
        } else {
            // A checkpoint from before each critic had its own Adam: one record for both.
            let device = select_device(&cfg.device)?;
            let [q1, q2] = [0, 1]
                .map(|k| BurnMlp::from_dense_with_ids(&critics[k].layers, &device, CRITIC_IDS[k]));
            split_critic_record(&bytes("critic_optim.bpk")?, [&q1, &q2])?
        };
        let state = SacState {
            actor,
            critics,
            critic_targets: [
                net("critic_target_1.safetensors", sa)?,
                net("critic_target_2.safetensors", sa)?,
            ],
            actor_optim: bytes("actor_optim.bpk")?,
            critic_optim,
            scalars,
        };
        Self::from_state(cfg, state)
    }

    /// The actor as a policy network (acts with the squashed mean: SB3's `deterministic=True`).
    pub fn policy(&self) -> Result<Net, Error> {
        let head = Head::TanhGaussian {
            dim: self.act_dim,
            low: self.low.clone(),
            high: self.high.clone(),
        };
        Ok(Net::plain(self.actor.to_dense()?, head))
    }

    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The actor's raw outputs (means, log stds) at one observation.
    pub fn actor_outputs(&self, obs: &[f32]) -> Result<Vec<f32>, Error> {
        let x = tensor2(obs.to_vec(), 1, self.obs_dim, &self.plain);
        Ok(read(self.actor.valid().forward(x))?)
    }

    /// One gradient step on `batch` (actions scaled to `[-1, 1]`); the noise comes from `rng`.
    pub fn update(&mut self, batch: &Batch, rng: &mut impl Rng) -> Result<Losses, Error> {
        let n = batch.size * self.act_dim;
        let (eps, eps_next) = (normals(n, rng), normals(n, rng));
        self.gradient_step(batch, eps, eps_next)
    }

    /// Work on the twin critics on two threads (and the actor's beside them) when `threads` is
    /// at least 2 (`None`: every core). The numbers are the same bits either way: each thread
    /// computes what the single thread would, in the same order.
    pub fn set_threads(&mut self, threads: Option<usize>) {
        let threads =
            threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        self.pair = if threads >= 2 { Pair::new() } else { None };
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

/// Each critic's Adam record from one saved for both critics (checkpoints from before each
/// critic had its own Adam): the record loaded, pruned of the other critic's moments (a new
/// parameter group resets their state), and saved again.
fn split_critic_record(both: &[u8], critics: [&BurnMlp; 2]) -> Result<[Vec<u8>; 2], Error> {
    let own = |other: &BurnMlp| -> Result<Vec<u8>, Error> {
        let optim = bco_nn::adam(1e-8, both.to_vec())?.with_group(
            ParamGroup::ids_from_module(other.clone()),
            bco_nn::adam::FusedAdam::new(1e-8),
            None,
        );
        Ok(bco_nn::adam_bytes(&optim)?)
    };
    Ok([own(critics[1])?, own(critics[0])?])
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

impl Learner for Sac {
    fn policy(&self) -> Result<Net, Error> {
        Sac::policy(self)
    }
    fn gradient_steps(&self) -> u64 {
        self.gradient_steps
    }
    fn save_to(
        &self,
        dir: &std::path::Path,
        meta: &serde_json::Value,
    ) -> Result<serde_json::Value, Error> {
        Sac::save_to(self, dir, meta)
    }
}

impl OffPolicy for Sac {
    /// Uniformly at random before `learning_starts`, then a draw from the actor; the replay
    /// buffer keeps the action scaled to `[-1, 1]`.
    fn act(
        &self,
        obs: &[f32],
        env_steps: u64,
        _total_steps: u64,
        rng: &mut EnvRng,
    ) -> Result<(Action, Vec<f32>), Error> {
        let scaled: Vec<f32> = if (env_steps as usize) < self.cfg.learning_starts {
            (0..self.act_dim)
                .map(|_| rng.random_range(-1.0f32..=1.0))
                .collect()
        } else {
            sample_squashed(&self.actor_outputs(obs)?, rng)
        };
        let action = Action::Continuous(squash(scaled.iter().copied(), &self.low, &self.high));
        Ok((action, scaled))
    }

    /// `gradient_steps` gradient steps per environment step once past `learning_starts`.
    fn gradient_steps_due(&self, env_steps: u64) -> usize {
        if env_steps as usize > self.cfg.learning_starts {
            self.cfg.gradient_steps
        } else {
            0
        }
    }

    fn batch_size(&self) -> usize {
        self.cfg.batch_size
    }

    fn train_on(&mut self, batch: &Batch, rng: &mut EnvRng) -> Result<StepLosses, Error> {
        let l = self.update(batch, rng)?;
        Ok(StepLosses {
            critic: l.critic,
            actor: Some(l.actor),
            ent_coef: Some(l.ent_coef),
            ent_coef_loss: Some(l.ent_coef_loss),
        })
    }
}

/// Train a SAC expert for `run.config.env` until `run.config.total_steps` environment steps,
/// going on from the run's last checkpoint if it has one. Returns the final deterministic
/// evaluation.
pub fn train(
    run: &ExpertRun,
    cfg: &SacConfig,
    observer: &mut dyn Observer,
) -> Result<ExpertSummary, Error> {
    let env = bco_envs::make(&run.config.env)?;
    let (low, high) = match env.action_space() {
        Space::Box { low, high, .. } => (low.clone(), high.clone()),
        other => {
            return Err(Error::Config(format!(
                "SAC needs a continuous (Box) action space; {} has {other:?}; use --algo dqn",
                run.config.env
            )));
        }
    };
    let obs_dim = env.observation_space().flat_dim();
    let threads = run.threads;
    let on_threads = move |mut sac: Sac| {
        sac.set_threads(threads);
        sac
    };
    off_policy::train(
        run,
        env,
        low.len(),
        cfg.buffer_size,
        |dir, scalars| Sac::load_from(cfg, run, dir, scalars, obs_dim).map(on_threads),
        |rng| Sac::new(cfg, obs_dim, &low, &high, rng).map(on_threads),
        observer,
    )
}

#[cfg(test)]
mod tests {
    use burn::module::{Module, ParamId};
    use burn::optim::GradientsParams;
    use burn::tensor::{Tensor, TensorData};
    use rand::Rng;

    use super::{
        CRITIC_IDS, Draws, HALF_LOG_2PI, LOG_STD_MAX, LOG_STD_MIN, Pair, TwinCritic, gradients,
        mlp_backward, split_critic_record,
    };
    use bco_nn::select_device;
    use bco_nn::{BurnMlp, init_layers};

    /// The written-out backward pass (the actor's, the critics') gives burn autodiff's
    /// parameter gradients to the bit, on one thread and on two.
    #[test]
    fn mlp_backward_gives_autodiffs_bits() {
        let (dims, rows) = ([17, 64, 48, 12], 40);
        let mut rng = bco_envs::seeded_rng(21);
        let layers = init_layers(&dims, &mut rng);
        let mut uniform =
            |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0..1.0)).collect() };
        let (x, c) = (uniform(rows * dims[0]), uniform(rows * dims[3]));
        let ad = select_device("cpu").expect("cpu").autodiff();
        let model = BurnMlp::from_dense_with_ids(&layers, &ad, 100);
        let x = Tensor::<2>::from_data(TensorData::new(x, [rows, dims[0]]), &ad);
        // A loss whose gradient at the outputs is the fixed, uneven matrix `c`.
        let c = Tensor::<2>::from_data(TensorData::new(c, [rows, dims[3]]), &ad);
        let loss = (model.forward(x.clone()) * c.clone()).sum();
        let mut autodiff = GradientsParams::from_grads(loss.backward(), &model);

        let plain = model.valid();
        let (inputs, _) = plain.forward_keeping_inputs(x.inner());
        let bits = |grads: &mut GradientsParams| -> Vec<Vec<u32>> {
            let to_bits = |v: Vec<f32>| v.iter().map(|x| x.to_bits()).collect();
            (0..plain.num_layers() as u64)
                .flat_map(|k| {
                    let w = grads
                        .remove::<2>(ParamId::from(100 + 2 * k))
                        .expect("weight");
                    let b = grads.remove::<1>(ParamId::from(101 + 2 * k)).expect("bias");
                    [w.flatten::<1>(0, 1), b]
                        .map(|t| to_bits(t.into_data().try_into_vec().expect("f32")))
                })
                .collect()
        };
        let want = bits(&mut autodiff);
        let pair = Pair::new().expect("a thread");
        for par in [None, Some(&pair)] {
            let mut grads = gradients(mlp_backward(par, &plain, &inputs, c.clone().inner()));
            assert_eq!(
                bits(&mut grads),
                want,
                "threads: {}",
                1 + par.is_some() as usize
            );
        }
    }

    /// A checkpoint from before each critic had its own Adam (one record for both) resumes
    /// each critic's moments: the next step is the one the split optimizers take.
    #[test]
    fn a_record_saved_for_both_critics_resumes_each_critics_adam() {
        let ad = select_device("cpu").expect("cpu").autodiff();
        let mut rng = bco_envs::seeded_rng(5);
        let layers = [
            init_layers(&[5, 8, 1], &mut rng),
            init_layers(&[5, 8, 1], &mut rng),
        ];
        let twin = || TwinCritic {
            q1: BurnMlp::from_dense_with_ids(&layers[0], &ad, CRITIC_IDS[0]),
            q2: BurnMlp::from_dense_with_ids(&layers[1], &ad, CRITIC_IDS[1]),
        };
        let xs: Vec<Tensor<2>> = (0..2)
            .map(|_| {
                let v = (0..15).map(|_| rng.random_range(-1.0..1.0)).collect();
                Tensor::from_data(TensorData::new(v, [3, 5]), &ad)
            })
            .collect();
        let grads = |net: &BurnMlp, x: &Tensor<2>| {
            GradientsParams::from_grads(net.forward(x.clone()).sum().backward(), net)
        };
        let lr = 1e-2;
        let bits = |net: &BurnMlp| -> Vec<u32> {
            net.weights()
                .into_iter()
                .flat_map(|w| w.into_data().try_into_vec::<f32>().expect("f32"))
                .map(f32::to_bits)
                .collect()
        };

        // The old way: one Adam over both critics, saved; then each critic's Adam from it.
        let c = twin();
        let both =
            (c.q1.forward(xs[0].clone()).sum() + c.q2.forward(xs[0].clone()).sum()).backward();
        let mut combined = bco_nn::adam(1e-8, Vec::new()).expect("adam");
        let c = combined.step(lr, c.clone(), GradientsParams::from_grads(both, &c));
        let saved = bco_nn::adam_bytes(&combined).expect("bytes");
        let [saved_1, saved_2] = split_critic_record(&saved, [&c.q1, &c.q2]).expect("split");
        let mut o1 = bco_nn::adam(1e-8, saved_1).expect("critic 1's adam");
        let mut o2 = bco_nn::adam(1e-8, saved_2).expect("critic 2's adam");
        let old = [
            o1.step(lr, c.q1.clone(), grads(&c.q1, &xs[1])),
            o2.step(lr, c.q2.clone(), grads(&c.q2, &xs[1])),
        ];

        // The new way: an Adam per critic from the start.
        let fresh = twin();
        let mut p = [0, 1].map(|_| bco_nn::adam(1e-8, Vec::new()).expect("adam"));
        let mut q = [fresh.q1, fresh.q2];
        for x in &xs {
            for k in 0..2 {
                let g = grads(&q[k], x);
                q[k] = p[k].step(lr, q[k].clone(), g);
            }
        }
        for k in 0..2 {
            assert_eq!(bits(&old[k]), bits(&q[k]), "critic {}", k + 1);
        }
        // Each loaded Adam kept only its own critic's moments: stepping the other critic with
        // it is a first Adam step.
        let first = |net: &BurnMlp| {
            let g = grads(net, &xs[0]);
            bits(
                &bco_nn::adam(1e-8, Vec::new())
                    .expect("adam")
                    .step(lr, net.clone(), g),
            )
        };
        for (o, other) in [(&o1, &c.q2), (&o2, &c.q1)] {
            let mut reloaded =
                bco_nn::adam(1e-8, bco_nn::adam_bytes(o).expect("bytes")).expect("adam");
            let g = grads(other, &xs[0]);
            assert_eq!(bits(&reloaded.step(lr, other.clone(), g)), first(other));
        }
    }

    /// [`Draws`] and its backward pass give what burn's operations and autodiff give for the
    /// same squashed Gaussian (SB3's formula), the log std's clamp included.
    #[test]
    fn draws_and_their_gradients_agree_with_burns_autodiff() {
        let (rows, a) = (40, 6);
        let mut rng = bco_envs::seeded_rng(8);
        let mut out: Vec<f32> = Vec::new();
        let mut eps: Vec<f32> = Vec::new();
        for r in 0..rows {
            out.extend((0..a).map(|_| rng.random_range(-1.0f32..1.0)));
            // Some log stds beyond the clamp on either side (small noise where the std is
            // large, so that tanh does not saturate).
            let row: Vec<f32> = (0..a)
                .map(|j| match (r + j) % 7 {
                    0 => -25.0,
                    1 => 2.5,
                    _ => rng.random_range(-3.0f32..1.0),
                })
                .collect();
            for &l in &row {
                let e: f32 = rng.random_range(-1.5f32..1.5);
                eps.push(if l > 1.0 { e * 0.1 } else { e });
            }
            out.extend(row);
        }
        let d_actions: Vec<f32> = (0..rows * a).map(|_| rng.random_range(-1.0..1.0)).collect();
        let d_log_prob: Vec<f32> = (0..rows).map(|_| rng.random_range(-1.0..1.0)).collect();

        let draws = Draws::new(&out, &eps, a);
        let d_out = draws.backward(&out, &eps, &d_actions, &d_log_prob);

        // The same with burn's operations (SB3's formula) and autodiff.
        let ad = select_device("cpu").expect("cpu").autodiff();
        let t = |v: &[f32], cols: usize| {
            Tensor::<2>::from_data(TensorData::new(v.to_vec(), [v.len() / cols, cols]), &ad)
        };
        let out_leaf = t(&out, 2 * a).require_grad();
        let e = t(&eps, a);
        let mean = out_leaf.clone().narrow(1, 0, a);
        let log_std = out_leaf
            .clone()
            .narrow(1, a, a)
            .clamp(LOG_STD_MIN, LOG_STD_MAX);
        let actions = (mean + log_std.clone().exp() * e.clone()).tanh();
        let log_prob = (e.square().mul_scalar(-0.5)
            - log_std
            - HALF_LOG_2PI
            - (actions.clone().square().neg().add_scalar(1.0 + 1e-6)).log())
        .sum_dim(1);
        let loss = (actions.clone() * t(&d_actions, a)).sum()
            + (log_prob.clone() * t(&d_log_prob, 1)).sum();
        let want_d_out = out_leaf.grad(&loss.backward()).expect("a gradient");
        let read = |x: Tensor<2>| -> Vec<f32> { x.into_data().try_into_vec().expect("f32") };
        let close = |got: &[f32], want: &[f32], what: &str| {
            assert_eq!(got.len(), want.len());
            for (k, (g, w)) in got.iter().zip(want).enumerate() {
                assert!(
                    (g - w).abs() <= 1e-5 * w.abs().max(1.0),
                    "{what}[{k}]: {g} against burn's {w}"
                );
            }
        };
        close(&draws.actions, &read(actions.inner()), "actions");
        close(&draws.log_prob, &read(log_prob.inner()), "log_prob");
        close(&d_out, &read(want_d_out), "d_out");
        // The clamp passes nothing outside its bounds (row 0: column 0's log std is -25).
        assert_eq!(d_out[a], 0.0);
    }
}
