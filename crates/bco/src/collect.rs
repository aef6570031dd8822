//! Demonstrations from a policy: what `bco demos collect`, a sweep's inputs and `bco.collect`
//! record. Episode `i` of a collection seeded with `seed` is the same on any thread count.

use bco_demos::policy::ActionNoise;
use bco_demos::{Dataset, DatasetInfo, Episode, RolloutConfig, collect_episodes};
use serde::{Deserialize, Serialize};

use crate::Error;

/// A collection: which env, which policy (see [`crate::policies::resolve`]), how many
/// episodes from which seed. A sweep file's `[inputs.NAME.collect]` table has these keys.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Collect {
    pub env: String,
    /// `scripted`, `random`, or a policy file.
    pub expert: String,
    /// Epsilon-expert, discrete actions: with this probability a random other action.
    pub epsilon: Option<f64>,
    /// Epsilon-expert, continuous actions: Gaussian noise of this variance (paper: 0.04).
    pub noise_variance: Option<f64>,
    /// Episodes (demonstrations).
    pub episodes: usize,
    #[serde(default)]
    pub seed: u64,
    /// The Minari dataset id (default: `<env>/<expert>-v0`).
    pub dataset_id: Option<String>,
}

impl Collect {
    /// The episodes, as a dataset of the env's spaces, on rayon's current pool
    /// ([`bco_demos::threads`]); `on_episode` is called as each one ends (a progress bar).
    pub fn run(&self, on_episode: &(dyn Fn(&Episode) + Sync)) -> Result<Dataset, Error> {
        if self.episodes == 0 {
            return Err(Error::Config("episodes must be at least 1".into()));
        }
        let noise = ActionNoise::from_options(self.epsilon, self.noise_variance)
            .map_err(bco_demos::policy::PolicyError::from)?;
        let spec = bco_envs::spec(&self.env)?;
        let probe = spec.make()?;
        let (observation_space, action_space) = (
            probe.observation_space().clone(),
            probe.action_space().clone(),
        );
        let (policy, described) =
            crate::policies::resolve(&self.expert, spec.id, &action_space, noise)?;
        let config = RolloutConfig::new(self.episodes, self.seed);
        let episodes = collect_episodes(|| spec.make(), &policy, &config, on_episode)?;
        Ok(Dataset {
            env_id: spec.id.to_string(),
            observation_space,
            action_space,
            episodes,
            info: DatasetInfo {
                dataset_id: self.dataset_id(spec.id),
                algorithm_name: Some(described),
                author: None,
                description: Some(format!(
                    "{} episodes of {} on {}, seed {}, collected by bco",
                    self.episodes, self.expert, spec.id, self.seed
                )),
            },
        })
    }

    /// The dataset id: the one given, else `<env>/<expert>-v0` of the resolved `env_id`
    /// (`mountaincar/scripted-v0`; a policy file is `expert`, a path being no Minari name).
    fn dataset_id(&self, env_id: &str) -> String {
        if let Some(id) = &self.dataset_id {
            return id.clone();
        }
        // `py:my_robot:MyRobot-v0` is named as `MyRobot-v0` (a Minari namespace has no `:`).
        let gym_name = bco_envs::gymnasium_name(env_id);
        let env_name = gym_name
            .split('-')
            .next()
            .unwrap_or(gym_name)
            .to_lowercase();
        let name = match self.expert.as_str() {
            n @ ("random" | "scripted") => n,
            _ => "expert",
        };
        format!("{env_name}/{name}-v0")
    }

    /// The `bco demos collect` command that makes the same dataset in `out` (for a sweep's
    /// plan and its log).
    pub fn command_line(&self, out: &std::path::Path) -> String {
        let mut args = vec![
            "bco demos collect".to_string(),
            format!("--env {}", self.env),
            format!("--expert {}", self.expert),
        ];
        if let Some(e) = self.epsilon {
            args.push(format!("--epsilon {e}"));
        }
        if let Some(v) = self.noise_variance {
            args.push(format!("--noise-variance {v}"));
        }
        args.push(format!("--episodes {} --seed {}", self.episodes, self.seed));
        if let Some(id) = &self.dataset_id {
            args.push(format!("--dataset-id {id}"));
        }
        args.push(format!("--out {}", out.display()));
        args.join(" ")
    }
}
