//! Results over seeds, as the paper reports them: run directories (from `bco train` / `bco
//! run`) grouped by experiment (the same config but for the seed), and per iteration the
//! normalized reward's mean and standard deviation over the group's runs, printed as a table,
//! written as a CSV, drawn as an SVG plot against iterations or environment steps.
//!
//! ```no_run
//! let runs = ["runs/a-seed0", "runs/a-seed1", "runs/bc-seed0"]
//!     .iter()
//!     .map(|d| bco_report::Run::load(std::path::Path::new(d)))
//!     .collect::<Result<Vec<_>, _>>()?;
//! let groups = bco_report::group(runs);
//! print!("{}", bco_report::table(&groups));
//! bco_report::plot_svg(&groups, bco_report::XAxis::Iteration, "MountainCar-v0", "fig.svg".as_ref())?;
//! # Ok::<(), bco_report::ReportError>(())
//! ```

use std::path::{Path, PathBuf};

use bco::evaluation::IterationRecord;
use bco::experiment::ExperimentConfig;
use bco::learner::Labels;
use serde::Serialize;

mod plot;

pub use plot::{XAxis, plot_svg};

/// What can go wrong reading runs or writing results.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{dir} is not a run directory (no config.toml): pass folders made by `bco train` or `bco run`", dir = .0.display())]
    NotARun(PathBuf),
    #[error("{dir} has no finished iteration yet (progress.csv is empty): let the run finish one, or leave it out", dir = .0.display())]
    EmptyRun(PathBuf),
    #[error(transparent)]
    Bco(#[from] bco::Error),
    #[error(transparent)]
    Write(#[from] bco_demos::DataError),
    #[error("cannot draw the plot: {0}")]
    Plot(String),
    #[error("cannot write the CSV: {0}")]
    Csv(String),
    #[error("nothing to report: no runs given")]
    NoRuns,
}

/// One run directory: its config and its per-iteration records.
#[derive(Clone, Debug)]
pub struct Run {
    pub dir: PathBuf,
    pub config: ExperimentConfig,
    pub records: Vec<IterationRecord>,
}

impl Run {
    /// Reads `dir/config.toml` and `dir/progress.csv`.
    pub fn load(dir: &Path) -> Result<Self, ReportError> {
        let cfg_path = dir.join("config.toml");
        let text =
            std::fs::read_to_string(&cfg_path).map_err(|_| ReportError::NotARun(dir.into()))?;
        let config = ExperimentConfig::from_toml(&text, &cfg_path)?;
        let progress = dir.join("progress.csv");
        if !progress.exists() {
            return Err(ReportError::EmptyRun(dir.into()));
        }
        let records = bco::run::read_progress(&progress)?;
        if records.is_empty() {
            return Err(ReportError::EmptyRun(dir.into()));
        }
        Ok(Self {
            dir: dir.into(),
            config,
            records,
        })
    }
}

/// `dirs` without the folders named twice (by another spelling, a `..`, a symlink: compared
/// by canonical path), in the order first given; and each dropped one with the one it repeats.
/// A folder that cannot be resolved is kept as given ([`Run::load`] then says why).
pub fn dedupe_dirs(dirs: &[PathBuf]) -> (Vec<PathBuf>, Vec<(PathBuf, PathBuf)>) {
    let mut kept: Vec<(PathBuf, PathBuf)> = Vec::new();
    let mut dropped = Vec::new();
    for dir in dirs {
        let canonical = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.clone());
        match kept.iter().find(|(c, _)| *c == canonical) {
            Some((_, first)) => dropped.push((dir.clone(), first.clone())),
            None => kept.push((canonical, dir.clone())),
        }
    }
    (kept.into_iter().map(|(_, d)| d).collect(), dropped)
}

/// The runs of one experiment, one per seed.
#[derive(Clone, Debug)]
pub struct Group {
    /// `bco-star K=2`, `bc K=30`, `bco` (with ` N=...` when a run uses only some of the
    /// demonstrations, and the run folder's name where two groups would read the same).
    pub label: String,
    pub runs: Vec<Run>,
    pub points: Vec<Point>,
}

impl Group {
    pub fn seeds(&self) -> Vec<u64> {
        self.runs.iter().map(|r| r.config.seed).collect()
    }

