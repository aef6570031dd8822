//! Experts (SAC, DQN): an interrupted and resumed run is the uninterrupted one, bit for bit
//! (and SAC on two threads the one on one);
//! SAC learns Pendulum-v1 and DQN MountainCar-v0; bad settings are refused with a clear error.

mod common;
use common::progress;

use std::path::Path;

use bco_nn::{Head, Net};
use bco_rl::config::{ExpertAlgo, ExpertConfig};
use bco_rl::dqn::DqnConfig;
use bco_rl::ppo::PpoConfig;
use bco_rl::run::{ExpertRun, Quiet};
use bco_rl::sac::SacConfig;

fn small(total_steps: u64) -> ExpertConfig {
    ExpertConfig {
        env: "Pendulum-v1".into(),
        seed: 3,
        total_steps,
        eval_freq: 400,
        eval_episodes: 2,
        checkpoint_freq: 400,
        log_interval: 200,
        sac: Some(SacConfig {
            hidden: vec![32, 32],
            batch_size: 32,
            learning_starts: 300,
            ..SacConfig::default()
        }),
        ..ExpertConfig::default()
    }
}

/// Train `cfg` in `dir` on `threads` threads.
fn train(dir: &Path, cfg: &ExpertConfig, threads: usize) -> bco_rl::run::ExpertSummary {
    let mut run = ExpertRun::open(dir, cfg).expect("open");
    bco_demos::threads::install(Some(threads), || bco_rl::train(&mut run, cfg, &mut Quiet))
        .expect("train")
}

fn small_dqn(total_steps: u64) -> ExpertConfig {
    ExpertConfig {
        algo: ExpertAlgo::Dqn,
        env: "CartPole-v1".into(),
        seed: 5,
        total_steps,
        eval_freq: 400,
        eval_episodes: 2,
        checkpoint_freq: 300,
        log_interval: 100,
        dqn: Some(DqnConfig {
            hidden: vec![16, 16],
            learning_starts: 100,
            target_update_interval: 50,
            ..DqnConfig::default()
        }),
        ..ExpertConfig::default()
    }
}

/// Interrupts training after `self.0` steps.
struct StopAt(u64);
impl bco_rl::Observer for StopAt {
    fn steps(&mut self, env_steps: u64, _total: u64) {
        if env_steps >= self.0 {
            self.0 = 0;
        }
    }
    fn interrupted(&mut self) -> bool {
        self.0 == 0
    }
}

/// Train `cfg` in `dir` on one thread, interrupted after `at` steps: the error. The
/// interrupted process ends with it, and so does its lock on the run directory.
fn interrupted(dir: &Path, cfg: &ExpertConfig, at: u64) -> bco_rl::Error {
    let mut run = ExpertRun::open(dir, cfg).expect("open");
    bco_demos::threads::install(Some(1), || bco_rl::train(&mut run, cfg, &mut StopAt(at)))
        .expect_err("interrupted")
}

/// The final mean evaluation return of `cfg`, trained in a fresh run directory.
fn final_return(cfg: &ExpertConfig) -> f64 {
    let tmp = tempfile::tempdir().expect("tempdir");
    train(&tmp.path().join("run"), cfg, 1).final_eval.mean
}

/// The latest actor of the run in `dir`.
fn policy(dir: &Path) -> Net {
    Net::load(&dir.join("policy.safetensors"))
        .expect("policy")
        .0
}

/// Why opening a run directory `dir` for `cfg` is refused.
fn refused(dir: &Path, cfg: &ExpertConfig) -> String {
    ExpertRun::open(dir, cfg).expect_err("refused").to_string()
}

