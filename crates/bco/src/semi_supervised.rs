//! Beyond the paper: BCO\*'s inverse dynamics model learning from the observation-only
//! demonstrations too, as the paper's closing section proposes ("modifying the inverse dynamics
//! model learning algorithm in order to take advantage of advances in semi-supervised
//! learning"). Off by default, which is the paper's algorithm.
//!
//! **Confident pseudo-labels** (the self-training of FixMatch, Sohn et al., 2020): before
//! iteration `i`'s line 4, `D_demo`'s transitions whose label is confident join `D` for that
//! fit, with that label. For discrete actions the previous iteration's model labels `D_demo`
//! and a label is confident at a softmax probability of at least `confidence`; that model is
//! the run's saved `inverse_model`, so a resumed run draws the same pseudo-labels as one that
//! went straight through. For continuous actions, which have no softmax, a small ensemble of
//! inverse models fitted on bootstrap resamples of `D` labels it, and a label is confident where
//! the members agree within `max_spread`; the members are fitted again from the run's seed
//! each iteration, so a resumed run fits the same ones.
//!
//! **Consistency training** (UDA, Xie et al., 2020): every fit of the inverse dynamics model,
//! iteration 0's included, adds to its supervised loss a consistency loss on `D_demo`'s
//! transitions: the model's prediction for a perturbed `(s, s' - s)` is pulled towards its
//! prediction for the clean one ([`bco_nn::consistency`]).

use bco_demos::{Actions, Dataset, Episode};
use bco_envs::{Action, EnvRng};
use bco_nn::mlp::argmax;
use bco_nn::{FitReport, Head, Net, NetConfig, Targets};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::algo::{Commit, Demonstrations};
use crate::data::{self, LabelQuality};
use crate::evaluation::Metrics;

/// `[bco_star.semi_supervised]`: what the inverse dynamics model learns from `D_demo`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SemiSupervised {
    /// `[bco_star.semi_supervised.pseudo_labels]`: confident pseudo-labels join `D`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pseudo_labels: Option<PseudoLabels>,
    /// `[bco_star.semi_supervised.consistency]`: a consistency loss on `D_demo`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub consistency: Option<ConsistencyTraining>,
}

/// Consistency training's settings, UDA's weight.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConsistencyTraining {
    /// The consistency loss's weight against the supervised loss (UDA: 1).
    pub weight: f64,
    /// The perturbation: Gaussian noise of this many standard deviations of each input
    /// dimension (the standardizer's).
    pub noise: f64,
    /// What is perturbed: `state` (`s` alone: the same change from a nearby state, which
    /// should take the same action) or `transition` (`s` and `s' - s` alike, which may change
    /// the action that explains it).
    pub perturb: Perturb,
}

/// What consistency training perturbs of the inverse dynamics model's input `(s, s' - s)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Perturb {
    State,
    Transition,
}

impl Default for ConsistencyTraining {
    fn default() -> Self {
        Self {
            weight: 1.0,
            noise: 0.1,
            perturb: Perturb::State,
        }
    }
}

impl ConsistencyTraining {
    /// The loss as the inverse model's fit takes it, on `unlabeled`'s inputs `(s, s' - s)` of
    /// observations of `obs_dim`, its draws from `seed`.
    pub fn loss<'a>(
        &self,
        unlabeled: &'a [f32],
        obs_dim: usize,
        seed: u64,
    ) -> bco_nn::Consistency<'a> {
        bco_nn::Consistency {
            seed,
            inputs: unlabeled,
            weight: self.weight,
            noise: self.noise,
            perturbed: match self.perturb {
                Perturb::State => 0..obs_dim,
                Perturb::Transition => 0..2 * obs_dim,
            },
        }
    }
}

/// The inverse dynamics model's inputs `(s, s' - s)` of every transition of `D_demo`.
pub fn unlabeled_inputs(demos: &Demonstrations) -> Vec<f32> {
    let d = demos.unlabeled.obs_dim();
    (demos.unlabeled.episodes.iter())
        .flat_map(|e| data::episode_inverse_inputs(e, d))
        .collect()
}

