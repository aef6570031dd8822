use std::path::{Path, PathBuf};

use bco::evaluation::IterationRecord;
use bco::experiment::{Algo, ExperimentConfig};

use super::*;

/// A run folder as `bco run` leaves it: its config and one record per normalized reward,
/// `steps` environment steps apart.
fn fake_run(
    root: &Path,
    name: &str,
    algo: Algo,
    labeled: usize,
    seed: u64,
    rewards: &[f64],
    steps: usize,
) -> PathBuf {
    let dir = root.join(name);
    std::fs::create_dir_all(&dir).unwrap();
    let config = ExperimentConfig::new(algo, "MountainCar-v0", Path::new("demos"), labeled, seed);
    std::fs::write(dir.join("config.toml"), config.to_toml()).unwrap();
    let records: Vec<IterationRecord> = rewards
        .iter()
        .enumerate()
        .map(|(i, &r)| IterationRecord {
            iteration: i,
            env_steps: steps * i,
            return_mean: -200.0 + 100.0 * r,
            normalized_reward: r,
            label_accuracy: Some(0.9),
            ..Default::default()
        })
        .collect();
    bco::run::write_progress(&dir.join("progress.csv"), &records).unwrap();
    dir
}

fn load(dirs: &[PathBuf]) -> Vec<Group> {
    group(dirs.iter().map(|d| Run::load(d).unwrap()).collect())
}

#[test]
fn seeds_of_one_experiment_average_and_stopped_runs_keep_their_last_value() {
    let tmp = tempfile::tempdir().unwrap();
    let dirs = [
        fake_run(
            tmp.path(),
            "star-seed0",
            Algo::BcoStar,
            1,
            0,
            &[0.4, 0.8, 1.0],
            1000,
        ),
        fake_run(tmp.path(), "bc-seed0", Algo::Bc, 1, 0, &[0.5], 1000),
        fake_run(
            tmp.path(),
            "star-seed1",
            Algo::BcoStar,
            1,
            1,
            &[0.6, 0.6],
            1000,
        ),
    ];
    let groups = load(&dirs);
    assert_eq!(groups.len(), 2);
    let (star, bc) = (&groups[0], &groups[1]);
    assert_eq!(star.label, "bco-star K=1");
    assert_eq!(star.seeds(), vec![0, 1]);
    assert_eq!(bc.label, "bc K=1");
    assert_eq!(star.points.len(), 3);
    let p0 = &star.points[0];
    assert!((p0.normalized_mean - 0.5).abs() < 1e-12);
    assert!((p0.normalized_std - 0.1).abs() < 1e-12, "population std");
    assert_eq!((p0.runs, p0.active), (2, 2));
    // Seed 1 stopped after two iterations: its 0.6 stands beside seed 0's 1.0.
    let p2 = &star.points[2];
    assert_eq!(p2.active, 1);
    assert!((p2.normalized_mean - 0.8).abs() < 1e-12);
    assert!((p2.env_steps_mean - 1500.0).abs() < 1e-9);
    assert_eq!(p2.label_accuracy_mean, Some(0.9));

    let t = table(&groups);
    assert!(t.contains("0.500 ± 0.100"), "{t}");
    assert!(t.contains("(2 seeds)") && t.contains("(seed 0)"), "{t}");
    // BC has one iteration: later rows show its value in parentheses.
    assert!(t.lines().nth(3).unwrap().contains("(0.500)"), "{t}");
}

#[test]
fn csv_has_a_row_per_experiment_and_iteration() {
    let tmp = tempfile::tempdir().unwrap();
    let dirs = [
        fake_run(
            tmp.path(),
            "a-seed0",
            Algo::BcoStar,
            2,
            0,
            &[0.2, 0.4],
            1000,
        ),
        fake_run(
            tmp.path(),
            "a-seed3",
            Algo::BcoStar,
            2,
            3,
            &[0.4, 0.8],
            1000,
        ),
    ];
    let path = tmp.path().join("out/results.csv");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    write_csv(&load(&dirs), &path).unwrap();
    let mut reader = csv::Reader::from_path(&path).unwrap();
    let headers = reader.headers().unwrap().clone();
    let rows: Vec<csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), 2);
    let col = |name: &str| headers.iter().position(|h| h == name).unwrap();
    assert_eq!(&rows[1][col("experiment")], "bco-star K=2");
    assert_eq!(&rows[1][col("seeds")], "0 3");
    assert_eq!(
        rows[1][col("normalized_mean")].parse::<f64>().unwrap(),
        0.6000000000000001
    );
    assert_eq!(rows[1][col("normalized_std")].parse::<f64>().unwrap(), 0.2);
}

