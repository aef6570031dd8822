//! The learner saved at the end of each iteration and read back to resume, and the policy it
//! leaves.

use std::path::Path;

use bco_envs::PhysicalState;
use serde::{Deserialize, Serialize};

use super::ValueDiceConfig;
use super::absorbing::States;
use super::update::{EPSILON, ValueDice, param_sizes};
use crate::Error;
use bco_nn::mlp::Standardizer;
use bco_nn::{Adam, Head, Net};
use bco_run::run_error;

/// The optimizers' states in an iteration's folder.
const ACTOR_OPTIM: &str = "actor_adam.safetensors";
const NU_OPTIM: &str = "nu_adam.safetensors";
use bco_rl::ReplayBuffer;

/// Where the agent's own environment is between iterations.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub(super) struct Agent {
    /// The env's physical state and the observation there; `None` between episodes.
    pub(super) env: Option<(PhysicalState, Vec<f32>)>,
    /// Steps of the episode in progress.
    pub(super) elapsed: usize,
    /// Episodes begun.
    pub(super) episodes: u64,
    pub(super) gradient_steps: u64,
}

/// The learner, saved at the end of iteration `i` into `dir/iter-i/` (written as
/// `iter-i.tmp/`, then renamed: a folder is whole or absent).
pub(super) fn save_learner(
    dir: &Path,
    i: usize,
    vd: &ValueDice,
    replay: &ReplayBuffer,
    agent: &Agent,
) -> Result<(), Error> {
    let tmp = dir.join(format!("iter-{i}.tmp"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| run_error(&tmp, e))?;
    let meta = serde_json::json!({"role": "value-dice learner state", "iteration": i});
    // The actor over the learner's states and the [-1, 1] action scale.
    let head = Head::TanhGaussian {
        dim: vd.act_dim,
        low: vec![-1.0; vd.act_dim],
        high: vec![1.0; vd.act_dim],
    };
    Net::plain(vd.actor.clone(), head).save(&tmp.join("actor.safetensors"), &meta)?;
    Net::plain(vd.nu.clone(), Head::value()).save(&tmp.join("nu.safetensors"), &meta)?;
    vd.actor_adam.save(&tmp.join(ACTOR_OPTIM))?;
    vd.nu_adam.save(&tmp.join(NU_OPTIM))?;
    replay.save(&tmp.join("replay.safetensors"))?;
    let text = serde_json::to_string(agent)
        .map_err(|e| Error::Config(format!("value-dice state: {e}")))?;
    bco_demos::atomic::write_bytes(&tmp.join("agent.json"), text.as_bytes())?;
    let done = dir.join(format!("iter-{i}"));
    let _ = std::fs::remove_dir_all(&done);
    std::fs::rename(&tmp, &done).map_err(|e| run_error(&done, e))
}

/// What [`save_learner`] wrote for iteration `i`.
pub(super) fn load_learner(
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
    let [actor_sizes, nu_sizes] = param_sizes(&actor.layers, &nu.layers);
    let adams = [
        Adam::load(&folder.join(ACTOR_OPTIM), EPSILON, &actor_sizes)?,
        Adam::load(&folder.join(NU_OPTIM), EPSILON, &nu_sizes)?,
    ];
    let vd = ValueDice::from_parts(cfg, act_dim, &actor.layers, &nu.layers, Some(adams))?;
    let replay = ReplayBuffer::load(&folder.join("replay.safetensors"), vd.state_dim, act_dim)?;
    let text = String::from_utf8(bytes("agent.json")?).map_err(|e| missing(e.to_string()))?;
    let agent: Agent = serde_json::from_str(&text).map_err(|e| missing(e.to_string()))?;
    Ok((vd, replay, agent))
}

/// The actor as a policy over raw observations: the standardization folded into the
/// network's standardizer and the absorbing indicator's input row dropped (it is 0 on every
/// state an environment returns).
pub(super) fn export_policy(vd: &ValueDice, states: &States, low: &[f32], high: &[f32]) -> Net {
    let mut layers = vd.actor.clone();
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
    net
}
