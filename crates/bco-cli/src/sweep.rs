//! `bco sweep`: a grid of experiments from one TOML file (see `sweeps/`), planned, run here
//! side by side or on Slurm as a job array, with its status and report (crates/bco-sweep).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use bco_sweep::status::{Local, State};
use bco_sweep::{Plan, PlannedInput, local, slurm};

#[derive(clap::Subcommand, Debug)]
pub enum Command {
    /// List the runs: index, state, folder, experiment, budget (and the inputs).
    Plan(PlanArgs),
    /// Run the sweep here: its inputs once, then N runs side by side; finished runs are
    /// skipped, begun ones resume, a failure does not stop the others.
    Run(RunArgs),
    /// Submit the sweep to Slurm: one array task per run not done, the inputs as a job the
    /// array depends on; the job ids are recorded in ROOT/sweep/jobs.json.
    Submit(SubmitArgs),
    /// What one Slurm array task runs: the run of that index (or the inputs).
    Task(TaskArgs),
    /// Each run's state: done, running, pending or failed (run folders, squeue, sacct).
    Status(FileArg),
    /// The table, CSV and plots of `bco report` over the sweep's runs, grouped by experiment.
    Report(ReportArgs),
}

#[derive(clap::Args, Debug)]
pub struct FileArg {
    /// The sweep file (see sweeps/); its paths are relative to the working directory.
    file: PathBuf,
}

#[derive(clap::Args, Debug)]
pub struct PlanArgs {
    /// The sweep file (see sweeps/); its paths are relative to the working directory.
    file: PathBuf,
    /// Also print each run's resolved config (what its config.toml will hold).
    #[arg(long)]
    configs: bool,
}

#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// The sweep file (see sweeps/); its paths are relative to the working directory.
    file: PathBuf,
    /// Runs side by side (each gets the cores divided among the jobs, unless --threads).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=1024))]
    jobs: u64,
    /// Only these runs (their indices in `bco sweep plan`: `0,3,5` or `2-7`).
    #[arg(long)]
    only: Option<String>,
}

#[derive(clap::Args, Debug)]
pub struct SubmitArgs {
    /// The sweep file (see sweeps/); its paths are relative to the working directory.
    file: PathBuf,
    /// The Slurm partition (default: the cluster's).
    #[arg(long)]
    partition: Option<String>,
    /// Each task's time limit (`04:00:00`, `1-00:00:00`); a task that runs out resumes when
    /// resubmitted with --failed.
    #[arg(long)]
    time: Option<String>,
    /// CPUs per task (and each run's --threads).
    #[arg(long, default_value_t = 1)]
    cpus: usize,
    /// At most this many tasks at once (`--array=...%K`).
    #[arg(long)]
    throttle: Option<usize>,
    /// Resubmit only the runs whose task failed (cancelled, timed out, errored).
    #[arg(long)]
    failed: bool,
    /// Write the scripts into ROOT/sweep/ and print them; submit nothing.
    #[arg(long)]
    dry_run: bool,
}

#[derive(clap::Args, Debug)]
pub struct TaskArgs {
    /// The sweep file (see sweeps/); its paths are relative to the working directory.
    file: PathBuf,
    /// The run's index in `bco sweep plan` (a Slurm array task's $SLURM_ARRAY_TASK_ID).
    #[arg(long, conflicts_with = "inputs", required_unless_present = "inputs")]
    index: Option<usize>,
    /// Make the sweep's missing inputs.
    #[arg(long)]
    inputs: bool,
}

#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    /// The sweep file (see sweeps/); its paths are relative to the working directory.
    file: PathBuf,
    /// The CSV (default: ROOT/results.csv).
    #[arg(long)]
    csv: Option<PathBuf>,
    /// The plot against iterations (default: ROOT/normalized-reward.svg; the one against
    /// environment steps goes beside it, `-steps.svg`).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Only the finished runs (those that wrote summary.json): the figures of a sweep whose
    /// other runs are still going, without their partial curves in the means.
    #[arg(long)]
    finished: bool,
}

/// `exe`: the command job scripts call (see [`crate::run`]).
pub fn run(command: Command, threads: Option<usize>, exe: Option<PathBuf>) -> Result<()> {
    match command {
        Command::Plan(a) => plan(a),
        Command::Run(a) => run_local(a, threads),
        Command::Submit(a) => submit(a, exe),
        Command::Task(a) => task(a, threads),
        Command::Status(a) => status(a),
        Command::Report(a) => report(a),
    }
}

fn load(file: &std::path::Path) -> Result<Plan> {
    Ok(Plan::load(file)?)
}

