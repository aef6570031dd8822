//! Reset draws follow Gymnasium's distributions; seeding is reproducible; bad input gives the
//! right `EnvError`; the time limit truncates exactly at the registered step.
//!
//! The generator (ChaCha8) differs from NumPy's PCG64, so the draws are compared by
//! distribution: range, mean, variance, Kolmogorov–Smirnov distance to the uniform, and
//! correlation between components. Fixed seeds make every check deterministic; the tolerances
//! are 5 standard errors (KS: the 0.1% critical value).

use std::f64::consts::PI;

use bco_envs::classic::{Acrobot, CartPole, MountainCar, MountainCarContinuous, Pendulum};
use bco_envs::{Action, Env, EnvError, PhysicalState, Step, TimeLimit, make, registry};

const N: usize = 20_000;

fn state_of(env: &dyn Env) -> Vec<f64> {
    match env.state().unwrap() {
        PhysicalState::Classic { state } => state,
        PhysicalState::Mujoco { qpos, qvel } => qpos.into_iter().chain(qvel).collect(),
        PhysicalState::Replay { .. } => panic!("bco's own envs have a physical state"),
    }
}

/// `N` reset states, the first reseeded, the rest continuing the stream.
fn reset_states(id: &str, seed: u64) -> Vec<Vec<f64>> {
    let mut env = make(id).expect("registered");
    (0..N)
        .map(|i| {
            let obs = env.reset(if i == 0 { Some(seed) } else { None }).unwrap();
            assert_eq!(obs.len(), env.observation_space().flat_dim());
            state_of(&*env)
        })
        .collect()
}

/// Component `k` is uniform on `[low, high)`: range, mean, variance and KS distance.
fn assert_uniform(id: &str, states: &[Vec<f64>], k: usize, low: f64, high: f64) {
    let xs: Vec<f64> = states.iter().map(|s| s[k]).collect();
    let n = xs.len() as f64;
    assert!(
        xs.iter().all(|&x| (low..high).contains(&x)),
        "{id}[{k}]: a draw outside [{low}, {high})"
    );
    let width = high - low;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let (want_mean, want_var) = ((low + high) / 2.0, width * width / 12.0);
    let se_mean = (want_var / n).sqrt();
    // Var(s^2) for a uniform: (mu4 - sigma^4) / n with mu4 = width^4 / 80.
    let se_var = (width.powi(4) * (1.0 / 80.0 - 1.0 / 144.0) / n).sqrt();
    assert!(
        (mean - want_mean).abs() < 5.0 * se_mean,
        "{id}[{k}]: mean {mean}, uniform's {want_mean} (se {se_mean})"
    );
    assert!(
        (var - want_var).abs() < 5.0 * se_var,
        "{id}[{k}]: variance {var}, uniform's {want_var} (se {se_var})"
    );
    let mut sorted = xs.clone();
    sorted.sort_by(f64::total_cmp);
    let ks = sorted
        .iter()
        .enumerate()
        .map(|(i, &x)| {
            let f = (x - low) / width;
            (f - i as f64 / n).abs().max(((i + 1) as f64 / n - f).abs())
        })
        .fold(0.0, f64::max);
    let critical = 1.95 / n.sqrt(); // alpha = 0.001
    assert!(ks < critical, "{id}[{k}]: KS distance {ks} >= {critical}");
    // Both ends of the range are reached (to within a few expected gaps).
    let gap = 10.0 * width / n;
    assert!(
        sorted[0] < low + gap && sorted[sorted.len() - 1] > high - gap,
        "{id}[{k}]: range not covered"
    );
}

/// Components drawn independently: pairwise correlation within 5 standard errors of 0.
fn assert_uncorrelated(id: &str, states: &[Vec<f64>], comps: &[usize]) {
    let n = states.len() as f64;
    let col = |k: usize| -> Vec<f64> { states.iter().map(|s| s[k]).collect() };
    for (i, &a) in comps.iter().enumerate() {
        for &b in &comps[i + 1..] {
            let (x, y) = (col(a), col(b));
            let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
            let cov: f64 = x.iter().zip(&y).map(|(p, q)| (p - mx) * (q - my)).sum();
            let vx: f64 = x.iter().map(|p| (p - mx).powi(2)).sum();
            let vy: f64 = y.iter().map(|q| (q - my).powi(2)).sum();
            let r = cov / (vx * vy).sqrt();
            assert!(r.abs() < 5.0 / n.sqrt(), "{id}: corr({a}, {b}) = {r}");
        }
    }
}

