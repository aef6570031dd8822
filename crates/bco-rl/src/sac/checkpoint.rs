//! The learner's state: what a checkpoint folder holds and how it is written and read back.

use burn::module::ParamGroup;
use serde::{Deserialize, Serialize};

use super::{CRITIC_IDS, Sac, SacConfig, ScalarAdam};
use crate::Error;
use crate::run::{ExpertRun, checkpoint_bytes, checkpoint_scalars};
use bco_nn::mlp::Dense;
use bco_nn::{BurnMlp, Head, Net, select_device};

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

impl Sac {
    /// Everything needed to resume.
    pub fn state(&self) -> Result<SacState, Error> {
        let optim_bytes = bco_nn::adam_bytes;
        let critic_nets =
            |[q1, q2]: &[Vec<Dense>; 2]| [q1, q2].map(|q| Net::plain(q.clone(), Head::value()));
        Ok(SacState {
            actor: self.policy()?,
            critics: critic_nets(&self.weights.critics),
            critic_targets: critic_nets(&self.weights.critic_targets),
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
            // A checkpoint with one Adam record for both critics.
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
}

/// Each critic's Adam record from one saved for both critics (`critic_optim.bpk`): the record
/// loaded, pruned of the other critic's moments (a new
/// parameter group resets their state), and saved again.
pub(super) fn split_critic_record(
    both: &[u8],
    critics: [&BurnMlp; 2],
) -> Result<[Vec<u8>; 2], Error> {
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
