//! Learning checks with thresholds: BC, the inverse dynamics model and BCO* on MountainCar
//! (with its semi-supervised inverse model too), plus resume and bad input. Quick versions run
//! by default; `--ignored` adds the paper-sized BCO* run.

mod common;

use std::path::Path;

use common::{StopAfter, dataset, mountain_car_demos, progress, refusal};

use bco::algo::{Demonstrations, NoObserver};
use bco::evaluation::IterationRecord;
use bco::experiment::{self, Algo, ExperimentConfig};
use bco::semi_supervised::{ConsistencyTraining, PseudoLabels, SemiSupervised};
use bco_demos::RandomPolicy;
use bco_nn::NetConfig;

/// A test's temporary directory, with the normalization cache set to one for the whole test
/// binary, away from the user's.
fn tempdir() -> tempfile::TempDir {
    let dir = std::env::temp_dir().join("bco-test-cache");
    // SAFETY: every test sets the same value; nothing reads it concurrently with a change.
    unsafe { std::env::set_var("BCO_CACHE_DIR", dir) };
    tempfile::tempdir().unwrap()
}

/// The paper's network, fitted for at most `max_epochs`, stopping after `patience` without
/// improvement.
fn net(max_epochs: usize, patience: usize) -> NetConfig {
    NetConfig {
        max_epochs,
        patience,
        ..NetConfig::default()
    }
}

fn config(algo: Algo, demos: &Path, labeled: usize) -> ExperimentConfig {
    let mut c = ExperimentConfig::new(algo, "MountainCar-v0", demos, labeled, 0);
    c.normalization.expert = "scripted".into();
    c.normalization.epsilon = Some(0.01);
    c.normalization.episodes = 100;
    c.resolved()
}

#[test]
fn bc_from_ten_labeled_demonstrations_reaches_0_8() {
    let dir = tempdir();
    let mut c = config(Algo::Bc, &mountain_car_demos(dir.path(), 10, 1), 10);
    let bc = c.bc.as_mut().unwrap();
    bc.eval_episodes = 100;
    bc.policy_net = net(200, 15);
    let out = experiment::run(&c, &dir.path().join("run"), &mut NoObserver).unwrap();
    let r = &out.state.records[0];
    assert!(
        r.normalized_reward >= 0.8,
        "BC normalized reward {}",
        r.normalized_reward
    );
    assert_eq!(r.env_steps, 0, "BC takes no environment steps");
    // The run directory has what it promises, and the checkpoint acts like the policy.
    for f in [
        "config.toml",
        "progress.csv",
        "summary.json",
        "checkpoints/state.json",
        "policy.safetensors",
    ] {
        assert!(out.run.path.join(f).exists(), "{f} missing");
    }
    let (loaded, meta) = bco_nn::Net::load(&out.run.output("policy")).unwrap();
    assert_eq!(meta["env_id"], "MountainCar-v0");
    let policy = out.state.policy.as_ref().unwrap();
    let probe: Vec<f32> = (0..200)
        .flat_map(|i| [-1.2 + i as f32 * 0.009, -0.07 + i as f32 * 0.0007])
        .collect();
    assert_eq!(loaded.predict(&probe), policy.predict(&probe));

    // A run directory whose commit record sits at its top (not this layout) is refused, and
    // nothing of it is touched.
    let run = dir.path().join("run");
    std::fs::rename(run.join("checkpoints/state.json"), run.join("state.json")).unwrap();
    let before = std::fs::read(run.join("progress.csv")).unwrap();
    let err = refusal(&c, &run);
    assert!(
        err.contains("holds state.json at its top") && err.contains("--out"),
        "{err}"
    );
    assert_eq!(std::fs::read(run.join("progress.csv")).unwrap(), before);
}