    /// Seeds that more than one of the group's runs has (copies of one run, most likely: they
    /// count as several seeds), each with those runs' folders.
    pub fn repeated_seeds(&self) -> Vec<(u64, Vec<&Path>)> {
        let mut repeated: Vec<(u64, Vec<&Path>)> = Vec::new();
        for run in &self.runs {
            let seed = run.config.seed;
            if self.runs.iter().filter(|r| r.config.seed == seed).count() < 2 {
                continue;
            }
            match repeated.iter_mut().find(|(s, _)| *s == seed) {
                Some((_, dirs)) => dirs.push(&run.dir),
                None => repeated.push((seed, vec![&run.dir])),
            }
        }
        repeated
    }
}

/// A group's iteration: means and standard deviations over its runs. A run that stopped
/// earlier (BC has one iteration; BCO* may stop on its patience) counts with its last record,
/// as its final policy is what it would be evaluated with.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Point {
    pub iteration: usize,
    /// Runs in the group.
    pub runs: usize,
    /// Runs that reached this iteration (the others count with their last record).
    pub active: usize,
    pub env_steps_mean: f64,
    pub normalized_mean: f64,
    /// Population standard deviation over the runs (NumPy's `np.std`, as RL plots use).
    pub normalized_std: f64,
    pub return_mean: f64,
    pub return_std: f64,
    /// Inverse dynamics model's label accuracy (discrete actions), mean over the runs that
    /// report it.
    pub label_accuracy_mean: Option<f64>,
    /// The same for continuous actions: mean squared error.
    pub label_mse_mean: Option<f64>,
}

/// The config with what does not define an experiment (seed, worker threads) cleared: runs
/// with equal keys are seeds of one experiment.
fn experiment_key(config: &ExperimentConfig) -> String {
    let mut c = config.clone();
    c.seed = 0;
    bco::experiment::comparable(&c)
}

fn label_of(config: &ExperimentConfig) -> String {
    let mut label = match config.learner().labels() {
        Labels::Unused => config.algo.to_string(),
        Labels::Required | Labels::Optional => format!("{} K={}", config.algo, config.labeled),
    };
    if let Some(n) = config.demonstrations {
        label.push_str(&format!(" N={n}"));
    }
    label
}

/// A run folder's name without a trailing `-seedN` (the default of `bco run`).
fn folder_stem(dir: &Path) -> String {
    let name = dir
        .file_name()
        .map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into());
    match name.rfind("-seed") {
        Some(i) if name[i + 5..].chars().all(|c| c.is_ascii_digit()) && i + 5 < name.len() => {
            name[..i].to_string()
        }
        _ => name,
    }
}

fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

