//! Proximal Policy Optimization (Schulman et al. 2017) as Stable-Baselines3 implements it: the
//! generator of GAIL and GAIfO, and a learner (or expert) of its own, for discrete and
//! continuous actions.
//!
//! Each iteration:
//!
//! 1. roll the policy out for `n_steps` steps in each of `n_envs` environments, keeping the
//!    value estimates and log-probabilities; a time-limit truncation adds `gamma * V(s_T)` to
//!    the last reward (SB3's bootstrap through truncation);
//! 2. advantages by GAE(`gamma`, `gae_lambda`), returns = advantages + values;
//! 3. `n_epochs` passes over the samples in shuffled minibatches of `batch_size`: the clipped
//!    surrogate `-min(A r, A clip(r, 1 - eps, 1 + eps))` with `r = pi(a|s) / pi_old(a|s)` and
//!    advantages normalized per minibatch, plus `vf_coef` times the value MSE, minus `ent_coef`
//!    times the entropy; one Adam step each, the gradient's global norm clipped to
//!    `max_grad_norm`.
//!
//! Step 1 is [`Workers::collect`] ([`crate::workers`]), steps 2 and 3 [`Ppo::learn`]; an
//! expert run iterates them in [`crate::on_policy`].
//!
//! The policy is SB3's `MlpPolicy`: separate actor and value networks (64-64 tanh), orthogonal
//! initialization (gains sqrt 2, 0.01 for the action layer, 1 for the value layer), and for
//! continuous actions a state-independent log standard deviation (initially 0). It acts with
//! the mode (argmax, or the mean clipped to the action bounds).

use bco_envs::{Action, Space};
use burn::module::{Module, Param, ParamId};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData, activation};
use rand::Rng;
use rand::seq::SliceRandom;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::run::checkpoint_net;
use crate::workers::{Drawn, RolloutPolicy, WorkersState};
pub use crate::workers::{Rollout, Workers};
use bco_nn::mlp::Dense;
use bco_nn::{
    Activation, Head, Net, ParamRank, clip_grad_norm, orthogonal, select_device, tensor2,
};
use bco_nn::{BurnMlp, read};

/// PPO's hyperparameters; the defaults are Stable-Baselines3's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Steps per environment per iteration.
    pub n_steps: usize,
    /// Environments stepped side by side.
    pub n_envs: usize,
    pub batch_size: usize,
    pub n_epochs: usize,
    pub learning_rate: f64,
    pub gamma: f64,
    pub gae_lambda: f64,
    pub clip_range: f64,
    pub normalize_advantage: bool,
    pub ent_coef: f64,
    pub vf_coef: f64,
    pub max_grad_norm: f64,
    /// Hidden layers of the actor and of the value network.
    pub hidden: Vec<usize>,
    pub activation: Activation,
    /// Continuous actions: the initial log standard deviation.
    pub log_std_init: f64,
    pub device: String,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            n_steps: 2048,
            n_envs: 1,
            batch_size: 64,
            n_epochs: 10,
            learning_rate: 3e-4,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip_range: 0.2,
            normalize_advantage: true,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            hidden: vec![64, 64],
            activation: Activation::Tanh,
            log_std_init: 0.0,
            device: "cpu".into(),
        }
    }
}

impl PpoConfig {
    /// rl-zoo's tuned preset for CartPole-v1 (its linear schedules taken at their start).
    pub fn cart_pole() -> Self {
        Self {
            n_envs: 8,
            n_steps: 32,
            batch_size: 256,
            gae_lambda: 0.8,
            gamma: 0.98,
            n_epochs: 20,
            learning_rate: 1e-3,
            ..Self::default()
        }
    }