/// An input made as `bco demos collect` makes it, in this process.
fn make_input(input: &PlannedInput) -> Result<(), String> {
    eprintln!(
        "input {}: {}",
        input.name,
        input.collect.command_line(&input.out)
    );
    crate::demos::collect_into(&input.collect, &input.out).map_err(|e| format!("{e:#}"))
}

fn plan(args: PlanArgs) -> Result<()> {
    let plan = load(&args.file)?;
    println!(
        "{}: {} runs under {}",
        args.file.display(),
        plan.runs.len(),
        plan.root.display()
    );
    for input in &plan.inputs {
        println!(
            "input {} ({}): {}",
            input.name,
            if local::input_exists(input) {
                "there"
            } else {
                "to make"
            },
            input.collect.command_line(&input.out)
        );
    }
    let width = plan.runs.iter().map(|r| r.name.len()).max().unwrap_or(0);
    for run in &plan.runs {
        let state = match bco_sweep::status::local(run) {
            Local::Done => "done".to_string(),
            Local::Partial(p) => {
                let rows = p.as_ref().map_or(0, |p| p.iterations);
                format!("begun ({})", bco_sweep::status::counted(rows, "row"))
            }
            Local::Fresh => "to run".into(),
            Local::Conflict(_) => "CONFLICT".into(),
        };
        println!(
            "{:>4}  {:<12} {:<width$}  {} on {}, K={}, seed {}: {} ({})",
            run.index,
            state,
            run.name,
            run.config.algo,
            run.config.env,
            run.config.labeled,
            run.config.seed,
            run.budget(),
            run.base.display(),
        );
        if args.configs {
            println!("{}", indent(&run.config.to_toml()));
        }
    }
    Ok(())
}

