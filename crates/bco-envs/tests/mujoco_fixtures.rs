//! Replays Gymnasium 1.4 MuJoCo episodes recorded by `tools/record_mujoco_fixtures.py` and
//! demands the same observations, float64 rewards and flags, bit for bit, over whole episodes.
//!
//! Gymnasium's MuJoCo observations are float64 and ours float32: the float32 observations are
//! compared with the recorded float64 ones cast to float32, and the exact float64 state
//! (`state()`) with the recorded `[x_position] + obs[..nq - 1]` and `obs[nq - 1..][..nv]`
//! (Ant, which leaves out x and y: `[x_position, y_position] + obs[..nq - 2]`; Hopper and
//! Walker2d, which clip the observed qvel: the recorded per-step `qvels`).
//!
//! `obs_f64()` must be the recorded float64 observation itself, bit for bit.
//!
//! Each step's `info` (and, after `set_state`, the reset's `info`) must have Gymnasium's keys
//! in Gymnasium's order, each value's Python type and its value, bit for bit.
//!
//! Needs `tools/setup_mujoco.sh` (the library and the model XMLs) and
//! `cargo test -p bco-envs --features mujoco`.
#![cfg(feature = "mujoco")]

use std::path::PathBuf;

use bco_envs::{Action, Env, Info, InfoKind, PhysicalState, Space, make};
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
    /// Ant: `qpos[1]` per step (its observation leaves out x and y).
    #[serde(default)]
    y_positions: Vec<f64>,
    /// Hopper, Walker2d: the unclipped `qvel` per step.
    #[serde(default)]
    qvels: Vec<Vec<f64>>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    final_qpos: Vec<f64>,
    final_qvel: Vec<f64>,
    /// A step's info: its keys, each value's Python type, and per step the values.
    info_keys: Vec<String>,
    info_kinds: Vec<String>,
    infos: Vec<Vec<f64>>,
    /// `_get_reset_info()` at the episode's start.
    reset_info_keys: Vec<String>,
    reset_info_kinds: Vec<String>,
    reset_info: Vec<f64>,
}

fn kind_name(kind: InfoKind) -> &'static str {
    match kind {
        InfoKind::Float64 => "float64",
        InfoKind::Float32 => "float32",
        InfoKind::Float => "float",
    }
}

