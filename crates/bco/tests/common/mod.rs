//! What the integration tests share: demonstrations of the committed experts.

// Each test binary uses a part of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use bco_demos::{RolloutConfig, collect_episodes};
use bco_nn::{Net, NetPolicy};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `episodes` demonstrations of the committed expert `experts/NAME/` on `env`, saved under
/// `dir`.
pub fn expert_demos(dir: &Path, expert: &str, env: &str, episodes: usize) -> PathBuf {
    let file = workspace()
        .join("experts")
        .join(expert)
        .join("policy.safetensors");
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

pub fn dataset(env: &str, id: &str, episodes: Vec<bco_demos::Episode>) -> bco_demos::Dataset {
    let probe = bco_envs::make(env).expect("env");
    bco_demos::Dataset {
        env_id: env.to_string(),
        observation_space: probe.observation_space().clone(),
        action_space: probe.action_space().clone(),
        episodes,
        info: bco_demos::DatasetInfo {
            dataset_id: id.to_string(),
            algorithm_name: None,
            author: None,
            description: None,
        },
    }
}
