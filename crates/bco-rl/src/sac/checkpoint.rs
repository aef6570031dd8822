//! The learner's state: what a checkpoint folder holds and how it is written and read back.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{Sac, SacConfig, ScalarAdam};
use crate::Error;
use crate::run::{ExpertLearner, ExpertRun, checkpoint_scalars};
use bco_nn::adam::slice_sizes;
use bco_nn::mlp::Dense;
use bco_nn::{Adam, Head, Net};

/// What [`Sac::from_state`] takes: every number needed to go on training exactly where it
/// stopped.
pub struct SacState {
    pub actor: Net,
    pub critics: [Net; 2],
    pub critic_targets: [Net; 2],
    /// The optimizers' states: the actor's, each critic's.
    pub actor_adam: Adam,
    pub critic_adam: [Adam; 2],
    pub scalars: SacScalars,
}

/// The small part of [`SacState`], kept as JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SacScalars {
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
        let sa = obs_dim + actor.out_dim() / 2;
        let critics = [
            net("critic_1.safetensors", sa)?,
            net("critic_2.safetensors", sa)?,
        ];
        let critic_adam =
            |k: usize| adam(&format!("critic_adam_{}.safetensors", k + 1), &critics[k]);
        let state = SacState {
            actor_adam: adam("actor_adam.safetensors", &actor)?,
            critic_adam: [critic_adam(0)?, critic_adam(1)?],
            actor,
            critics,
            critic_targets: [
                net("critic_target_1.safetensors", sa)?,
                net("critic_target_2.safetensors", sa)?,
            ],
            scalars,
        };
        Self::from_state(cfg, state)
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
        self.gradient_steps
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
        let scalars = SacScalars {
            log_ent_coef: self.log_ent_coef,
            ent_coef_optim: self.ent_coef_optim.clone(),
            gradient_steps: self.gradient_steps,
        };
        serde_json::to_value(&scalars).map_err(|e| Error::Config(format!("sac state: {e}")))
    }
}
