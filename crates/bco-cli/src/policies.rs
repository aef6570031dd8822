//! Turning `--expert` / `--policy` and noise flags into a policy.

use anyhow::Result;
use bco_demos::Policy;
use bco_demos::policy::ActionNoise;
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
        Ok(ActionNoise::from_options(
            self.epsilon,
            self.noise_variance,
        )?)
    }
}

/// `random`, `scripted` or a policy file, optionally made an epsilon-expert
/// ([`bco::policies::resolve`]); and its description.
pub fn build(
    name: &str,
    env_id: &str,
    action_space: &Space,
    noise: &NoiseArgs,
) -> Result<(Box<dyn Policy>, String)> {
    Ok(bco::policies::resolve(
        name,
        env_id,
        action_space,
        noise.noise()?,
    )?)
}
