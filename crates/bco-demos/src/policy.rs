//! Policies: the [`Policy`] trait, a random policy for every space, the scripted MountainCar
//! expert, and the paper's epsilon-expert.

use bco_envs::{Action, Space};
use rand::{Rng, RngCore};
use rand_distr::{Distribution, Normal};

/// Something that acts on an observation. Stochastic policies draw from the `rng` they are
/// given, never from a generator of their own, so that rollouts are reproducible.
pub trait Policy: Send + Sync {
    fn act(&self, obs: &[f32], rng: &mut dyn RngCore) -> Action;
}

impl<P: Policy + ?Sized> Policy for Box<P> {
    fn act(&self, obs: &[f32], rng: &mut dyn RngCore) -> Action {
        (**self).act(obs, rng)
    }
}

impl<P: Policy + ?Sized> Policy for &P {
    fn act(&self, obs: &[f32], rng: &mut dyn RngCore) -> Action {
        (**self).act(obs, rng)
    }
}

/// Uniformly random actions (`action_space.sample()`): the 0 of normalized reward.
#[derive(Clone, Debug)]
pub struct RandomPolicy {
    action_space: Space,
}

impl RandomPolicy {
    pub fn new(action_space: Space) -> Self {
        Self { action_space }
    }
}

impl Policy for RandomPolicy {
    fn act(&self, _obs: &[f32], rng: &mut dyn RngCore) -> Action {
        self.action_space.sample(rng)
    }
}

/// The scripted MountainCar expert: push in the direction of the velocity (right when at
/// rest), which pumps energy into the swing. Works for MountainCar-v0 (actions 0 and 2) and
/// MountainCarContinuous-v0 (force -1 and +1).
#[derive(Clone, Debug)]
pub struct ScriptedMountainCar {
    continuous: bool,
}

impl ScriptedMountainCar {
    /// `None` unless `action_space` is MountainCar's `Discrete(3)` or MountainCarContinuous's
    /// one-dimensional box.
    pub fn new(action_space: &Space) -> Option<Self> {
        match action_space {
            Space::Discrete { n: 3 } => Some(Self { continuous: false }),
            Space::Box { low, .. } if low.len() == 1 => Some(Self { continuous: true }),
            _ => None,
        }
    }
}

impl Policy for ScriptedMountainCar {
    fn act(&self, obs: &[f32], _rng: &mut dyn RngCore) -> Action {
        let push_right = obs[1] >= 0.0;
        match (self.continuous, push_right) {
            (false, true) => Action::Discrete(2),
            (false, false) => Action::Discrete(0),
            (true, true) => Action::Continuous(vec![1.0]),
            (true, false) => Action::Continuous(vec![-1.0]),
        }
    }
}

/// How an epsilon-expert departs from its expert.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ActionNoise {
    /// Discrete: with probability `epsilon`, replace the action by a uniformly random *other*
    /// action (the paper's MountainCar expert uses 0.01).
    Epsilon(f64),
    /// Continuous: add isotropic Gaussian noise of this variance, then clip to the bounds
    /// (the paper's Ant and HalfCheetah experts use 0.04).
    Gaussian { variance: f64 },
}

impl ActionNoise {
    /// From the two optional settings users give (`epsilon` for discrete actions, a Gaussian
    /// `variance` for continuous ones): at most one may be set.
    pub fn from_options(
        epsilon: Option<f64>,
        variance: Option<f64>,
    ) -> Result<Option<Self>, NoiseError> {
        // The ranges are checked here, where a config or a flag is read, not when the noise
        // is first drawn.
        match (epsilon, variance) {
            (Some(_), Some(_)) => Err(NoiseError::Both),
            (Some(e), None) if !(0.0..=1.0).contains(&e) => Err(NoiseError::Epsilon(e)),
            (None, Some(v)) if !v.is_finite() || v < 0.0 => Err(NoiseError::Variance(v)),
            (Some(e), None) => Ok(Some(ActionNoise::Epsilon(e))),
            (None, Some(v)) => Ok(Some(ActionNoise::Gaussian { variance: v })),
            (None, None) => Ok(None),
        }
    }
}

/// The paper's epsilon-expert: any policy, made imperfect by [`ActionNoise`].
#[derive(Clone, Debug)]
pub struct EpsilonExpert<P> {
    expert: P,
    noise: ActionNoise,
    action_space: Space,
    normal: Option<Normal<f64>>,
}

