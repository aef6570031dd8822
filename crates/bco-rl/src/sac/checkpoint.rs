//! The learner's state: what a checkpoint folder holds and how it is written and read back.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{Sac, SacConfig, ScalarAdam, Weights};
use crate::Error;
use crate::run::{ExpertLearner, ExpertRun, checkpoint_scalars};
use bco_nn::adam::slice_sizes;
use bco_nn::mlp::Dense;
use bco_nn::{Adam, Head, Net};

/// The learner's state beside its networks and optimizers, kept as JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(super) struct SacScalars {
    pub log_ent_coef: f64,
    pub ent_coef_optim: ScalarAdam,
    pub gradient_steps: u64,
}

impl Sac {
    /// Read a learner written by [`ExpertLearner::save_to`].
    pub fn load_from(
        cfg: &SacConfig,
        run: &ExpertRun,
        dir: &Path,
        scalars: serde_json::Value,
        obs_dim: usize,
    ) -> Result<Self, Error> {
        let scalars: SacScalars = checkpoint_scalars(dir, scalars, "SAC")?;
        let net = |name: &str, in_dim: usize| run.checkpoint_net(dir, name, in_dim);
        let adam = |name: &str, net: &Net| -> Result<Adam, Error> {
            let sizes: Vec<usize> = slice_sizes(&net.layers).collect();
            Ok(Adam::load(&dir.join(name), 1e-8, &sizes)?)
        };
        let actor = net("actor.safetensors", obs_dim)?;
        let Head::TanhGaussian { low, high, .. } = actor.head() else {
            return Err(Error::Config(
                "sac: the saved actor has no tanh-Gaussian head".into(),
            ));
        };
        // A fresh learner (its buffers, its second thread) given the saved state.
        let mut sac = Self::new(cfg, obs_dim, low, high, &mut bco_envs::seeded_rng(0))?;
        let sa = obs_dim + actor.out_dim() / 2;
        let twins = |name: &str| -> Result<[Net; 2], Error> {
            let file = |k: usize| format!("{name}_{k}.safetensors");
            Ok([net(&file(1), sa)?, net(&file(2), sa)?])
        };
        let critics = twins("critic")?;
        let critic_adam =
            |k: usize| adam(&format!("critic_adam_{}.safetensors", k + 1), &critics[k]);
        sac.actor_adam = adam("actor_adam.safetensors", &actor)?;
        sac.critic_adam = [critic_adam(0)?, critic_adam(1)?];
        sac.weights = Weights {
            actor: actor.layers,
            critics: critics.map(|c| c.layers),
            critic_targets: twins("critic_target")?.map(|c| c.layers),
        };
        sac.scalars = scalars;
        Ok(sac)
    }
}

impl ExpertLearner for Sac {
    /// The actor as a policy network (acts with the squashed mean: SB3's `deterministic=True`).
    fn policy(&self) -> Result<Net, Error> {
        let head = Head::TanhGaussian {
            dim: self.act_dim,
            low: self.low.clone(),
            high: self.high.clone(),
        };
        Ok(Net::plain(self.weights.actor.clone(), head))
    }
    fn gradient_steps(&self) -> u64 {
        self.scalars.gradient_steps
    }
    /// Write the learner into a checkpoint folder: the networks as network files, the
    /// optimizers' states; returns the scalars (kept in the checkpoint's `state.json`).
    fn save_to(&self, dir: &Path, meta: &serde_json::Value) -> Result<serde_json::Value, Error> {
        self.policy()?.save(&dir.join("actor.safetensors"), meta)?;
        let critic = |layers: &Vec<Dense>| Net::plain(layers.clone(), Head::value());
        let w = &self.weights;
        for (k, (q, target)) in w.critics.iter().zip(&w.critic_targets).enumerate() {
            critic(q).save(&dir.join(format!("critic_{}.safetensors", k + 1)), meta)?;
            critic(target).save(
                &dir.join(format!("critic_target_{}.safetensors", k + 1)),
                meta,
            )?;
        }
        self.actor_adam.save(&dir.join("actor_adam.safetensors"))?;
        for (k, adam) in self.critic_adam.iter().enumerate() {
            adam.save(&dir.join(format!("critic_adam_{}.safetensors", k + 1)))?;
        }
        serde_json::to_value(&self.scalars).map_err(|e| Error::Config(format!("sac state: {e}")))
    }
}
