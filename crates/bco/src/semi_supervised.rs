//! Beyond the paper: BCO\*'s inverse dynamics model learning from the observation-only
//! demonstrations too, as the paper's closing section proposes ("modifying the inverse dynamics
//! model learning algorithm in order to take advantage of advances in semi-supervised
//! learning"). Off by default, which is the paper's algorithm.
//!
//! **Confident pseudo-labels** (the self-training of FixMatch, Sohn et al., 2020): before
//! iteration `i`'s line 4, the previous iteration's model labels `D_demo`, and the transitions
//! it labels with a softmax probability of at least `confidence` join `D` for that fit, with
//! those labels. The model of iteration `i - 1` is the run's saved `inverse_model`, so a resumed
//! run draws the same pseudo-labels as one that went straight through.

use bco_demos::{Actions, Dataset, Episode};
use bco_nn::Net;
use bco_nn::mlp::argmax;
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::algo::Demonstrations;
use crate::data;

/// `[bco_star.semi_supervised]`: what the inverse dynamics model learns from `D_demo`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SemiSupervised {
    /// `[bco_star.semi_supervised.pseudo_labels]`: confident pseudo-labels join `D`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pseudo_labels: Option<PseudoLabels>,
}

/// Confident pseudo-labels, FixMatch's defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PseudoLabels {
    /// The least softmax probability of a label that joins `D` (FixMatch: 0.95).
    pub confidence: f64,
}

impl Default for PseudoLabels {
    fn default() -> Self {
        Self { confidence: 0.95 }
    }
}

impl SemiSupervised {
    pub fn validate(&self) -> Result<(), Error> {
        if let Some(p) = &self.pseudo_labels
            && !(p.confidence > 0.0 && p.confidence <= 1.0)
        {
            return Err(Error::Config(format!(
                "bco_star.semi_supervised.pseudo_labels: confidence {} is no probability: give \
                 one in (0, 1] (FixMatch's 0.95)",
                p.confidence
            )));
        }
        Ok(())
    }

    /// Confident pseudo-labels are softmax probabilities: discrete actions only.
    pub fn check_env(&self, env: &dyn bco_envs::Env) -> Result<(), Error> {
        match (&self.pseudo_labels, env.action_space()) {
            (Some(_), bco_envs::Space::Box { .. }) => Err(Error::Config(format!(
                "bco_star.semi_supervised.pseudo_labels takes a softmax confidence, which \
                 {}'s continuous actions do not have: leave [bco_star.semi_supervised] out for \
                 this env",
                env.id()
            ))),
            _ => Ok(()),
        }
    }
}

/// `D_demo`'s transitions that `inverse` labels confidently, with those labels.
pub struct PseudoLabeled {
    /// Each stretch of consecutive confident transitions as an episode of its own.
    pub data: Dataset,
    pub count: usize,
    /// The fraction of them that are right, where the true actions are known.
    pub accuracy: Option<f64>,
}

/// The transitions of `D_demo` whose label `inverse` predicts with a softmax probability of at
/// least `confidence`, labeled with it (the label [`data`]'s `label` gives: the arg max).
pub fn confident_labels(inverse: &Net, demos: &Demonstrations, confidence: f64) -> PseudoLabeled {
    let unlabeled = &demos.unlabeled;
    let d = unlabeled.obs_dim();
    let classes = inverse.out_dim();
    let mut out = unlabeled.without_actions();
    out.episodes.clear();
    let (mut count, mut right) = (0, 0);
    for (k, e) in unlabeled.episodes.iter().enumerate() {
        let logits = inverse.forward(&data::episode_inverse_inputs(e, d));
        let truth = demos
            .truth
            .as_ref()
            .and_then(|t| match &t.episodes[k].actions {
                Some(Actions::Discrete(a)) => Some(a),
                _ => None,
            });
        // The stretch being gathered: its first step and its labels.
        let mut stretch: Option<(usize, Vec<usize>)> = None;
        for t in 0..=e.len() {
            let confident = (t < e.len())
                .then(|| {
                    let row = &logits[t * classes..(t + 1) * classes];
                    let label = argmax(row);
                    (softmax_max(row) >= confidence).then_some(label)
                })
                .flatten();
            match confident {
                Some(label) => stretch.get_or_insert_with(|| (t, Vec::new())).1.push(label),
                None => {
                    let Some((start, labels)) = stretch.take() else {
                        continue;
                    };
                    count += labels.len();
                    if let Some(truth) = truth {
                        right += (labels.iter().zip(&truth[start..]))
                            .filter(|(a, b)| a == b)
                            .count();
                    }
                    out.episodes.push(piece(e, d, start, labels));
                }
            }
        }
    }
    PseudoLabeled {
        data: out,
        count,
        accuracy: (demos.truth.is_some() && count > 0).then(|| right as f64 / count as f64),
    }
}

/// The largest softmax probability of `logits`.
fn softmax_max(logits: &[f32]) -> f64 {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    let sum: f64 = logits.iter().map(|&z| (z as f64 - max).exp()).sum();
    1.0 / sum
}

/// Steps `start..start + labels.len()` of `e` with `labels` as their actions.
fn piece(e: &Episode, d: usize, start: usize, labels: Vec<usize>) -> Episode {
    let end = start + labels.len();
    Episode {
        seed: None,
        observations: e.observations[start * d..(end + 1) * d].to_vec(),
        actions: Some(Actions::Discrete(labels)),
        rewards: e.rewards[start..end].to_vec(),
        terminations: vec![false; end - start],
        truncations: vec![false; end - start],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_largest_softmax_probability() {
        assert!((softmax_max(&[0.0, 0.0]) - 0.5).abs() < 1e-12);
        let p = softmax_max(&[2.0, 0.0, -1.0]);
        let want = 2f64.exp() / (2f64.exp() + 1.0 + (-1f64).exp());
        assert!((p - want).abs() < 1e-9, "{p} {want}");
        // Large logits do not overflow.
        assert!((softmax_max(&[1000.0, 0.0]) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn continuous_actions_are_refused_with_the_reason() {
        let s = SemiSupervised {
            pseudo_labels: Some(PseudoLabels::default()),
        };
        let env = bco_envs::make("Pendulum-v1").unwrap();
        let e = s.check_env(env.as_ref()).unwrap_err().to_string();
        assert!(e.contains("Pendulum-v1") && e.contains("continuous"), "{e}");
        s.check_env(bco_envs::make("MountainCar-v0").unwrap().as_ref())
            .unwrap();
        SemiSupervised::default().check_env(env.as_ref()).unwrap();
    }

    #[test]
    fn a_confidence_that_is_no_probability_is_refused() {
        for c in [0.0, -0.1, 1.5, f64::NAN] {
            let s = SemiSupervised {
                pseudo_labels: Some(PseudoLabels { confidence: c }),
            };
            let e = s.validate().unwrap_err().to_string();
            assert!(e.contains("(0, 1]"), "{c}: {e}");
        }
        let s = SemiSupervised {
            pseudo_labels: Some(PseudoLabels::default()),
        };
        s.validate().unwrap();
    }
}