    pub fn validate(&self) -> Result<(), Error> {
        let bad = |s: &str| Err(Error::Config(format!("ppo: {s}")));
        if self.n_steps == 0 || self.n_envs == 0 || self.batch_size == 0 || self.n_epochs == 0 {
            return bad("n_steps, n_envs, batch_size and n_epochs must be at least 1");
        }
        if self.hidden.contains(&0) {
            return bad("hidden layer widths must be positive");
        }
        // The bounds every net of bco has (widths, depth, parameters): a clear error, not an
        // allocation failure.
        if let Err(why) = bco_nn::check_hidden("hidden", &self.hidden) {
            return bad(&why);
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return bad("learning_rate must be positive");
        }
        let unit = |x: f64| (0.0..=1.0).contains(&x);
        if !(unit(self.gamma) && unit(self.gae_lambda)) {
            return bad("gamma and gae_lambda must lie in [0, 1]");
        }
        if !(self.clip_range > 0.0 && self.max_grad_norm > 0.0 && self.vf_coef >= 0.0) {
            return bad("clip_range and max_grad_norm must be positive, vf_coef >= 0");
        }
        if !(self.ent_coef >= 0.0 && self.log_std_init.is_finite()) {
            return bad("ent_coef must be >= 0 and log_std_init finite");
        }
        Ok(())
    }
}

const PI_IDS: u64 = 1_000;
const VF_IDS: u64 = 2_000;
const LOG_STD_ID: u64 = 3_000;

/// Actor, value network and (continuous actions) the log standard deviation: one module, one
/// Adam, as SB3's policy.
#[derive(Module, Debug)]
struct ActorCritic {
    pi: BurnMlp,
    vf: BurnMlp,
    log_std: Option<Param<Tensor<1>>>,
}

impl ActorCritic {
    /// A stand-in while the optimizer holds the model.
    fn empty() -> Self {
        Self {
            pi: BurnMlp::empty(),
            vf: BurnMlp::empty(),
            log_std: None,
        }
    }
}

/// The action distribution's kind.
#[derive(Clone, Debug, PartialEq)]
enum Dist {
    Categorical { n: usize },
    Gaussian { low: Vec<f32>, high: Vec<f32> },
}

/// The learner.
pub struct Ppo {
    cfg: PpoConfig,
    obs_dim: usize,
    dist: Dist,
    ad: Device,
    plain: Device,
    model: ActorCritic,
    optim: ModuleOptimizer,
    pub gradient_steps: u64,
}

fn init_mlp(dims: &[usize], last_gain: f32, rng: &mut impl Rng) -> Vec<Dense> {
    let last = dims.len() - 2;
    dims.windows(2)
        .enumerate()
        .map(|(k, d)| {
            let gain = if k == last { last_gain } else { 2f32.sqrt() };
            orthogonal(d[0], d[1], gain, rng)
        })
        .collect()
}

/// `log(sqrt(2 pi))`.
const HALF_LOG_2PI: f32 = 0.918_938_5;

impl Ppo {
    /// A fresh learner; weights from `rng` (actor, then value network).
    pub fn new(
        cfg: &PpoConfig,
        obs_dim: usize,
        action_space: &Space,
        rng: &mut bco_envs::EnvRng,
    ) -> Result<Self, Error> {
        let (dist, out) = match action_space {
            Space::Discrete { n } => (Dist::Categorical { n: *n }, *n),
            Space::Box { low, high, .. } => (
                Dist::Gaussian {
                    low: low.clone(),
                    high: high.clone(),
                },
                low.len(),
            ),
        };
        let dims = |o: usize| -> Vec<usize> {
            std::iter::once(obs_dim)
                .chain(cfg.hidden.iter().copied())
                .chain([o])
                .collect()
        };
        let pi = init_mlp(&dims(out), 0.01, rng);
        let vf = init_mlp(&dims(1), 1.0, rng);
        let log_std =
            matches!(dist, Dist::Gaussian { .. }).then(|| vec![cfg.log_std_init as f32; out]);
        Self::from_parts(cfg, obs_dim, dist, &pi, &vf, log_std, Vec::new(), 0)
    }

