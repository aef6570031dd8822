//! Turning `--expert` / `--policy` and noise flags into a policy.

use anyhow::{Result, bail};
use bco_demos::policy::{ActionNoise, EpsilonExpert};
use bco_demos::{Policy, RandomPolicy, ScriptedMountainCar};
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
    fn noise(&self) -> Result<Option<ActionNoise>> {
        match (self.epsilon, self.noise_variance) {
            (Some(_), Some(_)) => {
                bail!("give --epsilon (discrete) or --noise-variance (continuous), not both")
            }
            (Some(e), None) => Ok(Some(ActionNoise::Epsilon(e))),
            (None, Some(v)) => Ok(Some(ActionNoise::Gaussian { variance: v })),
            (None, None) => Ok(None),
        }
    }

    /// How the noise reads in dataset metadata.
    pub fn describe(&self) -> String {
        match (self.epsilon, self.noise_variance) {
            (Some(e), _) => format!(" epsilon-expert (epsilon {e})"),
            (_, Some(v)) => format!(" epsilon-expert (Gaussian noise, variance {v})"),
            _ => String::new(),
        }
    }
}

/// `random` or `scripted`, optionally made an epsilon-expert.
pub fn build(
    name: &str,
    env_id: &str,
    action_space: &Space,
    noise: &NoiseArgs,
) -> Result<Box<dyn Policy>> {
    let base: Box<dyn Policy> = match name {
        "random" => Box::new(RandomPolicy::new(action_space.clone())),
        "scripted" => match (env_id, ScriptedMountainCar::new(action_space)) {
            ("MountainCar-v0" | "MountainCarContinuous-v0", Some(p)) => Box::new(p),
            _ => bail!(
                "there is no scripted expert for {env_id}; scripted experts exist for MountainCar-v0 and MountainCarContinuous-v0 (use --expert random, or a trained expert)"
            ),
        },
        other => bail!("unknown policy `{other}`; use `random` or `scripted`"),
    };
    Ok(match noise.noise()? {
        None => base,
        Some(n) => Box::new(EpsilonExpert::new(base, n, action_space.clone())?),
    })
}