/// Confident pseudo-labels: for discrete actions FixMatch's softmax threshold, for continuous
/// ones the agreement of a small bootstrap ensemble.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PseudoLabels {
    /// Discrete actions: the least softmax probability of a label that joins `D` (FixMatch:
    /// 0.95).
    pub confidence: f64,
    /// Continuous actions: the ensemble's inverse dynamics models, each fitted as M is on a
    /// bootstrap resample of `D`.
    pub members: usize,
    /// Continuous actions: the largest spread of the members' actions (their standard
    /// deviation, averaged over the action's dimensions, in the action's units) at which the
    /// members' mean joins `D`.
    pub max_spread: f64,
}

impl Default for PseudoLabels {
    fn default() -> Self {
        Self {
            confidence: 0.95,
            members: 3,
            max_spread: 0.1,
        }
    }
}

impl SemiSupervised {
    pub fn validate(&self) -> Result<(), Error> {
        if let Some(c) = &self.consistency {
            let bad = |key: &str, v: f64, range: &str, default: f64| {
                Err(Error::Config(format!(
                    "bco_star.semi_supervised.consistency: {key} {v} is out of range: give one \
                     in {range} (default {default}), or leave the section out for none"
                )))
            };
            if !(c.weight > 0.0 && c.weight <= 100.0) {
                return bad("weight", c.weight, "(0, 100]", 1.0);
            }
            if !(c.noise > 0.0 && c.noise <= 10.0) {
                return bad("noise", c.noise, "(0, 10]", 0.1);
            }
        }
        if let Some(p) = &self.pseudo_labels {
            let bad = |m: String| {
                Err(Error::Config(format!(
                    "bco_star.semi_supervised.pseudo_labels: {m}"
                )))
            };
            if !(p.confidence > 0.0 && p.confidence <= 1.0) {
                return bad(format!(
                    "confidence {} is no probability: give one in (0, 1] (FixMatch's 0.95)",
                    p.confidence
                ));
            }
            if !(2..=MAX_MEMBERS).contains(&p.members) {
                return bad(format!(
                    "members {} is out of range: an ensemble's spread needs 2 to {MAX_MEMBERS} \
                     members (default 3)",
                    p.members
                ));
            }
            if !(p.max_spread.is_finite() && p.max_spread > 0.0) {
                return bad(format!(
                    "max_spread {} must be a finite number > 0, in the action's units \
                     (default 0.1)",
                    p.max_spread
                ));
            }
        }
        Ok(())
    }
}

/// The most members an inverse dynamics ensemble may have: each is a fit of its own every
/// iteration.
pub const MAX_MEMBERS: usize = 20;

/// `D_demo`'s transitions whose pseudo-labels join `D`, with those labels.
pub struct PseudoLabeled {
    /// Each stretch of consecutive joined transitions as an episode of its own.
    pub data: Dataset,
    pub count: usize,
    /// How good they are where the true actions are known: the fraction right (discrete), the
    /// mean squared error (continuous).
    pub quality: Option<LabelQuality>,
}

/// Line 4's pseudo-labels at iteration `i > 0`: for discrete actions those `previous` (the last
/// iteration's M) gives with a softmax probability of at least `confidence`; for continuous
/// ones those on which an ensemble of `members` models, each fitted with M's settings (`net`)
/// on a bootstrap resample of `d`, agrees within `max_spread`.
pub fn pseudo_labels(
    p: &PseudoLabels,
    previous: &Net,
    d: &[&Dataset],
    net: &NetConfig,
    demos: &Demonstrations,
    rng: &mut EnvRng,
    observer: &mut dyn Commit,
) -> Result<PseudoLabeled, Error> {
    let d_demo = &demos.unlabeled;
    let dim = d_demo.obs_dim();
    let inputs: Vec<Vec<f32>> = (d_demo.episodes.iter())
        .map(|e| data::episode_inverse_inputs(e, dim))
        .collect();
    let labels = match previous.head() {
        Head::Discrete { n } => (inputs.iter())
            .map(|x| {
                let logits = previous.forward(x);
                (logits.chunks_exact(*n))
                    .map(|row| {
                        (softmax_max(row) >= p.confidence).then(|| Action::Discrete(argmax(row)))
                    })
                    .collect()
            })
            .collect(),
        _ => {
            let members = ensemble(d, net, p.members, rng, observer)?;
            (inputs.iter())
                .map(|x| agreed(&members, x, p.max_spread))
                .collect()
        }
    };
    Ok(join(demos, labels))
}

