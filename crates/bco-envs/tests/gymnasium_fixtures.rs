//! Replays Gymnasium 1.4 episodes recorded by `tools/record_gymnasium_fixtures.py` and demands
//! the same float32 observations, float64 rewards and flags, bit for bit, over whole episodes.
//!
//! Each episode starts from its recorded state through `set_state` (which restarts the time
//! limit, as the recorder's `reset` did), then steps the recorded actions.

use std::path::PathBuf;

use bco_envs::{Action, PhysicalState, Space, make};
use serde::Deserialize;

#[derive(Deserialize)]
struct Fixture {
    env_id: String,
    gymnasium: String,
    max_episode_steps: usize,
    observation_space: SpaceJson,
    action_space: SpaceJson,
    episodes: Vec<Episode>,
}

/// A Gymnasium space; box bounds as float32 bit patterns (JSON has no infinity).
#[derive(Deserialize)]
struct SpaceJson {
    #[serde(rename = "type")]
    kind: String,
    #[serde(default)]
    n: Option<usize>,
    #[serde(default)]
    shape: Vec<usize>,
    #[serde(default)]
    low_bits: Vec<u32>,
    #[serde(default)]
    high_bits: Vec<u32>,
}

impl SpaceJson {
    fn to_space(&self) -> Space {
        match self.kind.as_str() {
            "Discrete" => Space::Discrete {
                n: self.n.expect("Discrete has n"),
            },
            "Box" => Space::Box {
                low: self.low_bits.iter().map(|&b| f32::from_bits(b)).collect(),
                high: self.high_bits.iter().map(|&b| f32::from_bits(b)).collect(),
                shape: self.shape.clone(),
            },
            other => panic!("unknown space {other}"),
        }
    }
}

/// Spaces compared bit for bit (so `inf` bounds and float32 roundings count).
fn same_space(a: &Space, b: &Space) -> bool {
    match (a, b) {
        (Space::Discrete { n: x }, Space::Discrete { n: y }) => x == y,
        (
            Space::Box {
                low: l1,
                high: h1,
                shape: s1,
            },
            Space::Box {
                low: l2,
                high: h2,
                shape: s2,
            },
        ) => s1 == s2 && same_f32(l1, l2) && same_f32(h1, h2),
        _ => false,
    }
}

#[derive(Deserialize)]
struct Episode {
    name: String,
    state: Vec<f64>,
    obs: Vec<f64>,
    #[serde(default)]
    reset_obs: Option<Vec<f64>>,
    #[serde(default)]
    reset_state_dtype: Option<String>,
    actions: Vec<serde_json::Value>,
    observations: Vec<Vec<f64>>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    final_state: Vec<f64>,
}

fn load(id: &str) -> Fixture {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(format!("{id}.json"));
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("bad fixture {}: {e}", path.display()))
}

