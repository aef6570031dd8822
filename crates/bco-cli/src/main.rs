//! `bco`: the command line of the bco toolkit (imitation learning from observation).
//!
//! Each verb lives in its own module and only parses, calls the libraries, and prints.

mod bench;
mod demos;
mod envs;
mod eval;
mod expert;
mod policies;
mod progress;
mod replay;
mod report;
mod sweep;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Behavioral cloning from observation (BCO*) and its baselines.
#[derive(Parser, Debug)]
#[command(name = "bco", version, about, long_about = None)]
struct Cli {
    /// Worker threads for rollouts and for each network fit on the CPU, and for the seeds
    /// `bco run --seeds` runs side by side (default: all cores; 1 to 1024; 1 keeps a run on
    /// one thread). Results do not depend on it.
    #[arg(long, global = true, value_parser = parse_threads)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// List the environment ids with their spaces and time limits.
    Envs(envs::Args),
    /// Set an env to a state, step it through actions, print one JSON line per step.
    Replay(replay::Args),
    /// Collect, inspect and convert demonstrations.
    #[command(subcommand)]
    Demos(demos::Command),
    /// Train experts (SAC, DQN, PPO) whose demonstrations the learners imitate.
    #[command(subcommand)]
    Expert(expert::Command),
    /// Mean ± std return of a policy: the constants of normalized reward.
    Eval(eval::Args),
    /// Train a learner (bc, bco, bco-star, gail, gaifo, value-dice, ppo) in a run directory.
    Train(train::TrainArgs),
    /// Run an experiment from a TOML config (see configs/).
    Run(train::RunArgs),
    /// Normalized reward per iteration of several runs, side by side.
    Report(report::Args),
    /// Measure environment and rollout speed.
    Bench(bench::Args),
    /// A grid of experiments from a sweep file (sweeps/): plan, run here, submit to Slurm.
    #[command(subcommand)]
    Sweep(sweep::Command),
}

/// `--threads`: 1 ..= [`bco_demos::rollout::MAX_THREADS`] (results do not depend on it, and
/// each thread has a stack: a count in the thousands only exhausts the machine).
fn parse_threads(text: &str) -> Result<usize, String> {
    let max = bco_demos::rollout::MAX_THREADS;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    match text.trim().parse::<usize>() {
        Ok(n) if (1..=max).contains(&n) => Ok(n),
        _ => Err(format!(
            "`{text}` is not a thread count from 1 to {max} (this machine has {cores} cores; \
             leave --threads out to use them all)"
        )),
    }
}

fn main() -> ExitCode {
    // Rust ignores SIGPIPE, so `println!` into a closed pipe (`bco envs | head`) panics;
    // restore the default: the process ends quietly, as Unix tools do.
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to the default before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("BCO_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    // `--env py:MODULE:ID`: the interpreter starts when such an id is first made.
    #[cfg(feature = "python")]
    bco_gym::install_resolver();
    let result = match cli.command {
        Command::Envs(a) => envs::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Demos(c) => demos::run(c, cli.threads),
        Command::Eval(a) => eval::run(a, cli.threads),
        Command::Expert(c) => expert::run(c, cli.threads),
        Command::Train(a) => train::train(a, cli.threads),
        Command::Run(a) => train::run(a, cli.threads),
        Command::Report(a) => report::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Sweep(c) => sweep::run(c, cli.threads),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