#[test]
fn mountain_car_reset_distribution() {
    for id in ["MountainCar-v0", "MountainCarContinuous-v0"] {
        let states = reset_states(id, 11);
        assert_uniform(id, &states, 0, -0.6, -0.4);
        assert!(
            states.iter().all(|s| s[1].to_bits() == 0.0f64.to_bits()),
            "{id}: velocity not 0"
        );
    }
}

#[test]
fn cartpole_reset_distribution() {
    let id = "CartPole-v1";
    let states = reset_states(id, 12);
    for k in 0..4 {
        assert_uniform(id, &states, k, -0.05, 0.05);
    }
    assert_uncorrelated(id, &states, &[0, 1, 2, 3]);
}

#[test]
fn acrobot_reset_distribution() {
    let id = "Acrobot-v1";
    let states = reset_states(id, 13);
    for k in 0..4 {
        // Gymnasium casts the uniform draw to float32.
        assert!(
            states.iter().all(|s| f64::from(s[k] as f32) == s[k]),
            "{id}[{k}]: not float32"
        );
        // The float32 cast can round a draw to f32(±0.1), just outside ±0.1.
        let (low, high) = (f64::from(-0.1f32), f64::from(0.1f32).next_up());
        assert_uniform(id, &states, k, low, high);
    }
    assert_uncorrelated(id, &states, &[0, 1, 2, 3]);
}

#[test]
fn pendulum_reset_distribution() {
    let id = "Pendulum-v1";
    let states = reset_states(id, 14);
    assert_uniform(id, &states, 0, -PI, PI);
    assert_uniform(id, &states, 1, -1.0, 1.0);
    assert_uncorrelated(id, &states, &[0, 1]);
}

#[test]
fn reset_observation_is_the_state_observed() {
    for spec in registry() {
        let mut env = spec.make().unwrap();
        for seed in 0..20 {
            let obs = env.reset(Some(seed)).unwrap();
            let again = env
                .set_state(&env.state().unwrap())
                .expect("own state is valid");
            if spec.id == "Acrobot-v1" {
                // Reset observes a float32 state with NumPy's float32 cos/sin, set_state a float64
                // state with libm's: equal to within an ulp.
                assert!(
                    obs.iter().zip(&again).all(|(a, b)| (a - b).abs() <= 1.2e-7),
                    "{}",
                    spec.id
                );
            } else {
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&obs), bits(&again), "{}", spec.id);
            }
        }
    }
}

#[test]
fn same_seed_same_observation_and_none_continues() {
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for spec in registry() {
        let (mut a, mut b) = (spec.make().unwrap(), spec.make().unwrap());
        let first = bits(&a.reset(Some(42)).unwrap());
        assert_eq!(
            first,
            bits(&b.reset(Some(42)).unwrap()),
            "{}: same seed",
            spec.id
        );
        assert_ne!(
            first,
            bits(&b.reset(Some(43)).unwrap()),
            "{}: different seeds",
            spec.id
        );

        // `None` continues the stream: the second draw after seeding, not a repeat of the first.
        a.reset(Some(7)).unwrap();
        let next = bits(&a.reset(None).unwrap());
        let mut c = spec.make().unwrap();
        assert_eq!(
            bits(&c.reset(Some(7)).unwrap()),
            bits(&spec.make().unwrap().reset(Some(7)).unwrap())
        );
        assert_eq!(
            next,
            bits(&c.reset(None).unwrap()),
            "{}: None continues the seeded stream",
            spec.id
        );
        assert_ne!(
            next,
            bits(&spec.make().unwrap().reset(Some(7)).unwrap()),
            "{}: None reseeded",
            spec.id
        );

        // Stepping does not consume the generator (no torque noise etc.).
        let mut d = spec.make().unwrap();
        d.reset(Some(7)).unwrap();
        let action = d.action_space().sample(&mut bco_envs::seeded_rng(1));
        d.step(&action).expect("valid action");
        assert_eq!(
            next,
            bits(&d.reset(None).unwrap()),
            "{}: step drew from the generator",
            spec.id
        );

        // Never seeded: as if seeded with 0.
        assert_eq!(
            bits(&spec.make().unwrap().reset(None).unwrap()),
            bits(&spec.make().unwrap().reset(Some(0)).unwrap()),
            "{}: default seed",
            spec.id
        );
    }
}

