//! A learner added through the `Learner` trait alone (no line in `experiment.rs`'s list) runs
//! in the same run directory as the built-in ones: config.toml, progress.csv, checkpoints,
//! resume, refusal of another config, and its budget through the trait.

mod common;

use std::time::Instant;

use bco::Error;
use bco::algo::{self, Commit, Demonstrations, NoObserver, Stage, State, stage_rng};
use bco::evaluation::Evaluator;
use bco::experiment::{self, Setup};
use bco::learner::{Budget, Labels, Learner, wrong_budget};
use bco_nn::NetConfig;
use serde::{Deserialize, Serialize};

/// A toy learner: behavioral cloning on D0, refitted from a fresh generator each iteration.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RepeatedBc {
    iterations: usize,
    eval_episodes: usize,
    policy_net: NetConfig,
}

impl Learner for RepeatedBc {
    fn name(&self) -> &'static str {
        "repeated-bc"
    }
    fn validate(&self) -> Result<(), Error> {
        if self.eval_episodes == 0 {
            return Err(Error::Config(
                "repeated_bc: eval_episodes must be at least 1".into(),
            ));
        }
        Ok(self.policy_net.validate("repeated_bc.policy_net")?)
    }
    fn budget(&self) -> Option<Budget> {
        Some(Budget::Iterations(self.iterations))
    }
    fn set_budget(&mut self, budget: Budget) -> Result<(), Error> {
        match budget {
            Budget::Iterations(n) => self.iterations = n,
            other => return Err(wrong_budget(self, other)),
        }
        Ok(())
    }
    fn growable(&self) -> &'static [&'static str] {
        &["iterations"]
    }
    fn eval_episodes(&self) -> usize {
        self.eval_episodes
    }
    fn set_eval_episodes(&mut self, n: usize) {
        self.eval_episodes = n;
    }
    fn labels(&self) -> Labels {
        Labels::Required
    }
    fn train(
        &self,
        demos: &Demonstrations,
        evaluator: &Evaluator,
        seed: u64,
        mut state: State,
        commit: &mut dyn Commit,
    ) -> Result<State, Error> {
        while state.next_iteration <= self.iterations {
            let start = Instant::now();
            let mut rng = stage_rng(seed, Stage::PolicyFit, state.next_iteration);
            let policy = algo::fit_policy(&[&demos.labeled], &self.policy_net, &mut rng, commit)?;
            algo::finish_iteration(&mut state, evaluator, commit, policy, None, start)?;
            commit.iteration_done(&state)?;
        }
        Ok(state)
    }
}

#[test]
fn a_learner_added_through_the_trait_alone_runs_and_resumes_in_a_run_directory() {
    let dir = tempfile::tempdir().expect("tempdir");
    // SAFETY: the only test of this binary that reads the variable.
    unsafe { std::env::set_var("BCO_CACHE_DIR", dir.path().join("cache")) };
    let mut setup = Setup::new(
        "MountainCar-v0",
        &common::mountain_car_demos(dir.path(), 3, 5),
        1,
        3,
    );
    setup.normalization.episodes = 5;
    let mut toy = RepeatedBc {
        iterations: 1,
        eval_episodes: 3,
        policy_net: NetConfig {
            max_epochs: 5,
            ..NetConfig::default()
        },
    };
    assert!(
        toy.set_budget(Budget::EnvSteps(100)).is_err(),
        "a budget it does not take"
    );
    let run = dir.path().join("run");
    let first = experiment::run_learner(&setup, &toy, &run, &mut NoObserver).expect("run");
    assert_eq!(first.state.records.len(), 2);

    // The run directory holds what the built-in learners leave.
    let config = std::fs::read_to_string(run.join("config.toml")).expect("config.toml");
    assert!(config.starts_with("algo = \"repeated-bc\"\n"), "{config}");
    assert!(config.contains("[repeated_bc]"), "{config}");
    let progress = bco::run::read_progress(&run.join("progress.csv")).expect("progress");
    assert_eq!(progress.len(), 2);
    assert!(run.join("policy.safetensors").exists());
    assert!(run.join("summary.json").exists());
    drop(first);

    // Again: resumed, nothing redone; a larger budget goes on to the numbers of one long run.
    let again = experiment::run_learner(&setup, &toy, &run, &mut NoObserver).expect("resume");
    assert_eq!(again.state.records, progress);
    drop(again);
    toy.set_budget(Budget::Iterations(2)).expect("iterations");
    let grown = experiment::run_learner(&setup, &toy, &run, &mut NoObserver).expect("grow");
    let long = experiment::run_learner(&setup, &toy, &dir.path().join("long"), &mut NoObserver)
        .expect("one long run");
    let strip = |rs: &[bco::evaluation::IterationRecord]| -> Vec<(usize, f64)> {
        rs.iter()
            .map(|r| (r.iteration, r.normalized_reward))
            .collect()
    };
    assert_eq!(strip(&grown.state.records), strip(&long.state.records));
    assert_eq!(grown.state.records.len(), 3);
    drop(grown);

    // Another config in the same directory is refused.
    let mut other = toy.clone();
    other.eval_episodes = 4;
    let err = experiment::run_learner(&setup, &other, &run, &mut NoObserver)
        .err()
        .expect("refused");
    assert!(err.to_string().contains("different config"), "{err}");
}