    #[allow(clippy::too_many_arguments)]
    fn from_parts(
        cfg: &PpoConfig,
        obs_dim: usize,
        dist: Dist,
        pi: &[Dense],
        vf: &[Dense],
        log_std: Option<Vec<f32>>,
        optim: Vec<u8>,
        gradient_steps: u64,
    ) -> Result<Self, Error> {
        cfg.validate()?;
        let plain = select_device(&cfg.device)?;
        let ad = plain.clone().autodiff();
        let adam = bco_nn::adam(1e-5, optim)?;
        let model = ActorCritic {
            pi: BurnMlp::from_dense_with_ids(pi, &ad, PI_IDS).with_activation(cfg.activation),
            vf: BurnMlp::from_dense_with_ids(vf, &ad, VF_IDS).with_activation(cfg.activation),
            log_std: log_std.map(|v| {
                let n = v.len();
                Param::initialized(
                    ParamId::from(LOG_STD_ID),
                    Tensor::from_data(TensorData::new(v, [n]), &ad).require_grad(),
                )
            }),
        };
        Ok(Self {
            cfg: cfg.clone(),
            obs_dim,
            dist,
            model,
            optim: adam,
            gradient_steps,
            ad,
            plain,
        })
    }

    fn head(&self) -> Head {
        match &self.dist {
            Dist::Categorical { n } => Head::Discrete { n: *n },
            Dist::Gaussian { low, high } => Head::Continuous {
                dim: low.len(),
                low: low.clone(),
                high: high.clone(),
            },
        }
    }

    /// The policy: the actor network, acting with the mode.
    pub fn policy(&self) -> Result<Net, Error> {
        Ok(Net::plain(self.model.pi.to_dense()?, self.head()).with_activation(self.cfg.activation))
    }

    fn log_std(&self) -> Result<Vec<f32>, Error> {
        match &self.model.log_std {
            Some(p) => Ok(read(p.val())?),
            None => Ok(Vec::new()),
        }
    }

    /// Actor outputs and values at `rows` observations, without gradients.
    fn outputs(&self, obs: &[f32], rows: usize) -> Result<(Vec<f32>, Vec<f32>), Error> {
        let m = self.model.valid();
        let x = tensor2(obs.to_vec(), rows, self.obs_dim, &self.plain);
        Ok((read(m.pi.forward(x.clone()))?, read(m.vf.forward(x))?))
    }

    /// Draw an action from the actor's outputs `out` of one observation: the stored action
    /// (an index, or the unclipped Gaussian draw) and its log-probability.
    fn sample(&self, out: &[f32], log_std: &[f32], rng: &mut impl Rng) -> (Vec<f32>, f32) {
        match &self.dist {
            Dist::Categorical { .. } => {
                let max = out.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let z: f32 = out.iter().map(|&l| (l - max).exp()).sum();
                let u: f32 = rng.random();
                let mut acc = 0.0;
                let mut a = out.len() - 1;
                for (k, &l) in out.iter().enumerate() {
                    acc += (l - max).exp() / z;
                    if u < acc {
                        a = k;
                        break;
                    }
                }
                (vec![a as f32], out[a] - max - z.ln())
            }
            Dist::Gaussian { .. } => {
                let mut lp = 0.0;
                let a = out
                    .iter()
                    .zip(log_std)
                    .map(|(&m, &ls)| {
                        let eps: f32 = rng.sample(StandardNormal);
                        lp += -0.5 * eps * eps - ls - HALF_LOG_2PI;
                        m + ls.exp() * eps
                    })
                    .collect();
                (a, lp)
            }
        }
    }

    /// The env's action for a stored one (Gaussian draws clipped to the bounds, as SB3).
    fn env_action(&self, a: &[f32]) -> Action {
        match &self.dist {
            Dist::Categorical { .. } => Action::Discrete(a[0] as usize),
            Dist::Gaussian { low, high } => Action::Continuous(
                a.iter()
                    .zip(low.iter().zip(high))
                    .map(|(&x, (&lo, &hi))| x.max(lo).min(hi))
                    .collect(),
            ),
        }
    }

    pub fn act_dim(&self) -> usize {
        match &self.dist {
            Dist::Categorical { .. } => 1,
            Dist::Gaussian { low, .. } => low.len(),
        }
    }

