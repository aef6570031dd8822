//! Running a policy in an environment: whole episodes, in parallel over the cores.
//!
//! Episode `i` of a collection seeded with `seed` always gets the same reset seed and the same
//! policy generator (both derived from `(seed, i)`), and episodes come back in index order, so
//! the result is the same whatever the number of threads.
//!
//! [`collect_episodes`] holds every episode it returns, so it refuses more than
//! [`max_episodes`] (100,000 unless `BCO_MAX_EPISODES` says otherwise) before it starts;
//! [`evaluate`] keeps only the returns (8 bytes an episode), never the episodes.

use bco_envs::{Env, EnvError, EnvRng, seeded_rng};
use rand::{RngCore, SeedableRng};
use rayon::prelude::*;

use crate::{Actions, DataError, Episode, Policy};

/// The most episodes one [`collect_episodes`] call holds in memory, unless the environment
/// variable [`MAX_EPISODES_VAR`] sets another limit.
pub const DEFAULT_MAX_EPISODES: usize = 100_000;

/// The environment variable that raises (or lowers) [`DEFAULT_MAX_EPISODES`].
pub const MAX_EPISODES_VAR: &str = "BCO_MAX_EPISODES";

/// The most episodes one [`collect_episodes`] call holds: `$BCO_MAX_EPISODES`, else
/// [`DEFAULT_MAX_EPISODES`]. A value that is not a positive integer is an error naming it.
pub fn max_episodes() -> Result<usize, DataError> {
    match std::env::var(MAX_EPISODES_VAR) {
        Err(std::env::VarError::NotPresent) => Ok(DEFAULT_MAX_EPISODES),
        Ok(text) => match text.trim().parse::<usize>() {
            Ok(n) if n > 0 => Ok(n),
            _ => Err(too_many(format!(
                "cannot collect: {MAX_EPISODES_VAR}={text:?} is not a positive number of episodes"
            ))),
        },
        Err(std::env::VarError::NotUnicode(v)) => Err(too_many(format!(
            "cannot collect: {MAX_EPISODES_VAR}={v:?} is not a positive number of episodes"
        ))),
    }
}

/// Refuse a collection of `episodes` episodes above [`max_episodes`], before any is run.
pub fn check_episode_count(episodes: usize) -> Result<(), DataError> {
    let limit = max_episodes()?;
    if episodes > limit {
        return Err(too_many(format!(
            "past the limit of {limit} episodes one collection holds in memory \
                 ({episodes} asked for); ask for fewer, or raise the limit with the \
                 environment variable {MAX_EPISODES_VAR} if the machine has the memory"
        )));
    }
    Ok(())
}

/// The error of a refused collection or evaluation (the message says all).
fn too_many(what: String) -> DataError {
    DataError::Limit(what)
}

/// How many episodes to run, from which seed. They run on rayon's current pool
/// ([`crate::threads`]).
#[derive(Clone, Debug)]
pub struct RolloutConfig {
    pub episodes: usize,
    pub seed: u64,
    /// Keep observations and actions (for datasets); `false` keeps only rewards and flags,
    /// which is all an evaluation needs.
    pub record: bool,
}

