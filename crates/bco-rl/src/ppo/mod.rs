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

mod loss;

use bco_envs::{Action, Space};
use rand::Rng;
use rand::seq::SliceRandom;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::run::{checkpoint_net, checkpoint_scalars};
use crate::workers::{Drawn, WorkersState};
pub use crate::workers::{Rollout, Workers};
use crate::{Error, HALF_LOG_2PI};
use bco_nn::adam::slice_sizes;
use bco_nn::kernel::{self, LayerGrad, Parallelism, Pass};
use bco_nn::mlp::Dense;
use bco_nn::{Activation, Adam, Head, Net, orthogonal};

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
    /// `"cpu"`, the only device: the updates run on bco's MLP kernel (the key is kept so
    /// that configs written with it still load; any other device is refused).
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
        bco_nn::host_device("ppo", &self.device)?;
        if self.n_steps == 0 || self.n_envs == 0 || self.batch_size == 0 || self.n_epochs == 0 {
            return bad("n_steps, n_envs, batch_size and n_epochs must be at least 1");
        }
        crate::expert::check_net("ppo", &self.hidden, self.learning_rate)?;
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

/// The optimizer state's file in a checkpoint folder.
const OPTIM: &str = "adam.safetensors";

/// Every product of PPO runs on the thread that calls it.
const ONE: Parallelism = Parallelism::None;

/// The action distribution's kind.
#[derive(Clone, Debug, PartialEq)]
enum Dist {
    Categorical { n: usize },
    Gaussian { low: Vec<f32>, high: Vec<f32> },
}

/// The learner, on bco's MLP kernel: actor, value network and (continuous actions) the log
/// standard deviation, under one Adam, as SB3's policy.
pub struct Ppo {
    cfg: PpoConfig,
    obs_dim: usize,
    dist: Dist,
    /// Over the actor's slices, the value network's, then the log standard deviation.
    adam: Adam,
    /// The actor's weights, the value network's, the log standard deviation (empty for
    /// discrete actions).
    pi: Vec<Dense>,
    vf: Vec<Dense>,
    log_std: Vec<f32>,
    /// The kernel's buffers for the actor and the value network.
    passes: [Pass; 2],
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

/// The lengths of the slices PPO's Adam steps: the actor's, the value network's, the log
/// standard deviation unless empty.
fn param_sizes(pi: &[Dense], vf: &[Dense], log_std: &[f32]) -> Vec<usize> {
    let nets = slice_sizes(pi).chain(slice_sizes(vf));
    nets.chain((!log_std.is_empty()).then_some(log_std.len()))
        .collect()
}

impl Ppo {
    /// A fresh learner; weights from `rng` (actor, then value network).
    pub fn new(
        cfg: &PpoConfig,
        obs_dim: usize,
        action_space: &Space,
        rng: &mut bco_envs::EnvRng,
    ) -> Result<Self, Error> {
        let (dist, out, log_std) = match action_space {
            Space::Discrete { n } => (Dist::Categorical { n: *n }, *n, Vec::new()),
            Space::Box { low, high, .. } => (
                Dist::Gaussian {
                    low: low.clone(),
                    high: high.clone(),
                },
                low.len(),
                vec![cfg.log_std_init as f32; low.len()],
            ),
        };
        let dims = |o: usize| [&[obs_dim][..], &cfg.hidden, &[o]].concat();
        let pi = init_mlp(&dims(out), 0.01, rng);
        let vf = init_mlp(&dims(1), 1.0, rng);
        cfg.validate()?;
        let adam = Adam::new(1e-5, param_sizes(&pi, &vf, &log_std));
        let pass = Pass {
            activation: cfg.activation,
            ..Pass::default()
        };
        Ok(Self {
            cfg: cfg.clone(),
            obs_dim,
            dist,
            adam,
            pi,
            vf,
            log_std,
            passes: [pass.clone(), pass],
            gradient_steps: 0,
        })
    }

    /// The policy: the actor network, acting with the mode.
    pub fn policy(&self) -> Result<Net, Error> {
        let head = match &self.dist {
            Dist::Categorical { n } => Head::Discrete { n: *n },
            Dist::Gaussian { low, high } => Head::Continuous {
                dim: low.len(),
                low: low.clone(),
                high: high.clone(),
            },
        };
        Ok(Net::plain(self.pi.clone(), head).with_activation(self.cfg.activation))
    }

