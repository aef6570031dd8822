//! The local executor: the sweep's inputs once, then its runs, N side by side in threads;
//! finished runs skipped, begun ones resumed, a failed one recorded without stopping the
//! others.

use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use crate::status::{self, Local};
use crate::{Plan, PlannedInput, PlannedRun, SweepError};

/// How to run.
#[derive(Clone, Debug)]
pub struct Options {
    /// Runs side by side (at least 1).
    pub jobs: usize,
    /// Rollout threads per run (default: the cores shared out among the jobs). Results do not
    /// depend on it.
    pub threads: Option<usize>,
}

/// What a local sweep did.
#[derive(Clone, Debug, Default)]
pub struct Summary {
    /// Runs asked for.
    pub total: usize,
    /// Already finished: skipped.
    pub skipped: usize,
    /// Run (or resumed) to the end now.
    pub finished: usize,
    /// Failed: index, folder name, the error's last line.
    pub failed: Vec<(usize, String, String)>,
}

/// Makes an input (the CLI records it with [`bco::collect::Collect::run`], as `bco demos
/// collect` does).
pub type MakeInput<'a> = &'a (dyn Fn(&PlannedInput) -> Result<(), String> + Sync);

/// Whether an input's dataset is there (as `bco demos collect` sees it:
/// [`bco_demos::minari::holds_dataset`]).
pub fn input_exists(input: &PlannedInput) -> bool {
    bco_demos::minari::holds_dataset(&input.out)
}

/// Make every missing input, in order.
pub fn make_inputs(plan: &Plan, make: MakeInput) -> Result<(), SweepError> {
    for input in &plan.inputs {
        if input_exists(input) {
            continue;
        }
        make(input).map_err(|why| {
            SweepError::invalid(
                &plan.file,
                format!(
                    "input `{}` ({}) failed: {why}",
                    input.name,
                    input.out.display()
                ),
            )
        })?;
    }
    Ok(())
}

/// An input a run needs that is not there yet (a Slurm task must not make it: the inputs job
/// does, once).
pub fn missing_input<'a>(plan: &'a Plan, run: &PlannedRun) -> Option<&'a PlannedInput> {
    plan.inputs
        .iter()
        .find(|i| i.out == run.config.demos && !input_exists(i))
}

/// Run one planned run to its end (skipped if done), recording its error in the sweep
/// folder if it fails (and removing an old one if it succeeds). `Ok(false)`: it was done.
pub fn run_one(
    plan: &Plan,
    run: &PlannedRun,
    threads: Option<usize>,
    observer: &mut dyn bco::algo::Observer,
) -> Result<bool, String> {
    let error_file = status::error_file(plan, run);
    let result = match status::local(run) {
        Local::Done => {
            let _ = std::fs::remove_file(&error_file);
            return Ok(false);
        }
        Local::Conflict(why) => Err(why),
        Local::Partial(_) | Local::Fresh => match missing_input(plan, run) {
            Some(input) => Err(format!(
                "input `{}` is missing ({}): `bco sweep run` makes it, or `bco sweep task FILE \
                 --inputs`",
                input.name,
                input.out.display()
            )),
            None => {
                let mut config = run.config.clone();
                if threads.is_some() {
                    config.threads = threads;
                }
                let go = std::panic::AssertUnwindSafe(|| {
                    bco::experiment::run(&config, &run.dir, observer)
                });
                match std::panic::catch_unwind(go) {
                    Ok(Ok(_)) if config.tensorboard => {
                        write_hparams(run).map_err(|e| e.to_string())
                    }
                    Ok(Ok(_)) => Ok(()),
                    Ok(Err(e)) => Err(e.to_string()),
                    Err(panic) => Err(format!(
                        "panicked: {}",
                        panic
                            .downcast_ref::<String>()
                            .cloned()
                            .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                            .unwrap_or_default()
                    )),
                }
            }
        },
    };
    match result {
        Ok(()) => {
            let _ = std::fs::remove_file(&error_file);
            Ok(true)
        }
        Err(why) => {
            let _ = write_error(&error_file, &why);
            Err(why)
        }
    }
}

/// The run's hyperparameters for TensorBoard's HParams tab, in its `tb/`: every key of its
/// resolved config by its dotted name (`bco_star.policy_net.max_epochs`; `threads` and
/// `tensorboard` aside, which change no result), the sweep's axes among them; its group (whose
/// runs the tab averages) is its experiment at the axes' values but the seed:
/// `bco-star, labeled=1`.
fn write_hparams(run: &PlannedRun) -> Result<(), bco::Error> {
    use bco_run::tensorboard::HParam;
    fn flatten(prefix: &str, table: &toml::Table, out: &mut Vec<(String, HParam)>) {
        for (key, value) in table {
            let name = if prefix.is_empty() {
                key.clone()
            } else {
                format!("{prefix}.{key}")
            };
            let param = match value {
                toml::Value::Table(t) => {
                    flatten(&name, t, out);
                    continue;
                }
                toml::Value::Integer(n) => HParam::Number(*n as f64),
                toml::Value::Float(x) => HParam::Number(*x),
                toml::Value::Boolean(b) => HParam::Bool(*b),
                toml::Value::String(t) => HParam::Text(t.clone()),
                other => HParam::Text(other.to_string()),
            };
            out.push((name, param));
        }
    }
    let mut config: toml::Table = toml::from_str(&run.config.to_toml())
        .map_err(|e| bco_run::run_error(&run.dir, format!("its config as TOML: {e}")))?;
    config.remove("threads");
    config.remove("tensorboard");
    let mut hparams = Vec::new();
    flatten("", &config, &mut hparams);
    let mut group = run.experiment.clone();
    for (axis, value) in run.coordinates.iter().filter(|(axis, _)| axis != "seed") {
        group.push_str(&format!(", {axis}={value}"));
    }
    bco_run::tensorboard::write_hparams(&run.dir, &group, &hparams)
}

