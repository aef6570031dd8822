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
