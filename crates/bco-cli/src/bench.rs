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
    /// Random-policy episodes of MountainCar-v0 for the thread-scaling timing (0: skip).
    #[arg(long, default_value_t = 20_000)]
    rollout_episodes: usize,
    /// Thread counts to time rollout collection with.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    rollout_threads: Vec<usize>,
}

pub fn run(args: Args) -> Result<()> {
    for id in &args.envs {
        let steps_per_s = step_rate(id, args.steps)?;
        println!(
            "{}",
            serde_json::json!({"bench": "env_step", "impl": "bco", "env": id, "steps": args.steps, "steps_per_s": steps_per_s})
        );
    }
    if args.rollout_episodes > 0 {
        let spec = bco_envs::spec("MountainCar-v0")?;
        let policy = RandomPolicy::new(spec.make().action_space().clone());
        for &threads in &args.rollout_threads {
            let config = RolloutConfig {
                threads: Some(threads),
                ..RolloutConfig::new(args.rollout_episodes, 0)
            };
            let start = Instant::now();
            let eps = collect_episodes(|| spec.make(), &policy, &config, &|_| {})?;
            let secs = start.elapsed().as_secs_f64();
            let steps: usize = eps.iter().map(|e| e.len()).sum();
            println!(
                "{}",
                serde_json::json!({"bench": "rollouts", "impl": "bco", "env": spec.id, "threads": threads,
                    "episodes": args.rollout_episodes, "steps": steps, "seconds": secs, "steps_per_s": steps as f64 / secs})
            );
        }
    }
    Ok(())
}

/// Steps per second of `gym.make(id)`-equivalent stepping with pre-drawn random actions,
/// resetting when an episode ends (the same loop as `tools/bench_gymnasium.py`).
fn step_rate(id: &str, steps: usize) -> Result<f64> {
    let mut env = bco_envs::make(id)?;
    let mut rng = seeded_rng(0);
    let actions: Vec<Action> = (0..4096)
        .map(|_| env.action_space().sample(&mut rng))
        .collect();
    env.reset(Some(0));
    let start = Instant::now();
    for i in 0..steps {
        let step = env.step(&actions[i % actions.len()])?;
        if step.done() {
            env.reset(None);
        }
        std::hint::black_box(&step.obs);
    }
    Ok(steps as f64 / start.elapsed().as_secs_f64())
}
