//! `bco report`: normalized reward per iteration of several runs, seeds of one experiment
//! averaged (mean ± std), as a table, and optionally a CSV and an SVG plot.

use std::path::PathBuf;

use anyhow::Result;
use bco_report::{Run, XAxis};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run directories (from `bco train` / `bco run`); runs of one config that differ only in
    /// the seed are averaged.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Also write the table's numbers (one row per experiment and iteration) to this CSV.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Also draw the normalized reward (mean ± std over seeds) into this SVG file.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// The plot's x axis: `iteration` or `env-steps`.
    #[arg(long, default_value = "iteration")]
    x: XAxis,
    /// The plot's title (default: the env id).
    #[arg(long)]
    title: Option<String>,
    /// First write TensorBoard event files into each run directory that has none (`tb/`,
    /// drawn from its `progress.csv`: runs begun before bco wrote them, or with TensorBoard
    /// off), learners' and experts' alike; an expert run is then left out of the table.
    #[arg(long)]
    tensorboard: bool,
}

/// Whether `dir` is a learner's run: its `progress.csv` begins with the iteration (an
/// expert's with its env steps).
fn is_learner_run(dir: &std::path::Path) -> Result<bool> {
    use std::io::BufRead;
    let progress = dir.join("progress.csv");
    let file = std::fs::File::open(&progress).map_err(|e| {
        anyhow::anyhow!("{}: {e}; is this a bco run directory?", progress.display())
    })?;
    let mut header = String::new();
    std::io::BufReader::new(file).read_line(&mut header)?;
    Ok(header.starts_with("iteration,"))
}

/// Draw `dir`'s `progress.csv` into `dir/tb/` where it has no event file; says what it did.
fn draw_tensorboard(dir: &std::path::Path) -> Result<String> {
    let tb = dir.join(bco_run::tensorboard::TB_DIR);
    let has_events = std::fs::read_dir(&tb).is_ok_and(|entries| {
        entries
            .flatten()
            .any(|e| e.file_name().to_string_lossy().contains(".tfevents."))
    });
    if has_events {
        return Ok(format!(
            "{}: has its TensorBoard curves already",
            dir.display()
        ));
    }
    if let Some(holder) = bco_run::in_use(dir) {
        anyhow::bail!(
            "{} is in use by a running bco ({holder}); it writes its own curves",
            dir.display()
        );
    }
    let progress = dir.join("progress.csv");
    let mut events = if is_learner_run(dir)? {
        let rows: Vec<bco::evaluation::IterationRecord> = bco_run::progress::read(&progress)?;
        bco_run::tensorboard::Events::of_rows(dir, &rows)?
    } else {
        let rows: Vec<bco_rl::run::ProgressRow> = bco_run::progress::read(&progress)?;
        bco_run::tensorboard::Events::of_rows(dir, &rows)?
    };
    events.commit()?;
    Ok(format!("wrote {}", events.path().unwrap_or(dir).display()))
}

pub fn run(args: Args) -> Result<()> {
    // A folder named twice (`runs/a runs/a`, `runs/a runs/./a`) is one run, not two seeds.
    let (dirs, repeated) = bco_report::dedupe_dirs(&args.runs);
    for (dir, first) in &repeated {
        eprintln!(
            "note: {} is the same folder as {}: counted once",
            dir.display(),
            first.display()
        );
    }
    let mut dirs = dirs;
    if args.tensorboard {
        for dir in &dirs {
            println!("{}", draw_tensorboard(dir)?);
        }
        // The table is of learners' runs.
        dirs.retain(|d| is_learner_run(d).unwrap_or(false));
        if dirs.is_empty() {
            return Ok(());
        }
    }
    let runs = dirs
        .iter()
        .map(|d| Run::load(d))
        .collect::<Result<Vec<_>, _>>()?;
    let groups = bco_report::group(runs);
    for g in &groups {
        for (seed, dirs) in g.repeated_seeds() {
            let dirs: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
            eprintln!(
                "warning: {}: seed {seed} comes {} times ({}): copies of one run count as \
                 several seeds in the mean ± std",
                g.label,
                dirs.len(),
                dirs.join(", ")
            );
        }
    }
    print!("{}", bco_report::table(&groups));
    if let Some(path) = &args.csv {
        bco_report::write_csv(&groups, path)?;
        println!("wrote {}", path.display());
    }
    if let Some(path) = &args.plot {
        let title = args
            .title
            .clone()
            .unwrap_or_else(|| bco_report::default_title(&groups));
        bco_report::plot_svg(&groups, args.x, &title, path)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
