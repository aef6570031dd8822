//! `bco demos`: collect demonstrations from an expert, describe them, convert between formats.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use bco::collect::Collect;
use bco_demos::StoredDataset;
use bco_demos::rollout::ReturnStats;

use crate::policies::NoiseArgs;
use crate::progress;

#[derive(clap::Subcommand, Debug)]
pub enum Command {
    /// Record episodes of an expert (or a random policy) as a Minari dataset.
    Collect(CollectArgs),
    /// Episodes, steps and return mean ± std of a dataset.
    Info(InfoArgs),
    /// Convert between a Minari dataset folder and a Stable-Baselines expert `.npz`.
    Convert(ConvertArgs),
}

#[derive(clap::Args, Debug)]
pub struct CollectArgs {
    /// Gymnasium env id.
    #[arg(long)]
    env: String,
    /// `scripted` (MountainCar), `random`, or a policy file (`bco expert train`'s
    /// `policy.safetensors`).
    #[arg(long)]
    expert: String,
    #[command(flatten)]
    noise: NoiseArgs,
    /// Number of episodes (demonstrations): at most 100,000, all held in memory until written
    /// (the environment variable BCO_MAX_EPISODES sets another limit).
    #[arg(long)]
    episodes: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The dataset folder to write (Minari layout: DIR/data/main_data.hdf5, DIR/data/metadata.json).
    #[arg(long)]
    out: PathBuf,
    /// Minari dataset id (default: `<env>/<expert>-v0`).
    #[arg(long)]
    dataset_id: Option<String>,
    /// Replace a dataset already at --out.
    #[arg(long)]
    force: bool,
}

#[derive(clap::Args, Debug)]
pub struct InfoArgs {
    /// A Minari dataset folder (or a `.npz` file, with --env).
    path: PathBuf,
    /// The env of a `.npz` file (the format does not record it).
    #[arg(long)]
    env: Option<String>,
    /// Print a JSON object instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args, Debug)]
pub struct ConvertArgs {
    /// Source: a Minari dataset folder or a `.npz` file.
    from: PathBuf,
    /// Destination: a folder (Minari) or a path ending in `.npz`.
    to: PathBuf,
    /// The env of a `.npz` source (the format does not record it).
    #[arg(long)]
    env: Option<String>,
    /// The Minari dataset id of a Minari destination (default `bco/<env>-v0`: the source's
    /// names the source).
    #[arg(long)]
    dataset_id: Option<String>,
    /// Replace an existing destination.
    #[arg(long)]
    force: bool,
}

pub fn run(command: Command) -> Result<()> {
    match command {
        Command::Collect(a) => collect(a),
        Command::Info(a) => info(a),
        Command::Convert(a) => convert(a),
    }
}

fn collect(args: CollectArgs) -> Result<()> {
    refuse_overwrite(&args.out, args.force)?;
    let collect = Collect {
        env: args.env,
        expert: args.expert,
        epsilon: args.noise.epsilon,
        noise_variance: args.noise.noise_variance,
        episodes: args.episodes,
        seed: args.seed,
        dataset_id: args.dataset_id,
    };
    collect_into(&collect, &args.out)
}

/// Record `collect`'s episodes as a Minari dataset in `out`, with a progress bar and a line
/// saying what was written (`bco demos collect`, a sweep's inputs).
pub fn collect_into(collect: &Collect, out: &Path) -> Result<()> {
    let bar = progress::episodes(collect.episodes, "collect");
    let dataset = collect.run(&|_| bar.inc(1))?;
    bar.finish_and_clear();
    bco_demos::minari::save(&dataset, out)?;
    let stats = ReturnStats::from_episodes(&dataset.episodes);
    println!(
        "wrote {} episodes ({} steps) of {} to {}: return {:.2} ± {:.2}",
        stats.episodes,
        stats.steps,
        dataset.env_id,
        out.display(),
        stats.mean,
        stats.std
    );
    Ok(())
}

fn is_npz(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("npz"))
}

/// Load a Minari folder (its observations in their dtype), or a `.npz` file given its env.
fn load_any(path: &Path, env: Option<&str>) -> Result<StoredDataset> {
    if is_npz(path) {
        let Some(env) = env else {
            bail!(
                "{}: a .npz file does not say which env it is from; add --env ID",
                path.display()
            );
        };
        Ok(bco_demos::npz::load(path, env)?.into())
    } else {
        Ok(bco_demos::minari::read(path)?)
    }
}

fn refuse_overwrite(path: &Path, force: bool) -> Result<()> {
    let exists = if is_npz(path) {
        path.exists()
    } else {
        bco_demos::minari::holds_dataset(path)
    };
    if exists && !force {
        bail!(
            "{} already holds a dataset; pass --force to replace it, or choose another --out",
            path.display()
        );
    }
    Ok(())
}

fn info(args: InfoArgs) -> Result<()> {
    let stored = load_any(&args.path, args.env.as_deref())?;
    let dtype = stored.observation_dtype();
    let d = &stored.dataset;
    let stats = ReturnStats::from_episodes(&d.episodes);
    let labeled = d.episodes.iter().filter(|e| e.actions.is_some()).count();
    if args.json {
        let v = serde_json::json!({
            "dataset_id": d.info.dataset_id,
            "env_id": d.env_id,
            "episodes": d.episodes.len(),
            "steps": stats.steps,
            "labeled_episodes": labeled,
            "return": stats,
            "observation_space": d.observation_space,
            "observation_dtype": dtype,
            "action_space": d.action_space,
            "algorithm_name": d.info.algorithm_name,
        });
        println!("{v}");
        return Ok(());
    }
    println!("dataset       {}", d.info.dataset_id);
    println!("env           {}", d.env_id);
    // `describe` names a Box float32, the dtype learners take; the file's may be float64.
    let observations = d.observation_space.describe();
    let observations = match observations.strip_suffix(", float32)") {
        Some(head) if !d.observation_space.is_discrete() => format!("{head}, {})", dtype.name()),
        _ => observations,
    };
    println!("observations  {observations}");
    println!("actions       {}", d.action_space.describe());
    if let Some(a) = &d.info.algorithm_name {
        println!("collected by  {a}");
    }
    println!(
        "episodes      {} ({} with actions)",
        d.episodes.len(),
        labeled
    );
    println!("steps         {}", stats.steps);
    println!(
        "return        {:.2} ± {:.2} (min {:.2}, max {:.2})",
        stats.mean, stats.std, stats.min, stats.max
    );
    Ok(())
}

fn convert(args: ConvertArgs) -> Result<()> {
    refuse_overwrite(&args.to, args.force)?;
    let mut stored = load_any(&args.from, args.env.as_deref())?;
    let d = &mut stored.dataset;
    d.info.dataset_id = match args.dataset_id {
        Some(id) => id,
        None => bco_demos::minari::default_dataset_id(&d.env_id),
    };
    let d = &stored.dataset;
    if is_npz(&args.to) {
        bco_demos::npz::save(d, &args.to)
    } else {
        bco_demos::minari::save(&stored, &args.to)
    }
    .with_context(|| format!("cannot write {}", args.to.display()))?;
    println!(
        "wrote {} episodes ({} steps) to {}",
        d.episodes.len(),
        d.total_steps(),
        args.to.display()
    );
    Ok(())
}
