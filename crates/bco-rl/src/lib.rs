//! Reinforcement learning: the expert trainers (Soft Actor-Critic for continuous actions, DQN
//! for discrete ones, PPO for both) with Stable-Baselines3's defaults, each training in a
//! resumable expert run directory; PPO is also GAIL's and GAIfO's generator.
//!
//! * [`sac`], [`dqn`], [`ppo`]: the algorithms, each with its config at the top of its file;
//!   [`expert`]: what a config is to the run loop, and [`config`]: the list of them.
//! * [`off_policy`]: the loop SAC and DQN share; [`on_policy`]: PPO's.
//! * [`ReplayBuffer`]: uniform experience replay that bootstraps through time-limit
//!   truncations (only `terminated` transitions cut the return).
//! * [`workers`]: PPO's vectorised environments.
//! * [`run`]: the expert run directory (progress, evaluations, checkpoints, resume) and the
//!   bookkeeping both loops share.
//!
//! The networks train on burn (the device chosen by name, as in [`bco_nn`]); the actor a run
//! leaves behind is a plain [`Net`](bco_nn::Net) with a
//! [`Head::TanhGaussian`](bco_nn::Head::TanhGaussian) head, which `bco eval --policy` and
//! `bco demos collect --expert` load like any other network file.

pub mod config;
pub mod dqn;
pub mod expert;
pub mod off_policy;
pub mod on_policy;
mod pair;
pub mod ppo;
mod replay;
pub mod run;
pub mod sac;
pub mod workers;

pub use bco_run::{Error, Observer};
pub use replay::{Batch, ReplayBuffer};

use config::ExpertConfig;
use run::{ExpertRun, ExpertSummary};

/// `log(sqrt(2 pi))`, of the Gaussian's log-density (SAC's and PPO's).
const HALF_LOG_2PI: f32 = 0.918_938_5;

/// The tests' check of the kernel's numbers against burn's: each of `got` within `rel` of
/// `want`'s magnitude, or of `floor` where that is larger.
#[cfg(test)]
fn assert_close(got: &[f32], want: &[f32], what: &str, rel: f32, floor: f32) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        let ok = (g - w).abs() <= rel * w.abs().max(floor);
        assert!(ok, "{what}[{k}]: {g} against burn's {w}");
    }
}

/// Train the expert of `config` in `run` (opened for it: [`ExpertRun::open`]) with its
/// algorithm ([`expert::ExpertAlgorithm`]), going on from the run's last checkpoint.
pub fn train(
    run: &mut ExpertRun,
    config: &ExpertConfig,
    observer: &mut dyn Observer,
) -> Result<ExpertSummary, Error> {
    if config.settings() != run.config {
        return Err(Error::Config(
            "the run directory was opened for another config".into(),
        ));
    }
    config.algorithm().train(run, observer)
}
