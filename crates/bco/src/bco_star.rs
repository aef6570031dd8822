//! BCO*: behavioral cloning from observation with concurrent training of the inverse dynamics
//! model and the policy (Robertson & Walter, CoRL 2020, Algorithm 1).
//!
//! ```text
//! 1  Initialize the inverse dynamics model M            (on D = D0, the labeled demos)
//! 2  Set D = |D0| with buffer-size = N                  (N rollouts per iteration)
//! 3  while policy improvement do
//! 4      Improve M by modelLearning(D)
//! 5      Use M to compute label(D_demo)
//! 6      Improve pi using D_demo with labels            (plus D0's true labels)
//! 7      for t = 1 to N do
//! 8          Generate samples (s_t, a_t, s_t+1) using pi
//! 9          Append to D
//! ```
//!
//! Iteration 0 is lines 1-2: M is fitted on D0 alone and the first policy is BC on D0 (or, with
//! `initial_policy = "bco"`, BC on D0 plus D_demo labeled by that first M). Every iteration is
//! evaluated before its rollouts; the loop stops after `max_iterations`, or when the
//! normalized reward has not improved for `patience` iterations (then the last rollouts, which
//! nothing would learn from, are not taken).

use std::time::Instant;

use bco_demos::policy::ActionNoise;
use rand::RngCore;
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::algo::{self, Commit, Demonstrations, Stage, State, stage_rng};
use crate::evaluation::Evaluator;
use crate::learner::{Labels, Learner, budget_and_eval_episodes, train_by};
use crate::semi_supervised::{self, SemiSupervised};
use bco_nn::NetConfig;

// The `--8<--` lines mark what the documentation's Algorithm 1 page includes.
// --8<-- [start:config]
/// BCO*'s hyperparameters, with the paper's defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BcoStarConfig {
    /// Policy rollouts added to D each iteration (the paper: 25).
    pub rollouts_per_iteration: usize,
    /// Iterations after iteration 0.
    pub max_iterations: usize,
    /// Stop when the normalized reward has not improved for this many iterations (0: never).
    pub patience: usize,
    /// The first policy: `bc` (BC on D0, the default) or `bco` (BC on D0 plus D_demo labeled
    /// by the inverse model fitted on D0).
    pub initial_policy: InitialPolicy,
    /// Exploration noise on the rollouts (off by default, as the paper).
    pub exploration_epsilon: Option<f64>,
    pub exploration_noise_variance: Option<f64>,
    /// Continue each inverse model fit from the previous one's weights (the paper's short
    /// 50-epoch retraining) instead of from scratch.
    pub warm_start_inverse: bool,
    /// Caps every fit after iteration 0 at this many epochs (the paper on MuJoCo: "besides the
    /// initial model, we train all of the models for 50 epochs"); none: the nets' own
    /// `max_epochs` throughout.
    pub retrain_max_epochs: Option<usize>,
    /// Evaluation episodes per iteration (the paper: 500 on MountainCar, 50 on MuJoCo).
    pub eval_episodes: usize,
    /// The policy network: two ReLU layers of 300 and 200, 30% validation.
    pub policy_net: NetConfig,
    /// The inverse dynamics model, the same network.
    pub inverse_net: NetConfig,
    /// Beyond the paper: the inverse dynamics model learns from `D_demo` too
    /// ([`crate::semi_supervised`]). Left out: the paper's algorithm.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub semi_supervised: Option<SemiSupervised>,
}
// --8<-- [end:config]

/// How BCO* makes its first policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InitialPolicy {
    Bc,
    Bco,
}

// --8<-- [start:defaults]
impl Default for BcoStarConfig {
    fn default() -> Self {
        Self {
            rollouts_per_iteration: 25,
            max_iterations: 20,
            patience: 5,
            initial_policy: InitialPolicy::Bc,
            exploration_epsilon: None,
            exploration_noise_variance: None,
            warm_start_inverse: false,
            retrain_max_epochs: None,
            eval_episodes: 50,
            policy_net: NetConfig::default(),
            inverse_net: NetConfig::default(),
            semi_supervised: None,
        }
    }
}
// --8<-- [end:defaults]