/// `members` inverse dynamics models, each fitted on a bootstrap resample of `d`'s transitions.
fn ensemble(
    d: &[&Dataset],
    net: &NetConfig,
    members: usize,
    rng: &mut EnvRng,
    observer: &mut dyn Commit,
) -> Result<Vec<Net>, Error> {
    let s = data::inverse_samples(d);
    let Targets::Continuous {
        dim,
        values,
        low,
        high,
    } = &s.targets
    else {
        return Err(Error::Config(
            "the inverse dynamics ensemble takes continuous actions".into(),
        ));
    };
    let n = s.len();
    if n == 0 {
        return Err(Error::Config(
            "the inverse dynamics ensemble has no labeled transitions to learn from".into(),
        ));
    }
    let mut out = Vec::with_capacity(members);
    for m in 0..members {
        observer.status(&format!(
            "inverse dynamics ensemble: member {} of {members}",
            m + 1
        ));
        let rows: Vec<usize> = (0..n).map(|_| rng.random_range(0..n)).collect();
        let resample = |x: &[f32], width: usize| -> Vec<f32> {
            (rows.iter())
                .flat_map(|&r| &x[r * width..(r + 1) * width])
                .copied()
                .collect()
        };
        let targets = Targets::Continuous {
            dim: *dim,
            values: resample(values, *dim),
            low: low.clone(),
            high: high.clone(),
        };
        let (member, _) = Net::fit_observed(
            &resample(&s.inputs, s.in_dim),
            s.in_dim,
            &targets,
            net,
            None,
            None,
            rng,
            &mut |e| observer.epoch("inverse dynamics ensemble", e),
        )?;
        out.push(member);
    }
    Ok(out)
}

/// The members' mean action for each row of `inputs` where their spread (the standard
/// deviation over the members, averaged over the action's dimensions) is at most `max_spread`.
fn agreed(members: &[Net], inputs: &[f32], max_spread: f64) -> Vec<Option<Action>> {
    let predictions: Vec<Vec<Action>> = members.iter().map(|m| m.predict(inputs)).collect();
    let k = members.len() as f64;
    (0..predictions.first().map_or(0, |p| p.len()))
        .map(|t| {
            let actions: Vec<&[f32]> = (predictions.iter())
                .filter_map(|p| match &p[t] {
                    Action::Continuous(a) => Some(a.as_slice()),
                    Action::Discrete(_) => None,
                })
                .collect();
            let dim = actions.first().map_or(0, |a| a.len());
            let mean: Vec<f64> = (0..dim)
                .map(|j| actions.iter().map(|a| f64::from(a[j])).sum::<f64>() / k)
                .collect();
            let spread = (0..dim)
                .map(|j| {
                    let var = actions.iter().map(|a| (f64::from(a[j]) - mean[j]).powi(2));
                    (var.sum::<f64>() / k).sqrt()
                })
                .sum::<f64>()
                / dim.max(1) as f64;
            (spread <= max_spread)
                .then(|| Action::Continuous(mean.iter().map(|&v| v as f32).collect()))
        })
        .collect()
}

