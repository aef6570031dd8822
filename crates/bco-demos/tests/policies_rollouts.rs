//! Behaviour of the experts, the epsilon-expert and parallel rollouts.

use bco_demos::policy::{ActionNoise, EpsilonExpert, NoiseError};
use bco_demos::rollout::{ReturnStats, episode_seeds};
use bco_demos::{
    Policy, RandomPolicy, RolloutConfig, ScriptedMountainCar, collect_episodes, evaluate,
};
use bco_envs::{Action, Space, make, seeded_rng, spec};

fn scripted(env: &str) -> ScriptedMountainCar {
    let space = make(env).unwrap().action_space().clone();
    ScriptedMountainCar::new(&space).unwrap()
}

#[test]
fn scripted_mountain_car_expert_reaches_about_minus_120() {
    let spec = spec("MountainCar-v0").unwrap();
    let stats = evaluate(
        || spec.make(),
        &scripted(spec.id),
        &RolloutConfig::new(200, 3),
        &|_| {},
    )
    .unwrap();
    assert!(
        (-130.0..=-100.0).contains(&stats.mean),
        "scripted expert mean return {} not near -120",
        stats.mean
    );
    // Every episode reaches the goal before the time limit.
    assert!(
        stats.min > -200.0,
        "an episode timed out: min {}",
        stats.min
    );
}

#[test]
fn random_policy_on_mountain_car_never_reaches_the_goal() {
    let spec = spec("MountainCar-v0").unwrap();
    let policy = RandomPolicy::new(spec.make().unwrap().action_space().clone());
    let stats = evaluate(|| spec.make(), &policy, &RolloutConfig::new(50, 0), &|_| {}).unwrap();
    assert_eq!(stats.mean, -200.0);
    assert_eq!(stats.steps, 50 * 200);
}

#[test]
fn rollouts_are_identical_whatever_the_thread_count() {
    let spec = spec("CartPole-v1").unwrap();
    let policy = RandomPolicy::new(spec.make().unwrap().action_space().clone());
    let run = |threads| {
        let config = RolloutConfig::new(64, 11);
        bco_demos::threads::install(Some(threads), || {
            collect_episodes(|| spec.make(), &policy, &config, &|_| {})
        })
        .unwrap()
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(3));
    // Different seeds give different data; episodes differ from each other.
    let other = {
        let config = RolloutConfig::new(64, 12);
        collect_episodes(|| spec.make(), &policy, &config, &|_| {}).unwrap()
    };
    assert_ne!(one, other);
    assert_ne!(one[0].observations, one[1].observations);
}

#[test]
fn recorded_episodes_have_gymnasium_shapes_and_replay_exactly() {
    let spec = spec("MountainCar-v0").unwrap();
    let eps = collect_episodes(
        || spec.make(),
        &scripted(spec.id),
        &RolloutConfig::new(4, 5),
        &|_| {},
    )
    .unwrap();
    for e in &eps {
        let t = e.len();
        assert_eq!(e.observations.len(), (t + 1) * 2);
        assert_eq!(e.actions.as_ref().unwrap().len(), t);
        assert_eq!(e.terminations.len(), t);
        assert!(e.terminations[t - 1] || e.truncations[t - 1]);
        assert!(e.terminations[..t - 1].iter().all(|x| !x));
        // Re-running the recorded actions from the recorded seed gives the same observations.
        let mut env = spec.make().unwrap();
        let first = env.reset(e.seed).unwrap();
        assert_eq!(first, e.observation(0, 2));
        let actions = e.actions.as_ref().unwrap();
        for s in 0..t {
            let step = env.step(&actions.get(s)).unwrap();
            assert_eq!(step.obs, e.observation(s + 1, 2));
            assert_eq!(step.reward, e.rewards[s]);
        }
    }
}

#[test]
fn epsilon_expert_takes_another_action_with_probability_epsilon() {
    let space = Space::Discrete { n: 3 };
    let noisy =
        EpsilonExpert::new(scripted("MountainCar-v0"), ActionNoise::Epsilon(0.2), space).unwrap();
    let mut rng = seeded_rng(1);
    let obs = [-0.5f32, 0.01]; // the expert pushes right (2)
    let n = 50_000;
    let mut counts = [0usize; 3];
    for _ in 0..n {
        counts[noisy.act(&obs, &mut rng).as_discrete().unwrap()] += 1;
    }
    let changed = (counts[0] + counts[1]) as f64 / n as f64;
    assert!((changed - 0.2).abs() < 0.01, "changed fraction {changed}");
    // The replacement is uniform over the *other* actions.
    let ratio = counts[0] as f64 / counts[1] as f64;
    assert!(
        (ratio - 1.0).abs() < 0.1,
        "other actions not uniform: {counts:?}"
    );
}