impl BcoStarConfig {
    fn exploration(&self) -> Result<Option<ActionNoise>, Error> {
        ActionNoise::from_options(self.exploration_epsilon, self.exploration_noise_variance)
            .map_err(|e| Error::Config(format!("bco_star exploration: {e}")))
    }
}

impl Learner for BcoStarConfig {
    fn name(&self) -> &'static str {
        "bco-star"
    }
    fn validate(&self) -> Result<(), Error> {
        let bad = |m: &str| Err(Error::Config(format!("bco_star: {m}")));
        if self.rollouts_per_iteration == 0 {
            return bad("rollouts_per_iteration must be at least 1");
        }
        // Each iteration's rollouts are held in memory: the limit every collection has.
        bco_demos::rollout::check_episode_count(self.rollouts_per_iteration)?;
        if self.eval_episodes == 0 {
            return bad("eval_episodes must be at least 1");
        }
        if self.retrain_max_epochs == Some(0) {
            return bad("retrain_max_epochs must be at least 1 (or left out)");
        }
        self.exploration()?;
        self.policy_net.validate("bco_star.policy_net")?;
        self.inverse_net.validate("bco_star.inverse_net")?;
        if let Some(s) = &self.semi_supervised {
            s.validate()?;
        }
        Ok(())
    }
    budget_and_eval_episodes!(Iterations, max_iterations; eval_episodes);
    fn growable(&self) -> &'static [&'static str] {
        &["max_iterations"]
    }
    fn labels(&self) -> Labels {
        Labels::Required
    }
    train_by!(train);
}

// --8<-- [start:rollouts]
/// Lines 7-9 of iteration `i`: N rollouts of the current policy, appended to D.
fn add_rollouts(
    config: &BcoStarConfig,
    evaluator: &Evaluator,
    exploration: Option<ActionNoise>,
    seed: u64,
    i: usize,
    state: &mut State,
) -> Result<(), Error> {
    let rollout_seed = stage_rng(seed, Stage::Rollouts, i).next_u64();
    let policy = state
        .policy
        .as_ref()
        .ok_or_else(|| Error::Config("no policy".into()))?;
    let episodes = algo::rollouts(
        &evaluator.env_id,
        policy,
        exploration,
        config.rollouts_per_iteration,
        rollout_seed,
    )?;
    state.env_steps += episodes.iter().map(|e| e.len()).sum::<usize>();
    state.interactions.episodes.extend(episodes);
    Ok(())
}
// --8<-- [end:rollouts]

