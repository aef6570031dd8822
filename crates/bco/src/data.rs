//! From demonstrations to training data: the policy's `(s_t, a_t)` pairs, the inverse
//! dynamics model's `((s_t, s_{t+1}), a_t)` triples, and labels put back on demonstrations.

use bco_demos::{Actions, Dataset, Episode};
use bco_envs::{Action, Space};

use bco_nn::Targets;

/// Inputs (row-major) and targets for a network.
#[derive(Clone, Debug)]
pub struct Samples {
    pub inputs: Vec<f32>,
    pub in_dim: usize,
    pub targets: Targets,
}

impl Samples {
    pub fn len(&self) -> usize {
        self.inputs.len() / self.in_dim.max(1)
    }

    pub fn is_empty(&self) -> bool {
        self.inputs.is_empty()
    }
}

/// Empty targets of an action space.
fn empty_targets(space: &Space) -> Targets {
    match space {
        Space::Discrete { n } => Targets::Discrete {
            n: *n,
            labels: Vec::new(),
        },
        Space::Box { low, high, .. } => Targets::Continuous {
            dim: low.len(),
            values: Vec::new(),
            low: low.clone(),
            high: high.clone(),
        },
    }
}

fn push_target(targets: &mut Targets, actions: &Actions, t: usize) {
    match (targets, actions) {
        (Targets::Discrete { labels, .. }, Actions::Discrete(a)) => labels.push(a[t]),
        (Targets::Continuous { values, .. }, Actions::Continuous { dim, values: v }) => {
            values.extend_from_slice(&v[t * dim..(t + 1) * dim])
        }
        _ => unreachable!("datasets are validated against their action space"),
    }
}

/// The inverse dynamics model's input for one transition: `s_t` and `s_{t+1} - s_t`.
///
/// The model sees both states (the authors' released code fed it only `s_t`, a bug). The
/// difference is an invertible re-coding of `s_{t+1}` that puts the action's effect, often a
/// tiny velocity change, on the scale the standardizer gives it.
pub fn inverse_input(s: &[f32], next: &[f32], out: &mut Vec<f32>) {
    out.extend_from_slice(s);
    out.extend(next.iter().zip(s).map(|(n, s)| n - s));
}

/// `(s_t, a_t)` for every labeled step of `datasets` (episodes without actions are skipped).
pub fn policy_samples(datasets: &[&Dataset]) -> Samples {
    samples(datasets, 1, |e, t, d, out| {
        out.extend_from_slice(e.observation(t, d))
    })
}

/// `((s_t, s_{t+1}), a_t)` for every labeled transition of `datasets`.
pub fn inverse_samples(datasets: &[&Dataset]) -> Samples {
    samples(datasets, 2, |e, t, d, out| {
        inverse_input(e.observation(t, d), e.observation(t + 1, d), out)
    })
}

/// Every labeled step `t` of `datasets`, its action the target and its `width` observations'
/// worth of inputs what `input(episode, t, obs_dim, inputs)` appends.
fn samples(
    datasets: &[&Dataset],
    width: usize,
    input: impl Fn(&Episode, usize, usize, &mut Vec<f32>),
) -> Samples {
    let first = datasets[0];
    let d = first.obs_dim();
    let mut samples = Samples {
        inputs: Vec::new(),
        in_dim: width * d,
        targets: empty_targets(&first.action_space),
    };
    for ds in datasets {
        for e in &ds.episodes {
            let Some(actions) = &e.actions else { continue };
            for t in 0..e.len() {
                input(e, t, d, &mut samples.inputs);
                push_target(&mut samples.targets, actions, t);
            }
        }
    }
    samples
}

/// The inverse model's inputs for every transition of an episode.
pub fn episode_inverse_inputs(e: &Episode, obs_dim: usize) -> Vec<f32> {
    let mut inputs = Vec::with_capacity(e.len() * 2 * obs_dim);
    for t in 0..e.len() {
        inverse_input(
            e.observation(t, obs_dim),
            e.observation(t + 1, obs_dim),
            &mut inputs,
        );
    }
    inputs
}

/// A copy of `demos` whose actions are `labels`, episode after episode.
pub fn with_labels(demos: &Dataset, labels: &[Action]) -> Dataset {
    let mut out = demos.without_actions();
    let mut next = labels.iter();
    for e in &mut out.episodes {
        let mut actions = Actions::for_space(&demos.action_space);
        for a in next.by_ref().take(e.len()) {
            actions.push(a);
        }
        e.actions = Some(actions);
    }
    out
}

/// How well inferred labels match the true actions: the fraction correct for discrete
/// actions, the mean squared error for continuous ones.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum LabelQuality {
    Accuracy(f64),
    Mse(f64),
}

impl LabelQuality {
    pub fn value(&self) -> f64 {
        match self {
            LabelQuality::Accuracy(x) | LabelQuality::Mse(x) => *x,
        }
    }
}

/// Compare inferred labels with the true actions of `truth` (which must have them).
pub fn label_quality(truth: &Dataset, labels: &[Action]) -> Option<LabelQuality> {
    let mut actions = Vec::with_capacity(labels.len());
    for e in &truth.episodes {
        let a = e.actions.as_ref()?;
        actions.extend((0..e.len()).map(|t| a.get(t)));
    }
    if actions.len() > labels.len() {
        return None;
    }
    labels_against(&actions, labels)
}

/// Compare inferred labels with the true actions, one for one: the fraction right for discrete
/// actions, the mean squared error for continuous ones; `None` if there are none or their kinds
/// differ.
pub fn labels_against(truth: &[Action], labels: &[Action]) -> Option<LabelQuality> {
    let (mut correct, mut sq, mut values) = (0usize, 0f64, 0usize);
    for (truth, label) in truth.iter().zip(labels) {
        match (truth, label) {
            (Action::Discrete(a), Action::Discrete(b)) => correct += usize::from(a == b),
            (Action::Continuous(a), Action::Continuous(b)) => {
                for (x, y) in a.iter().zip(b) {
                    sq += f64::from(x - y).powi(2);
                    values += 1;
                }
            }
            _ => return None,
        }
    }
    Some(match truth.first()? {
        Action::Discrete(_) => LabelQuality::Accuracy(correct as f64 / truth.len() as f64),
        Action::Continuous(_) => LabelQuality::Mse(sq / values.max(1) as f64),
    })
}

/// The demonstrations' mean episode return.
pub fn mean_return(dataset: &Dataset) -> f64 {
    let r = dataset.returns();
    r.iter().sum::<f64>() / r.len().max(1) as f64
}