    /// Behavioral cloning of the actor on `(obs, actions)` rows (GAIL's optional warm start):
    /// `epochs` passes of minibatches of `batch_size`, Adam at `learning_rate` (an optimizer
    /// of its own: PPO's starts afresh), loss `-log pi(a|s) - 1e-3 H(pi(.|s))` (the
    /// `imitation` library's BC defaults). Returns the last epoch's mean loss.
    pub fn behavior_clone(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        epochs: usize,
        batch_size: usize,
        learning_rate: f64,
        rng: &mut impl Rng,
    ) -> Result<f64, Error> {
        let _flush = bco_nn::FlushSubnormals::new();
        let (o, a) = (self.obs_dim, self.act_dim());
        let n = obs.len() / o;
        let mut optim = bco_nn::adam(1e-8, Vec::new())?;
        let mut order: Vec<usize> = (0..n).collect();
        let mut last = f64::NAN;
        for _ in 0..epochs {
            order.shuffle(rng);
            let (mut sum, mut batches) = (0.0, 0usize);
            for chunk in order.chunks(batch_size.max(1)) {
                let b = chunk.len();
                let mut x = Vec::with_capacity(b * o);
                let mut y = Vec::with_capacity(b * a);
                for &i in chunk {
                    x.extend_from_slice(&obs[i * o..(i + 1) * o]);
                    y.extend_from_slice(&actions[i * a..(i + 1) * a]);
                }
                let out = self.model.pi.forward(tensor2(x, b, o, &self.ad));
                let (log_prob, entropy) = self.log_prob_entropy(out, &y, b)?;
                let loss = log_prob.mean().neg() + entropy.mean().mul_scalar(-1e-3);
                sum += read(loss.clone().detach())?[0] as f64;
                batches += 1;
                let grads = GradientsParams::from_grads(loss.backward(), &self.model);
                let model = std::mem::replace(&mut self.model, ActorCritic::empty());
                self.model = optim.step(learning_rate, model, grads);
            }
            last = sum / batches.max(1) as f64;
        }
        Ok(last)
    }

    /// `log pi(a|s)` and the entropy of `pi(.|s)`, `[b, 1]` each, from the actor's outputs
    /// `out` and the actions `actions` (discrete: indices as floats).
    fn log_prob_entropy(
        &self,
        out: Tensor<2>,
        actions: &[f32],
        b: usize,
    ) -> Result<(Tensor<2>, Tensor<2>), Error> {
        let ad = &self.ad;
        Ok(match &self.dist {
            Dist::Categorical { n } => {
                let n = *n;
                let mut one_hot = vec![0f32; b * n];
                for (row, &a) in one_hot.chunks_exact_mut(n).zip(actions) {
                    row[(a as usize).min(n - 1)] = 1.0;
                }
                let logp_all = activation::log_softmax(out, 1);
                let log_prob = (logp_all.clone() * tensor2(one_hot, b, n, ad)).sum_dim(1);
                let entropy = (logp_all.clone().exp() * logp_all).sum_dim(1).neg();
                (log_prob, entropy)
            }
            Dist::Gaussian { low, .. } => {
                let d = low.len();
                let log_std = self
                    .model
                    .log_std
                    .as_ref()
                    .map(|p| p.val())
                    .ok_or_else(|| Error::Config("ppo: Gaussian policy without log_std".into()))?
                    .reshape([1, d]);
                let actions = tensor2(actions.to_vec(), b, d, ad);
                let z = (actions - out) / log_std.clone().exp();
                let log_prob =
                    (z.square().mul_scalar(-0.5) - log_std.clone() - HALF_LOG_2PI).sum_dim(1);
                let entropy = (log_std.add_scalar(0.5 + HALF_LOG_2PI))
                    .sum_dim(1)
                    .repeat_dim(0, b);
                (log_prob, entropy)
            }
        })
    }

