//! The paper's baselines through the experiment API: GAIL and GAIfO learn CartPole-v1 from
//! 10 demonstrations of the PPO expert in experts/, Value-DICE learns Pendulum-v1 from a few of
//! the SAC expert's; they refuse demonstrations of another env, and resume exactly.

mod common;

use std::path::Path;

use common::{StopAfter, expert_demos, mountain_car_demos, progress, refusal};

use bco::algo::NoObserver;
use bco::experiment::{self, Algo, ExperimentConfig};
use bco::gail::{AdversarialConfig, Gaifo, Gail};
use bco::ppo::PpoRunConfig;
use bco::value_dice::ValueDiceConfig;
use bco_nn::Net;
use bco_rl::ppo::PpoConfig;

fn config(algo: Algo, demos: &Path, labeled: usize) -> ExperimentConfig {
    let mut c = ExperimentConfig::new(algo, "CartPole-v1", demos, labeled, 0);
    c.threads = Some(1);
    let adv = AdversarialConfig {
        total_steps: 61_440,
        rounds_per_iteration: 5,
        eval_episodes: 20,
        ..AdversarialConfig::default()
    };
    match algo {
        Algo::Gail => c.gail = Some(Gail(adv)),
        _ => c.gaifo = Some(Gaifo(adv)),
    }
    c
}

/// Both reach normalized reward 0.8 (expert = the demonstrations' return, 500) within 61,440
/// environment steps (6 iterations of 5 rounds of 2048 steps: SB3's PPO defaults as the
/// generator) and end there. (With rl-zoo's CartPole PPO, 256-step rounds, the discriminator
/// gets 8 times as many updates per generator sample and GAIL collapsed after its first
/// iteration: imitation's balance is one PPO rollout of 2048 steps per 2 discriminator steps.)
///
/// CartPole rewards survival, and GAIL's reward `softplus(D) > 0` does too (`imitation`'s
/// reward form has this bias), so this is an easy task for them; the discriminator's own
/// learning is checked apart (the unit tests of gail/).
#[test]
#[ignore = "about a minute; run by CI (tools/test.sh --ignored)"]
fn gail_and_gaifo_learn_cart_pole_from_10_demonstrations() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let demos = expert_demos(tmp.path(), "cartpole-v1-ppo", "CartPole-v1", 10);
    for (algo, labeled) in [(Algo::Gail, 10), (Algo::Gaifo, 0)] {
        let out = experiment::run(
            &config(algo, &demos, labeled),
            &tmp.path().join(algo.to_string()),
            &mut NoObserver,
        )
        .expect("run");
        let curve: Vec<f64> = out
            .state
            .records
            .iter()
            .map(|r| r.normalized_reward)
            .collect();
        let best = out.state.best().expect("records").normalized_reward;
        assert!(
            best >= 0.8,
            "{algo}: normalized reward per iteration {curve:?}"
        );
        eprintln!("{algo}: normalized reward per iteration {curve:?}");
        assert_eq!(out.state.env_steps, 61_440);
    }
}

#[test]
fn demonstrations_of_another_env_are_refused() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let demos = mountain_car_demos(tmp.path(), 2, 0);
    for algo in [Algo::Gail, Algo::Gaifo] {
        let err = refusal(&config(algo, &demos, 1), &tmp.path().join("run"));
        assert!(
            err.contains("MountainCar-v0") && err.contains("CartPole-v1"),
            "{algo}: {err}"
        );
    }
}

/// The column `name` of progress.csv, a cell a row.
fn column(run: &Path, name: &str) -> Vec<String> {
    let text = std::fs::read_to_string(run.join("progress.csv")).expect("progress");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let k = header.iter().position(|c| *c == name).expect(name);
    lines
        .map(|l| l.split(',').nth(k).unwrap_or("").to_string())
        .collect()
}

/// A run's latest policy.
fn policy(run: &Path) -> Net {
    let (net, _) = Net::load(&run.join("policy.safetensors")).expect("policy");
    net
}

