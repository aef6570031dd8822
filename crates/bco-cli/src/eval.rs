//! `bco eval`: mean ± std return of a policy. For `random` and the expert these are the
//! constants of normalized reward; they are cached where `bco train` looks for them.

use anyhow::Result;
use bco_demos::rollout::ReturnStats;
use bco_demos::{RolloutConfig, evaluate};

use crate::policies::NoiseArgs;
use crate::progress;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Gymnasium env id.
    #[arg(long)]
    env: String,
    /// `random`, `scripted`, or a policy file (`RUN/policy.safetensors` of a learner's or an
    /// expert's run).
    #[arg(long)]
    policy: String,
    #[command(flatten)]
    noise: NoiseArgs,
    /// Evaluation episodes (at least 1; only their returns are kept, so any number runs in
    /// constant memory).
    #[arg(long, default_value_t = 100)]
    episodes: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Measure again even if the result is cached.
    #[arg(long)]
    no_cache: bool,
    /// Print a JSON object instead of a sentence.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    if args.episodes == 0 {
        anyhow::bail!("--episodes must be at least 1: no episodes have no return to report");
    }
    let spec = bco_envs::spec(&args.env)?;
    let noise = args.noise.noise()?;
    let (stats, described) = if args.policy == "random" || args.policy == "scripted" {
        let bar = progress::episodes(args.episodes, "eval");
        let stats = bco::normalize::policy_return(
            spec.id,
            &args.policy,
            noise,
            args.episodes,
            args.seed,
            !args.no_cache,
            &|_| bar.inc(1),
        )?;
        bar.finish_and_clear();
        (stats, bco_demos::policy::describe(&args.policy, noise))
    } else {
        (checkpoint_return(&args)?, args.policy.clone())
    };
    if args.json {
        println!(
            "{}",
            serde_json::json!({"env": spec.id, "policy": described, "seed": args.seed, "return": stats})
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

/// Evaluate a policy checkpoint (optionally as an epsilon-expert).
fn checkpoint_return(args: &Args) -> Result<ReturnStats> {
    let spec = bco_envs::spec(&args.env)?;
    let action_space = spec.make()?.action_space().clone();
    let (policy, _) = crate::policies::build(&args.policy, spec.id, &action_space, &args.noise)?;
    let bar = progress::episodes(args.episodes, "eval");
    let config = RolloutConfig::new(args.episodes, args.seed);
    let stats = evaluate(|| spec.make(), policy.as_ref(), &config, &|_| bar.inc(1))?;
    bar.finish_and_clear();
    Ok(stats)
}