    /// Actor outputs and values at `rows` observations, without gradients.
    fn outputs(&self, obs: &[f32], rows: usize) -> (Vec<f32>, Vec<f32>) {
        let mut pass = Pass {
            activation: self.cfg.activation,
            ..Pass::default()
        };
        let out = pass.forward(ONE, &self.pi, obs, rows).to_vec();
        (out, pass.forward(ONE, &self.vf, obs, rows).to_vec())
    }

    /// One step of `adam` (PPO's own if `None`) with these gradients: the actor's, the value
    /// network's (none: its weights stay), the log standard deviation's.
    fn adam_step(
        &mut self,
        adam: Option<&mut Adam>,
        learning_rate: f64,
        pi: Vec<LayerGrad>,
        vf: Vec<LayerGrad>,
        d_log_std: Vec<f32>,
    ) {
        let adam = adam.unwrap_or(&mut self.adam);
        // `vf` has a gradient for each of the value network's layers, or none.
        let layers = self.pi.iter_mut().chain(self.vf.iter_mut().take(vf.len()));
        let params = layers.flat_map(Dense::parts_mut);
        let log_std = (!self.log_std.is_empty()).then_some(&mut self.log_std[..]);
        let grads = pi.iter().chain(&vf).flat_map(LayerGrad::slices);
        let d_log_std = (!d_log_std.is_empty()).then_some(&d_log_std[..]);
        adam.step(learning_rate, params.chain(log_std), grads.chain(d_log_std));
    }