fn write_error(path: &Path, why: &str) -> Result<(), SweepError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| SweepError::io(dir, e))?;
    }
    bco_demos::atomic::write_bytes(path, format!("{why}\n").as_bytes())?;
    Ok(())
}

/// The sweep's inputs (made if missing), then the runs of `indices` (all of them if `None`),
/// `jobs` side by side, with a progress bar over the sweep and a line per active run.
pub fn run(
    plan: &Plan,
    indices: Option<&[usize]>,
    options: &Options,
    make: MakeInput,
) -> Result<Summary, SweepError> {
    make_inputs(plan, make)?;
    let runs: Vec<&PlannedRun> = match indices {
        None => plan.runs.iter().collect(),
        Some(ix) => ix.iter().map(|&i| plan.run(i)).collect::<Result<_, _>>()?,
    };
    let jobs = options.jobs.clamp(1, runs.len().max(1));
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = options.threads.or(Some((cores / jobs).max(1)));
    let multi = MultiProgress::new();
    let total = multi.add(ProgressBar::new(runs.len() as u64));
    total.set_style(
        ProgressStyle::with_template("sweep [{elapsed_precise}] {bar:30} {pos}/{len} runs {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let next = AtomicUsize::new(0);
    let summary = Mutex::new(Summary {
        total: runs.len(),
        ..Summary::default()
    });
    // Runs taken off a counter, as `bco run --seeds` takes its seeds.
    bco_demos::threads::side_by_side(jobs, || {
        while let Some(run) = runs.get(next.fetch_add(1, Ordering::Relaxed)) {
            let mut bar = RunBar::new(&multi, &run.name);
            let result = run_one(plan, run, threads, &mut bar);
            bar.0.finish_and_clear();
            let mut s = summary.lock().unwrap_or_else(|p| p.into_inner());
            match result {
                Ok(true) => s.finished += 1,
                Ok(false) => s.skipped += 1,
                Err(why) => {
                    let line = why
                        .lines()
                        .rev()
                        .find(|l| !l.trim().is_empty())
                        .unwrap_or("")
                        .to_string();
                    total.println(format!("failed: {}: {line}", run.name));
                    s.failed.push((run.index, run.name.clone(), line));
                }
            }
            if !s.failed.is_empty() {
                total.set_message(format!("({} failed)", s.failed.len()));
            }
            total.inc(1);
        }
    });
    total.finish_and_clear();
    let mut summary = summary.into_inner().unwrap_or_else(|p| p.into_inner());
    summary.failed.sort_by_key(|(i, _, _)| *i);
    Ok(summary)
}

/// A run's line under the sweep's bar: what it is doing, and each finished iteration.
struct RunBar(ProgressBar);

impl RunBar {
    fn new(multi: &MultiProgress, name: &str) -> Self {
        let bar = multi.add(ProgressBar::new_spinner());
        bar.set_style(
            ProgressStyle::with_template("{spinner} [{elapsed_precise}] {prefix}: {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        );
        bar.set_prefix(name.to_string());
        bar.enable_steady_tick(std::time::Duration::from_millis(200));
        Self(bar)
    }
}

impl bco::algo::Observer for RunBar {
    fn committed(&mut self, row: &dyn bco_run::Row) -> Result<(), bco::Error> {
        self.0
            .println(format!("{}: {}", self.0.prefix(), row.describe()));
        Ok(())
    }

    fn status(&mut self, message: &str) {
        self.0.set_message(message.to_string());
    }

    fn epoch(&mut self, what: &str, p: &bco_nn::EpochProgress) {
        self.0
            .set_message(format!("{what}: epoch {}/{}", p.epoch, p.max_epochs));
    }
}

/// An observer that writes each finished iteration as a line on stderr (a Slurm task's log).
pub struct Lines(pub String);

impl bco::algo::Observer for Lines {
    fn committed(&mut self, row: &dyn bco_run::Row) -> Result<(), bco::Error> {
        eprintln!("{}: {}", self.0, row.describe());
        Ok(())
    }

    fn status(&mut self, message: &str) {
        eprintln!("{}: {message}", self.0);
    }
}
