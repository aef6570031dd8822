//! `bco eval`: mean ± std return of a policy, the constants of normalized reward.

use anyhow::Result;
use bco_demos::{RolloutConfig, evaluate};

use crate::policies::{self, NoiseArgs};
use crate::progress;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Gymnasium env id.
    #[arg(long)]
    env: String,
    /// `random` or `scripted`.
    #[arg(long)]
    policy: String,
    #[command(flatten)]
    noise: NoiseArgs,
    /// Evaluation episodes.
    #[arg(long, default_value_t = 100)]
    episodes: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print a JSON object instead of a sentence.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args, threads: Option<usize>) -> Result<()> {
    let spec = bco_envs::spec(&args.env)?;
    let action_space = spec.make().action_space().clone();
    let (policy, described) = policies::build(&args.policy, spec.id, &action_space, &args.noise)?;
    let bar = progress::episodes(args.episodes, "eval");
    let config = RolloutConfig {
        threads,
        ..RolloutConfig::new(args.episodes, args.seed)
    };
    let stats = evaluate(|| spec.make(), &policy, &config, &|_| bar.inc(1))?;
    bar.finish_and_clear();
    if args.json {
        println!(
            "{}",
            serde_json::json!({"env": spec.id, "policy": args.policy, "seed": args.seed, "return": stats})
        );
    } else {
        println!(
            "{} {}: return {:.2} ± {:.2} over {} episodes (min {:.2}, max {:.2}, {} steps)",
            spec.id,
            described,
            stats.mean,
            stats.std,
            stats.episodes,
            stats.min,
            stats.max,
            stats.steps
        );
    }
    Ok(())
}