fn mean_of(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let v: Vec<f64> = values.flatten().collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn points(runs: &[Run]) -> Vec<Point> {
    let len = runs.iter().map(|r| r.records.len()).max().unwrap_or(0);
    (0..len)
        .map(|i| {
            // Every run has at least one record (`Run::load`).
            let at: Vec<&IterationRecord> = runs
                .iter()
                .filter_map(|r| r.records.get(i).or(r.records.last()))
                .collect();
            let active = runs.iter().filter(|r| r.records.len() > i).count();
            let col = |f: fn(&IterationRecord) -> f64| at.iter().map(|r| f(r)).collect::<Vec<_>>();
            let (env_steps_mean, _) = mean_std(&col(|r| r.env_steps as f64));
            let (normalized_mean, normalized_std) = mean_std(&col(|r| r.normalized_reward));
            let (return_mean, return_std) = mean_std(&col(|r| r.return_mean));
            Point {
                iteration: i,
                runs: runs.len(),
                active,
                env_steps_mean,
                normalized_mean,
                normalized_std,
                return_mean,
                return_std,
                label_accuracy_mean: mean_of(at.iter().map(|r| r.label_accuracy)),
                label_mse_mean: mean_of(at.iter().map(|r| r.label_mse)),
            }
        })
        .collect()
}

/// Groups runs by experiment, in the order their first runs come; within a group, runs in
/// the order given.
pub fn group(runs: Vec<Run>) -> Vec<Group> {
    let mut keyed: Vec<(String, Vec<Run>)> = Vec::new();
    for run in runs {
        let key = experiment_key(&run.config);
        match keyed.iter_mut().find(|(k, _)| *k == key) {
            Some((_, g)) => g.push(run),
            None => keyed.push((key, vec![run])),
        }
    }
    let labels: Vec<String> = keyed.iter().map(|(_, g)| label_of(&g[0].config)).collect();
    keyed
        .into_iter()
        .enumerate()
        .map(|(i, (_, runs))| {
            let mut label = labels[i].clone();
            if labels.iter().filter(|l| **l == label).count() > 1 {
                label = format!("{label} ({})", folder_stem(&runs[0].dir));
            }
            let points = points(&runs);
            Group {
                label,
                runs,
                points,
            }
        })
        .collect()
}

/// A plot's default title: the environments of the groups, in order, each once in a row.
pub fn default_title(groups: &[Group]) -> String {
    let mut envs: Vec<&str> = groups
        .iter()
        .map(|g| g.runs[0].config.env.as_str())
        .collect();
    envs.dedup();
    envs.join(", ")
}

/// Per iteration, each group's mean environment steps and normalized reward mean ± std over
/// its runs; a group whose runs have all stopped shows its final value in parentheses.
pub fn table(groups: &[Group]) -> String {
    use std::fmt::Write;
    let cell = |p: &Point| {
        if p.runs > 1 {
            format!("{:.3} ± {:.3}", p.normalized_mean, p.normalized_std)
        } else {
            format!("{:.3}", p.normalized_mean)
        }
    };
    let headers: Vec<String> = groups
        .iter()
        .map(|g| match g.seeds().as_slice() {
            [seed] => format!("{} (seed {seed})", g.label),
            seeds => format!("{} ({} seeds)", g.label, seeds.len()),
        })
        .collect();
    let mut out = format!("{:>4}", "iter");
    for h in &headers {
        let _ = write!(out, "  {:>10}  {h}", "env steps");
    }
    out.push('\n');
    let rows = groups.iter().map(|g| g.points.len()).max().unwrap_or(0);
    for i in 0..rows {
        let _ = write!(out, "{i:>4}");
        for (g, h) in groups.iter().zip(&headers) {
            let w = h.chars().count();
            let (steps, value) = match (g.points.get(i), g.points.last()) {
                (Some(p), _) => (format!("{:.0}", p.env_steps_mean), cell(p)),
                (None, Some(p)) => (String::new(), format!("({})", cell(p))),
                (None, None) => (String::new(), "-".into()),
            };
            let _ = write!(out, "  {steps:>10}  {value:>w$}");
        }
        out.push('\n');
    }
    out
}

/// A CSV row: the experiment, then a [`Point`]'s fields (csv cannot flatten).
#[derive(Serialize)]
struct CsvRow<'a> {
    experiment: &'a str,
    env: &'a str,
    algo: String,
    labeled: usize,
    seeds: String,
    iteration: usize,
    runs: usize,
    active: usize,
    env_steps_mean: f64,
    normalized_mean: f64,
    normalized_std: f64,
    return_mean: f64,
    return_std: f64,
    label_accuracy_mean: Option<f64>,
    label_mse_mean: Option<f64>,
}

/// The groups' points as one CSV (one row per experiment and iteration), written atomically.
pub fn write_csv(groups: &[Group], path: &Path) -> Result<(), ReportError> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for g in groups {
        let seeds = g
            .seeds()
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(" ");
        let c = &g.runs[0].config;
        for p in &g.points {
            let row = CsvRow {
                experiment: &g.label,
                env: &c.env,
                algo: c.algo.to_string(),
                labeled: c.labeled,
                seeds: seeds.clone(),
                iteration: p.iteration,
                runs: p.runs,
                active: p.active,
                env_steps_mean: p.env_steps_mean,
                normalized_mean: p.normalized_mean,
                normalized_std: p.normalized_std,
                return_mean: p.return_mean,
                return_std: p.return_std,
                label_accuracy_mean: p.label_accuracy_mean,
                label_mse_mean: p.label_mse_mean,
            };
            w.serialize(row)
                .map_err(|e| ReportError::Csv(e.to_string()))?;
        }
    }
    let bytes = w
        .into_inner()
        .map_err(|e| ReportError::Csv(e.to_string()))?;
    bco_demos::atomic::write_bytes(path, &bytes)?;
    Ok(())
}

#[cfg(test)]
mod tests;