// --8<-- [start:train]
/// Run BCO* from `state` (a fresh [`State::new`] or one restored from a run directory) until
/// it stops; `observer` sees every finished iteration.
pub fn train(
    config: &BcoStarConfig,
    demos: &Demonstrations,
    evaluator: &Evaluator,
    seed: u64,
    mut state: State,
    observer: &mut dyn Commit,
) -> Result<State, Error> {
    config.validate()?;
    let exploration = config.exploration()?;
    let semi_supervised = config.semi_supervised.clone().unwrap_or_default();
    let pseudo_labels = semi_supervised.pseudo_labels.as_ref();
    let consistency = semi_supervised.consistency.as_ref();
    let unlabeled = consistency.map(|_| semi_supervised::unlabeled_inputs(demos));
    let d0 = &demos.labeled;
    // A run that ended at a smaller max_iterations and goes on: the rollouts of its last
    // iteration were skipped then (the loop ended there), so collect them now, as one run with
    // this maximum would have.
    if let Some(last) = state.next_iteration.checked_sub(1)
        && state.interactions.episodes.len() < state.next_iteration * config.rollouts_per_iteration
        && state.next_iteration <= config.max_iterations
        && !state.stalled(config.patience)
    {
        observer.status(&format!("iteration {last}: rollouts"));
        add_rollouts(config, evaluator, exploration, seed, last, &mut state)?;
    }
    while state.next_iteration <= config.max_iterations && !state.stalled(config.patience) {
        let i = state.next_iteration;
        let start = Instant::now();
        // After the initial models, the paper's short retraining (if asked for).
        let net = |net: &NetConfig| match config.retrain_max_epochs {
            Some(max_epochs) if i > 0 => NetConfig {
                max_epochs,
                ..net.clone()
            },
            _ => net.clone(),
        };

        // Line 4: improve M by modelLearning(D), D = D0 + the policy's rollouts (beyond the
        // paper, with D_demo's transitions that the last M labels confidently, and a
        // consistency loss on D_demo).
        observer.status(&format!("iteration {i}: inverse dynamics model"));
        let mut d = vec![d0, &state.interactions];
        let init = state.inverse.as_ref().filter(|_| config.warm_start_inverse);
        let pseudo = match pseudo_labels.zip(state.inverse.as_ref()) {
            Some((p, previous)) => {
                let mut rng = stage_rng(seed, Stage::InverseEnsemble, i);
                let inverse_net = net(&config.inverse_net);
                Some(semi_supervised::pseudo_labels(
                    p,
                    previous,
                    &d,
                    &inverse_net,
                    demos,
                    &mut rng,
                    observer,
                )?)
            }
            None => None,
        };
        d.extend(pseudo.as_ref().map(|p| &p.data));
        let mut rng = stage_rng(seed, Stage::InverseFit, i);
        let consistency = consistency.zip(unlabeled.as_deref()).map(|(c, u)| {
            let seed = stage_rng(seed, Stage::Consistency, i).next_u64();
            c.loss(u, d0.obs_dim(), seed)
        });
        let (inverse, inverse_fit) = algo::fit_inverse(
            &d,
            &net(&config.inverse_net),
            init,
            consistency.as_ref(),
            &mut rng,
            observer,
        )?;

        // Line 5: use M to compute label(D_demo).
        let (labeled_demo, quality) = algo::label(&inverse, demos);

        // Line 6: improve pi using D_demo with labels (and D0 with its true ones).
        observer.status(&format!("iteration {i}: policy"));
        let mut rng = stage_rng(seed, Stage::PolicyFit, i);
        let bc_only = i == 0 && config.initial_policy == InitialPolicy::Bc;
        let training: Vec<&bco_demos::Dataset> = if bc_only {
            vec![d0]
        } else {
            vec![d0, &labeled_demo]
        };
        let mut policy: algo::PolicyStep =
            algo::fit_policy(&training, &net(&config.policy_net), &mut rng, observer)?.into();
        semi_supervised::record(pseudo.as_ref(), &inverse_fit, &mut policy.metrics);

        // Evaluate pi before its rollouts: the loop may end here.
        let inverse = algo::InverseStep {
            model: inverse,
            fit: inverse_fit,
            quality,
        };
        algo::finish_iteration(
            &mut state,
            evaluator,
            observer,
            policy,
            Some(inverse),
            start,
        )?;

        // Lines 7-9: generate N rollouts with pi and append them to D, unless the loop ends here.
        if state.next_iteration <= config.max_iterations && !state.stalled(config.patience) {
            observer.status(&format!("iteration {i}: rollouts"));
            add_rollouts(config, evaluator, exploration, seed, i, &mut state)?;
        }
        if let Some(last) = state.records.last_mut() {
            last.seconds = start.elapsed().as_secs_f64();
        }
        observer.iteration_done(&state)?;
    }
    Ok(state)
}
// --8<-- [end:train]

#[cfg(test)]
mod tests {
    use super::{BcoStarConfig, Learner};

    /// Each iteration's rollouts are held in memory: past the collection limit is refused up
    /// front, naming the limit's variable.
    #[test]
    fn rollouts_per_iteration_past_the_collection_limit_is_refused() {
        let config = BcoStarConfig {
            rollouts_per_iteration: usize::MAX,
            ..Default::default()
        };
        let e = config.validate().unwrap_err().to_string();
        assert!(e.contains("BCO_MAX_EPISODES"), "{e}");
    }

    /// A network's bad hyperparameter is named with the config section that holds it.
    #[test]
    fn a_bad_network_setting_names_its_section() {
        let mut config = BcoStarConfig::default();
        config.inverse_net.batch_size = 0;
        let e = config.validate().unwrap_err().to_string();
        assert!(e.contains("[bco_star.inverse_net] batch_size"), "{e}");
        let mut config = BcoStarConfig::default();
        config.policy_net.hidden = vec![0];
        let e = config.validate().unwrap_err().to_string();
        assert!(e.contains("[bco_star.policy_net] hidden"), "{e}");
    }
}
