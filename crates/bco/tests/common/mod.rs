//! What the integration tests share: demonstrations of the committed experts.

// Each test binary uses a part of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use bco::algo::NoObserver;
use bco::evaluation::IterationRecord;
use bco::experiment::{self, ExperimentConfig};
use bco_demos::policy::ActionNoise;
use bco_demos::{EpsilonExpert, RolloutConfig, ScriptedMountainCar, collect_episodes};
use bco_nn::{Net, NetPolicy};

/// `episodes` demonstrations of the committed expert `experts/NAME/` on `env`, saved under
/// `dir`.
pub fn expert_demos(dir: &Path, expert: &str, env: &str, episodes: usize) -> PathBuf {
    let experts = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experts");
    let file = experts.join(expert).join("policy.safetensors");
    let (net, _) = Net::load(&file).expect("the committed expert");
    let policy = NetPolicy::new(net);
    let spec = bco_envs::spec(env).expect("spec");
    let config = RolloutConfig::new(episodes, 0);
    let eps = bco_demos::threads::install(Some(1), || {
        collect_episodes(|| spec.make(), &policy, &config, &|_| {})
    })
    .expect("collect");
    let dataset = dataset(env, &format!("{expert}/expert-v0"), eps);
    let out = dir.join(format!("demos-{expert}"));
    bco_demos::minari::save(&dataset, &out).expect("save");
    out
}

/// `n` demonstrations of the scripted MountainCar epsilon-expert (epsilon 0.01) from `seed`,
/// saved under `dir`.
pub fn mountain_car_demos(dir: &Path, n: usize, seed: u64) -> PathBuf {
    let spec = bco_envs::spec("MountainCar-v0").expect("spec");
    let space = spec.make().expect("env").action_space().clone();
    let expert = EpsilonExpert::new(
        ScriptedMountainCar::new(&space).expect("scripted"),
        ActionNoise::Epsilon(0.01),
        space,
    )
    .expect("expert");
    let config = RolloutConfig::new(n, seed);
    let eps = collect_episodes(|| spec.make(), &expert, &config, &|_| {}).expect("demos");
    let dataset = dataset(spec.id, "mountaincar/test-v0", eps);
    let out = dir.join(format!("demos-{n}-{seed}"));
    bco_demos::minari::save(&dataset, &out).expect("save");
    out
}

/// progress.csv's lines without the wall-time column (`seconds`, which the learner's metrics
/// follow; its fields are numbers and names: no quoting).
pub fn progress(run: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(run.join("progress.csv")).expect("progress");
    let column = text
        .lines()
        .next()
        .and_then(|h| h.split(',').position(|c| c == "seconds"))
        .expect("a seconds column");
    text.lines()
        .map(|l| {
            let mut cells: Vec<&str> = l.split(',').collect();
            cells.remove(column);
            cells.join(",")
        })
        .collect()
}

pub fn dataset(env: &str, id: &str, episodes: Vec<bco_demos::Episode>) -> bco_demos::Dataset {
    let probe = bco_envs::make(env).expect("env");
    bco_demos::Dataset {
        env_id: env.to_string(),
        observation_space: probe.observation_space().clone(),
        action_space: probe.action_space().clone(),
        episodes,
        info: bco_demos::DatasetInfo {
            dataset_id: id.to_string(),
            ..Default::default()
        },
    }
}

/// The error that refuses to run `c` in `out` (a run that goes through fails the test).
pub fn refusal(c: &ExperimentConfig, out: &Path) -> String {
    experiment::run(c, out, &mut NoObserver)
        .err()
        .expect("refused")
        .to_string()
}

/// Stops the run (as a kill would) once iteration `self.0` is committed.
pub struct StopAfter(pub usize);
impl bco::algo::Observer for StopAfter {
    fn committed(&mut self, row: &dyn bco_run::Row) -> Result<(), bco::Error> {
        let record = row.as_any().downcast_ref::<IterationRecord>();
        if record.is_some_and(|r| r.iteration == self.0) {
            return Err(bco::Error::Interrupted(row.env_steps()));
        }
        Ok(())
    }
}
