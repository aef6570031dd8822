//! BCO*'s semi-supervised inverse dynamics model ([`bco::semi_supervised`]) on MountainCar:
//! confident pseudo-labels learn past a threshold, are right where they join, give the same
//! numbers on one thread and on all, and a config without them is the paper's, key for key.

use std::path::{Path, PathBuf};

use bco::algo::NoObserver;
use bco::experiment::{self, Algo, ExperimentConfig};
use bco::semi_supervised::{PseudoLabels, SemiSupervised};
use bco_demos::policy::ActionNoise;
use bco_demos::{Dataset, DatasetInfo, EpsilonExpert, RolloutConfig, ScriptedMountainCar};
use bco_nn::NetConfig;

fn cache() {
    let dir = std::env::temp_dir().join("bco-test-cache");
    // SAFETY: every test sets the same value; nothing reads it concurrently with a change.
    unsafe { std::env::set_var("BCO_CACHE_DIR", dir) };
}

/// 30 demonstrations of the scripted MountainCar epsilon-expert (epsilon 0.01), saved.
fn demos(dir: &Path) -> PathBuf {
    let spec = bco_envs::spec("MountainCar-v0").unwrap();
    let env = spec.make().unwrap();
    let space = env.action_space().clone();
    let expert = EpsilonExpert::new(
        ScriptedMountainCar::new(&space).unwrap(),
        ActionNoise::Epsilon(0.01),
        space.clone(),
    )
    .unwrap();
    let episodes =
        bco_demos::collect_episodes(|| spec.make(), &expert, &RolloutConfig::new(30, 0), &|_| {})
            .unwrap();
    let dataset = Dataset {
        env_id: spec.id.into(),
        observation_space: env.observation_space().clone(),
        action_space: space,
        episodes,
        info: DatasetInfo {
            dataset_id: "mountaincar/test-v0".into(),
            ..Default::default()
        },
    };
    let path = dir.join("demos");
    bco_demos::minari::save(&dataset, &path).unwrap();
    path
}

/// BCO* from one labeled demonstration, two iterations, small fits.
fn config(demos: &Path, semi_supervised: Option<SemiSupervised>) -> ExperimentConfig {
    let mut c = ExperimentConfig::new(Algo::BcoStar, "MountainCar-v0", demos, 1, 0);
    c.normalization.expert = "scripted".into();
    c.normalization.epsilon = Some(0.01);
    c.normalization.episodes = 100;
    let mut c = c.resolved();
    let s = c.bco_star.as_mut().unwrap();
    s.max_iterations = 2;
    s.patience = 0;
    s.eval_episodes = 50;
    s.policy_net = NetConfig {
        max_epochs: 200,
        patience: 15,
        ..NetConfig::default()
    };
    s.inverse_net = NetConfig {
        max_epochs: 60,
        patience: 8,
        ..NetConfig::default()
    };
    s.semi_supervised = semi_supervised;
    c
}

fn pseudo_labels() -> Option<SemiSupervised> {
    Some(SemiSupervised {
        pseudo_labels: Some(PseudoLabels::default()),
    })
}

/// progress.csv's lines as the run wrote them, the wall-time column aside (its fields are
/// numbers and names: no quoting).
fn rows(run: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(run.join("progress.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep = |line: &str| -> String {
        let fields = line.split(',').zip(&header);
        let kept: Vec<&str> = fields
            .filter(|(_, h)| **h != "seconds")
            .map(|(v, _)| v)
            .collect();
        kept.join(",")
    };
    std::iter::once(keep(&header.join(",")))
        .chain(lines.map(keep))
        .collect()
}

#[test]
fn confident_pseudo_labels_learn_and_give_the_same_numbers_on_any_thread_count() {
    cache();
    let dir = tempfile::tempdir().unwrap();
    let c = config(&demos(dir.path()), pseudo_labels());
    let all = dir.path().join("all-threads");
    let out = experiment::run(&c, &all, &mut NoObserver).unwrap();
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

    let one = dir.path().join("one-thread");
    bco_demos::threads::install(Some(1), || experiment::run(&c, &one, &mut NoObserver)).unwrap();
    assert_eq!(rows(&all), rows(&one));
    let header = &rows(&all)[0];
    assert!(
        header.ends_with("pseudo_label_accuracy,pseudo_labels"),
        "{header}"
    );
}

#[test]
fn without_the_section_the_config_is_the_papers() {
    let dir = tempfile::tempdir().unwrap();
    let plain = config(dir.path(), None).to_toml();
    assert!(!plain.contains("semi_supervised"), "{plain}");
    let on = config(dir.path(), pseudo_labels()).to_toml();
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
