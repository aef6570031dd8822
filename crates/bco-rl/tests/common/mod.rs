//! What the expert-run tests share.

use std::path::Path;

/// `progress.csv` without its two timing columns (steps per second, seconds).
pub fn progress(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("progress.csv")).expect("progress.csv");
    let header: Vec<&str> = text.lines().next().unwrap_or_default().split(',').collect();
    let clocks: Vec<usize> = ["steps_per_second", "seconds"]
        .iter()
        .filter_map(|c| header.iter().position(|h| h == c))
        .collect();
    text.lines()
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(k, _)| !clocks.contains(k))
                .map(|(_, f)| f)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}