fn indent(text: &str) -> String {
    text.lines()
        .map(|l| format!("      {l}"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// `0,3,5` or `2-7` (or a mix: `0,2-4`).
fn parse_indices(text: &str) -> Result<Vec<usize>> {
    let mut out = Vec::new();
    for part in text.split(',') {
        let part = part.trim();
        let bad = || format!("--only {text:?}: give run indices as `0,3,5` or `2-7`");
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (usize, usize) = (
                    a.trim().parse().with_context(bad)?,
                    b.trim().parse().with_context(bad)?,
                );
                if a > b {
                    bail!(bad());
                }
                out.extend(a..=b);
            }
            None => out.push(part.parse().with_context(bad)?),
        }
    }
    Ok(out)
}

fn run_local(args: RunArgs, threads: Option<usize>) -> Result<()> {
    let plan = load(&args.file)?;
    let only = args.only.as_deref().map(parse_indices).transpose()?;
    let options = local::Options {
        jobs: args.jobs as usize,
        threads,
    };
    let summary = local::run(&plan, only.as_deref(), &options, &make_input)?;
    println!(
        "{} runs: {} run now, {} already done, {} failed",
        summary.total,
        summary.finished,
        summary.skipped,
        summary.failed.len()
    );
    if !summary.failed.is_empty() {
        let lines: Vec<String> = summary
            .failed
            .iter()
            .map(|(i, name, line)| format!("  {i:>4} {name}: {line}"))
            .collect();
        bail!(
            "{} of {} runs failed (the others are complete; run the same command again to \
             resume; the full errors are in {}):\n{}",
            summary.failed.len(),
            summary.total,
            plan.sweep_dir().join("errors").display(),
            lines.join("\n")
        );
    }
    println!("`bco sweep report {}` for the results", args.file.display());
    Ok(())
}

fn submit(args: SubmitArgs, exe: Option<PathBuf>) -> Result<()> {
    let plan = load(&args.file)?;
    let bco = exe.context("cannot find this bco's own path, which the job scripts call")?;
    let options = slurm::SubmitOptions {
        partition: args.partition,
        time: args.time,
        cpus: args.cpus,
        throttle: args.throttle,
        failed_only: args.failed,
        bco,
        dry_run: args.dry_run,
    };
    let done = slurm::submit(&plan, &options)?;
    if args.dry_run {
        if let Some(path) = &done.inputs_script {
            println!("== {}", path.display());
            print!("{}", std::fs::read_to_string(path).unwrap_or_default());
        }
        println!("== {}", done.array_script.display());
        print!(
            "{}",
            std::fs::read_to_string(&done.array_script).unwrap_or_default()
        );
        println!("(dry run: nothing submitted)");
        return Ok(());
    }
    if let Some(sub) = &done.submission {
        if let Some(inputs) = &sub.inputs {
            println!("inputs: job {inputs}");
        }
        println!(
            "runs: array job {} ({} tasks: {}), recorded in {}",
            sub.array,
            sub.indices.len(),
            slurm::array_spec(&sub.indices),
            plan.sweep_dir().join("jobs.json").display()
        );
    }
    Ok(())
}

fn task(args: TaskArgs, threads: Option<usize>) -> Result<()> {
    let plan = load(&args.file)?;
    if args.inputs {
        local::make_inputs(&plan, &make_input)?;
        println!("inputs ready");
        return Ok(());
    }
    let Some(index) = args.index else {
        bail!("give --index I (a run of `bco sweep plan`) or --inputs");
    };
    let run = plan.run(index)?;
    eprintln!("run {index}: {} ({})", run.name, run.describe_coordinates());
    let mut observer = local::Lines(run.name.clone());
    match local::run_one(&plan, run, threads, &mut observer) {
        Ok(true) => println!("run {index} ({}): finished", run.dir.display()),
        Ok(false) => println!("run {index} ({}): already done", run.dir.display()),
        Err(why) => bail!("run {index} ({}): {why}", run.dir.display()),
    }
    Ok(())
}

fn status(args: FileArg) -> Result<()> {
    let plan = load(&args.file)?;
    let states = bco_sweep::states(&plan)?;
    let width = plan.runs.iter().map(|r| r.name.len()).max().unwrap_or(0);
    let mut counts = [0usize; 5];
    for (run, (state, local)) in plan.runs.iter().zip(&states) {
        let detail = match (state, local) {
            (State::Failed(why) | State::Conflict(why), _) => format!("  {why}"),
            (_, Local::Partial(Some(p))) => format!("  ({})", p.describe()),
            _ => String::new(),
        };
        let slot = match state {
            State::Done => 0,
            State::Running => 1,
            State::Pending => 2,
            State::Failed(_) => 3,
            State::Conflict(_) => 4,
        };
        counts[slot] += 1;
        let line = format!(
            "{:>4}  {:<8} {:<width$}{detail}",
            run.index,
            state.word(),
            run.name
        );
        println!("{}", line.trim_end());
    }
    println!(
        "{} runs: {} done, {} running, {} pending, {} failed{}",
        plan.runs.len(),
        counts[0],
        counts[1],
        counts[2],
        counts[3],
        if counts[4] > 0 {
            format!(", {} conflicting", counts[4])
        } else {
            String::new()
        }
    );
    Ok(())
}

fn report(args: ReportArgs) -> Result<()> {
    let plan = load(&args.file)?;
    let bco_sweep::ReportRuns {
        runs,
        not_begun,
        unfinished,
        left_out,
    } = bco_sweep::report_runs(&plan, args.finished);
    // The runs a report leaves out, by name: "note: N of M runs WHY: names".
    let note = |names: &[String], why: &str| {
        if !names.is_empty() {
            let (n, all) = (names.len(), plan.runs.len());
            eprintln!("note: {n} of {all} runs {why}: {}", names.join(", "));
        }
    };
    note(&not_begun, "not begun, left out");
    note(&unfinished, "unfinished, left out (--finished)");
    for (dir, why) in &left_out {
        eprintln!("note: left out {}: {why}", dir.display());
    }
    if runs.is_empty() {
        bail!(
            "no run of {} has {} yet: `bco sweep run` or `submit` first",
            args.file.display(),
            if args.finished {
                "finished"
            } else {
                "a finished iteration"
            }
        );
    }
    let groups = bco_report::group(runs);
    print!("{}", bco_report::table(&groups));
    let csv = args.csv.unwrap_or_else(|| plan.root.join("results.csv"));
    bco_report::write_csv(&groups, &csv)?;
    println!("wrote {}", csv.display());
    let title = plan
        .title
        .clone()
        .unwrap_or_else(|| bco_report::default_title(&groups));
    let plot = args
        .plot
        .unwrap_or_else(|| plan.root.join("normalized-reward.svg"));
    bco_report::plot_svg(&groups, bco_report::XAxis::Iteration, &title, &plot)?;
    println!("wrote {}", plot.display());
    let steps = plot.with_file_name(format!(
        "{}-steps.svg",
        plot.file_stem().map_or("normalized-reward".into(), |s| s
            .to_string_lossy()
            .into_owned())
    ));
    bco_report::plot_svg(
        &groups,
        bco_report::XAxis::EnvSteps,
        &format!("{title}: against environment interactions"),
        &steps,
    )?;
    println!("wrote {}", steps.display());
    Ok(())
}