#[test]
fn inverse_model_labels_random_transitions_95_percent_right() {
    let spec = bco_envs::spec("MountainCar-v0").unwrap();
    let random = RandomPolicy::new(spec.make().unwrap().action_space().clone());
    let train = bco::algo::rollout_steps(spec.id, &random, 8_000, 1).unwrap();
    let test = bco::algo::rollout_steps(spec.id, &random, 4_000, 2).unwrap();
    let (train, test) = (dataset(spec.id, "", train), dataset(spec.id, "", test));
    let mut rng = bco_envs::seeded_rng(0);
    let net = net(60, 10);
    let (model, _) =
        bco::algo::fit_inverse(&[&train], &net, None, None, &mut rng, &mut NoObserver).unwrap();
    let demos = Demonstrations::all_unlabeled(&test);
    let (_, quality) = bco::algo::label(&model, &demos);
    let accuracy = quality.unwrap().value();
    assert!(accuracy >= 0.95, "inverse model label accuracy {accuracy}");
}

fn bco_star_config(demos: &Path, iterations: usize) -> ExperimentConfig {
    let mut c = config(Algo::BcoStar, demos, 1);
    let s = c.bco_star.as_mut().unwrap();
    s.max_iterations = iterations;
    s.patience = 0;
    s.eval_episodes = 50;
    s.policy_net = net(200, 15);
    s.inverse_net = net(60, 8);
    c
}

#[test]
fn bco_star_from_one_labeled_demonstration_improves_past_0_8() {
    let dir = tempdir();
    let c = bco_star_config(&mountain_car_demos(dir.path(), 30, 0), 2);
    let out = experiment::run(&c, &dir.path().join("run"), &mut NoObserver).unwrap();
    let records = &out.state.records;
    assert_eq!(records.len(), 3);
    let (first, last) = (&records[0], &records[2]);
    assert!(
        last.normalized_reward > first.normalized_reward,
        "no improvement: {records:?}"
    );
    assert!(
        last.normalized_reward >= 0.8,
        "final normalized reward {}",
        last.normalized_reward
    );
    // Every rollout step is counted: 25 episodes per iteration of at least 80 steps.
    assert!(records[1].env_steps >= 25 * 80 && records[2].env_steps > records[1].env_steps);
    assert_eq!(records[0].env_steps, 0);
    assert!(
        records
            .iter()
            .all(|r| r.label_accuracy.is_some_and(|a| a > 0.9))
    );
}

#[test]
fn bco_labels_demonstrations_from_random_interaction_and_counts_it() {
    let dir = tempdir();
    let mut c = config(Algo::Bco, &mountain_car_demos(dir.path(), 20, 2), 0);
    let b = c.bco.as_mut().unwrap();
    b.pre_demo_steps = 5_000;
    b.eval_episodes = 50;
    b.policy_net = net(200, 15);
    b.inverse_net = net(60, 10);
    let out = experiment::run(&c, &dir.path().join("run"), &mut NoObserver).unwrap();
    let r = &out.state.records[0];
    assert_eq!(out.state.records.len(), 1, "BCO(0) is one iteration");
    // Whole random episodes of 200 steps: exactly the budget here.
    assert_eq!(r.env_steps, 5_000);
    let accuracy = r.label_accuracy.unwrap();
    assert!(
        accuracy >= 0.8,
        "label accuracy from random interaction {accuracy}"
    );
    assert!(
        r.normalized_reward >= 0.6,
        "BCO normalized reward {}",
        r.normalized_reward
    );
}

