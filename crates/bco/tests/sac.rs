//! SAC: an interrupted and resumed run is the uninterrupted one, bit for bit; SAC learns
//! Pendulum-v1; bad settings are refused with a clear error.

use std::path::Path;

use bco::nn::{Head, Net};
use bco::rl::run::{ExpertConfig, ExpertRun, Quiet};
use bco::rl::sac::{self, SacConfig};

fn small(total_steps: u64) -> ExpertConfig {
    ExpertConfig {
        env: "Pendulum-v1".into(),
        seed: 3,
        total_steps,
        eval_freq: 400,
        eval_episodes: 2,
        checkpoint_freq: 400,
        log_interval: 200,
        sac: SacConfig {
            hidden: vec![32, 32],
            batch_size: 32,
            learning_starts: 300,
            ..SacConfig::default()
        },
        ..ExpertConfig::default()
    }
}

fn train(dir: &Path, cfg: &ExpertConfig) -> bco::rl::run::ExpertSummary {
    let mut run = ExpertRun::open(dir, cfg).expect("open");
    run.eval_threads = Some(1);
    sac::train(&mut run, &cfg.sac, &mut Quiet).expect("train")
}

/// progress.csv without the timing columns.
fn progress(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("progress.csv"))
        .expect("progress.csv")
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            f[..f.len() - 2].join(",")
        })
        .collect()
}

#[test]
fn interrupted_and_resumed_run_equals_the_uninterrupted_one() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let whole = train(&a, &small(1200));
    // B stops at 600 (a checkpoint at an episode end), then the same command with a larger
    // budget goes on from it.
    let first = train(&b, &small(600));
    assert_eq!(first.env_steps, 600);
    let resumed = train(&b, &small(1200));
    assert_eq!(resumed.env_steps, 1200);
    assert_eq!(progress(&a), progress(&b));
    assert_eq!(progress(&a).len(), 1 + 1200 / 200);
    let (pa, _) = Net::load(&a.join("policy.safetensors")).expect("policy a");
    let (pb, _) = Net::load(&b.join("policy.safetensors")).expect("policy b");
    assert_eq!(pa, pb, "the resumed run ends with other weights");
    assert_eq!(whole.final_eval, resumed.final_eval);
    assert!(matches!(pa.head(), Head::TanhGaussian { dim: 1, .. }));
    // Losses are there once learning started.
    let rows = progress(&a);
    assert!(
        rows[1].split(',').nth(5).is_some_and(|v| v.is_empty()),
        "{}",
        rows[1]
    );
    assert!(
        rows[2].split(',').nth(5).is_some_and(|v| !v.is_empty()),
        "{}",
        rows[2]
    );
}

#[test]
fn a_run_directory_with_another_config_is_refused() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("run");
    ExpertRun::open(&dir, &small(200)).expect("open");
    let mut other = small(200);
    other.seed = 4;
    let err = ExpertRun::open(&dir, &other)
        .expect_err("refused")
        .to_string();
    assert!(err.contains("different config"), "{err}");
}

#[test]
fn bad_settings_are_clear_errors() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let mut cfg = small(200);
    cfg.env = "CartPole-v1".into();
    let mut run = ExpertRun::open(&tmp.path().join("cp"), &cfg).expect("open");
    let err = sac::train(&mut run, &cfg.sac, &mut Quiet)
        .expect_err("refused")
        .to_string();
    assert!(
        err.contains("continuous") && err.contains("CartPole-v1"),
        "{err}"
    );

    let mut cfg = small(200);
    cfg.env = "NoSuchEnv-v0".into();
    let err = ExpertRun::open(&tmp.path().join("x"), &cfg)
        .expect_err("refused")
        .to_string();
    assert!(err.contains("NoSuchEnv-v0"), "{err}");

    let mut cfg = small(200);
    cfg.eval_freq = 300;
    let err = ExpertRun::open(&tmp.path().join("y"), &cfg)
        .expect_err("refused")
        .to_string();
    assert!(err.contains("multiple of log_interval"), "{err}");

    let mut cfg = small(200);
    cfg.sac.tau = 2.0;
    let err = ExpertRun::open(&tmp.path().join("z"), &cfg)
        .expect_err("refused")
        .to_string();
    assert!(err.contains("tau"), "{err}");
}

/// SAC with SB3's defaults (but 100 random steps, as SB3's own default) reaches a mean
/// deterministic return above -250 on Pendulum-v1 within 8000 steps (random: about -1200).
#[test]
#[ignore = "about 2 minutes; run by CI (tools/test.sh --ignored)"]
fn sac_learns_pendulum() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let cfg = ExpertConfig {
        env: "Pendulum-v1".into(),
        seed: 0,
        total_steps: 8000,
        eval_freq: 2000,
        eval_episodes: 10,
        checkpoint_freq: 4000,
        sac: SacConfig {
            learning_starts: 100,
            ..SacConfig::default()
        },
        ..ExpertConfig::default()
    };
    let summary = train(&tmp.path().join("run"), &cfg);
    assert!(
        summary.final_eval.mean > -250.0,
        "SAC reached only {:.1} on Pendulum-v1",
        summary.final_eval.mean
    );
}
