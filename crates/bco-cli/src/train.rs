//! `bco train` and `bco run`: one experiment, from flags or from a TOML config, in a run
//! directory that resumes when the same command is run again.

use std::path::PathBuf;

use anyhow::{Context, Result};
use bco::algo::Observer;
use bco::evaluation::IterationRecord;
use bco::experiment::{self, Algo, ExperimentConfig};
use bco::learner::Budget;
use indicatif::{ProgressBar, ProgressStyle};

#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// bc, bco, bco-star, gail, gaifo, value-dice or ppo.
    #[arg(long)]
    algo: String,
    /// Gymnasium env id.
    #[arg(long)]
    env: String,
    /// Demonstrations: a Minari dataset folder (`bco demos collect`).
    #[arg(long)]
    demos: PathBuf,
    /// K: demonstrations that keep their actions (D0). Ignored by bco and ppo (ppo learns
    /// from the environment's reward; the demonstrations set the expert's normalized reward).
    #[arg(long, default_value_t = 1)]
    labeled: usize,
    /// Use only the first N demonstrations.
    #[arg(long)]
    demonstrations: Option<usize>,
    #[arg(long, default_value_t = 0, value_parser = parse_seed)]
    seed: u64,
    /// The run directory (resumed if it holds the same experiment).
    #[arg(long)]
    out: PathBuf,
    /// The expert that defines normalized reward 1: `demos` (the demonstrations' mean return)
    /// or `scripted`.
    #[arg(long, default_value = "demos")]
    expert: String,
    /// The expert's epsilon, as when the demonstrations were collected.
    #[arg(long)]
    expert_epsilon: Option<f64>,
    /// Evaluation episodes per iteration.
    #[arg(long)]
    eval_episodes: Option<usize>,
    /// GAIL, GAIfO, Value-DICE, PPO: environment steps in all (GAIL, GAIfO and PPO round up to
    /// whole iterations of rollouts, and say so).
    #[arg(long)]
    steps: Option<usize>,
    /// BCO*/BCO(alpha): iterations after iteration 0.
    #[arg(long)]
    max_iterations: Option<usize>,
    /// Print the resolved config and stop.
    #[arg(long)]
    dry_run: bool,
    /// Write no TensorBoard event files (the run directory's `tb/`, on by default).
    #[arg(long)]
    no_tensorboard: bool,
}

#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// The experiment's TOML config (see configs/).
    config: PathBuf,
    /// The run directory (default: runs/<config name>-seed<seed>). With --seeds, the common
    /// start of the run directories: <out>-seed<S> (default: runs/<config name>-seed<S>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override the config's seed.
    #[arg(long, conflicts_with = "seeds", value_parser = parse_seed)]
    seed: Option<u64>,
    /// Run the experiment once per seed, side by side, then print the normalized reward's mean
    /// ± std over them: a list (`0,1,2`) or a range (`0-4`).
    #[arg(long, value_parser = parse_seeds)]
    seeds: Option<Seeds>,
    /// Write no TensorBoard event files (the run directory's `tb/`, on by default).
    #[arg(long)]
    no_tensorboard: bool,
}

/// `--seed`: a seed a config can record ([`bco::setup::check_seed`]).
fn parse_seed(text: &str) -> Result<u64, String> {
    let seed = text
        .trim()
        .parse::<u64>()
        .map_err(|_| format!("`{text}` is not a seed: give a whole number from 0"))?;
    bco::setup::check_seed(seed).map_err(|e| e.to_string())?;
    Ok(seed)
}

/// The most seeds one `--seeds` runs.
const MAX_SEEDS: u64 = 1_000;

/// The seeds of `--seeds`.
#[derive(Clone, Debug)]
pub struct Seeds(Vec<u64>);