#[test]
fn an_interrupted_bco_star_run_resumes_to_the_same_numbers() {
    let dir = tempdir();
    let mut c = bco_star_config(&mountain_car_demos(dir.path(), 8, 4), 2);
    let s = c.bco_star.as_mut().unwrap();
    s.rollouts_per_iteration = 4;
    s.eval_episodes = 10;
    s.policy_net.max_epochs = 30;
    s.inverse_net.max_epochs = 20;
    let whole = experiment::run(&c, &dir.path().join("whole"), &mut NoObserver).unwrap();
    let part = dir.path().join("part");
    // The paper's short retraining after iteration 0 caps every later fit, not the first.
    let mut short = c.clone();
    short.bco_star.as_mut().unwrap().retrain_max_epochs = Some(2);
    let capped = experiment::run(&short, &dir.path().join("short"), &mut NoObserver).unwrap();
    let (first, later) = capped.state.records.split_first().unwrap();
    assert!(first.policy_epochs.is_some_and(|e| e > 2), "{first:?}");
    assert!(!later.is_empty());
    for r in later {
        assert!(
            r.policy_epochs.is_some_and(|e| e <= 2) && r.inverse_epochs.is_some_and(|e| e <= 2),
            "{r:?}"
        );
    }
    assert!(experiment::run(&c, &part, &mut StopAfter(1)).is_err());
    let progress = bco::run::read_progress(&part.join("progress.csv")).unwrap();
    assert_eq!(
        progress.len(),
        2,
        "two iterations were finished and written"
    );
    let resumed = experiment::run(&c, &part, &mut NoObserver).unwrap();
    let strip = |rs: &[IterationRecord]| -> Vec<_> {
        let no_time = |r: &IterationRecord| IterationRecord {
            seconds: 0.0,
            ..r.clone()
        };
        rs.iter().map(no_time).collect()
    };
    assert_eq!(strip(&resumed.state.records), strip(&whole.state.records));
    // A finished run started again does nothing more.
    let again = experiment::run(&c, &part, &mut NoObserver).unwrap();
    assert_eq!(again.state.records.len(), 3);
    // A run that ended at max_iterations = 1 goes on to 2 when asked, to the numbers of the
    // run that had 2 from the start (the rollouts its last iteration skipped are collected).
    let grown = dir.path().join("grown");
    let mut fewer = c.clone();
    fewer.bco_star.as_mut().unwrap().max_iterations = 1;
    let first = experiment::run(&fewer, &grown, &mut NoObserver).unwrap();
    assert_eq!(first.state.records.len(), 2);
    let more = experiment::run(&c, &grown, &mut NoObserver).unwrap();
    assert_eq!(strip(&more.state.records), strip(&whole.state.records));
    assert_eq!(more.state.env_steps, whole.state.env_steps);
    let saved = std::fs::read_to_string(grown.join("config.toml")).unwrap();
    assert!(saved.contains("max_iterations = 2"), "{saved}");
    // Any other change is still refused.
    let mut other = c.clone();
    other.bco_star.as_mut().unwrap().rollouts_per_iteration = 5;
    let err = refusal(&other, &grown);
    assert!(err.contains("different config"), "{err}");
}

