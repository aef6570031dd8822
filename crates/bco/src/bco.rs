//! BCO (Torabi et al., 2018): learn the inverse dynamics model from a random policy's
//! pre-demonstration interaction `I_pre`, label all demonstrations with it, clone; then
//! BCO(alpha): each further iteration adds `alpha * |I_pre|` post-demonstration interactions
//! of the current policy, and retrains both.

use std::time::Instant;

use bco_demos::RandomPolicy;
use rand::RngCore;
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::algo::{self, Commit, Demonstrations, Stage, State, stage_rng};
use crate::evaluation::Evaluator;
use crate::learner::{Labels, Learner, budget_and_eval_episodes, train_by};
use bco_nn::{NetConfig, NetPolicy};

/// BCO's hyperparameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BcoConfig {
    /// `|I_pre|`: random-policy transitions before the demonstrations are used.
    pub pre_demo_steps: usize,
    /// BCO(alpha): post-demonstration transitions per iteration, as a fraction of `|I_pre|`
    /// (0: plain BCO, a single iteration).
    pub alpha: f64,
    /// Post-demonstration iterations after iteration 0 (used when alpha > 0).
    pub max_iterations: usize,
    /// Stop when the normalized reward has not improved for this many iterations (0: never).
    pub patience: usize,
    pub eval_episodes: usize,
    pub policy_net: NetConfig,
    pub inverse_net: NetConfig,
}

impl Default for BcoConfig {
    fn default() -> Self {
        Self {
            pre_demo_steps: 50_000,
            alpha: 0.0,
            max_iterations: 10,
            patience: 5,
            eval_episodes: 50,
            policy_net: NetConfig::default(),
            inverse_net: NetConfig::default(),
        }
    }
}

impl Learner for BcoConfig {
    fn name(&self) -> &'static str {
        "bco"
    }
    fn validate(&self) -> Result<(), Error> {
        let bad = |m: &str| Err(Error::Config(format!("bco: {m}")));
        if self.pre_demo_steps == 0 {
            return bad("pre_demo_steps must be at least 1");
        }
        if !(self.alpha.is_finite() && self.alpha >= 0.0) {
            return bad("alpha must be a number >= 0");
        }
        if self.eval_episodes == 0 {
            return bad("eval_episodes must be at least 1");
        }
        self.policy_net.validate("bco.policy_net")?;
        Ok(self.inverse_net.validate("bco.inverse_net")?)
    }
    budget_and_eval_episodes!(Iterations, max_iterations; eval_episodes);
    fn labels(&self) -> Labels {
        Labels::Unused
    }
    train_by!(train);
}

/// Run BCO / BCO(alpha). The demonstrations' labels are never used for learning (pass
/// [`Demonstrations::all_unlabeled`] for the paper's setting).
pub fn train(
    config: &BcoConfig,
    demos: &Demonstrations,
    evaluator: &Evaluator,
    seed: u64,
    mut state: State,
    observer: &mut dyn Commit,
) -> Result<State, Error> {
    config.validate()?;
    let env_id = evaluator.env_id.clone();
    let last_iteration = if config.alpha > 0.0 {
        config.max_iterations
    } else {
        0
    };
    while state.next_iteration <= last_iteration && !state.stalled(config.patience) {
        let i = state.next_iteration;
        let start = Instant::now();

        // Interaction: I_pre with a random policy first, then alpha * |I_pre| with the policy.
        let interaction_seed = stage_rng(seed, Stage::RandomInteraction, i).next_u64();
        let new = if i == 0 {
            observer.status("pre-demonstration interaction (random policy)");
            let random = RandomPolicy::new(bco_envs::make(&env_id)?.action_space().clone());
            algo::rollout_steps(&env_id, &random, config.pre_demo_steps, interaction_seed)?
        } else {
            observer.status(&format!("iteration {i}: post-demonstration interaction"));
            let steps = ((config.pre_demo_steps as f64) * config.alpha).ceil() as usize;
            let policy = state
                .policy
                .clone()
                .ok_or_else(|| Error::Config("no policy to roll out".into()))?;
            algo::rollout_steps(
                &env_id,
                &NetPolicy::new(policy),
                steps.max(1),
                interaction_seed,
            )?
        };
        state.env_steps += new.iter().map(|e| e.len()).sum::<usize>();
        state.interactions.episodes.extend(new);

        // The inverse dynamics model on all interaction, labels, behavioral cloning.
        observer.status(&format!("iteration {i}: inverse dynamics model"));
        let mut rng = stage_rng(seed, Stage::InverseFit, i);
        let (inverse, inverse_fit) = algo::fit_inverse(
            &[&state.interactions],
            &config.inverse_net,
            None,
            None,
            &mut rng,
            observer,
        )?;
        let (labeled_demo, quality) = algo::label(&inverse, demos);
        observer.status(&format!("iteration {i}: policy"));
        let mut rng = stage_rng(seed, Stage::PolicyFit, i);
        let policy = algo::fit_policy(&[&labeled_demo], &config.policy_net, &mut rng, observer)?;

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
        observer.iteration_done(&state)?;
    }
    Ok(state)
}
