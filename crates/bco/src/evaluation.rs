//! Evaluating a learned policy in normalized reward, and the per-iteration record every
//! algorithm writes (`progress.csv`).

use bco_demos::{Policy, RolloutConfig, evaluate};
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::data::LabelQuality;
use crate::normalize::Normalization;
use bco_nn::FitReport;

/// Runs evaluation episodes, always from the same seed so that iterations are compared on the
/// same start states. Evaluation steps are counted apart from the learner's interactions.
#[derive(Clone, Debug)]
pub struct Evaluator {
    pub env_id: String,
    pub episodes: usize,
    pub seed: u64,
    pub normalization: Normalization,
}

/// One evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    pub return_mean: f64,
    pub return_std: f64,
    pub normalized_reward: f64,
    pub episodes: usize,
    pub steps: usize,
}

impl Evaluator {
    pub fn evaluate(&self, policy: &dyn Policy) -> Result<Evaluation, Error> {
        let spec = bco_envs::spec(&self.env_id)?;
        let config = RolloutConfig::new(self.episodes, self.seed);
        let stats = evaluate(|| spec.make(), policy, &config, &|_| {})?;
        Ok(Evaluation {
            return_mean: stats.mean,
            return_std: stats.std,
            normalized_reward: self.normalization.normalize(stats.mean),
            episodes: stats.episodes,
            steps: stats.steps,
        })
    }
}

/// One row of `progress.csv`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    pub iteration: usize,
    /// Environment steps the learner has taken so far (evaluation episodes not included).
    pub env_steps: usize,
    pub return_mean: f64,
    pub return_std: f64,
    pub normalized_reward: f64,
    /// Evaluation steps so far, counted apart.
    pub eval_steps: usize,
    /// Inverse dynamics model: fraction of correct labels on the unlabeled demonstrations
    /// (discrete actions), measured against their true actions.
    pub label_accuracy: Option<f64>,
    /// The same for continuous actions: mean squared error.
    pub label_mse: Option<f64>,
    /// Transitions the inverse dynamics model was trained on.
    pub inverse_samples: Option<usize>,
    pub inverse_epochs: Option<usize>,
    pub inverse_val_loss: Option<f64>,
    /// Samples (state, action) the policy was fitted on (behavioral cloning's fits; empty
    /// for a learner whose policy learns otherwise).
    pub policy_samples: Option<usize>,
    pub policy_epochs: Option<usize>,
    pub policy_val_loss: Option<f64>,
    /// Wall time of the iteration.
    pub seconds: f64,
    /// The learner's own measurements of the iteration, by name (Value-DICE's updates and
    /// losses, the GAIL discriminator's): `progress.csv`'s columns after the shared ones.
    #[serde(default, skip_serializing_if = "Metrics::is_empty")]
    pub metrics: Metrics,
}

/// A learner's own measurements of an iteration (as Stable-Baselines3's `logger.record`).
pub use bco_run::Metrics;

/// TensorBoard's curves of an iteration, at its env steps (the x axis of the paper's figures):
/// `eval/` the evaluation, `inverse_model/` and `policy/` their fits (`inverse_model/samples`
/// is the transitions it learned from, BCO*'s |D| with the labeled demonstrations), `time/`
/// the counters, `train/` the learner's own metrics.
impl bco_run::tensorboard::ToScalars for IterationRecord {
    fn scalars(&self) -> bco_run::tensorboard::Scalars {
        let count = |n: Option<usize>| n.map(|n| n as f64);
        let mut s = bco_run::tensorboard::Scalars::at(self.env_steps as u64);
        s.add("eval/normalized_reward", self.normalized_reward)
            .add("eval/return_mean", self.return_mean)
            .add("eval/return_std", self.return_std)
            .add("inverse_model/label_accuracy", self.label_accuracy)
            .add("inverse_model/label_mse", self.label_mse)
            .add("inverse_model/samples", count(self.inverse_samples))
            .add("inverse_model/epochs", count(self.inverse_epochs))
            .add("inverse_model/val_loss", self.inverse_val_loss)
            .add("policy/samples", count(self.policy_samples))
            .add("policy/epochs", count(self.policy_epochs))
            .add("policy/val_loss", self.policy_val_loss)
            .add("time/iteration", self.iteration as f64)
            .add("time/eval_steps", self.eval_steps as f64)
            .add("time/iteration_seconds", self.seconds);
        for (name, value) in &self.metrics {
            s.add(&format!("train/{name}"), *value);
        }
        s
    }
}

impl bco_run::progress::Record for IterationRecord {
    fn metrics(&self) -> &Metrics {
        &self.metrics
    }
    fn metrics_mut(&mut self) -> &mut Metrics {
        &mut self.metrics
    }
}

impl bco_run::Row for IterationRecord {
    fn env_steps(&self) -> u64 {
        self.env_steps as u64
    }
    fn describe(&self) -> String {
        format!(
            "iteration {:>3}: normalized reward {:.3} (return {:.1} ± {:.1}), {} env steps",
            self.iteration,
            self.normalized_reward,
            self.return_mean,
            self.return_std,
            self.env_steps
        )
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

impl IterationRecord {
    /// A record from an evaluation and the fit that made the policy, if it was fitted.
    pub fn new(
        iteration: usize,
        env_steps: usize,
        eval: &Evaluation,
        eval_steps: usize,
        policy_fit: Option<&FitReport>,
    ) -> Self {
        Self {
            iteration,
            env_steps,
            return_mean: eval.return_mean,
            return_std: eval.return_std,
            normalized_reward: eval.normalized_reward,
            eval_steps,
            policy_samples: policy_fit.map(|f| f.train_samples + f.val_samples),
            policy_epochs: policy_fit.map(|f| f.epochs),
            policy_val_loss: policy_fit.and_then(|f| f.best_val_loss),
            ..Default::default()
        }
    }

    /// Add what the inverse dynamics model did this iteration.
    pub fn with_inverse(mut self, fit: &FitReport, quality: Option<LabelQuality>) -> Self {
        self.inverse_samples = Some(fit.train_samples + fit.val_samples);
        self.inverse_epochs = Some(fit.epochs);
        self.inverse_val_loss = fit.best_val_loss;
        match quality {
            Some(LabelQuality::Accuracy(a)) => self.label_accuracy = Some(a),
            Some(LabelQuality::Mse(m)) => self.label_mse = Some(m),
            None => {}
        }
        self
    }
}
