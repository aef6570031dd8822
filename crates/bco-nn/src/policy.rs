//! A [`Net`] as a [`Policy`].

use bco_demos::Policy;
use bco_envs::Action;
use rand::RngCore;

use super::Net;

/// A trained network acting as a policy: the observation goes through [`Net::predict_one`]
/// (greedy argmax, or clipped regression); the generator is not used. `Send + Sync`, so one
/// policy can be shared by every rollout thread.
#[derive(Clone, Debug, PartialEq)]
pub struct NetPolicy(Net);

impl NetPolicy {
    pub fn new(net: Net) -> Self {
        Self(net)
    }
}

impl Policy for NetPolicy {
    fn act(&self, obs: &[f32], _rng: &mut dyn RngCore) -> Action {
        self.0.predict_one(obs)
    }
}