fn parse_seeds(text: &str) -> Result<Seeds, String> {
    let bad = || format!("invalid seeds {text:?}: give a list (0,1,2) or a range (0-4)");
    let seeds: Vec<u64> = match text.split_once('-') {
        Some((a, b)) => {
            let (a, b): (u64, u64) = (
                a.trim().parse().map_err(|_| bad())?,
                b.trim().parse().map_err(|_| bad())?,
            );
            if a > b {
                return Err(bad());
            }
            if b - a >= MAX_SEEDS {
                return Err(format!(
                    "seeds {text:?} name {} seeds: at most {MAX_SEEDS} run at once",
                    u128::from(b - a) + 1
                ));
            }
            (a..=b).collect()
        }
        None => text
            .split(',')
            .map(|s| s.trim().parse().map_err(|_| bad()))
            .collect::<Result<_, _>>()?,
    };
    let mut unique = seeds.clone();
    unique.sort_unstable();
    unique.dedup();
    if unique.len() != seeds.len() {
        return Err(format!("seeds {text:?} name a seed twice"));
    }
    if let Some(&last) = seeds.iter().max() {
        bco::setup::check_seed(last).map_err(|e| e.to_string())?;
    }
    Ok(Seeds(seeds))
}

pub fn train(args: TrainArgs, threads: Option<usize>) -> Result<()> {
    let algo: Algo = args.algo.parse()?;
    let mut config = ExperimentConfig::new(algo, &args.env, &args.demos, args.labeled, args.seed);
    config.demonstrations = args.demonstrations;
    config.threads = threads;
    config.tensorboard = !args.no_tensorboard;
    config.normalization.expert = args.expert.clone();
    config.normalization.epsilon = args.expert_epsilon;
    if let Some(n) = args.eval_episodes {
        config.learner_mut().set_eval_episodes(n);
    }
    if let Some(n) = args.steps {
        config.learner_mut().set_budget(Budget::EnvSteps(n))?;
    }
    if let Some(n) = args.max_iterations {
        config.learner_mut().set_budget(Budget::Iterations(n))?;
    }
    note_rounding(&config);
    if args.dry_run {
        print!("{}", config.to_toml());
        return Ok(());
    }
    execute(&config, &args.out)
}

/// Say so on stderr where the learner rounds its step budget up, with the steps it will take.
fn note_rounding(config: &ExperimentConfig) {
    if let Some(note) = config.rounding_note() {
        eprintln!("note: {note}");
    }
}

pub fn run(args: RunArgs, threads: Option<usize>) -> Result<()> {
    let text = std::fs::read_to_string(&args.config)
        .with_context(|| format!("cannot read the config {}", args.config.display()))?;
    let mut config = ExperimentConfig::from_toml(&text, &args.config)?;
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    if threads.is_some() {
        config.threads = threads;
    }
    if args.no_tensorboard {
        config.tensorboard = false;
    }
    note_rounding(&config);
    let base = args.out.clone().unwrap_or_else(|| {
        let stem = args
            .config
            .file_stem()
            .map_or("run".into(), |s| s.to_string_lossy().into_owned());
        PathBuf::from("runs").join(stem)
    });
    let out_of = |seed: u64| {
        let mut name = base.as_os_str().to_os_string();
        name.push(format!("-seed{seed}"));
        PathBuf::from(name)
    };
    match args.seeds {
        None => {
            let out = args.out.clone().unwrap_or_else(|| out_of(config.seed));
            execute(&config, &out)
        }
        Some(Seeds(seeds)) => run_seeds(&config, &seeds, threads, out_of),
    }
}