impl RolloutConfig {
    pub fn new(episodes: usize, seed: u64) -> Self {
        Self {
            episodes,
            seed,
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
    let mut obs = env.reset(Some(reset_seed))?;
    check_finite(env, &obs, None, 0, reset_seed)?;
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
        let n = episode.rewards.len() + 1;
        check_finite(env, &step.obs, Some(step.reward), n, reset_seed)?;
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

/// Refuse a NaN or infinite observation or reward, naming the env, the step and the episode's
/// reset seed: in rollouts and in evaluations alike, the env is blamed for what it returned.
fn check_finite(
    env: &dyn Env,
    obs: &[f32],
    reward: Option<f64>,
    step: usize,
    seed: u64,
) -> Result<(), EnvError> {
    let bad = |what, value: f64| EnvError::NotFinite {
        env: env.id().to_string(),
        what,
        value,
        step,
        seed,
    };
    if let Some(r) = reward.filter(|r| !r.is_finite()) {
        return Err(bad("reward", r));
    }
    match obs.iter().find(|x| !x.is_finite()) {
        Some(&x) => Err(bad("observation", f64::from(x))),
        None => Ok(()),
    }
}

/// Collect `config.episodes` episodes of `policy`, each in an env made by `make_env` (one env
/// per worker, reused across its episodes: every episode starts with a seeded reset). Calls
/// `on_episode` as each one finishes (for progress bars). The env must end its episodes by
/// itself: envs from [`bco_envs::make`] carry their registered time limit. A `make_env` that
/// fails fails the collection.
///
/// Every episode is held until the call returns: more than [`max_episodes`] is refused before
/// any is run (an error naming the limit and `BCO_MAX_EPISODES`). [`evaluate`] needs no such
/// limit.
pub fn collect_episodes<E, F>(
    make_env: F,
    policy: &dyn Policy,
    config: &RolloutConfig,
    on_episode: &(dyn Fn(&Episode) + Sync),
) -> Result<Vec<Episode>, DataError>
where
    E: Env,
    F: Fn() -> Result<E, EnvError> + Sync,
{
    check_episode_count(config.episodes)?;
    Ok(run_range(
        &make_env,
        policy,
        config,
        0..config.episodes as u64,
        on_episode,
    )?)
}

/// Episodes `range` of the collection `config` describes, in index order.
fn run_range<E, F>(
    make_env: &F,
    policy: &dyn Policy,
    config: &RolloutConfig,
    range: std::ops::Range<u64>,
    on_episode: &(dyn Fn(&Episode) + Sync),
) -> Result<Vec<Episode>, EnvError>
where
    E: Env,
    F: Fn() -> Result<E, EnvError> + Sync,
{
    range
        .into_par_iter()
        .map_init(make_env, |env, i| {
            let env = env.as_mut().map_err(|e| e.clone())?;
            let (reset_seed, mut rng) = episode_seeds(config.seed, i);
            let episode = run_episode(env, policy, reset_seed, &mut rng, config.record)?;
            on_episode(&episode);
            Ok(episode)
        })
        .collect()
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

/// Episodes an evaluation runs at a time: each block's episodes are run in parallel and
/// dropped once their returns are added up, so memory does not grow with the episode count.
/// Evaluations of up to this many episodes run as one block.
const EVALUATION_BLOCK: u64 = 1 << 16;

/// The returns of an evaluation, in episode order (so the result does not depend on the
/// threads), and its steps: 8 bytes an episode instead of the episodes themselves, so that
/// the standard deviation is [`ReturnStats::from_returns`]'s two-pass one to the bit (a
/// running variance would change the last bits of every recorded `return_std`).
#[derive(Clone, Debug)]
struct ReturnSums {
    returns: Vec<f64>,
    steps: usize,
}

impl ReturnSums {
    fn new() -> Self {
        Self {
            returns: Vec::new(),
            steps: 0,
        }
    }

    fn add(&mut self, r: f64, steps: usize) {
        self.returns.push(r);
        self.steps += steps;
    }

    fn stats(&self) -> ReturnStats {
        ReturnStats {
            steps: self.steps,
            ..ReturnStats::from_returns(&self.returns)
        }
    }
}

/// The most episodes one [`evaluate`] runs: it keeps 8 bytes an episode (800 MB here), and
/// the mean of this many returns is already known to 1/10,000 of their standard deviation.
pub const MAX_EVALUATION_EPISODES: usize = 100_000_000;

/// Refuse an evaluation of more than [`MAX_EVALUATION_EPISODES`] episodes, before any is run.
pub fn check_evaluation_count(episodes: usize) -> Result<(), DataError> {
    if episodes > MAX_EVALUATION_EPISODES {
        return Err(too_many(format!(
            "{episodes} evaluation episodes asked for, past the limit of \
                 {MAX_EVALUATION_EPISODES} (an evaluation keeps each episode's return, and the \
                 mean of that many is known to 1/10,000 of their standard deviation); ask for fewer"
        )));
    }
    Ok(())
}

/// Run `config.episodes` evaluation episodes and summarise their returns (nothing recorded
/// but each return: 8 bytes an episode). More than [`MAX_EVALUATION_EPISODES`] is refused.
pub fn evaluate<E, F>(
    make_env: F,
    policy: &dyn Policy,
    config: &RolloutConfig,
    on_episode: &(dyn Fn(&Episode) + Sync),
) -> Result<ReturnStats, DataError>
where
    E: Env,
    F: Fn() -> Result<E, EnvError> + Sync,
{
    check_evaluation_count(config.episodes)?;
    Ok(evaluate_in_blocks(
        make_env,
        policy,
        config,
        on_episode,
        EVALUATION_BLOCK,
    )?)
}

/// [`evaluate`], `block` episodes at a time.
fn evaluate_in_blocks<E, F>(
    make_env: F,
    policy: &dyn Policy,
    config: &RolloutConfig,
    on_episode: &(dyn Fn(&Episode) + Sync),
    block: u64,
) -> Result<ReturnStats, EnvError>
where
    E: Env,
    F: Fn() -> Result<E, EnvError> + Sync,
{
    let total = config.episodes as u64;
    let mut sums = ReturnSums::new();
    let mut start = 0;
    while start < total {
        let end = total.min(start.saturating_add(block.max(1)));
        let returns: Vec<(f64, usize)> = (start..end)
            .into_par_iter()
            .map_init(&make_env, |env, i| {
                let env = env.as_mut().map_err(|e| e.clone())?;
                let (reset_seed, mut rng) = episode_seeds(config.seed, i);
                let episode = run_episode(env, policy, reset_seed, &mut rng, false)?;
                on_episode(&episode);
                Ok((episode.episode_return(), episode.len()))
            })
            .collect::<Result<_, EnvError>>()?;
        for (r, steps) in returns {
            sums.add(r, steps);
        }
        start = end;
    }
    Ok(sums.stats())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RandomPolicy;

    /// Streamed in blocks, an evaluation gives what the episodes held together give: the same
    /// mean, standard deviation, steps, min and max to the bit, on any
    /// number of threads.
    #[test]
    fn evaluation_in_blocks_matches_the_held_episodes() {
        let spec = bco_envs::spec("CartPole-v1").unwrap();
        let policy = RandomPolicy::new(spec.make().unwrap().action_space().clone());
        let config = RolloutConfig::new(203, 4);
        let held = collect_episodes(|| spec.make(), &policy, &config, &|_| {}).unwrap();
        let want = ReturnStats::from_episodes(&held);
        for (block, threads) in [(1, Some(1)), (7, Some(3)), (64, None), (1 << 16, Some(2))] {
            let got = crate::threads::install(threads, || {
                evaluate_in_blocks(|| spec.make(), &policy, &config, &|_| {}, block)
            })
            .unwrap();
            assert_eq!(
                (
                    got.episodes,
                    got.mean.to_bits(),
                    got.steps,
                    got.min,
                    got.max
                ),
                (
                    want.episodes,
                    want.mean.to_bits(),
                    want.steps,
                    want.min,
                    want.max
                ),
                "block {block}"
            );
            assert_eq!(
                got.std.to_bits(),
                want.std.to_bits(),
                "block {block}: {got:?}"
            );
        }
        // Constant returns have no spread at all.
        let mc = bco_envs::spec("MountainCar-v0").unwrap();
        let random = RandomPolicy::new(mc.make().unwrap().action_space().clone());
        let got = evaluate_in_blocks(|| mc.make(), &random, &RolloutConfig::new(9, 0), &|_| {}, 2)
            .unwrap();
        assert_eq!((got.mean, got.std, got.steps), (-200.0, 0.0, 9 * 200));
    }
}
