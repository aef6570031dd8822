//! Running a policy in an environment: whole episodes, in parallel over the cores.
//!
//! Episode `i` of a collection seeded with `seed` always gets the same reset seed and the same
//! policy generator (both derived from `(seed, i)`), and episodes come back in index order, so
//! the result is the same whatever the number of threads.

use bco_envs::{Env, EnvError, EnvRng, seeded_rng};
use rand::{RngCore, SeedableRng};
use rayon::prelude::*;

use crate::{Actions, Episode, Policy};

/// How many episodes to run, from which seed, on how many threads.
#[derive(Clone, Debug)]
pub struct RolloutConfig {
    pub episodes: usize,
    pub seed: u64,
    /// Worker threads; `None` uses rayon's global pool (all cores, or `RAYON_NUM_THREADS`).
    pub threads: Option<usize>,
    /// Keep observations and actions (for datasets); `false` keeps only rewards and flags,
    /// which is all an evaluation needs.
    pub record: bool,
}

impl RolloutConfig {
    pub fn new(episodes: usize, seed: u64) -> Self {
        Self {
            episodes,
            seed,
            threads: None,
            record: true,
        }
    }
}

/// The reset seed and policy generator of episode `index` of a collection seeded with `seed`.
pub fn episode_seeds(seed: u64, index: u64) -> (u64, EnvRng) {
    let mut root = seeded_rng(seed);
    root.set_stream(index);
    let reset_seed = root.next_u64();
    let policy_rng = EnvRng::seed_from_u64(root.next_u64());
    (reset_seed, policy_rng)
}

/// Run one episode from `env.reset(Some(reset_seed))` until it terminates or is truncated.
pub fn run_episode(
    env: &mut dyn Env,
    policy: &dyn Policy,
    reset_seed: u64,
    rng: &mut dyn RngCore,
    record: bool,
) -> Result<Episode, EnvError> {
    let mut obs = env.reset(Some(reset_seed));
    let mut episode = Episode {
        seed: Some(reset_seed),
        observations: Vec::new(),
        actions: record.then(|| Actions::for_space(env.action_space())),
        rewards: Vec::new(),
        terminations: Vec::new(),
        truncations: Vec::new(),
    };
    if record {
        episode.observations.extend_from_slice(&obs);
    }
    loop {
        let action = policy.act(&obs, rng);
        let step = env.step(&action)?;
        if let Some(actions) = &mut episode.actions {
            actions.push(&action);
        }
        episode.rewards.push(step.reward);
        episode.terminations.push(step.terminated);
        episode.truncations.push(step.truncated);
        let done = step.done();
        obs = step.obs;
        if record {
            episode.observations.extend_from_slice(&obs);
        }
        if done {
            return Ok(episode);
        }
    }
}

/// Collect `config.episodes` episodes of `policy`, each in an env made by `make_env` (one env
/// per worker, reused across its episodes: every episode starts with a seeded reset). Calls
/// `on_episode` as each one finishes (for progress bars). The env must end its episodes by
/// itself: envs from [`bco_envs::make`] carry their registered time limit.
pub fn collect_episodes<E, F>(
    make_env: F,
    policy: &dyn Policy,
    config: &RolloutConfig,
    on_episode: &(dyn Fn(&Episode) + Sync),
) -> Result<Vec<Episode>, EnvError>
where
    E: Env,
    F: Fn() -> E + Sync,
{
    let work = || {
        (0..config.episodes as u64)
            .into_par_iter()
            .map_init(&make_env, |env, i| {
                let (reset_seed, mut rng) = episode_seeds(config.seed, i);
                let episode = run_episode(env, policy, reset_seed, &mut rng, config.record)?;
                on_episode(&episode);
                Ok(episode)
            })
            .collect::<Result<Vec<_>, EnvError>>()
    };
    match config.threads {
        None => work(),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build()
            .map_or_else(|_| work(), |pool| pool.install(work)),
    }
}

/// Mean and standard deviation of episode returns.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReturnStats {
    pub episodes: usize,
    pub mean: f64,
    /// Population standard deviation (NumPy's default `np.std`, as Stable-Baselines reports).
    pub std: f64,
    pub min: f64,
    pub max: f64,
    /// Environment steps taken.
    pub steps: usize,
}

impl ReturnStats {
    pub fn from_episodes(episodes: &[Episode]) -> Self {
        let returns: Vec<f64> = episodes.iter().map(Episode::episode_return).collect();
        let mut stats = Self::from_returns(&returns);
        stats.steps = episodes.iter().map(Episode::len).sum();
        stats
    }

    pub fn from_returns(returns: &[f64]) -> Self {
        let n = returns.len();
        let mean = returns.iter().sum::<f64>() / n.max(1) as f64;
        let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n.max(1) as f64;
        Self {
            episodes: n,
            mean,
            std: var.sqrt(),
            min: returns.iter().copied().fold(f64::INFINITY, f64::min),
            max: returns.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            steps: 0,
        }
    }
}

/// Run `config.episodes` evaluation episodes and summarise their returns (nothing recorded).
pub fn evaluate<E, F>(
    make_env: F,
    policy: &dyn Policy,
    config: &RolloutConfig,
    on_episode: &(dyn Fn(&Episode) + Sync),
) -> Result<ReturnStats, EnvError>
where
    E: Env,
    F: Fn() -> E + Sync,
{
    let config = RolloutConfig {
        record: false,
        ..config.clone()
    };
    let eps = collect_episodes(make_env, policy, &config, on_episode)?;
    Ok(ReturnStats::from_episodes(&eps))
}
