//! Turning `--expert` / `--policy` and noise flags into a policy.

use anyhow::{Result, bail};
use bco_demos::Policy;
use bco_demos::policy::{self, ActionNoise};
use bco_envs::Space;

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
        match (self.epsilon, self.noise_variance) {
            (Some(_), Some(_)) => {
                bail!("give --epsilon (discrete) or --noise-variance (continuous), not both")
            }
            (Some(e), None) => Ok(Some(ActionNoise::Epsilon(e))),
            (None, Some(v)) => Ok(Some(ActionNoise::Gaussian { variance: v })),
            (None, None) => Ok(None),
        }
    }
}

/// `random` or `scripted`, optionally made an epsilon-expert; and its description.
pub fn build(
    name: &str,
    env_id: &str,
    action_space: &Space,
    noise: &NoiseArgs,
) -> Result<(Box<dyn Policy>, String)> {
    let noise = noise.noise()?;
    let p = policy::by_name(name, env_id, action_space, noise)?;
    Ok((p, policy::describe(name, noise)))
}