/// Recorded float32 values are written as the doubles they widen to, so the cast is exact.
fn as_f32(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

fn action(v: &serde_json::Value) -> Action {
    match v {
        serde_json::Value::Number(n) => {
            Action::Discrete(n.as_u64().expect("discrete action is an integer") as usize)
        }
        serde_json::Value::Array(a) => Action::Continuous(
            a.iter()
                .map(|x| x.as_f64().expect("continuous action is a number") as f32)
                .collect(),
        ),
        other => panic!("unexpected action {other}"),
    }
}

fn same_f32(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn show_f32(v: &[f32]) -> String {
    let items: Vec<String> = v
        .iter()
        .map(|x| format!("{x:?} ({:#010x})", x.to_bits()))
        .collect();
    format!("[{}]", items.join(", "))
}

/// Replays every episode of `id`; returns the number of steps checked.
fn replay(id: &str) -> usize {
    let fixture = load(id);
    assert_eq!(fixture.env_id, id);
    assert!(
        fixture.gymnasium.starts_with("1.4"),
        "fixtures from Gymnasium {}",
        fixture.gymnasium
    );
    let mut failures = Vec::new();
    let mut checked = 0;
    for ep in &fixture.episodes {
        let mut env = make(id).expect("registered");
        assert_eq!(env.max_episode_steps(), Some(fixture.max_episode_steps));
        for (got, want) in [
            (
                env.observation_space(),
                fixture.observation_space.to_space(),
            ),
            (env.action_space(), fixture.action_space.to_space()),
        ] {
            assert!(
                same_space(got, &want),
                "{id}: space {got:?}, Gymnasium has {want:?}"
            );
        }
        let n = ep.actions.len();
        assert!(
            ep.observations.len() == n
                && ep.rewards.len() == n
                && ep.terminated.len() == n
                && ep.truncated.len() == n,
            "{id}/{}: ragged fixture",
            ep.name
        );
        // Only Acrobot's reset state is float32 in Gymnasium: elsewhere the reset observation is
        // the observation of the float64 state.
        if let (Some(reset_obs), Some("float64")) = (&ep.reset_obs, ep.reset_state_dtype.as_deref())
        {
            assert!(
                same_f32(&as_f32(reset_obs), &as_f32(&ep.obs)),
                "{id}/{}: fixture",
                ep.name
            );
        }

        let obs = env
            .set_state(&PhysicalState::Classic {
                state: ep.state.clone(),
            })
            .expect("valid state");
        let want = as_f32(&ep.obs);
        if !same_f32(&obs, &want) {
            failures.push(format!(
                "{id} episode {} initial obs: expected {} got {}",
                ep.name,
                show_f32(&want),
                show_f32(&obs)
            ));
            continue;
        }
        let mut ok = true;
        for t in 0..n {
            let step = match env.step(&action(&ep.actions[t])) {
                Ok(s) => s,
                Err(e) => {
                    failures.push(format!("{id} episode {} step {t}: error {e}", ep.name));
                    ok = false;
                    break;
                }
            };
            checked += 1;
            let want = as_f32(&ep.observations[t]);
            let mut msgs = Vec::new();
            if !same_f32(&step.obs, &want) {
                msgs.push(format!(
                    "obs expected {} got {}",
                    show_f32(&want),
                    show_f32(&step.obs)
                ));
            }
            if step.reward.to_bits() != ep.rewards[t].to_bits() {
                msgs.push(format!(
                    "reward expected {:?} ({:#018x}) got {:?} ({:#018x})",
                    ep.rewards[t],
                    ep.rewards[t].to_bits(),
                    step.reward,
                    step.reward.to_bits()
                ));
            }
            if step.terminated != ep.terminated[t] || step.truncated != ep.truncated[t] {
                msgs.push(format!(
                    "flags (terminated, truncated) expected {:?} got {:?}",
                    (ep.terminated[t], ep.truncated[t]),
                    (step.terminated, step.truncated)
                ));
            }
            if !msgs.is_empty() {
                failures.push(format!(
                    "{id} episode {} step {t} (action {}): {}",
                    ep.name,
                    ep.actions[t],
                    msgs.join("; ")
                ));
                // The trajectories diverge from here: one report per episode.
                ok = false;
                break;
            }
        }
        if ok {
            let PhysicalState::Classic { state } = env.state().unwrap() else {
                panic!("{id}: classic env returned a MuJoCo state");
            };
            let same = state.len() == ep.final_state.len()
                && state
                    .iter()
                    .zip(&ep.final_state)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
            if !same {
                failures.push(format!(
                    "{id} episode {} final state: expected {:?} got {:?}",
                    ep.name, ep.final_state, state
                ));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} mismatches:\n{}",
        failures.len(),
        failures.join("\n")
    );
    checked
}

#[test]
fn mountain_car_matches_gymnasium() {
    assert!(replay("MountainCar-v0") > 500);
}

#[test]
fn mountain_car_continuous_matches_gymnasium() {
    assert!(replay("MountainCarContinuous-v0") > 2000);
}

#[test]
fn cartpole_matches_gymnasium() {
    assert!(replay("CartPole-v1") > 500);
}

#[test]
fn acrobot_matches_gymnasium() {
    assert!(replay("Acrobot-v1") > 500);
}

#[test]
fn pendulum_matches_gymnasium() {
    assert!(replay("Pendulum-v1") > 500);
}

/// The fixtures cover termination, truncation and both ends of each episode kind.
#[test]
fn fixtures_cover_termination_and_truncation() {
    for id in [
        "MountainCar-v0",
        "MountainCarContinuous-v0",
        "CartPole-v1",
        "Acrobot-v1",
    ] {
        let f = load(id);
        assert!(
            f.episodes.iter().any(|e| e.terminated.iter().any(|&t| t)),
            "{id}: no termination"
        );
        assert!(
            f.episodes.iter().any(|e| e.truncated.last() == Some(&true)),
            "{id}: no truncation"
        );
    }
    let f = load("Pendulum-v1");
    assert!(
        f.episodes
            .iter()
            .all(|e| e.truncated.len() == 200 && e.truncated[199])
    );
}
