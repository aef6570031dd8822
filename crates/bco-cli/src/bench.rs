//! `bco bench`: environment steps per second and rollout scaling over threads.
//!
//! `tools/bench_envs.sh` runs this beside Gymnasium in one go; `docs/benchmarks.md` has figures.

use std::time::Instant;

use anyhow::Result;
use bco_demos::{RandomPolicy, RolloutConfig, collect_episodes};
use bco_envs::{Action, seeded_rng};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Env ids to time stepping for.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "MountainCar-v0,CartPole-v1"
    )]
    envs: Vec<String>,
    /// Steps per env timing.
    #[arg(long, default_value_t = 2_000_000)]
    steps: usize,
    /// Random-policy episodes of `--rollout-env` for the thread-scaling timing (0: skip).
    #[arg(long, default_value_t = 50_000)]
    rollout_episodes: usize,
    /// The env of the thread-scaling timing.
    #[arg(long, default_value = "MountainCar-v0")]
    rollout_env: String,
    /// Thread counts to time rollout collection with.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    rollout_threads: Vec<usize>,
    /// Timings per thread count (the median is reported).
    #[arg(long, default_value_t = 7)]
    repeats: usize,
}

pub fn run(args: Args) -> Result<()> {
    for id in &args.envs {
        let (steps_per_s, episodes) = step_rate(id, args.steps)?;
        println!(
            "{}",
            serde_json::json!({"bench": "env_step", "impl": "bco", "env": id, "steps": args.steps, "steps_per_s": steps_per_s})
        );
        #[cfg(feature = "mujoco")]
        if bco_envs::mujoco::is_mujoco(id) {
            // The same random actions through raw MuJoCo: `ctrl`, then `frame_skip` × mj_step.
            let actions = random_actions(id)?
                .into_iter()
                .map(|a| match a {
                    Action::Continuous(v) => v,
                    Action::Discrete(_) => unreachable!("MuJoCo actions are continuous"),
                })
                .collect::<Vec<_>>();
            // Reset as often as the env loop did (Ant-v5 ends early when unhealthy): a fallen
            // body in contact costs more per mj_step than a running one.
            let episode_len = args.steps.div_ceil(episodes.max(1));
            let seconds =
                bco_envs::mujoco::time_bare_mj_steps(id, &actions, args.steps, episode_len)?;
            println!(
                "{}",
                serde_json::json!({"bench": "env_step", "impl": "bare_mj_step", "env": id, "steps": args.steps, "steps_per_s": args.steps as f64 / seconds})
            );
        }
    }
    if args.rollout_episodes > 0 {
        let spec = bco_envs::spec(&args.rollout_env)?;
        bco_envs::make(spec.id)?; // a clear error where the env is unavailable
        let policy = RandomPolicy::new(spec.make()?.action_space().clone());
        // Warm up the allocator and the caches, so that the first timing is not penalised.
        let warm = RolloutConfig::new(args.rollout_episodes / 4 + 1, 1);
        collect_episodes(|| spec.make(), &policy, &warm, &|_| {})?;
        // Thread counts alternate, repeat after repeat, and each reports its median: the
        // machine's noise then hits every count alike.
        let mut seconds: Vec<Vec<f64>> = vec![Vec::new(); args.rollout_threads.len()];
        let mut steps = 0;
        for _ in 0..args.repeats.max(1) {
            for (k, &threads) in args.rollout_threads.iter().enumerate() {
                let config = RolloutConfig::new(args.rollout_episodes, 0);
                let (eps, elapsed) = bco_demos::threads::install(Some(threads), || {
                    let start = Instant::now();
                    let eps = collect_episodes(|| spec.make(), &policy, &config, &|_| {});
                    (eps, start.elapsed().as_secs_f64())
                });
                let eps = eps?;
                seconds[k].push(elapsed);
                steps = eps.iter().map(|e| e.len()).sum();
            }
        }
        for (k, &threads) in args.rollout_threads.iter().enumerate() {
            let mut t = seconds[k].clone();
            t.sort_by(f64::total_cmp);
            let median = t[t.len() / 2];
            println!(
                "{}",
                serde_json::json!({"bench": "rollouts", "impl": "bco", "env": spec.id, "threads": threads,
                    "episodes": args.rollout_episodes, "steps": steps, "seconds_median": median,
                    "seconds": seconds[k], "steps_per_s": steps as f64 / median})
            );
        }
    }
    Ok(())
}

/// Steps per second of `gym.make(id)`-equivalent stepping with pre-drawn random actions,
/// resetting when an episode ends (the same loop as `tools/bench_gymnasium.py`); and the
/// number of episodes begun.
fn step_rate(id: &str, steps: usize) -> Result<(f64, usize)> {
    let mut env = bco_envs::make(id)?;
    let actions = random_actions(id)?;
    env.reset(Some(0))?;
    let mut episodes = 1;
    let start = Instant::now();
    for i in 0..steps {
        let step = env.step(&actions[i % actions.len()])?;
        if step.done() {
            env.reset(None)?;
            episodes += 1;
        }
        std::hint::black_box(&step.obs);
    }
    Ok((steps as f64 / start.elapsed().as_secs_f64(), episodes))
}

/// 4096 random actions of `id`, seed 0.
fn random_actions(id: &str) -> Result<Vec<Action>> {
    let env = bco_envs::make(id)?;
    let mut rng = seeded_rng(0);
    Ok((0..4096)
        .map(|_| env.action_space().sample(&mut rng))
        .collect())
}
