//! `bco expert train`: train an expert (SAC) in a run directory that resumes when the same
//! command is run again.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use bco_rl::Observer;
use bco_rl::config::ExpertAlgo;
use bco_rl::config::ExpertConfig;
use bco_rl::run::{ExpertRun, ProgressRow};
use indicatif::{ProgressBar, ProgressStyle};

#[derive(clap::Subcommand, Debug)]
pub enum Command {
    /// Train an expert with reinforcement learning (SAC, DQN or PPO; Stable-Baselines3's defaults,
    /// rl-zoo's presets in configs/experts/).
    Train(TrainArgs),
}

#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// `sac` (continuous actions; the default), `dqn` (discrete actions) or `ppo` (both).
    #[arg(long)]
    algo: Option<String>,
    /// Gymnasium env id.
    #[arg(long)]
    env: Option<String>,
    /// Environment steps in total (a finished run extends to a larger number).
    #[arg(long)]
    steps: Option<u64>,
    #[arg(long)]
    seed: Option<u64>,
    /// The run directory (resumed if it holds the same run).
    #[arg(long)]
    out: PathBuf,
    /// A TOML file with the run's settings (`config.toml` of a run has the layout); flags
    /// override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Random steps before learning starts (SAC default 10000, rl-zoo's for HalfCheetah and Ant).
    #[arg(long)]
    learning_starts: Option<usize>,
    /// Environment steps between deterministic evaluations.
    #[arg(long)]
    eval_freq: Option<u64>,
    #[arg(long)]
    eval_episodes: Option<usize>,
    /// Environment steps between checkpoints.
    #[arg(long)]
    checkpoint_freq: Option<u64>,
    /// Environment steps between rows of progress.csv.
    #[arg(long)]
    log_interval: Option<u64>,
    /// Write no TensorBoard event files (the run directory's `tb/`, on by default).
    #[arg(long)]
    no_tensorboard: bool,
}

pub fn run(command: Command) -> Result<()> {
    match command {
        Command::Train(args) => train(args),
    }
}

fn train(args: TrainArgs) -> Result<()> {
    let algo: Option<ExpertAlgo> = args.algo.as_deref().map(str::parse).transpose()?;
    let mut config = match (&args.config, algo) {
        (Some(path), _) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading the config {}", path.display()))?;
            let config = ExpertConfig::from_toml(&text, path)?;
            match algo {
                Some(algo) => config.with_algo(algo),
                None => config,
            }
        }
        (None, algo) => ExpertConfig::new(algo.unwrap_or_default(), ""),
    };
    if let Some(env) = &args.env {
        config.env = env.clone();
    }
    if config.env.is_empty() {
        bail!("no env: give --env (e.g. --env HalfCheetah-v5) or an `env` in --config");
    }
    macro_rules! set {
        ($flag:expr, $field:expr) => {
            if let Some(v) = $flag.clone() {
                $field = v;
            }
        };
    }
    set!(args.steps, config.total_steps);
    set!(args.seed, config.seed);
    set!(args.eval_freq, config.eval_freq);
    set!(args.eval_episodes, config.eval_episodes);
    set!(args.checkpoint_freq, config.checkpoint_freq);
    set!(args.log_interval, config.log_interval);
    if args.no_tensorboard {
        config.tensorboard = false;
    }
    if let Some(n) = args.learning_starts {
        config.set_learning_starts(n)?;
    }
    let mut run = ExpertRun::open(&args.out, &config)?;
    let mut bar = Bar::new(config.total_steps);
    let summary = bco_rl::train(&mut run, &config, &mut bar)?;
    bar.bar.finish_and_clear();
    println!(
        "{} {} seed {}: {} steps in {:.0} s; deterministic return {:.1} ± {:.1} over {} episodes (best periodic evaluation {}); policy: {}",
        summary.algo,
        summary.env,
        summary.seed,
        summary.env_steps,
        summary.seconds,
        summary.final_eval.mean,
        summary.final_eval.std,
        summary.final_eval.episodes,
        summary.best_eval.map_or("-".into(), |b| format!("{b:.1}")),
        run.policy_path().display()
    );
    Ok(())
}

/// A bar over environment steps, with the recent return and the last evaluation.
struct Bar {
    bar: ProgressBar,
    last_eval: Option<f64>,
}

impl Bar {
    fn new(total: u64) -> Self {
        let bar = ProgressBar::new(total);
        bar.set_style(
            ProgressStyle::with_template(
                "{spinner} [{bar:30}] {pos}/{len} steps, {per_sec}, eta {eta} | {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        Self {
            bar,
            last_eval: None,
        }
    }
}

impl Observer for Bar {
    fn steps(&mut self, env_steps: u64, _total: u64) {
        if env_steps.is_multiple_of(100) {
            self.bar.set_position(env_steps);
        }
    }
    fn committed(&mut self, row: &dyn bco_run::Row) -> Result<(), bco_rl::Error> {
        let Some(row) = row.as_any().downcast_ref::<ProgressRow>() else {
            return Ok(());
        };
        if row.eval_return_mean.is_some() {
            self.last_eval = row.eval_return_mean;
        }
        let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1}"));
        self.bar.set_message(format!(
            "return {} | eval {} | {:.0} steps/s",
            fmt(row.ep_return_mean),
            fmt(self.last_eval),
            row.steps_per_second
        ));
        Ok(())
    }
    fn status(&mut self, message: &str) {
        self.bar.println(message);
    }
}
