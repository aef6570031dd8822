//! `bco`: the command line of the bco toolkit (imitation learning from observation).
//!
//! Each verb lives in its own module and only parses, calls the libraries, and prints. The
//! command is this library's [`run`], called by the `bco` binary (`src/main.rs`) and, in the
//! Python package, by the `bco` entry point inside the Python process (so that the wheel holds
//! one native library, and `py:` envs use the interpreter that runs it).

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

use std::ffi::OsString;
use std::path::PathBuf;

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
    /// This command line's reference in Markdown, generated from its own parser (clap-markdown):
    /// the documentation site's CLI page (tools/docs.sh).
    #[command(hide = true)]
    MarkdownHelp,
}

/// `--threads`: [`bco_demos::threads::check`]'s bounds.
fn parse_threads(text: &str) -> Result<usize, String> {
    match text.trim().parse::<usize>() {
        Ok(n) => bco_demos::threads::check(n).map_err(|e| format!("--threads: {e}")),
        Err(_) => Err(format!(
            "--threads `{text}` is not a whole number of threads: give 1 to {} (leave \
             --threads out to use every core)",
            bco_demos::threads::MAX_THREADS
        )),
    }
}

/// The CLI reference: every verb and flag as [`Cli`] parses them, a page of Markdown.
fn markdown_help() -> String {
    let options = clap_markdown::MarkdownOptions::new()
        .title("CLI reference".to_string())
        .show_footer(false);
    clap_markdown::help_markdown_custom::<Cli>(&options)
}

/// The exit status of a command that failed (clap's own for a usage error is 2 as well).
pub const FAILURE: u8 = 2;

/// Run the `bco` command line on `args` (the program name first, as `std::env::args_os`
/// gives it) and return its exit status. `exe` is the command that runs bco again, which
/// `sweep submit` writes into job scripts: the binary itself, or the Python package's entry
/// point (`None`: unknown, and `sweep submit` says so).
///
/// A process entry point: it sets SIGPIPE's disposition to the default (a closed pipe ends the
/// process quietly, as Unix tools do) and installs the global tracing subscriber.
pub fn run(args: Vec<OsString>, exe: Option<PathBuf>) -> u8 {
    // Rust ignores SIGPIPE (and so does Python), so `println!` into a closed pipe
    // (`bco envs | head`) panics; restore the default.
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to the default; nothing of bco handles SIGPIPE.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    // `try_init`: a second call in one process (tests) keeps the first subscriber.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("BCO_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .try_init();
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            // `--help` and `--version` print to stdout and succeed; usage errors to stderr.
            let _ = e.print();
            return u8::try_from(e.exit_code()).unwrap_or(FAILURE);
        }
    };
    // `--env py:MODULE:ID`: the interpreter starts when such an id is first made.
    #[cfg(feature = "python")]
    bco_gym::install_resolver();
    // Every command runs on one pool of --threads workers; below, nothing takes a count.
    // `bco run` also records it in the run's config (over the file's), and sweeps share the
    // cores out among their jobs.
    let threads = cli.threads;
    let result = bco_demos::threads::install(threads, || match cli.command {
        Command::Envs(a) => envs::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Demos(c) => demos::run(c),
        Command::Eval(a) => eval::run(a),
        Command::Expert(c) => expert::run(c),
        Command::Train(a) => train::train(a, threads),
        Command::Run(a) => train::run(a, threads),
        Command::Report(a) => report::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Sweep(c) => sweep::run(c, threads, exe),
        Command::MarkdownHelp => {
            print!("{}", markdown_help());
            Ok(())
        }
    });
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e:#}");
            FAILURE
        }
    }
}