#[test]
fn bad_input_gives_clear_errors() {
    let dir = tempdir();
    let d = mountain_car_demos(dir.path(), 3, 0);
    let msg = |c: &ExperimentConfig, out: &str| refusal(c, &dir.path().join(out));
    // K larger than the number of demonstrations.
    let c = config(Algo::BcoStar, &d, 5);
    let e = msg(&c, "a");
    assert!(e.contains("only 3"), "{e}");
    // Normalization constants that cannot be measured: refused before the run is written.
    let mut c = config(Algo::Bc, &d, 1);
    c.normalization.expert = "random".into();
    let e = msg(&c, "n");
    assert!(e.contains("random policy"), "{e}");
    assert!(
        !dir.path().join("n").exists(),
        "a refused run wrote its directory"
    );
    // Demonstrations of another env (with an expert that env has).
    let mut c = config(Algo::Bc, &d, 1);
    c.env = "CartPole-v1".into();
    c.normalization.expert = "random".into();
    let e = msg(&c, "b");
    assert!(e.contains("not of this environment"), "{e}");
    // Unknown env and algorithm.
    c.env = "Nope-v0".into();
    assert!(msg(&c, "c").contains("known ids"));
    assert!(
        "gail2"
            .parse::<Algo>()
            .unwrap_err()
            .to_string()
            .contains("bco-star")
    );
    // Missing demonstrations.
    let c = config(Algo::Bc, &dir.path().join("none"), 1);
    assert!(msg(&c, "d").contains("bco demos collect"));
    // Out-of-range values.
    let mut c = config(Algo::BcoStar, &d, 1);
    c.bco_star.as_mut().unwrap().rollouts_per_iteration = 0;
    assert!(msg(&c, "e").contains("rollouts_per_iteration"));
    let mut c = config(Algo::BcoStar, &d, 1);
    c.bco_star.as_mut().unwrap().retrain_max_epochs = Some(0);
    assert!(msg(&c, "e2").contains("retrain_max_epochs"));
    // An unknown key in a TOML config names the key.
    let err = ExperimentConfig::from_toml(
        "algo = \"bc\"\nenv = \"MountainCar-v0\"\ndemos = \"x\"\nlabeled = 1\nseed = 0\nrollouts = 3\n",
        Path::new("c.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("c.toml") && err.contains("rollouts"), "{err}");
    // A run directory holding another experiment is refused, and left as it was.
    let c = config(Algo::Bc, &d, 1);
    let mut bc = c.clone();
    bc.bc.as_mut().unwrap().policy_net = NetConfig {
        max_epochs: 5,
        ..NetConfig::default()
    };
    experiment::run(&bc, &dir.path().join("f"), &mut NoObserver).unwrap();
    let before = std::fs::read(dir.path().join("f/progress.csv")).unwrap();
    assert!(msg(&c, "f").contains("different config"));
    assert_eq!(
        std::fs::read(dir.path().join("f/progress.csv")).unwrap(),
        before
    );
}

#[test]
#[ignore = "paper-sized: 30 demonstrations, 500 evaluation episodes, about a minute"]
fn bco_star_with_the_paper_settings_reaches_expert_level() {
    let dir = tempdir();
    let mut c = bco_star_config(&mountain_car_demos(dir.path(), 30, 0), 8);
    let s = c.bco_star.as_mut().unwrap();
    s.eval_episodes = 500;
    s.patience = 4;
    let out = experiment::run(&c, &dir.path().join("run"), &mut NoObserver).unwrap();
    let best = out.state.best().unwrap();
    assert!(best.normalized_reward >= 0.95, "best {best:?}");
    assert!(out.state.records.last().unwrap().normalized_reward >= 0.9);
}

// ---- Beyond the paper: BCO*'s semi-supervised inverse dynamics model (bco::semi_supervised).
// Confident pseudo-labels learn past a threshold, are right where they join, give the same
// numbers on one thread and on all; a config without them is the paper's, key for key.

fn pseudo_labels() -> Option<SemiSupervised> {
    Some(SemiSupervised {
        pseudo_labels: Some(PseudoLabels::default()),
        ..Default::default()
    })
}

/// `c` run on all threads and on one (under `dir`): the same progress.csv rows. Returns the
/// first run's outcome and progress.csv header.
fn on_all_threads_and_one(c: &ExperimentConfig, dir: &Path) -> (experiment::Outcome, String) {
    let (all, one) = (dir.join("all-threads"), dir.join("one-thread"));
    let out = experiment::run(c, &all, &mut NoObserver).unwrap();
    bco_demos::threads::install(Some(1), || experiment::run(c, &one, &mut NoObserver)).unwrap();
    let rows = progress(&all);
    assert_eq!(rows, progress(&one));
    (out, rows[0].clone())
}

#[test]
fn confident_pseudo_labels_learn_and_give_the_same_numbers_on_any_thread_count() {
    let dir = tempdir();
    let mut c = bco_star_config(&mountain_car_demos(dir.path(), 30, 0), 2);
    c.bco_star.as_mut().unwrap().semi_supervised = pseudo_labels();
    let (out, header) = on_all_threads_and_one(&c, dir.path());
    let records = &out.state.records;
    assert_eq!(records.len(), 3);
    // Iteration 0 has no model before it; then the last model's confident labels join D.
    assert!(
        !records[0].metrics.contains_key("pseudo_labels"),
        "{records:?}"
    );
    for r in &records[1..] {
        let n = r.metrics["pseudo_labels"];
        // 29 observation-only demonstrations of over 80 steps each: most of them join.
        assert!(n > 0.5 * 29.0 * 80.0, "{n} pseudo-labels: {r:?}");
        let accuracy = r.metrics["pseudo_label_accuracy"];
        assert!(accuracy > 0.97, "pseudo-labels {accuracy} right");
        // The inverse model's data: D0, the rollouts and the pseudo-labeled transitions.
        assert!(r.inverse_samples.unwrap() as f64 > n, "{r:?}");
    }
    let last = records.last().unwrap();
    assert!(last.normalized_reward >= 0.8, "{records:?}");
    assert!(
        header.ends_with("pseudo_label_accuracy,pseudo_labels"),
        "{header}"
    );
}

#[test]
fn without_semi_supervised_the_config_is_the_papers() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = bco_star_config(dir.path(), 2);
    let plain = c.to_toml();
    assert!(!plain.contains("semi_supervised"), "{plain}");
    c.bco_star.as_mut().unwrap().semi_supervised = pseudo_labels();
    let on = c.to_toml();
    assert!(
        on.contains("[bco_star.semi_supervised.pseudo_labels]") && on.contains("confidence = 0.95"),
        "{on}"
    );
    // Read back, it is the same config; an unknown key in the section is refused.
    let back = ExperimentConfig::from_toml(&on, Path::new("config.toml")).unwrap();
    assert_eq!(back.to_toml(), on);
    let bad = on.replace("confidence = 0.95", "confidence = 0.95\nthreshold = 0.9");
    let e = ExperimentConfig::from_toml(&bad, Path::new("config.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("threshold"), "{e}");
}

/// Consistency training: the inverse dynamics model learns with its consistency loss from
/// iteration 0 on (reported in progress.csv), the policy past 0.8, the same numbers on one
/// thread and on all.
#[test]
fn consistency_training_learns_and_gives_the_same_numbers_on_any_thread_count() {
    let dir = tempdir();
    let mut c = bco_star_config(&mountain_car_demos(dir.path(), 30, 0), 2);
    c.bco_star.as_mut().unwrap().semi_supervised = Some(SemiSupervised {
        consistency: Some(ConsistencyTraining::default()),
        ..Default::default()
    });
    let (out, header) = on_all_threads_and_one(&c, dir.path());
    let records = &out.state.records;
    assert_eq!(records.len(), 3);
    for r in records {
        let loss = r.metrics["consistency_loss"];
        assert!(loss > 0.0 && loss < 0.5, "{r:?}");
        assert!(r.label_accuracy.unwrap() > 0.95, "{r:?}");
    }
    assert!(
        records.last().unwrap().normalized_reward >= 0.8,
        "{records:?}"
    );
    assert!(header.ends_with("consistency_loss"), "{header:?}");
}

/// Pseudo-labels of continuous actions (Pendulum-v1, one labeled demonstration of the SAC
/// expert): where a bootstrap ensemble of inverse models agrees, its labels are better than
/// the model's labels of all of `D_demo`, they join the next fit, and a run gives the same
/// numbers on one thread and on all.
#[test]
fn an_inverse_ensemble_picks_better_continuous_labels_and_is_deterministic() {
    let dir = tempdir();
    let demos = common::expert_demos(dir.path(), "pendulum-v1-sac", "Pendulum-v1", 10);
    let mut c = ExperimentConfig::new(Algo::BcoStar, "Pendulum-v1", &demos, 1, 0).resolved();
    c.normalization.episodes = 20;
    let s = c.bco_star.as_mut().unwrap();
    s.max_iterations = 2;
    s.patience = 0;
    s.eval_episodes = 20;
    s.rollouts_per_iteration = 10;
    s.warm_start_inverse = true;
    s.retrain_max_epochs = Some(50);
    s.policy_net = net(200, 15);
    s.inverse_net = net(100, 10);
    // Pendulum's torques span [-2, 2]: a spread of 0.05 is agreement.
    s.semi_supervised = Some(SemiSupervised {
        pseudo_labels: Some(PseudoLabels {
            max_spread: 0.05,
            ..Default::default()
        }),
        ..Default::default()
    });
    let (out, _) = on_all_threads_and_one(&c, dir.path());
    let records = &out.state.records;
    for (before, r) in records.iter().zip(&records[1..]) {
        let joined = r.metrics["pseudo_labels"];
        // 9 observation-only demonstrations of 200 steps.
        assert!(joined > 0.3 * 1800.0 && joined <= 1800.0, "{r:?}");
        let all_labels = before.label_mse.unwrap();
        let agreed = r.metrics["pseudo_label_mse"];
        assert!(agreed < 0.7 * all_labels, "{agreed} vs {all_labels}: {r:?}");
    }
}