/// Why an epsilon-expert cannot be built.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum NoiseError {
    #[error("epsilon must lie in [0, 1], got {0:?}")]
    Epsilon(f64),
    #[error("noise variance must be finite and >= 0, got {0:?}")]
    Variance(f64),
    #[error("give an epsilon (discrete actions) or a noise variance (continuous), not both")]
    Both,
    #[error("{noise} noise does not apply to a {space} action space; use {fix}")]
    WrongSpace {
        noise: &'static str,
        space: String,
        fix: &'static str,
    },
}

impl<P: Policy> EpsilonExpert<P> {
    pub fn new(expert: P, noise: ActionNoise, action_space: Space) -> Result<Self, NoiseError> {
        let normal = match (noise, &action_space) {
            (ActionNoise::Epsilon(e), Space::Discrete { .. }) => {
                if !(0.0..=1.0).contains(&e) {
                    return Err(NoiseError::Epsilon(e));
                }
                None
            }
            (ActionNoise::Gaussian { variance }, Space::Box { .. }) => {
                if !variance.is_finite() || variance < 0.0 {
                    return Err(NoiseError::Variance(variance));
                }
                Normal::new(0.0, variance.sqrt()).ok()
            }
            (ActionNoise::Epsilon(_), s) => {
                return Err(NoiseError::WrongSpace {
                    noise: "epsilon (random action)",
                    space: s.describe(),
                    fix: "Gaussian noise (--noise-variance) for continuous actions",
                });
            }
            (ActionNoise::Gaussian { .. }, s) => {
                return Err(NoiseError::WrongSpace {
                    noise: "Gaussian",
                    space: s.describe(),
                    fix: "--epsilon for discrete actions",
                });
            }
        };
        Ok(Self {
            expert,
            noise,
            action_space,
            normal,
        })
    }

    pub fn noise(&self) -> ActionNoise {
        self.noise
    }
}

impl<P: Policy> Policy for EpsilonExpert<P> {
    fn act(&self, obs: &[f32], rng: &mut dyn RngCore) -> Action {
        let action = self.expert.act(obs, rng);
        match (self.noise, action, &self.action_space) {
            (ActionNoise::Epsilon(eps), Action::Discrete(a), Space::Discrete { n }) => {
                if *n > 1 && rng.random::<f64>() < eps {
                    // A uniformly random action other than the expert's.
                    let other = rng.random_range(0..n - 1);
                    Action::Discrete(if other >= a { other + 1 } else { other })
                } else {
                    Action::Discrete(a)
                }
            }
            (
                ActionNoise::Gaussian { .. },
                Action::Continuous(mut v),
                Space::Box { low, high, .. },
            ) => {
                if let Some(normal) = &self.normal {
                    for ((x, lo), hi) in v.iter_mut().zip(low).zip(high) {
                        let noisy = *x as f64 + normal.sample(rng);
                        *x = (noisy as f32).clamp(*lo, *hi);
                    }
                }
                Action::Continuous(v)
            }
            (_, action, _) => action,
        }
    }
}

/// Why a policy cannot be built from its name.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PolicyError {
    #[error("unknown policy `{0}`; use `random` or `scripted`")]
    Unknown(String),
    #[error(
        "there is no scripted expert for {0}; scripted experts exist for MountainCar-v0 and MountainCarContinuous-v0 (use random, or a trained expert)"
    )]
    NoScriptedExpert(String),
    #[error(transparent)]
    Noise(#[from] NoiseError),
}

/// A policy by name, `random` or `scripted`, made an epsilon-expert by `noise` if given.
pub fn by_name(
    name: &str,
    env_id: &str,
    action_space: &Space,
    noise: Option<ActionNoise>,
) -> Result<Box<dyn Policy>, PolicyError> {
    let base: Box<dyn Policy> = match name {
        "random" => Box::new(RandomPolicy::new(action_space.clone())),
        "scripted" => match (env_id, ScriptedMountainCar::new(action_space)) {
            ("MountainCar-v0" | "MountainCarContinuous-v0", Some(p)) => Box::new(p),
            _ => return Err(PolicyError::NoScriptedExpert(env_id.to_string())),
        },
        other => return Err(PolicyError::Unknown(other.to_string())),
    };
    Ok(match noise {
        None => base,
        Some(n) => Box::new(EpsilonExpert::new(base, n, action_space.clone())?),
    })
}

/// How a policy name and its noise read in metadata and reports.
pub fn describe(name: &str, noise: Option<ActionNoise>) -> String {
    match noise {
        None => name.to_string(),
        Some(ActionNoise::Epsilon(e)) => format!("{name} epsilon-expert (epsilon {e})"),
        Some(ActionNoise::Gaussian { variance }) => {
            format!("{name} epsilon-expert (Gaussian noise, variance {variance})")
        }
    }
}