#[test]
fn dqn_interrupted_and_resumed_equals_uninterrupted() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    train(&a, &small_dqn(1600), 1);
    // B is interrupted at step 700 (its last checkpoint: the first episode end after 600
    // steps, or after 300), then goes on from that checkpoint, redoing the steps after it.
    let cfg = small_dqn(1600);
    let err = interrupted(&b, &cfg, 700);
    assert!(matches!(err, bco_rl::Error::Interrupted(700)), "{err}");
    train(&b, &cfg, 1);
    assert_eq!(progress(&a), progress(&b));
    assert_eq!(policy(&a), policy(&b));
    let rows = progress(&a);
    let col = rows[0]
        .split(',')
        .position(|h| h == "exploration_rate")
        .expect("column");
    // Epsilon falls linearly over the first 10% of the 1600 steps (row 100 shows step 99's).
    let eps: f64 = rows[1]
        .split(',')
        .nth(col)
        .expect("value")
        .parse()
        .expect("number");
    assert!(
        (eps - (1.0 - 99.0 / 160.0 * 0.95)).abs() < 1e-12,
        "{}",
        rows[1]
    );
}

/// DQN with rl-zoo's MountainCar-v0 preset (configs/experts/mountaincar-dqn.toml) reaches a
/// mean greedy return above -140 in its 120k steps (random: -200; rl-zoo reports -103).
#[test]
#[ignore = "about 3 minutes; run by CI (tools/test.sh --ignored)"]
fn dqn_learns_mountain_car() {
    let cfg = ExpertConfig {
        algo: ExpertAlgo::Dqn,
        env: "MountainCar-v0".into(),
        seed: 0,
        total_steps: 120_000,
        eval_freq: 20_000,
        eval_episodes: 20,
        checkpoint_freq: 60_000,
        dqn: Some(DqnConfig::mountain_car()),
        ..ExpertConfig::default()
    };
    let mean = final_return(&cfg);
    assert!(
        mean > -140.0,
        "DQN reached only {mean:.1} on MountainCar-v0"
    );
}

#[test]
fn interrupted_and_resumed_run_equals_the_uninterrupted_one() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let whole = train(&a, &small(1200), 1);
    // B stops at 600 (a checkpoint at an episode end), then the same command with a larger
    // budget goes on from it.
    let first = train(&b, &small(600), 1);
    assert_eq!(first.env_steps, 600);
    let resumed = train(&b, &small(1200), 1);
    assert_eq!(resumed.env_steps, 1200);
    assert_eq!(progress(&a), progress(&b));
    assert_eq!(progress(&a).len(), 1 + 1200 / 200);
    let (pa, pb) = (policy(&a), policy(&b));
    assert_eq!(pa, pb, "the resumed run ends with other weights");
    assert_eq!(whole.final_eval, resumed.final_eval);
    assert!(matches!(pa.head(), Head::TanhGaussian { dim: 1, .. }));
    // Losses are there once learning started.
    let rows = progress(&a);
    let loss = |row: usize| rows[row].split(',').nth(5);
    assert!(loss(1).is_some_and(str::is_empty), "{}", rows[1]);
    assert!(loss(2).is_some_and(|v| !v.is_empty()), "{}", rows[2]);
}

#[test]
fn sac_on_two_threads_gives_the_bits_of_one() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let one = train(&a, &small(800), 1);
    let two = train(&b, &small(800), 2);
    assert_eq!(progress(&a), progress(&b));
    assert_eq!(
        policy(&a),
        policy(&b),
        "the twin critics on two threads changed the weights"
    );
    assert_eq!(one.final_eval, two.final_eval);
}

#[test]
fn a_run_directory_with_another_config_is_refused() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("run");
    ExpertRun::open(&dir, &small(200)).expect("open");
    let mut other = small(200);
    other.seed = 4;
    let err = refused(&dir, &other);
    assert!(err.contains("different config"), "{err}");
}

