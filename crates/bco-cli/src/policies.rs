//! Turning `--expert` / `--policy` and noise flags into a policy.

use std::path::Path;

use anyhow::{Result, bail};
use bco_demos::Policy;
use bco_demos::policy::{self, ActionNoise, EpsilonExpert};
use bco_envs::Space;
use bco_nn::{Net, NetPolicy};

/// Noise flags shared by the verbs that run an expert.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct NoiseArgs {
    /// Epsilon-expert, discrete actions: with this probability take a random other action.
    #[arg(long)]
    pub epsilon: Option<f64>,
    /// Epsilon-expert, continuous actions: add Gaussian noise of this variance (paper: 0.04).
    #[arg(long)]
    pub noise_variance: Option<f64>,
}

impl NoiseArgs {
    pub fn noise(&self) -> Result<Option<ActionNoise>> {
        Ok(ActionNoise::from_options(
            self.epsilon,
            self.noise_variance,
        )?)
    }
}

/// `random`, `scripted` or a policy file (a `.safetensors` checkpoint: `bco train`'s
/// `checkpoints/policy.safetensors`, `bco expert train`'s `policy.safetensors`), optionally
/// made an epsilon-expert; and its description.
pub fn build(
    name: &str,
    env_id: &str,
    action_space: &Space,
    noise: &NoiseArgs,
) -> Result<(Box<dyn Policy>, String)> {
    let noise = noise.noise()?;
    if name == "random" || name == "scripted" {
        let p = policy::by_name(name, env_id, action_space, noise)?;
        return Ok((p, policy::describe(name, noise)));
    }
    let base: Box<dyn Policy> = Box::new(NetPolicy::new(load_policy_file(name, env_id)?));
    let p: Box<dyn Policy> = match noise {
        None => base,
        Some(n) => Box::new(EpsilonExpert::new(base, n, action_space.clone())?),
    };
    Ok((p, policy::describe(name, noise)))
}

/// A policy network file, after checking that it is a policy trained on `env_id`.
pub fn load_policy_file(name: &str, env_id: &str) -> Result<Net> {
    let path = Path::new(name);
    if !path.exists() {
        bail!(
            "`{name}` is neither `random`, `scripted` nor an existing policy file (.safetensors)"
        );
    }
    let (net, meta) = Net::load(path)?;
    let trained_on = meta.get("env_id").and_then(|v| v.as_str()).unwrap_or("");
    if trained_on != env_id {
        bail!(
            "{} was trained on `{trained_on}`, not {env_id}; use it with --env {trained_on}",
            path.display()
        );
    }
    if meta.get("role").and_then(|v| v.as_str()) == Some("inverse_model") {
        bail!(
            "{} is an inverse dynamics model, not a policy; use checkpoints/policy.safetensors",
            path.display()
        );
    }
    let obs_dim = bco_envs::spec(env_id)?
        .make()?
        .observation_space()
        .flat_dim();
    if net.in_dim() != obs_dim {
        bail!(
            "{} takes inputs of size {}, but {env_id} observations have {obs_dim}",
            path.display(),
            net.in_dim(),
        );
    }
    Ok(net)
}