fn step_err(env: &mut dyn Env, action: Action) -> EnvError {
    match env.step(&action) {
        Ok(step) => panic!("{}: {action:?} accepted: {step:?}", env.id()),
        Err(e) => e,
    }
}

#[test]
fn bad_actions_are_errors_and_leave_the_state() {
    let mut env = make("MountainCar-v0").expect("registered");
    env.reset(Some(0)).unwrap();
    let before = state_of(&*env);
    assert_eq!(
        step_err(&mut *env, Action::Discrete(3)),
        EnvError::ActionOutOfRange { n: 3, got: 3 }
    );
    assert_eq!(
        step_err(&mut *env, Action::Continuous(vec![1.0])),
        EnvError::WrongActionKind {
            env: "MountainCar-v0".into(),
            expected: "discrete",
            got: "continuous"
        }
    );
    assert_eq!(
        state_of(&*env),
        before,
        "a rejected action changed the state"
    );

    let mut env = make("CartPole-v1").expect("registered");
    env.reset(Some(0)).unwrap();
    assert_eq!(
        step_err(&mut *env, Action::Discrete(2)),
        EnvError::ActionOutOfRange { n: 2, got: 2 }
    );

    for id in ["Pendulum-v1", "MountainCarContinuous-v0"] {
        let mut env = make(id).expect("registered");
        env.reset(Some(0)).unwrap();
        let before = state_of(&*env);
        for wrong in [vec![], vec![0.0, 0.0]] {
            let got = wrong.len();
            assert_eq!(
                step_err(&mut *env, Action::Continuous(wrong)),
                EnvError::WrongActionDim {
                    env: id.into(),
                    expected: 1,
                    got
                }
            );
        }
        assert_eq!(
            step_err(&mut *env, Action::Discrete(0)),
            EnvError::WrongActionKind {
                env: id.into(),
                expected: "continuous",
                got: "discrete"
            }
        );
        assert_eq!(
            state_of(&*env),
            before,
            "{id}: a rejected action changed the state"
        );
        // Out-of-bound values are not errors: the env clips them as Gymnasium's does.
        for x in [-1e6, 1e6, f32::MAX] {
            let step = env.step(&Action::Continuous(vec![x])).expect("clipped");
            assert!(step.obs.iter().all(|v| v.is_finite()));
        }
    }
}

#[test]
fn bad_states_are_errors() {
    let cases: [(&str, usize, &str); 5] = [
        ("MountainCar-v0", 2, "[position, velocity]"),
        ("MountainCarContinuous-v0", 2, "[position, velocity]"),
        ("CartPole-v1", 4, "[x, x_dot, theta, theta_dot]"),
        ("Acrobot-v1", 4, "[theta1, theta2, dtheta1, dtheta2]"),
        ("Pendulum-v1", 2, "[th, thdot]"),
    ];
    for (id, expected, layout) in cases {
        let mut env = make(id).expect("registered");
        env.reset(Some(0)).unwrap();
        let before = state_of(&*env);
        for got in [0, expected - 1, expected + 1] {
            let err = env
                .set_state(&PhysicalState::Classic {
                    state: vec![0.0; got],
                })
                .expect_err("wrong length accepted");
            assert_eq!(
                err,
                EnvError::WrongStateLength {
                    env: id.into(),
                    expected,
                    got,
                    layout
                }
            );
        }
        let err = env
            .set_state(&PhysicalState::Mujoco {
                qpos: vec![0.0; expected],
                qvel: vec![],
            })
            .expect_err("MuJoCo state accepted");
        assert!(
            matches!(err, EnvError::WrongStateKind { .. }),
            "{id}: {err:?}"
        );
        assert_eq!(
            state_of(&*env),
            before,
            "{id}: a rejected state changed the env"
        );
        // The state round-trips through JSON as `{"state": [...]}`.
        let json = serde_json::to_string(&env.state().unwrap()).expect("serializes");
        assert!(json.starts_with("{\"state\":["), "{json}");
        let back: PhysicalState = serde_json::from_str(&json).expect("parses");
        assert_eq!(back, env.state().unwrap());
    }
}