/// Bad settings, SAC on discrete actions and DQN on continuous ones among them.
#[test]
fn bad_settings_are_clear_errors() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let with = |change: fn(&mut ExpertConfig)| {
        let mut cfg = small(200);
        change(&mut cfg);
        cfg
    };
    let cases = [
        (
            with(|c| c.env = "CartPole-v1".into()),
            &["continuous", "CartPole-v1"][..],
        ),
        (
            ExpertConfig {
                env: "Pendulum-v1".into(),
                ..small_dqn(100)
            },
            &["discrete", "Pendulum-v1"],
        ),
        (with(|c| c.env = "NoSuchEnv-v0".into()), &["NoSuchEnv-v0"]),
        (with(|c| c.eval_freq = 300), &["multiple of log_interval"]),
        (with(|c| c.sac.as_mut().expect("sac").tau = 2.0), &["tau"]),
    ];
    for (k, (cfg, says)) in cases.into_iter().enumerate() {
        let dir = tmp.path().join(k.to_string());
        let err = refused(&dir, &cfg);
        // Refused before anything is made: the corrected command finds no run directory.
        assert!(!dir.exists(), "nothing made for a config that cannot run");
        assert!(says.iter().all(|s| err.contains(s)), "{err}");
    }
}

/// SAC with SB3's defaults (but 100 random steps, as SB3's own default) reaches a mean
/// deterministic return above -250 on Pendulum-v1 within 8000 steps (random: about -1200).
#[test]
#[ignore = "about 2 minutes; run by CI (tools/test.sh --ignored)"]
fn sac_learns_pendulum() {
    let cfg = ExpertConfig {
        env: "Pendulum-v1".into(),
        seed: 0,
        total_steps: 8000,
        eval_freq: 2000,
        eval_episodes: 10,
        checkpoint_freq: 4000,
        sac: Some(SacConfig {
            learning_starts: 100,
            ..SacConfig::default()
        }),
        ..ExpertConfig::default()
    };
    let mean = final_return(&cfg);
    assert!(mean > -250.0, "SAC reached only {mean:.1} on Pendulum-v1");
}

fn small_ppo(env: &str) -> ExpertConfig {
    ExpertConfig {
        algo: ExpertAlgo::Ppo,
        env: env.into(),
        seed: 7,
        total_steps: 1536,
        eval_freq: 512,
        eval_episodes: 2,
        checkpoint_freq: 500,
        log_interval: 256,
        ppo: Some(PpoConfig {
            n_envs: 2,
            n_steps: 128,
            batch_size: 64,
            n_epochs: 2,
            hidden: vec![16, 16],
            ..PpoConfig::default()
        }),
        ..ExpertConfig::default()
    }
}

/// PPO checkpoints between iterations with each env's state: on classic control the resumed
/// run is the uninterrupted one, for discrete and continuous actions.
#[test]
fn ppo_interrupted_and_resumed_equals_uninterrupted() {
    for env in ["CartPole-v1", "Pendulum-v1"] {
        let tmp = tempfile::tempdir().expect("tempdir");
        let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
        let cfg = small_ppo(env);
        train(&a, &cfg, 1);
        let err = interrupted(&b, &cfg, 1000);
        assert!(matches!(err, bco_rl::Error::Interrupted(1024)), "{err}");
        train(&b, &cfg, 1);
        assert_eq!(progress(&a), progress(&b), "{env}");
        let (pa, pb) = (policy(&a), policy(&b));
        assert_eq!(pa, pb, "{env}");
        assert_eq!(pa.activation(), bco_nn::Activation::Tanh);
    }
}

/// PPO with rl-zoo's CartPole-v1 preset (configs/experts/cartpole-ppo.toml) reaches a mean
/// greedy return of at least 475 within 100k steps.
#[test]
#[ignore = "about a minute; run by CI (tools/test.sh --ignored)"]
fn ppo_learns_cart_pole() {
    let cfg = ExpertConfig {
        algo: ExpertAlgo::Ppo,
        env: "CartPole-v1".into(),
        seed: 0,
        total_steps: 100_000,
        eval_freq: 20_000,
        eval_episodes: 20,
        checkpoint_freq: 50_000,
        log_interval: 2_000,
        ppo: Some(PpoConfig::cart_pole()),
        ..ExpertConfig::default()
    };
    let mean = final_return(&cfg);
    assert!(mean >= 475.0, "PPO reached only {mean:.1} on CartPole-v1");
}