    /// Draw an action from the actor's outputs `out` of one observation: the stored action
    /// (an index, or the unclipped Gaussian draw) and its log-probability.
    fn sample(&self, out: &[f32], rng: &mut impl Rng) -> (Vec<f32>, f32) {
        match &self.dist {
            Dist::Categorical { .. } => {
                let max = out.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let z: f32 = out.iter().map(|&l| (l - max).exp()).sum();
                let (u, mut acc): (f32, f32) = (rng.random(), 0.0);
                let a = out
                    .iter()
                    .position(|&l| {
                        acc += (l - max).exp() / z;
                        u < acc
                    })
                    .unwrap_or(out.len() - 1);
                (vec![a as f32], out[a] - max - z.ln())
            }
            Dist::Gaussian { .. } => {
                let mut lp = 0.0;
                let a = out
                    .iter()
                    .zip(&self.log_std)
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
        let mut adam = Adam::new(1e-8, param_sizes(&self.pi, &[], &self.log_std));
        let mut order: Vec<usize> = (0..n).collect();
        let mut last = f64::NAN;
        for _ in 0..epochs {
            order.shuffle(rng);
            let (mut sum, mut batches) = (0.0, 0usize);
            for chunk in order.chunks(batch_size.max(1)) {
                let (b, x, y) = (chunk.len(), rows(obs, o, chunk), rows(actions, a, chunk));
                let mut pass = std::mem::take(&mut self.passes[0]);
                let out = pass.forward(ONE, &self.pi, &x, b);
                // -mean log pi - 1e-3 mean H.
                let like = self.likelihood(out, &y, b);
                let mean = |v: &[f32]| v.iter().map(|&x| x as f64).sum::<f64>() / b as f64;
                sum += -mean(&like.log_prob) - 1e-3 * mean(&like.entropy);
                batches += 1;
                let (g_lp, g_h) = (vec![-1.0 / b as f32; b], vec![-1e-3 / b as f32; b]);
                let (d_out, d_log_std) = self.likelihood_backward(&like, out, &y, &g_lp, &g_h);
                let pi = pass.backward(ONE, &self.pi, b, &d_out).to_vec();
                self.passes[0] = pass;
                self.adam_step(Some(&mut adam), learning_rate, pi, Vec::new(), d_log_std);
            }
            last = sum / batches.max(1) as f64;
        }
        Ok(last)
    }

    pub fn save_to(
        &self,
        dir: &std::path::Path,
        meta: &serde_json::Value,
        scalars: &WorkersState,
    ) -> Result<serde_json::Value, Error> {
        self.policy()?.save(&dir.join("actor.safetensors"), meta)?;
        let value = Net::plain(self.vf.clone(), Head::value()).with_activation(self.cfg.activation);
        value.save(&dir.join("value.safetensors"), meta)?;
        self.adam.save(&dir.join(OPTIM))?;
        let mut v =
            serde_json::to_value(scalars).map_err(|e| Error::Config(format!("ppo state: {e}")))?;
        v["log_std"] = serde_json::json!(self.log_std);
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
        let log_std: Vec<f32> = checkpoint_scalars(dir, v["log_std"].clone(), "PPO")?;
        let scalars: WorkersState = checkpoint_scalars(dir, v, "PPO")?;
        let actor = checkpoint_net(dir, "actor.safetensors", obs_dim, env)?;
        let value = checkpoint_net(dir, "value.safetensors", obs_dim, env)?;
        let sizes = param_sizes(&actor.layers, &value.layers, &log_std);
        let adam = Adam::load(&dir.join(OPTIM), 1e-5, &sizes)?;
        // A fresh learner (its distribution, its buffers) given the saved state.
        let mut ppo = Self::new(cfg, obs_dim, action_space, &mut bco_envs::seeded_rng(0))?;
        (ppo.pi, ppo.vf, ppo.log_std) = (actor.layers, value.layers, log_std);
        (ppo.adam, ppo.gradient_steps) = (adam, scalars.gradient_steps);
        Ok((ppo, scalars))
    }
}

/// What the workers step: the actor's draws and the value network's estimates.
impl Ppo {
    /// The width of a stored action (a discrete action: its index as one float).
    fn act_dim(&self) -> usize {
        match &self.dist {
            Dist::Categorical { .. } => 1,
            Dist::Gaussian { low, .. } => low.len(),
        }
    }

    /// The discount: a step cut by the time limit bootstraps with `gamma * V(s_T)`.
    pub(crate) fn gamma(&self) -> f32 {
        self.cfg.gamma as f32
    }

    /// An action drawn at each of `rows` observations (row-major), row after row; and the
    /// value estimates there.
    pub(crate) fn act(
        &self,
        obs: &[f32],
        rows: usize,
        rng: &mut impl Rng,
    ) -> (Vec<Drawn>, Vec<f32>) {
        let (out, values) = self.outputs(obs, rows);
        let drawn = out
            .chunks_exact(out.len() / rows)
            .map(|out| {
                let (action, log_prob) = self.sample(out, rng);
                Drawn {
                    env_action: self.env_action(&action),
                    action,
                    log_prob,
                }
            })
            .collect();
        (drawn, values)
    }

    /// The value estimates at `rows` observations.
    pub(crate) fn values(&self, obs: &[f32], rows: usize) -> Vec<f32> {
        self.outputs(obs, rows).1
    }
}

/// The rows `chunk` of `data`, rows of `width`, in that order.
fn rows(data: &[f32], width: usize, chunk: &[usize]) -> Vec<f32> {
    let mut out = Vec::with_capacity(chunk.len() * width);
    crate::replay::extend_rows(&mut out, data, width, chunk);
    out
}

/// One minibatch of the rollout.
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
                let mb = Minibatch {
                    obs: rows(&r.obs, obs_dim, chunk),
                    actions: rows(&r.actions, act_dim, chunk),
                    log_probs: rows(&r.log_probs, 1, chunk),
                    advantages: rows(&advantages, 1, chunk),
                    returns: rows(&returns, 1, chunk),
                };
                // One gradient step: (policy loss, value loss, entropy).
                let (p, v, h) = {
                    let _flush = bco_nn::FlushSubnormals::new();
                    let (losses, mut pi, mut vf, mut d_log_std) = self.gradients(&mb);
                    // The gradient's global norm clipped to `max_grad_norm` first.
                    let parts = pi.iter_mut().chain(&mut vf).flat_map(LayerGrad::parts);
                    let parts = parts.chain([d_log_std.as_mut_slice()]);
                    kernel::clip_grad_norm(parts, self.cfg.max_grad_norm);
                    self.adam_step(None, self.cfg.learning_rate, pi, vf, d_log_std);
                    self.gradient_steps += 1;
                    losses
                };
                sums = (sums.0 + p, sums.1 + v, sums.2 + h, sums.3 + 1);
            }
        }
        let k = sums.3.max(1) as f64;
        Ok((sums.0 / k, sums.1 / k, sums.2 / k))
    }
}

#[cfg(test)]
mod tests;