/// Where `info` differs from Gymnasium's recorded `keys`, `kinds` and `values`, if it does.
fn info_mismatch(info: &Info, keys: &[String], kinds: &[String], values: &[f64]) -> Option<String> {
    let got_keys: Vec<&str> = info.iter().map(|i| i.key).collect();
    let got_kinds: Vec<&str> = info.iter().map(|i| kind_name(i.kind)).collect();
    let got: Vec<f64> = info.iter().map(|i| i.value).collect();
    if got_keys != keys || got_kinds != kinds {
        return Some(format!(
            "info keys {got_keys:?} of types {got_kinds:?}, Gymnasium has {keys:?} of {kinds:?}"
        ));
    }
    if info
        .iter()
        .any(|i| i.kind == InfoKind::Float32 && f64::from(i.value as f32) != i.value)
    {
        return Some(format!("a float32 info value is not a float32: {info:?}"));
    }
    (!same_f64(&got, values)).then(|| format!("info values {got:?}, Gymnasium has {values:?}"))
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
    match env.state().unwrap() {
        PhysicalState::Mujoco { qpos, qvel } => (qpos, qvel),
        other => panic!("{}: not a MuJoCo state: {other:?}", env.id()),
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
                ep.infos.len(),
                ep.terminated.len(),
                ep.truncated.len()
            ]
            .iter()
            .all(|&l| l == n),
            "{id}/{}: ragged fixture",
            ep.name
        );
        let (nq, nv) = (ep.qpos.len(), ep.qvel.len());
        assert!(ep.y_positions.is_empty() || ep.y_positions.len() == n);
        assert!(ep.qvels.is_empty() || ep.qvels.len() == n);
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
        if !env.obs_f64().is_some_and(|o| same_f64(&o, &ep.obs)) {
            failures.push(format!("{id}/{} initial float64 obs differs", ep.name));
            continue;
        }
        if let Some(m) = info_mismatch(
            &env.info(),
            &ep.reset_info_keys,
            &ep.reset_info_kinds,
            &ep.reset_info,
        ) {
            failures.push(format!("{id}/{} reset info: {m}", ep.name));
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
            want_qpos.extend(ep.y_positions.get(t));
            let skipped = want_qpos.len();
            want_qpos.extend_from_slice(&want[..nq - skipped]);
            let want_qvel = match ep.qvels.get(t) {
                Some(v) => &v[..],
                None => &want[nq - skipped..][..nv],
            };
            let mut msgs = Vec::new();
            if !env.obs_f64().is_some_and(|o| same_f64(&o, want)) {
                msgs.push(format!(
                    "float64 obs expected {want:?} got {:?}",
                    env.obs_f64()
                ));
            }
            if !same_f32(&step.obs, &as_f32(want)) {
                msgs.push(format!(
                    "obs expected {:?} got {:?}",
                    as_f32(want),
                    step.obs
                ));
            }
            if !same_f64(&qpos, &want_qpos) || !same_f64(&qvel, want_qvel) {
                msgs.push(format!(
                    "state expected qpos {want_qpos:?} qvel {want_qvel:?}, got qpos {qpos:?} qvel {qvel:?}"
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
            if let Some(m) = info_mismatch(&env.info(), &ep.info_keys, &ep.info_kinds, &ep.infos[t])
            {
                msgs.push(m);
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
    let a = env.reset(Some(3)).unwrap();
    let b = env.reset(Some(3)).unwrap();
    let c = env.reset(None).unwrap();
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
    env.reset(Some(0)).unwrap();
    assert!(env.step(&Action::Continuous(vec![0.0; 5])).is_err());
    let bad = PhysicalState::Mujoco {
        qpos: vec![0.0; 8],
        qvel: vec![0.0; 9],
    };
    assert!(env.set_state(&bad).is_err());
    let classic = PhysicalState::Classic { state: vec![0.0] };
    assert!(env.set_state(&classic).is_err());
}

#[test]
fn ant_matches_gymnasium() {
    assert!(replay("Ant-v5") >= 370);
}

/// Both ends of Ant's episodes: falling out of the healthy z range, and a long run.
#[test]
fn ant_fixture_terminates_and_reaches_the_time_limit() {
    let f = load("Ant-v5");
    assert!(
        f.episodes
            .iter()
            .filter(|e| e.terminated.last() == Some(&true))
            .count()
            >= 2
    );
    assert!(f.episodes.iter().any(|e| e.actions.len() == 1000
        && e.truncated.last() == Some(&true)
        && !e.terminated.contains(&true)));
    for e in &f.episodes {
        // Only the last step may terminate (the replay checks the flags too).
        assert!(!e.terminated[..e.terminated.len() - 1].contains(&true));
    }
}

#[test]
fn hopper_matches_gymnasium() {
    assert!(replay("Hopper-v5") >= 100);
}

#[test]
fn walker2d_matches_gymnasium() {
    assert!(replay("Walker2d-v5") >= 150);
}

/// Hopper and Walker2d fixtures: each episode ends by termination, and some observed
/// velocities are clipped at 10 (where `qvels` and the observation differ).
#[test]
fn planar_fixtures_terminate_and_clip() {
    for id in ["Hopper-v5", "Walker2d-v5"] {
        let f = load(id);
        let nq = f.episodes[0].qpos.len();
        assert!(
            f.episodes
                .iter()
                .any(|e| e.terminated.last() == Some(&true)),
            "{id}"
        );
        let clipped = f.episodes.iter().any(|e| {
            e.observations
                .iter()
                .zip(&e.qvels)
                .any(|(o, v)| o[nq - 1..].iter().zip(v).any(|(a, b)| a != b))
        });
        assert!(clipped, "{id}: no clipped velocity");
    }
}

/// Reset noise: Ant's `U(-0.1, 0.1)` on qpos around its initial pose (torso at z 0.75, the
/// identity quaternion); Hopper's and Walker2d's `U(-5e-3, 5e-3)` on both qpos and qvel.
#[test]
fn reset_noise_sizes() {
    let mut env = make("Ant-v5").unwrap();
    let obs = env.reset(Some(5)).unwrap();
    assert_eq!(obs.len(), 105);
    assert_eq!(obs, env.reset(Some(5)).unwrap());
    let (qpos, _) = mujoco_state(&*env);
    assert!(
        (qpos[2] - 0.75).abs() <= 0.1 && (qpos[3] - 1.0).abs() <= 0.1,
        "{qpos:?}"
    );
    // The observed contact forces are zero right after a reset (`mj_forward` leaves
    // `cfrc_ext` as `mj_resetData` zeroed it).
    assert!(obs[27..].iter().all(|&f| f == 0.0));
    for (id, obs_len) in [("Hopper-v5", 11), ("Walker2d-v5", 17)] {
        let mut env = make(id).unwrap();
        let obs = env.reset(Some(7)).unwrap();
        assert_eq!(obs.len(), obs_len);
        assert_eq!(obs, env.reset(Some(7)).unwrap());
        let (_, qvel) = mujoco_state(&*env);
        assert!(qvel.iter().all(|v| v.abs() <= 5e-3), "{id}: {qvel:?}");
        assert!(
            env.step(&Action::Continuous(vec![0.0; obs_len / 2 - 2]))
                .is_ok()
        );
    }
}