/// A run interrupted after an iteration and run again equals an uninterrupted one: GAIfO,
/// and plain PPO (`bco train --algo ppo`, the same loop without a discriminator).
#[test]
fn gaifo_and_ppo_interrupted_and_resumed_equal_uninterrupted() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let demos = expert_demos(tmp.path(), "cartpole-v1-ppo", "CartPole-v1", 2);
    let small_ppo = PpoConfig {
        n_envs: 2,
        n_steps: 64,
        n_epochs: 2,
        batch_size: 64,
        ..PpoConfig::default()
    };
    let mut gaifo = config(Algo::Gaifo, &demos, 0);
    gaifo.gaifo = Some(Gaifo(AdversarialConfig {
        ppo: small_ppo.clone(),
        total_steps: 128 * 6,
        rounds_per_iteration: 2,
        demo_batch_size: 32,
        eval_episodes: 2,
        ..AdversarialConfig::default()
    }));
    let mut ppo = ExperimentConfig::new(Algo::Ppo, "CartPole-v1", &demos, 0, 0);
    ppo.threads = Some(1);
    ppo.ppo = Some(PpoRunConfig {
        ppo: small_ppo,
        total_steps: 128 * 6,
        rounds_per_iteration: 2,
        eval_episodes: 2,
    });
    for c in [gaifo, ppo] {
        let algo = c.algo.to_string();
        let (a, b) = (
            tmp.path().join(format!("{algo}-a")),
            tmp.path().join(format!("{algo}-b")),
        );
        experiment::run(&c, &a, &mut NoObserver).expect("a");
        let err = experiment::run(&c, &b, &mut StopAfter(0))
            .err()
            .expect("stopped");
        assert!(matches!(err, bco::Error::Interrupted(256)), "{algo}: {err}");
        assert!(b.join("checkpoints/learner/iter-0").is_dir());
        let resumed = experiment::run(&c, &b, &mut NoObserver).expect("b");
        assert_eq!(resumed.state.records.len(), 3);
        assert_eq!(progress(&a), progress(&b), "{algo}");
        // The generator's own measurements, not a behavioral-cloning fit's.
        assert!(column(&a, "policy_epochs").iter().all(String::is_empty));
        assert!(
            column(&a, "ppo_epochs").iter().all(|e| e == "4.0"),
            "{algo}"
        );
        if algo == "gaifo" {
            let discriminator = column(&a, "discriminator_accuracy");
            assert!(
                discriminator
                    .iter()
                    .all(|a| a.parse::<f64>().is_ok_and(|a| (0.0..=1.0).contains(&a))),
                "{discriminator:?}"
            );
        }
        assert_eq!(policy(&a), policy(&b), "{algo}");
        // Only the last iteration's learner state is kept.
        let kept: Vec<_> = std::fs::read_dir(b.join("checkpoints/learner"))
            .expect("dir")
            .collect();
        assert_eq!(kept.len(), 1);
    }
}

fn value_dice_config(demos: &Path, labeled: usize, vd: ValueDiceConfig) -> ExperimentConfig {
    let mut c = ExperimentConfig::new(Algo::ValueDice, "Pendulum-v1", demos, labeled, 0);
    c.threads = Some(1);
    c.value_dice = Some(vd);
    c
}

/// Value-DICE from 10 demonstrations of experts/pendulum-v1-sac (-143 ± 99) learns within
/// 15,000 environment steps: its best iteration's mean return passes -650, past halfway from
/// the random policy (about -1200; Value-DICE's first iterations: -1140 to -1600) to the
/// demonstrations, and the last five iterations' mean stays above -800. The settings are
/// configs/pendulum-value-dice.toml's: the authors' except 64-64 networks and actor lr 1e-4.
/// The bounds are set from seeds, not from one curve: a run is chaotic (gemm's AVX2 and
/// AVX-512 kernels part in the last bits, and then the episodes part), and seed 0, -220 at
/// 15,000 steps on an AVX2 machine, ends at -442 on AVX-512. Over seeds 0-7 on AVX-512
/// (`bco run configs/pendulum-value-dice.toml --seed S --threads 1`) the best iterations were
/// -124 to -515 and the last five's means -167 to -653.
#[test]
#[ignore = "about 5 minutes; run by CI (tools/test.sh --ignored)"]
fn value_dice_learns_pendulum_from_10_demonstrations() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let demos = expert_demos(tmp.path(), "pendulum-v1-sac", "Pendulum-v1", 10);
    let vd = ValueDiceConfig {
        hidden: vec![64, 64],
        actor_learning_rate: 1e-4,
        total_steps: 15_000,
        ..ValueDiceConfig::default()
    };
    let out = experiment::run(
        &value_dice_config(&demos, 10, vd),
        &tmp.path().join("run"),
        &mut NoObserver,
    )
    .expect("run");
    let curve: Vec<f64> = out.state.records.iter().map(|r| r.return_mean).collect();
    eprintln!("value-dice: return per iteration {curve:?}");
    let best = curve.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!(best > -650.0, "return per iteration {curve:?}");
    let last_five = &curve[curve.len().saturating_sub(5)..];
    let last_five_mean = last_five.iter().sum::<f64>() / last_five.len() as f64;
    assert!(
        last_five_mean > -800.0,
        "the last five iterations' mean {last_five_mean}; return per iteration {curve:?}"
    );
    assert_eq!(out.state.env_steps, 15_000);
}