    /// One gradient step on a minibatch; returns (policy loss, value loss, entropy).
    fn step(&mut self, mb: &Minibatch) -> Result<(f64, f64, f64), Error> {
        let _flush = bco_nn::FlushSubnormals::new();
        let b = mb.advantages.len();
        let ad = &self.ad;
        let obs = tensor2(mb.obs.clone(), b, self.obs_dim, ad);
        let out = self.model.pi.forward(obs.clone());
        let values = self.model.vf.forward(obs);
        let (log_prob, entropy) = self.log_prob_entropy(out, &mb.actions, b)?;
        let mut adv = mb.advantages.clone();
        if self.cfg.normalize_advantage && b > 1 {
            let mean = adv.iter().map(|&a| a as f64).sum::<f64>() / b as f64;
            // torch.std: the unbiased estimate.
            let var = adv.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / (b - 1) as f64;
            let sd = var.sqrt();
            for a in &mut adv {
                *a = ((*a as f64 - mean) / (sd + 1e-8)) as f32;
            }
        }
        let adv = tensor2(adv, b, 1, ad);
        let old = tensor2(mb.log_probs.clone(), b, 1, ad);
        let ratio = (log_prob - old).exp();
        let c = self.cfg.clip_range as f32;
        let surrogate = (adv.clone() * ratio.clone()).min_pair(adv * ratio.clamp(1.0 - c, 1.0 + c));
        let policy_loss = surrogate.mean().neg();
        let returns = tensor2(mb.returns.clone(), b, 1, ad);
        let value_loss = (returns - values).square().mean();
        let entropy_mean = entropy.mean();
        let loss = policy_loss.clone()
            + entropy_mean.clone().mul_scalar(-self.cfg.ent_coef)
            + value_loss.clone().mul_scalar(self.cfg.vf_coef);
        let scalars = (
            read(policy_loss.detach())?[0] as f64,
            read(value_loss.detach())?[0] as f64,
            read(entropy_mean.detach())?[0] as f64,
        );
        let mut grads = GradientsParams::from_grads(loss.backward(), &self.model);
        let mut ids = self.model.pi.param_ids(PI_IDS);
        ids.extend(self.model.vf.param_ids(VF_IDS));
        if self.model.log_std.is_some() {
            ids.push((ParamId::from(LOG_STD_ID), ParamRank::One));
        }
        clip_grad_norm(&mut grads, &ids, self.cfg.max_grad_norm)?;
        // The optimizer gets the only handle, so that it updates the weights in place.
        let model = std::mem::replace(&mut self.model, ActorCritic::empty());
        self.model = self.optim.step(self.cfg.learning_rate, model, grads);
        self.gradient_steps += 1;
        Ok(scalars)
    }

    pub fn save_to(
        &self,
        dir: &std::path::Path,
        meta: &serde_json::Value,
        scalars: &WorkersState,
    ) -> Result<serde_json::Value, Error> {
        self.policy()?.save(&dir.join("actor.safetensors"), meta)?;
        let value = Net::plain(self.model.vf.to_dense()?, Head::value())
            .with_activation(self.cfg.activation);
        value.save(&dir.join("value.safetensors"), meta)?;
        let bytes = bco_nn::adam_bytes(&self.optim)?;
        bco_demos::atomic::write_bytes(&dir.join("optim.bpk"), &bytes)?;
        let mut v =
            serde_json::to_value(scalars).map_err(|e| Error::Config(format!("ppo state: {e}")))?;
        v["log_std"] = serde_json::json!(self.log_std()?);
        Ok(v)
    }

    pub fn load_from(
        cfg: &PpoConfig,
        env: &str,
        dir: &std::path::Path,
        v: serde_json::Value,
        obs_dim: usize,
        action_space: &Space,
    ) -> Result<(Self, WorkersState), Error> {
        let corrupt = |e: String| Error::Run {
            path: dir.to_path_buf(),
            why: format!("corrupt PPO state: {e}"),
        };
        let log_std: Vec<f32> =
            serde_json::from_value(v["log_std"].clone()).map_err(|e| corrupt(e.to_string()))?;
        let scalars: WorkersState =
            serde_json::from_value(v).map_err(|e| corrupt(e.to_string()))?;
        let actor = checkpoint_net(dir, "actor.safetensors", obs_dim, env)?;
        let value = checkpoint_net(dir, "value.safetensors", obs_dim, env)?;
        let optim = std::fs::read(dir.join("optim.bpk")).map_err(|e| corrupt(e.to_string()))?;
        let fresh = Self::new(cfg, obs_dim, action_space, &mut bco_envs::seeded_rng(0))?;
        let log_std = (!log_std.is_empty()).then_some(log_std);
        let ppo = Self::from_parts(
            cfg,
            obs_dim,
            fresh.dist,
            &actor.layers,
            &value.layers,
            log_std,
            optim,
            scalars.gradient_steps,
        )?;
        Ok((ppo, scalars))
    }
}