/// The joined transitions of `D_demo` (`labels[k][t]`: step `t` of episode `k`, `None` where it
/// does not join), each stretch of consecutive ones an episode, with their quality.
fn join(demos: &Demonstrations, labels: Vec<Vec<Option<Action>>>) -> PseudoLabeled {
    let unlabeled = &demos.unlabeled;
    let d = unlabeled.obs_dim();
    let mut out = unlabeled.without_actions();
    out.episodes.clear();
    let mut joined = Vec::new();
    let mut truth = Vec::new();
    for (k, (e, labels)) in unlabeled.episodes.iter().zip(labels).enumerate() {
        let true_actions = (demos.truth.as_ref()).and_then(|t| t.episodes[k].actions.as_ref());
        let mut t = 0;
        while t < labels.len() {
            let start = t;
            let mut actions = Actions::for_space(&unlabeled.action_space);
            while let Some(Some(a)) = labels.get(t) {
                actions.push(a);
                joined.push(a.clone());
                truth.extend(true_actions.map(|ta| ta.get(t)));
                t += 1;
            }
            if t > start {
                out.episodes.push(piece(e, d, start, t, actions));
            }
            t += 1;
        }
    }
    // Known only where every joined transition's true action is.
    let quality = (truth.len() == joined.len())
        .then(|| data::labels_against(&truth, &joined))
        .flatten();
    PseudoLabeled {
        count: joined.len(),
        data: out,
        quality,
    }
}

/// The options' measurements of an iteration, as the learner's own metrics: the pseudo-labels
/// that joined and their quality, the inverse model's last consistency loss.
pub fn record(pseudo: Option<&PseudoLabeled>, inverse_fit: &FitReport, metrics: &mut Metrics) {
    if let Some(&loss) = inverse_fit.consistency_losses.last() {
        metrics.insert("consistency_loss".into(), loss);
    }
    let Some(p) = pseudo else { return };
    metrics.insert("pseudo_labels".into(), p.count as f64);
    match p.quality {
        Some(LabelQuality::Accuracy(a)) => metrics.insert("pseudo_label_accuracy".into(), a),
        Some(LabelQuality::Mse(e)) => metrics.insert("pseudo_label_mse".into(), e),
        None => None,
    };
}

/// The largest softmax probability of `logits`.
fn softmax_max(logits: &[f32]) -> f64 {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    let sum: f64 = logits.iter().map(|&z| (z as f64 - max).exp()).sum();
    1.0 / sum
}

/// Steps `start..end` of `e` with `actions` as their actions.
fn piece(e: &Episode, d: usize, start: usize, end: usize, actions: Actions) -> Episode {
    Episode {
        seed: None,
        observations: e.observations[start * d..(end + 1) * d].to_vec(),
        actions: Some(actions),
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

    /// An ensemble too small, a spread not positive and a confidence that is no probability
    /// are refused; the defaults pass (the consistency settings' with them).
    #[test]
    fn pseudo_label_settings_out_of_range_are_refused() {
        let refusal = |confidence, members, max_spread| {
            let pseudo_labels = PseudoLabels {
                confidence,
                members,
                max_spread,
            };
            let s = SemiSupervised {
                pseudo_labels: Some(pseudo_labels),
                ..Default::default()
            };
            s.validate().unwrap_err().to_string()
        };
        for (members, max_spread, words) in [
            (1, 0.05, "members 1 is out of range"),
            (MAX_MEMBERS + 1, 0.05, "members 21"),
            (3, 0.0, "max_spread 0"),
            (3, f64::NAN, "max_spread NaN"),
        ] {
            let e = refusal(0.95, members, max_spread);
            assert!(e.contains(words), "{e}");
        }
        for c in [0.0, -0.1, 1.5, f64::NAN] {
            let e = refusal(c, 3, 0.1);
            assert!(e.contains("(0, 1]"), "{c}: {e}");
        }
        let s = SemiSupervised {
            pseudo_labels: Some(PseudoLabels::default()),
            consistency: Some(ConsistencyTraining::default()),
        };
        s.validate().unwrap();
    }

    #[test]
    fn consistency_settings_out_of_range_are_refused_naming_the_key() {
        for (weight, noise, key) in [
            (0.0, 0.1, "weight"),
            (f64::NAN, 0.1, "weight"),
            (101.0, 0.1, "weight"),
            (1.0, 0.0, "noise"),
            (1.0, f64::INFINITY, "noise"),
        ] {
            let s = SemiSupervised {
                consistency: Some(ConsistencyTraining {
                    weight,
                    noise,
                    ..Default::default()
                }),
                ..Default::default()
            };
            let e = s.validate().unwrap_err().to_string();
            assert!(e.contains(&format!("consistency: {key}")), "{e}");
        }
    }
}