/// A small Value-DICE: a few hundred steps, iterations that end mid-episode.
fn small_value_dice() -> ValueDiceConfig {
    ValueDiceConfig {
        hidden: vec![16, 16],
        batch_size: 32,
        updates_per_step: 1,
        total_steps: 300,
        random_steps: 100,
        start_training_steps: 50,
        steps_per_iteration: 100,
        eval_episodes: 1,
        ..ValueDiceConfig::default()
    }
}

/// Interrupted after its first iteration (mid-episode: Pendulum's episodes last 200 steps)
/// and run again, Value-DICE goes on exactly as an uninterrupted run: the environment's
/// state, the replay buffer, both networks and their optimizers come back.
#[test]
fn value_dice_interrupted_and_resumed_equals_uninterrupted() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let demos = expert_demos(tmp.path(), "pendulum-v1-sac", "Pendulum-v1", 2);
    let c = value_dice_config(&demos, 2, small_value_dice());
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    experiment::run(&c, &a, &mut NoObserver).expect("a");
    let err = experiment::run(&c, &b, &mut StopAfter(0))
        .err()
        .expect("stopped");
    assert!(matches!(err, bco::Error::Interrupted(100)), "{err}");
    let resumed = experiment::run(&c, &b, &mut NoObserver).expect("b");
    assert_eq!(resumed.state.records.len(), 3);
    assert_eq!(resumed.state.env_steps, 300);
    assert_eq!(progress(&a), progress(&b));
    // Value-DICE's own measurements: its updates an iteration and their mean losses.
    let updates = column(&a, "updates");
    assert!(
        updates.iter().all(|u| u.parse::<f64>().is_ok()),
        "{updates:?}"
    );
    assert!(
        column(&a, "objective")
            .iter()
            .skip(1)
            .all(|o| o.parse::<f64>().is_ok_and(f64::is_finite))
    );
    assert_eq!(policy(&a), policy(&b));
}

/// Value-DICE is for continuous actions; on a discrete env it says what to use instead.
#[test]
fn value_dice_refuses_discrete_actions() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let demos = expert_demos(tmp.path(), "cartpole-v1-ppo", "CartPole-v1", 1);
    let mut c = value_dice_config(&demos, 1, small_value_dice());
    c.env = "CartPole-v1".into();
    let err = refusal(&c, &tmp.path().join("run"));
    assert!(err.contains("continuous") && err.contains("gail"), "{err}");
}

/// GAIL's optional warm start: behavioral cloning of the generator's policy on the labeled
/// demonstrations before the first round. With it, CartPole is solved at the first evaluation
/// (the round after it barely moves the policy: PPO's learning rate is tiny here); without it
/// the untrained policy fails.
#[test]
fn gail_bc_warm_start_clones_the_expert_before_the_first_round() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let demos = expert_demos(tmp.path(), "cartpole-v1-ppo", "CartPole-v1", 10);
    let first_eval = |epochs: usize, name: &str| {
        let mut c = config(Algo::Gail, &demos, 10);
        c.gail = Some(Gail(AdversarialConfig {
            ppo: PpoConfig {
                n_envs: 2,
                n_steps: 64,
                learning_rate: 1e-9,
                ..PpoConfig::default()
            },
            total_steps: 128,
            rounds_per_iteration: 1,
            demo_batch_size: 32,
            bc_warm_start_epochs: epochs,
            eval_episodes: 5,
            ..AdversarialConfig::default()
        }));
        let out = experiment::run(&c, &tmp.path().join(name), &mut NoObserver).expect("run");
        out.state.records[0].normalized_reward
    };
    let (with, without) = (first_eval(10, "warm"), first_eval(0, "cold"));
    assert!(with >= 0.9, "with the warm start: {with}");
    assert!(without < 0.5, "without: {without}");
}
