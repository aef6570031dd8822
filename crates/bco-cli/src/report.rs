//! `bco report`: normalized reward per iteration of several runs, side by side.

use std::path::PathBuf;

use anyhow::{Context, Result};
use bco::experiment::ExperimentConfig;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run directories (from `bco train` / `bco run`).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let mut columns = Vec::new();
    for dir in &args.runs {
        let cfg_path = dir.join("config.toml");
        let text = std::fs::read_to_string(&cfg_path).with_context(|| {
            format!("{} is not a run directory (no config.toml)", dir.display())
        })?;
        let config = ExperimentConfig::from_toml(&text, &cfg_path)?;
        let records = bco::run::read_progress(&dir.join("progress.csv"))?;
        let name = match config.algo {
            bco::experiment::Algo::Bco => format!("{} seed {}", config.algo, config.seed),
            _ => format!("{} K={} seed {}", config.algo, config.labeled, config.seed),
        };
        columns.push((name, records));
    }
    let rows = columns.iter().map(|(_, r)| r.len()).max().unwrap_or(0);
    print!("{:>4}", "iter");
    for (name, _) in &columns {
        print!("  {:>24}", format!("{name}: steps"));
        print!(" {:>10}", "normalized");
    }
    println!();
    for i in 0..rows {
        print!("{i:>4}");
        for (_, records) in &columns {
            match records.get(i) {
                Some(r) => print!("  {:>24} {:>10.3}", r.env_steps, r.normalized_reward),
                // A run that stopped earlier (BC has one iteration) keeps its last value.
                None => match records.last() {
                    Some(r) => print!(
                        "  {:>24} {:>10}",
                        "",
                        format!("({:.3})", r.normalized_reward)
                    ),
                    None => print!("  {:>24} {:>10}", "", "-"),
                },
            }
        }
        println!();
    }
    Ok(())
}