/// Each seed's run in its own directory, in parallel (`threads` of them at a time, default
/// all cores; each run's result does not depend on the threads it gets), each with its own
/// progress line; then the table over the seeds. A seed that fails does not stop the others;
/// the command fails after the table, naming it.
fn run_seeds(
    config: &ExperimentConfig,
    seeds: &[u64],
    threads: Option<usize>,
    out_of: impl Fn(u64) -> PathBuf + Sync,
) -> Result<()> {
    let workers = threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .clamp(1, seeds.len().max(1));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let multi = indicatif::MultiProgress::new();
    let done = std::sync::Mutex::new(Vec::new());
    bco_demos::threads::side_by_side(workers, || {
        while let Some(&seed) = seeds.get(next.fetch_add(1, std::sync::atomic::Ordering::Relaxed)) {
            let mut config = config.clone();
            config.seed = seed;
            let out = out_of(seed);
            let mut bar = Bar::new();
            bar.0 = multi.add(bar.0);
            bar.0.set_prefix(format!("seed {seed}: "));
            // The finished run's records, as `bco report` would read them back.
            let result = experiment::run(&config, &out, &mut bar)
                .map(|outcome| bco_report::Run {
                    dir: out.clone(),
                    config: config.clone(),
                    records: outcome.state.records,
                })
                .map_err(anyhow::Error::from);
            bar.0.finish_and_clear();
            if let Ok(mut done) = done.lock() {
                done.push((seed, out, result));
            }
        }
    });
    let mut outcomes: Vec<(u64, PathBuf, Result<bco_report::Run>)> = done
        .into_inner()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    // In the order the seeds were given, whatever order they finished in.
    outcomes.sort_by_key(|(seed, _, _)| seeds.iter().position(|s| s == seed));
    let mut runs = Vec::new();
    let mut failed = Vec::new();
    for (seed, out, result) in outcomes {
        match result {
            Ok(run) => runs.push(run),
            Err(e) => failed.push(format!("seed {seed} ({}): {e:#}", out.display())),
        }
    }
    println!("{} on {}: {} seeds", config.algo, config.env, seeds.len());
    if !runs.is_empty() {
        print!("{}", bco_report::table(&bco_report::group(runs)));
    }
    if !failed.is_empty() {
        anyhow::bail!(
            "{} of {} seeds failed (the others' runs are complete; run the same command again to \
             resume):\n{}",
            failed.len(),
            seeds.len(),
            failed.join("\n")
        );
    }
    Ok(())
}

fn execute(config: &ExperimentConfig, out: &std::path::Path) -> Result<()> {
    let mut bar = Bar::new();
    let outcome = experiment::run(config, out, &mut bar)?;
    bar.0.finish_and_clear();
    println!(
        "{} on {} (seed {}): {}",
        config.algo,
        config.env,
        config.seed,
        outcome.run.path.display()
    );
    print_table(&outcome.state.records);
    Ok(())
}

/// Print the per-iteration records as a table.
pub fn print_table(records: &[IterationRecord]) {
    println!(
        "{:>4} {:>10} {:>18} {:>10} {:>9}",
        "iter", "env steps", "return", "normalized", "label acc"
    );
    for r in records {
        let label = match (r.label_accuracy, r.label_mse) {
            (Some(a), _) => format!("{:.3}", a),
            (_, Some(m)) => format!("mse {m:.3}"),
            _ => "-".into(),
        };
        println!(
            "{:>4} {:>10} {:>18} {:>10.3} {:>9}",
            r.iteration,
            r.env_steps,
            format!("{:.1} ± {:.1}", r.return_mean, r.return_std),
            r.normalized_reward,
            label
        );
    }
}

/// A spinner that shows what the learner is doing and each finished iteration.
struct Bar(ProgressBar);

impl Bar {
    fn new() -> Self {
        let bar = ProgressBar::new_spinner();
        bar.set_style(
            ProgressStyle::with_template("{spinner} [{elapsed_precise}] {prefix}{msg}")
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        );
        bar.enable_steady_tick(std::time::Duration::from_millis(200));
        Self(bar)
    }
}

impl Observer for Bar {
    fn committed(&mut self, row: &dyn bco_run::Row) -> Result<(), bco::Error> {
        self.0
            .println(format!("{}{}", self.0.prefix(), row.describe()));
        Ok(())
    }

    fn status(&mut self, message: &str) {
        self.0.set_message(message.to_string());
    }

    fn epoch(&mut self, what: &str, p: &bco_nn::EpochProgress) {
        let val = p
            .val_loss
            .map_or(String::new(), |v| format!(", validation loss {v:.4}"));
        self.0.set_message(format!(
            "{what}: epoch {}/{} (train loss {:.4}{val})",
            p.epoch, p.max_epochs, p.train_loss
        ));
    }
}
