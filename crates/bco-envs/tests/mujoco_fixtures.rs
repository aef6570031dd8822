//! Replays Gymnasium 1.4 MuJoCo episodes recorded by `tools/record_mujoco_fixtures.py` and
//! demands the same observations, float64 rewards and flags, bit for bit, over whole episodes.
//!
//! Gymnasium's MuJoCo observations are float64 and ours float32: the float32 observations are
//! compared with the recorded float64 ones cast to float32, and the exact float64 state
//! (`state()`) with the recorded `[x_position] + obs[..nq - 1]` and `obs[nq - 1..]`.
//!
//! Needs `tools/setup_mujoco.sh` (the library and the model XMLs) and
//! `cargo test -p bco-envs --features mujoco`.
#![cfg(feature = "mujoco")]

use std::path::PathBuf;

use bco_envs::{Action, Env, PhysicalState, Space, make};
use serde::Deserialize;

#[derive(Deserialize)]
struct Fixture {
    env_id: String,
    gymnasium: String,
    mujoco: String,
    max_episode_steps: usize,
    observation_space: BoxJson,
    action_space: BoxJson,
    episodes: Vec<Episode>,
}

/// A Box; bounds as float32 bit patterns (JSON has no infinity).
#[derive(Deserialize)]
struct BoxJson {
    shape: Vec<usize>,
    low_bits: Vec<u32>,
    high_bits: Vec<u32>,
}

impl BoxJson {
    fn to_space(&self) -> Space {
        Space::Box {
            low: self.low_bits.iter().map(|&b| f32::from_bits(b)).collect(),
            high: self.high_bits.iter().map(|&b| f32::from_bits(b)).collect(),
            shape: self.shape.clone(),
        }
    }
}

#[derive(Deserialize)]
struct Episode {
    name: String,
    qpos: Vec<f64>,
    qvel: Vec<f64>,
    obs: Vec<f64>,
    actions: Vec<Vec<f32>>,
    observations: Vec<Vec<f64>>,
    rewards: Vec<f64>,
    x_positions: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    final_qpos: Vec<f64>,
    final_qvel: Vec<f64>,
}

fn load(id: &str) -> Fixture {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(format!("{id}.json"));
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("bad fixture {}: {e}", path.display()))
}

fn as_f32(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

fn same_f32(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn same_f64(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn same_space(a: &Space, b: &Space) -> bool {
    match (a, b) {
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

fn mujoco_state(env: &dyn Env) -> (Vec<f64>, Vec<f64>) {
    match env.state() {
        PhysicalState::Mujoco { qpos, qvel } => (qpos, qvel),
        PhysicalState::Classic { .. } => panic!("{}: a classic state", env.id()),
    }
}

/// Replays every episode of `id`; returns the number of steps checked.
fn replay(id: &str) -> usize {
    let fixture = load(id);
    assert_eq!(fixture.env_id, id);
    assert!(
        fixture.gymnasium.starts_with("1.4"),
        "Gymnasium {}",
        fixture.gymnasium
    );
    assert_eq!(fixture.mujoco, "3.17.0");
    let mut failures = Vec::new();
    let mut checked = 0;
    for ep in &fixture.episodes {
        let mut env = make(id).expect("registered, and tools/setup_mujoco.sh was run");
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
            [
                ep.observations.len(),
                ep.rewards.len(),
                ep.x_positions.len(),
                ep.terminated.len(),
                ep.truncated.len()
            ]
            .iter()
            .all(|&l| l == n),
            "{id}/{}: ragged fixture",
            ep.name
        );
        let nq = ep.qpos.len();
        let obs = env
            .set_state(&PhysicalState::Mujoco {
                qpos: ep.qpos.clone(),
                qvel: ep.qvel.clone(),
            })
            .expect("valid state");
        if !same_f32(&obs, &as_f32(&ep.obs)) {
            failures.push(format!(
                "{id}/{} initial obs: expected {:?} got {obs:?}",
                ep.name, ep.obs
            ));
            continue;
        }
        let mut ok = true;
        for t in 0..n {
            let step = match env.step(&Action::Continuous(ep.actions[t].clone())) {
                Ok(s) => s,
                Err(e) => {
                    failures.push(format!("{id}/{} step {t}: error {e}", ep.name));
                    ok = false;
                    break;
                }
            };
            checked += 1;
            let want = &ep.observations[t];
            let (qpos, qvel) = mujoco_state(&*env);
            let mut want_qpos = vec![ep.x_positions[t]];
            want_qpos.extend_from_slice(&want[..nq - 1]);
            let mut msgs = Vec::new();
            if !same_f32(&step.obs, &as_f32(want)) {
                msgs.push(format!(
                    "obs expected {:?} got {:?}",
                    as_f32(want),
                    step.obs
                ));
            }
            if !same_f64(&qpos, &want_qpos) || !same_f64(&qvel, &want[nq - 1..]) {
                msgs.push(format!(
                    "state expected qpos {want_qpos:?} qvel {:?}, got qpos {qpos:?} qvel {qvel:?}",
                    &want[nq - 1..]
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
                    "{id}/{} step {t} (action {:?}): {}",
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
            let (qpos, qvel) = mujoco_state(&*env);
            if !same_f64(&qpos, &ep.final_qpos) || !same_f64(&qvel, &ep.final_qvel) {
                failures.push(format!("{id}/{} final state differs", ep.name));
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
fn half_cheetah_matches_gymnasium() {
    assert!(replay("HalfCheetah-v5") >= 1150);
}

#[test]
fn half_cheetah_fixture_reaches_the_time_limit() {
    let f = load("HalfCheetah-v5");
    assert!(
        f.episodes
            .iter()
            .any(|e| e.truncated.len() == 1000 && e.truncated[999])
    );
}

/// Reset: noise of the right size around the initial pose, reproducible from its seed.
#[test]
fn half_cheetah_reset_is_seeded_and_small() {
    let mut env = make("HalfCheetah-v5").unwrap();
    let a = env.reset(Some(3));
    let b = env.reset(Some(3));
    let c = env.reset(None);
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert_eq!(a.len(), 17);
    let (qpos, _) = mujoco_state(&*env);
    assert!(qpos.iter().all(|q| q.abs() <= 0.1), "{qpos:?}");
}

#[test]
fn half_cheetah_state_errors() {
    let mut env = make("HalfCheetah-v5").unwrap();
    assert!(env.step(&Action::Continuous(vec![0.0; 6])).is_err());
    env.reset(Some(0));
    assert!(env.step(&Action::Continuous(vec![0.0; 5])).is_err());
    let bad = PhysicalState::Mujoco {
        qpos: vec![0.0; 8],
        qvel: vec![0.0; 9],
    };
    assert!(env.set_state(&bad).is_err());
    let classic = PhysicalState::Classic { state: vec![0.0] };
    assert!(env.set_state(&classic).is_err());
}
