//! Normalized reward: 0 is the random policy's mean return, 1 the expert's.
//!
//! Both constants are measured by running the policies (what `bco eval` prints) and cached
//! per env, policy, episode count and seed in `returns.json` under the cache folder
//! (`$BCO_CACHE_DIR`, else `$XDG_CACHE_HOME/bco`, else `~/.cache/bco`).

use std::collections::BTreeMap;
use std::path::PathBuf;

use bco_demos::policy::{self, ActionNoise};
use bco_demos::rollout::ReturnStats;
use bco_demos::{RolloutConfig, evaluate};
use serde::{Deserialize, Serialize};

use crate::Error;

/// The two constants and where they came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    pub random_return: f64,
    pub expert_return: f64,
    /// E.g. `scripted epsilon-expert (epsilon 0.01), 500 episodes, seed 1`.
    pub expert: String,
}

impl Normalization {
    pub fn new(random_return: f64, expert_return: f64, expert: String) -> Result<Self, Error> {
        if !(expert_return - random_return).is_normal() {
            return Err(Error::Config(format!(
                "the expert's mean return ({expert_return}) equals the random policy's ({random_return}): normalized reward is undefined; use a better expert"
            )));
        }
        Ok(Self {
            random_return,
            expert_return,
            expert,
        })
    }

    /// A warning when the expert's return is not above the random policy's: normalized reward
    /// is then upside down (a policy better than random scores below 0, one worse than random
    /// above 1) or, with the two nearly equal, blown up by a tiny denominator.
    pub fn warning(&self) -> Option<String> {
        (self.expert_return <= self.random_return).then(|| {
            format!(
                "the expert's mean return ({}, {}) is not above the random policy's ({}): \
                 normalized reward is upside down (better than random scores below 0) and may \
                 be far outside [0, 1]; check the demonstrations (`bco demos info`) or \
                 measure another expert",
                self.expert_return, self.expert, self.random_return
            )
        })
    }

    /// `(r - random) / (expert - random)`.
    pub fn normalize(&self, r: f64) -> f64 {
        (r - self.random_return) / (self.expert_return - self.random_return)
    }
}

/// Which expert defines 1.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NormalizationConfig {
    /// `scripted` (a named policy, run for `episodes`), or `demos`: the demonstrations' own
    /// mean return (for datasets whose expert cannot be rerun).
    pub expert: String,
    /// The expert's epsilon (discrete), as when the demonstrations were collected.
    pub epsilon: Option<f64>,
    /// The expert's Gaussian noise variance (continuous).
    pub noise_variance: Option<f64>,
    /// Episodes per constant (the paper evaluates MountainCar over 500).
    pub episodes: usize,
    pub seed: u64,
}

impl Default for NormalizationConfig {
    fn default() -> Self {
        Self {
            expert: "demos".into(),
            epsilon: None,
            noise_variance: None,
            episodes: 500,
            seed: 1,
        }
    }
}

impl NormalizationConfig {
    pub fn noise(&self) -> Result<Option<ActionNoise>, Error> {
        ActionNoise::from_options(self.epsilon, self.noise_variance)
            .map_err(|e| Error::Config(format!("normalization: {e}")))
    }
}

/// Measure (or read from the cache) both constants for `env_id`. `demos_return` is used when
/// the config's expert is `demos`.
pub fn constants(
    env_id: &str,
    config: &NormalizationConfig,
    demos_return: f64,
) -> Result<Normalization, Error> {
    let (episodes, seed) = (config.episodes, config.seed);
    let measure =
        |name: &str, noise| policy_return(env_id, name, noise, episodes, seed, true, &|_| {});
    let random = measure("random", None)?;
    let (expert_return, expert) = if config.expert == "demos" {
        (demos_return, "the demonstrations' mean return".to_string())
    } else {
        let noise = config.noise()?;
        let stats = measure(&config.expert, noise)?;
        let name = policy::describe(&config.expert, noise);
        (
            stats.mean,
            format!("{name}, {episodes} episodes, seed {seed}"),
        )
    };
    let normalization = Normalization::new(random.mean, expert_return, expert)?;
    if let Some(warning) = normalization.warning() {
        tracing::warn!("{env_id}: {warning}");
    }
    Ok(normalization)
}

/// The return statistics of a named policy, from the cache (if `use_cache`) or by running it
/// (`on_episode` hears of each episode: a progress bar, or a caller that stops the work by
/// unwinding from it); a fresh measurement is always written to the cache.
pub fn policy_return(
    env_id: &str,
    name: &str,
    noise: Option<ActionNoise>,
    episodes: usize,
    seed: u64,
    use_cache: bool,
    on_episode: &(dyn Fn(&bco_demos::Episode) + Sync),
) -> Result<ReturnStats, Error> {
    let spec = bco_envs::spec(env_id)?;
    // A user's env can change without its id changing: measured afresh each time.
    let use_cache = use_cache && spec.is_builtin();
    let key = format!(
        "{env_id}|{}|{episodes}|{seed}",
        policy::describe(name, noise)
    );
    let path = cache_dir().map(|d| d.join("returns.json"));
    let mut cache: BTreeMap<String, ReturnStats> = path
        .as_ref()
        .and_then(|p| std::fs::read_to_string(p).ok())
        // A damaged cache (its seal does not match) only costs a re-measurement.
        .and_then(|s| bco_demos::checksum::unseal_json(&s).ok())
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or_default();
    if let Some(hit) = cache.get(&key).filter(|_| use_cache) {
        return Ok(hit.clone());
    }
    let action_space = spec.make()?.action_space().clone();
    let policy = policy::by_name(name, env_id, &action_space, noise)?;
    let config = RolloutConfig::new(episodes, seed);
    let stats = evaluate(|| spec.make(), &policy, &config, on_episode)?;
    if let Some(path) = path.filter(|_| spec.is_builtin()) {
        cache.insert(key, stats.clone());
        // A cache that cannot be written only costs a re-measurement next time.
        if let Ok(text) = serde_json::to_string_pretty(&cache)
            && let Err(e) = bco_demos::atomic::write_bytes(
                &path,
                bco_demos::checksum::seal_json(&text).as_bytes(),
            )
        {
            tracing::warn!("cannot write the normalization cache: {e}");
        }
    }
    Ok(stats)
}

/// Where bco caches what it measures once: `$BCO_CACHE_DIR`, else `$XDG_CACHE_HOME/bco`, else
/// `~/.cache/bco`.
pub fn cache_dir() -> Option<PathBuf> {
    let var = |name: &str| std::env::var_os(name).map(PathBuf::from);
    var("BCO_CACHE_DIR")
        .or_else(|| var("XDG_CACHE_HOME").map(|d| d.join("bco")))
        .or_else(|| var("HOME").map(|h| h.join(".cache").join("bco")))
}

#[cfg(test)]
mod tests {
    use super::Normalization;

    #[test]
    fn an_expert_not_above_random_is_warned_about() {
        let good = Normalization::new(-200.0, -110.0, "scripted".into()).unwrap();
        assert_eq!(good.warning(), None);
        let worse = Normalization::new(-200.0, -250.0, "demos".into()).unwrap();
        let w = worse.warning().expect("a warning");
        assert!(
            w.contains("-250") && w.contains("-200") && w.contains("not above"),
            "{w}"
        );
        assert!(worse.normalize(-110.0) < 0.0);
    }
}