#[test]
fn epsilon_zero_is_the_expert() {
    let noisy = EpsilonExpert::new(
        scripted("MountainCar-v0"),
        ActionNoise::Epsilon(0.0),
        Space::Discrete { n: 3 },
    )
    .unwrap();
    let mut rng = seeded_rng(2);
    for v in [-0.02f32, 0.0, 0.03] {
        let expected = scripted("MountainCar-v0").act(&[-0.5, v], &mut rng);
        for _ in 0..100 {
            assert_eq!(noisy.act(&[-0.5, v], &mut rng), expected);
        }
    }
}

#[test]
fn gaussian_noise_has_the_given_variance_and_is_clipped() {
    let space = make("MountainCarContinuous-v0")
        .unwrap()
        .action_space()
        .clone();
    let expert = scripted("MountainCarContinuous-v0");
    let noisy =
        EpsilonExpert::new(expert, ActionNoise::Gaussian { variance: 0.04 }, space).unwrap();
    let mut rng = seeded_rng(3);
    // Left push (-1) sits on the bound: half the noise is clipped away.
    let xs: Vec<f64> = (0..40_000)
        .map(|_| noisy.act(&[-0.5, -0.01], &mut rng).as_continuous().unwrap()[0] as f64)
        .collect();
    assert!(xs.iter().all(|&x| (-1.0..=1.0).contains(&x)));
    let at_bound = xs.iter().filter(|&&x| x == -1.0).count() as f64 / xs.len() as f64;
    assert!((at_bound - 0.5).abs() < 0.02, "fraction clipped {at_bound}");
    // Above the bound the noise is the upper half of N(0, 0.04): mean 0.2 * sqrt(2/pi).
    let above: Vec<f64> = xs.iter().filter(|&&x| x > -1.0).map(|x| x + 1.0).collect();
    let mean = above.iter().sum::<f64>() / above.len() as f64;
    let expected = 0.2 * (2.0 / std::f64::consts::PI).sqrt();
    assert!(
        (mean - expected).abs() < 0.005,
        "half-normal mean {mean} vs {expected}"
    );
    let second = above.iter().map(|x| x * x).sum::<f64>() / above.len() as f64;
    assert!((second - 0.04).abs() < 0.002, "variance {second}");
}

#[test]
fn noise_of_the_wrong_kind_or_range_is_refused() {
    let disc = Space::Discrete { n: 3 };
    let cont = Space::uniform_box(-1.0, 1.0, 1);
    let e = scripted("MountainCar-v0");
    assert_eq!(
        EpsilonExpert::new(e.clone(), ActionNoise::Epsilon(1.5), disc.clone()).unwrap_err(),
        NoiseError::Epsilon(1.5)
    );
    assert!(matches!(
        EpsilonExpert::new(e.clone(), ActionNoise::Gaussian { variance: 0.04 }, disc).unwrap_err(),
        NoiseError::WrongSpace { .. }
    ));
    assert!(matches!(
        EpsilonExpert::new(e.clone(), ActionNoise::Epsilon(0.1), cont.clone()).unwrap_err(),
        NoiseError::WrongSpace { .. }
    ));
    assert_eq!(
        EpsilonExpert::new(e, ActionNoise::Gaussian { variance: -1.0 }, cont).unwrap_err(),
        NoiseError::Variance(-1.0)
    );
}

#[test]
fn random_policy_samples_every_action_uniformly() {
    let policy = RandomPolicy::new(Space::Discrete { n: 3 });
    let mut rng = seeded_rng(4);
    let mut counts = [0usize; 3];
    for _ in 0..30_000 {
        counts[policy.act(&[0.0], &mut rng).as_discrete().unwrap()] += 1;
    }
    for c in counts {
        assert!((c as f64 / 10_000.0 - 1.0).abs() < 0.05, "{counts:?}");
    }
    let policy = RandomPolicy::new(Space::boxed(vec![-2.0, 0.0], vec![2.0, 1.0]));
    for _ in 0..1000 {
        let Action::Continuous(a) = policy.act(&[0.0], &mut rng) else {
            panic!()
        };
        assert!((-2.0..=2.0).contains(&a[0]) && (0.0..=1.0).contains(&a[1]));
    }
}