#[test]
fn step_before_reset_is_an_error() {
    for spec in registry() {
        let mut env = spec.make().unwrap();
        let action = env.action_space().sample(&mut bco_envs::seeded_rng(0));
        assert_eq!(
            step_err(&mut *env, action.clone()),
            EnvError::ResetNeeded {
                env: spec.id.into()
            }
        );
        // The bare env refuses too, and reports an empty state.
        let mut bare = spec.make_unlimited().unwrap().unwrap();
        assert_eq!(
            step_err(&mut *bare, action.clone()),
            EnvError::ResetNeeded {
                env: spec.id.into()
            }
        );
        assert_eq!(state_of(&*bare), Vec::<f64>::new());
        // set_state counts as a start.
        let mut env = spec.make().unwrap();
        let mut donor = spec.make().unwrap();
        donor.reset(Some(1)).unwrap();
        env.set_state(&donor.state().unwrap()).expect("valid");
        env.step(&action).expect("stepping after set_state");
    }
}

/// A valid action that never errs: the first of a discrete space, zeros for a box.
fn fixed_action(env: &dyn Env) -> Action {
    match env.action_space().n() {
        Some(_) => Action::Discrete(0),
        None => Action::Continuous(vec![0.0; env.action_space().flat_dim()]),
    }
}

#[test]
fn truncation_exactly_at_the_registered_limit() {
    let limits = [
        ("CartPole-v1", 500),
        ("MountainCar-v0", 200),
        ("MountainCarContinuous-v0", 999),
        ("Pendulum-v1", 200),
        ("Acrobot-v1", 500),
    ];
    for (id, limit) in limits {
        let mut env = make(id).expect("registered");
        assert_eq!(env.max_episode_steps(), Some(limit));
        let action = fixed_action(&*env);
        for episode in 0..2 {
            // Episode 0 starts from reset, episode 1 from set_state: both restart the count.
            if episode == 0 {
                env.reset(Some(3)).unwrap();
            } else {
                let s = env.state().unwrap();
                env.set_state(&s).expect("own state");
            }
            for t in 1..limit {
                let step = env.step(&action).expect("valid");
                assert!(!step.truncated, "{id}: truncated early at step {t}");
            }
            let last = env.step(&action).expect("valid");
            assert!(last.truncated, "{id}: not truncated at step {limit}");
        }
    }
}

#[test]
fn terminated_and_truncated_together() {
    // CartPole pushed right falls early and stays terminated; Gymnasium keeps stepping (it only
    // warns), rewarding 0.0 after the terminating step, and the time limit still truncates.
    let mut env = make("CartPole-v1").expect("registered");
    env.reset(Some(0)).unwrap();
    let steps: Vec<Step> = (0..500)
        .map(|_| env.step(&Action::Discrete(1)).expect("valid"))
        .collect();
    let first = steps
        .iter()
        .position(|s| s.terminated)
        .expect("the pole falls");
    assert_eq!(steps[first].reward, 1.0);
    assert!(
        steps[..first]
            .iter()
            .all(|s| s.reward == 1.0 && !s.terminated)
    );
    assert!(steps[first + 1..].iter().all(|s| s.reward == 0.0));
    let last = &steps[499];
    assert!(last.terminated && last.truncated, "{last:?}");
    // A reset forgets the termination.
    env.reset(Some(0)).unwrap();
    assert_eq!(env.step(&Action::Discrete(1)).expect("valid").reward, 1.0);

    // Reaching the goal on the limit's last step sets both flags.
    let mut env = TimeLimit::new(MountainCar::new(), 1);
    env.set_state(&PhysicalState::Classic {
        state: vec![0.5, 0.01],
    })
    .expect("valid");
    let step = env.step(&Action::Discrete(2)).expect("valid");
    assert!(step.terminated && step.truncated, "{step:?}");
}

#[test]
fn bare_envs_have_gymnasium_ids() {
    let envs: [Box<dyn Env>; 5] = [
        Box::new(MountainCar::new()),
        Box::new(MountainCarContinuous::new()),
        Box::new(CartPole::new()),
        Box::new(Acrobot::new()),
        Box::new(Pendulum::new()),
    ];
    for env in envs {
        let spec = bco_envs::spec(env.id()).expect("registered id");
        assert_eq!(spec.make_unlimited().unwrap().unwrap().id(), env.id());
        assert_eq!(
            env.max_episode_steps(),
            None,
            "bare envs have no time limit"
        );
    }
}