/// What the workers step: the actor's draws and the value network's estimates.
impl RolloutPolicy for Ppo {
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn act_dim(&self) -> usize {
        Ppo::act_dim(self)
    }

    fn gamma(&self) -> f32 {
        self.cfg.gamma as f32
    }

    fn act(
        &self,
        obs: &[f32],
        rows: usize,
        rng: &mut impl Rng,
    ) -> Result<(Vec<Drawn>, Vec<f32>), Error> {
        let log_std = self.log_std()?;
        let (out, values) = self.outputs(obs, rows)?;
        let drawn = out
            .chunks_exact(out.len() / rows)
            .map(|out| {
                let (action, log_prob) = self.sample(out, &log_std, rng);
                Drawn {
                    env_action: self.env_action(&action),
                    action,
                    log_prob,
                }
            })
            .collect();
        Ok((drawn, values))
    }

    fn values(&self, obs: &[f32], rows: usize) -> Result<Vec<f32>, Error> {
        Ok(self.outputs(obs, rows)?.1)
    }
}

/// One minibatch of the rollout.
#[derive(Default)]
struct Minibatch {
    obs: Vec<f32>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
}

impl Ppo {
    /// GAE on `rewards` (one per rollout step; the rollout's bootstrap is added), then
    /// `n_epochs` of minibatch steps. Returns the mean policy loss, value loss and entropy.
    pub fn learn(
        &mut self,
        r: &Rollout,
        rewards: &[f32],
        rng: &mut impl Rng,
    ) -> Result<(f64, f64, f64), Error> {
        let (n_envs, n_steps) = (r.n_envs, r.n_steps);
        let total = n_envs * n_steps;
        let (obs_dim, act_dim) = (self.obs_dim, self.act_dim());
        let (gamma, lambda) = (self.cfg.gamma as f32, self.cfg.gae_lambda as f32);
        let mut advantages = vec![0f32; total];
        for (e, &last_value) in r.last_values.iter().enumerate() {
            let mut gae = 0f32;
            for t in (0..n_steps).rev() {
                let i = t * n_envs + e;
                let next_value = if t + 1 == n_steps {
                    last_value
                } else {
                    r.values[i + n_envs]
                };
                let not_done = if r.dones[i] { 0.0 } else { 1.0 };
                let reward = rewards[i] + r.bootstrap[i];
                let delta = reward + gamma * next_value * not_done - r.values[i];
                gae = delta + gamma * lambda * not_done * gae;
                advantages[i] = gae;
            }
        }
        let returns: Vec<f32> = advantages
            .iter()
            .zip(&r.values)
            .map(|(a, v)| a + v)
            .collect();
        let mut order: Vec<usize> = (0..total).collect();
        let mut sums = (0.0, 0.0, 0.0, 0usize);
        for _ in 0..self.cfg.n_epochs {
            order.shuffle(rng);
            for chunk in order.chunks(self.cfg.batch_size) {
                let mut mb = Minibatch::default();
                for &i in chunk {
                    mb.obs
                        .extend_from_slice(&r.obs[i * obs_dim..(i + 1) * obs_dim]);
                    mb.actions
                        .extend_from_slice(&r.actions[i * act_dim..(i + 1) * act_dim]);
                    mb.log_probs.push(r.log_probs[i]);
                    mb.advantages.push(advantages[i]);
                    mb.returns.push(returns[i]);
                }
                let (p, v, h) = self.step(&mb)?;
                sums = (sums.0 + p, sums.1 + v, sums.2 + h, sums.3 + 1);
            }
        }
        let k = sums.3.max(1) as f64;
        Ok((sums.0 / k, sums.1 / k, sums.2 / k))
    }
}