#[test]
fn episode_seeds_are_distinct_and_stable() {
    let (a, _) = episode_seeds(0, 0);
    let (b, _) = episode_seeds(0, 1);
    let (c, _) = episode_seeds(1, 0);
    assert_ne!(a, b);
    assert_ne!(a, c);
    assert_eq!(episode_seeds(0, 0).0, a);
}

#[test]
fn return_stats_use_the_population_std() {
    let s = ReturnStats::from_returns(&[1.0, 3.0]);
    assert_eq!((s.mean, s.std, s.min, s.max), (2.0, 1.0, 1.0, 3.0));
}

/// Noise out of range is refused where the options are read (a config, a flag), naming the
/// value, not later when the first action is drawn.
#[test]
fn noise_options_out_of_range_are_refused_when_read() {
    let nan = ActionNoise::from_options(None, Some(f64::NAN)).expect_err("NaN variance");
    assert!(
        matches!(nan, NoiseError::Variance(v) if v.is_nan()),
        "{nan}"
    );
    assert!(nan.to_string().contains("finite"), "{nan}");
    for v in [-0.1, f64::INFINITY] {
        assert_eq!(
            ActionNoise::from_options(None, Some(v)),
            Err(NoiseError::Variance(v))
        );
    }
    for e in [-0.01, 1.5, f64::NAN] {
        let err = ActionNoise::from_options(Some(e), None).expect_err("epsilon");
        assert!(err.to_string().contains("[0, 1]"), "{err}");
    }
    assert_eq!(
        ActionNoise::from_options(Some(0.01), None),
        Ok(Some(ActionNoise::Epsilon(0.01)))
    );
}

/// CartPole, but its `at`-th step of every episode returns `reward` and, with `obs`, a NaN in
/// the observation.
struct Broken {
    inner: Box<dyn bco_envs::Env>,
    at: usize,
    steps: usize,
    reward: f64,
    obs: bool,
}

impl bco_envs::Env for Broken {
    fn id(&self) -> &str {
        "Broken-v0"
    }
    fn observation_space(&self) -> &Space {
        self.inner.observation_space()
    }
    fn action_space(&self) -> &Space {
        self.inner.action_space()
    }
    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, bco_envs::EnvError> {
        self.steps = 0;
        self.inner.reset(seed)
    }
    fn step(&mut self, action: &Action) -> Result<bco_envs::Step, bco_envs::EnvError> {
        let mut step = self.inner.step(action)?;
        self.steps += 1;
        if self.steps == self.at {
            step.reward = self.reward;
            if self.obs {
                step.obs[1] = f32::NAN;
            }
        }
        Ok(step)
    }
    fn state(&self) -> Result<bco_envs::PhysicalState, bco_envs::EnvError> {
        self.inner.state()
    }
    fn set_state(
        &mut self,
        state: &bco_envs::PhysicalState,
    ) -> Result<Vec<f32>, bco_envs::EnvError> {
        self.inner.set_state(state)
    }
}

/// A NaN or infinite reward or observation is the env's error, in a collection and in an
/// evaluation alike, naming the env, the step and the episode.
#[test]
fn an_env_that_returns_nan_or_infinity_is_blamed_for_it() {
    let broken = |reward: f64, obs: bool| {
        move || -> Result<Broken, bco_envs::EnvError> {
            Ok(Broken {
                inner: make("CartPole-v1")?,
                at: 3,
                steps: 0,
                reward,
                obs,
            })
        }
    };
    let space = make("CartPole-v1").unwrap().action_space().clone();
    let policy = RandomPolicy::new(space);
    let config = RolloutConfig::new(4, 0);
    for (reward, obs, what) in [
        (f64::NAN, false, "non-finite reward (NaN)"),
        (f64::INFINITY, false, "non-finite reward (inf)"),
        (1.0, true, "non-finite observation (NaN)"),
    ] {
        let collected = collect_episodes(broken(reward, obs), &policy, &config, &|_| {});
        let evaluated = evaluate(broken(reward, obs), &policy, &config, &|_| {});
        for e in [collected.err(), evaluated.err()] {
            let e = e.expect("refused").to_string();
            assert!(
                e.contains("Broken-v0") && e.contains(what) && e.contains("at step 3"),
                "{e}"
            );
            assert!(e.contains("fix the env"), "{e}");
        }
    }
}