#[test]
fn the_plot_draws_every_experiment() {
    let tmp = tempfile::tempdir().unwrap();
    let dirs = [
        fake_run(
            tmp.path(),
            "star-seed0",
            Algo::BcoStar,
            1,
            0,
            &[0.4, 0.8, 1.0],
            1000,
        ),
        fake_run(
            tmp.path(),
            "star-seed1",
            Algo::BcoStar,
            1,
            1,
            &[0.2, 0.9, 0.95],
            1000,
        ),
        fake_run(tmp.path(), "bc-seed0", Algo::Bc, 1, 0, &[0.5], 1000),
    ];
    let groups = load(&dirs);
    for (axis, desc) in [
        (XAxis::Iteration, "iteration"),
        // Steps 1,000 and 2,000 on a logarithmic axis of whole decades: up to 10k (a linear
        // one would end near 2k).
        (XAxis::EnvSteps, "environment steps (log scale)"),
    ] {
        let path = tmp.path().join("fig.svg");
        plot_svg(&groups, axis, "MountainCar-v0", &path).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        assert!(svg.starts_with("<svg"), "{svg}");
        for text in [
            "MountainCar-v0",
            "bco-star K=1 (2 seeds)",
            "bc K=1 (1 seed)",
            desc,
        ] {
            assert!(svg.contains(text), "{text} missing from the SVG");
        }
        assert_eq!(svg.contains("\n10k\n"), axis == XAxis::EnvSteps, "{svg}");
    }
    assert_eq!("env-steps".parse::<XAxis>(), Ok(XAxis::EnvSteps));
    let err = "epochs".parse::<XAxis>().unwrap_err();
    assert!(
        err.contains("iteration") && err.contains("env-steps"),
        "{err}"
    );
    assert!(matches!(
        plot_svg(&[], XAxis::Iteration, "t", &tmp.path().join("x.svg")),
        Err(ReportError::NoRuns)
    ));
}

/// The comparison figure's shape: GAIL's 10^6 steps beside BCO*'s 10^5. The axis ends at 2M,
/// not at the next decade, and no legend row lies over the plot, whose width is 900.
#[test]
fn a_million_steps_end_the_axis_at_2m_and_the_legend_stands_beside_the_plot() {
    let tmp = tempfile::tempdir().unwrap();
    let gail: Vec<f64> = (0..50).map(|i| 0.05 + 0.001 * i as f64).collect();
    let dirs = [
        fake_run(tmp.path(), "gail", Algo::Gail, 30, 0, &gail, 20_480),
        fake_run(
            tmp.path(),
            "star",
            Algo::BcoStar,
            1,
            0,
            &[0.7, 1.0, 1.1],
            25_000,
        ),
    ];
    let path = tmp.path().join("fig.svg");
    plot_svg(&load(&dirs), XAxis::EnvSteps, "HalfCheetah-v5", &path).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(svg.contains("\n1.0M\n") && !svg.contains("10.0M"), "{svg}");
    for label in ["gail K=30 (1 seed)", "bco-star K=1 (1 seed)"] {
        let at = svg.find(label).unwrap_or_else(|| panic!("{label} missing"));
        let tag = &svg[svg[..at].rfind("<text").unwrap()..at];
        let x: f64 = tag
            .split("x=\"")
            .nth(1)
            .and_then(|r| r.split('"').next())
            .and_then(|x| x.parse().ok())
            .unwrap_or_else(|| panic!("no x in {tag}"));
        assert!(
            x >= 900.0,
            "the legend row {label:?} is at x = {x}, over the plot"
        );
    }
}

#[test]
fn two_experiments_with_one_label_are_told_apart_by_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let a = fake_run(tmp.path(), "noisy-seed0", Algo::BcoStar, 1, 0, &[0.5], 1000);
    let b = fake_run(tmp.path(), "clean-seed0", Algo::BcoStar, 1, 0, &[0.7], 1000);
    // Same label, different experiments (another demos folder).
    let cfg = std::fs::read_to_string(b.join("config.toml")).unwrap();
    std::fs::write(
        b.join("config.toml"),
        cfg.replace("demos = \"demos\"", "demos = \"clean\""),
    )
    .unwrap();
    let groups = load(&[a, b]);
    let labels: Vec<&str> = groups.iter().map(|g| g.label.as_str()).collect();
    assert_eq!(labels, ["bco-star K=1 (noisy)", "bco-star K=1 (clean)"]);
}

#[test]
fn a_folder_that_is_not_a_finished_run_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let err = Run::load(tmp.path()).unwrap_err().to_string();
    assert!(
        err.contains("config.toml") && err.contains("bco run"),
        "{err}"
    );
    let dir = fake_run(tmp.path(), "fresh", Algo::Bc, 1, 0, &[], 1000);
    let err = Run::load(&dir).unwrap_err().to_string();
    assert!(err.contains("no finished iteration"), "{err}");
    std::fs::write(dir.join("progress.csv"), "iteration,env_steps\nx,y\n").unwrap();
    let err = Run::load(&dir).unwrap_err().to_string();
    assert!(err.contains("corrupt progress file"), "{err}");
}
