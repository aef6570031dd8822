//! What the expert-run tests share.

use std::path::Path;

/// `progress.csv` without its two timing columns (steps per second, seconds: the last two).
pub fn progress(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("progress.csv"))
        .expect("progress.csv")
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            f[..f.len() - 2].join(",")
        })
        .collect()
}
