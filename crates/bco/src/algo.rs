//! What every algorithm shares: the demonstrations it learns from, the state it can resume
//! from, the observer that persists each iteration, and the steps of Algorithm 1 that BCO and
//! BCO* both take (fit the inverse dynamics model, label, fit the policy, roll it out).

use bco_demos::policy::{ActionNoise, EpsilonExpert};
use bco_demos::{Dataset, Episode, Policy, RolloutConfig, collect_episodes};
use bco_envs::{Action, EnvRng, seeded_rng};
use rand::RngCore;

use crate::Error;
use crate::data::{self, LabelQuality};
pub use bco_run::{Observer, Stage, stage_rng};
use std::time::Instant;

use crate::evaluation::{Evaluator, IterationRecord, Metrics};
use bco_nn::{FitReport, Net, NetConfig, NetPolicy};

/// The demonstrations as the paper splits them.
#[derive(Clone, Debug)]
pub struct Demonstrations {
    /// `D0`: the few labeled demonstrations.
    pub labeled: Dataset,
    /// `D_demo`: the observation-only demonstrations the learner sees.
    pub unlabeled: Dataset,
    /// The same episodes as `unlabeled` with their true actions, where known: used only to
    /// report the inverse dynamics model's label accuracy, never to learn.
    pub truth: Option<Dataset>,
}

impl Demonstrations {
    /// The first `k` episodes keep their actions; the rest lose them.
    pub fn split(dataset: &Dataset, k: usize) -> Result<Self, Error> {
        let (labeled, rest) = dataset.split_labeled(k)?;
        let truth = rest.is_labeled().then(|| rest.clone());
        Ok(Self {
            labeled,
            unlabeled: rest.without_actions(),
            truth,
        })
    }

    /// All episodes observation-only (BCO's setting: no labels at all).
    pub fn all_unlabeled(dataset: &Dataset) -> Self {
        Self {
            labeled: Dataset {
                episodes: Vec::new(),
                ..dataset.clone()
            },
            unlabeled: dataset.without_actions(),
            truth: dataset.is_labeled().then(|| dataset.clone()),
        }
    }
}

/// Everything needed to continue after a finished iteration.
#[derive(Clone, Debug)]
pub struct State {
    /// The next iteration to run.
    pub next_iteration: usize,
    /// Environment steps taken by the learner (rollouts, random interaction).
    pub env_steps: usize,
    /// Evaluation steps, counted apart.
    pub eval_steps: usize,
    pub records: Vec<IterationRecord>,
    /// The latest policy.
    pub policy: Option<Net>,
    /// The latest inverse dynamics model.
    pub inverse: Option<Net>,
    /// The learner's own interaction with the environment (the inverse model's data beyond
    /// `D0`), with the actions it took.
    pub interactions: Dataset,
    /// A folder where an algorithm keeps what it needs to resume beyond the policy and the
    /// inverse model (GAIL: the generator's and discriminator's training state); the run
    /// directory's `checkpoints/learner/`. `None`: nowhere (the algorithm cannot resume).
    pub learner_dir: Option<std::path::PathBuf>,
}

impl State {
    pub fn new(template: &Dataset) -> Self {
        Self {
            next_iteration: 0,
            env_steps: 0,
            eval_steps: 0,
            records: Vec::new(),
            policy: None,
            inverse: None,
            interactions: Dataset {
                episodes: Vec::new(),
                info: bco_demos::DatasetInfo {
                    dataset_id: String::new(),
                    algorithm_name: Some("bco learner interactions".into()),
                    author: None,
                    description: Some("the learner's rollouts, with the actions it took".into()),
                },
                ..template.clone()
            },
            learner_dir: None,
        }
    }

    /// The record of the best normalized reward so far (the earliest, among equals).
    pub fn best(&self) -> Option<&IterationRecord> {
        self.records
            .iter()
            .fold(None, |best: Option<&IterationRecord>, r| match best {
                Some(b) if b.normalized_reward >= r.normalized_reward => Some(b),
                _ => Some(r),
            })
    }

    /// The normalized reward has not improved on its best for `patience` iterations
    /// (`patience` 0: never stalls).
    pub fn stalled(&self, patience: usize) -> bool {
        match (self.best(), self.records.last()) {
            (Some(best), Some(last)) if patience > 0 => last.iteration - best.iteration >= patience,
            _ => false,
        }
    }
}

/// Where a learner's finished iterations go: the run directory commits each (checkpoints,
/// `progress.csv`, then `state.json`) and tells its [`Observer`]; a learner reports what it
/// is doing through the same object.
pub trait Commit: Observer {
    fn iteration_done(&mut self, state: &State) -> Result<(), Error>;
}

/// Keeps nothing and shows nothing (a learner trained outside a run directory).
pub struct NoObserver;

impl Observer for NoObserver {}

impl Commit for NoObserver {
    fn iteration_done(&mut self, _state: &State) -> Result<(), Error> {
        Ok(())
    }
}

/// What the inverse dynamics model did in an iteration.
pub struct InverseStep {
    pub model: Net,
    pub fit: FitReport,
    pub quality: Option<LabelQuality>,
}

/// An iteration's policy: fitted by behavioral cloning ([`fit_policy`]'s `(Net, FitReport)`),
/// or learned otherwise, with the learner's own measurements.
pub struct PolicyStep {
    pub policy: Net,
    pub fit: Option<FitReport>,
    pub metrics: Metrics,
}

impl From<(Net, FitReport)> for PolicyStep {
    fn from((policy, fit): (Net, FitReport)) -> Self {
        Self {
            policy,
            fit: Some(fit),
            metrics: Metrics::new(),
        }
    }
}

/// A policy learned otherwise than by a fit (GAIL's generator, Value-DICE's actor), with the
/// learner's own measurements.
impl From<(Net, Metrics)> for PolicyStep {
    fn from((policy, metrics): (Net, Metrics)) -> Self {
        Self {
            policy,
            fit: None,
            metrics,
        }
    }
}

/// The end of every iteration: evaluate its policy, record it, and make it the state's.
pub fn finish_iteration(
    state: &mut State,
    evaluator: &Evaluator,
    observer: &mut dyn Commit,
    policy: impl Into<PolicyStep>,
    inverse: Option<InverseStep>,
    start: Instant,
) -> Result<(), Error> {
    let i = state.next_iteration;
    observer.status(&format!("iteration {i}: evaluation"));
    let PolicyStep {
        policy,
        fit,
        metrics,
    } = policy.into();
    let eval = evaluator.evaluate(&NetPolicy::new(policy.clone()))?;
    state.eval_steps += eval.steps;
    let mut record =
        IterationRecord::new(i, state.env_steps, &eval, state.eval_steps, fit.as_ref());
    record.metrics = metrics;
    if let Some(m) = inverse {
        record = record.with_inverse(&m.fit, m.quality);
        state.inverse = Some(m.model);
    }
    record.seconds = start.elapsed().as_secs_f64();
    state.records.push(record);
    state.policy = Some(policy);
    state.next_iteration = i + 1;
    Ok(())
}

/// The end of an iteration of a learner with state of its own in `state.learner_dir` (GAIL's,
/// Value-DICE's): [`finish_iteration`], commit it (the observer writes state.json), then drop
/// the previous iteration's learner state (`iter-K/` folders): it is no longer needed to resume.
pub fn finish_learner_iteration(
    state: &mut State,
    evaluator: &Evaluator,
    observer: &mut dyn Commit,
    policy: impl Into<PolicyStep>,
    start: Instant,
) -> Result<(), Error> {
    finish_iteration(state, evaluator, observer, policy, None, start)?;
    observer.iteration_done(state)?;
    if let (Some(dir), Some(prev)) = (&state.learner_dir, state.next_iteration.checked_sub(2)) {
        let _ = std::fs::remove_dir_all(dir.join(format!("iter-{prev}")));
    }
    Ok(())
}

/// modelLearning(D): fit the inverse dynamics model on labeled transitions (with a consistency
/// loss on unlabeled ones where given).
pub fn fit_inverse(
    transitions: &[&Dataset],
    config: &NetConfig,
    init: Option<&Net>,
    consistency: Option<&bco_nn::Consistency>,
    rng: &mut EnvRng,
    observer: &mut dyn Commit,
) -> Result<(Net, FitReport), Error> {
    let s = data::inverse_samples(transitions);
    if s.is_empty() {
        return Err(Error::Config(
            "the inverse dynamics model has no labeled transitions to learn from".into(),
        ));
    }
    Ok(Net::fit_observed(
        &s.inputs,
        s.in_dim,
        &s.targets,
        config,
        init,
        consistency,
        rng,
        &mut |p| observer.epoch("inverse dynamics model", p),
    )?)
}

/// label(D_demo): infer the demonstrations' actions with the inverse dynamics model, and say
/// how good the labels are where the true actions are known.
pub fn label(inverse: &Net, demos: &Demonstrations) -> (Dataset, Option<LabelQuality>) {
    let d = demos.unlabeled.obs_dim();
    let labels: Vec<Action> = demos
        .unlabeled
        .episodes
        .iter()
        .flat_map(|e| inverse.predict(&data::episode_inverse_inputs(e, d)))
        .collect();
    let quality = demos
        .truth
        .as_ref()
        .and_then(|t| data::label_quality(t, &labels));
    (data::with_labels(&demos.unlabeled, &labels), quality)
}

/// Behavioral cloning: fit the policy on labeled demonstrations.
pub fn fit_policy(
    labeled: &[&Dataset],
    config: &NetConfig,
    rng: &mut EnvRng,
    observer: &mut dyn Commit,
) -> Result<(Net, FitReport), Error> {
    let s = data::policy_samples(labeled);
    if s.is_empty() {
        return Err(Error::Config(
            "the policy has no labeled steps to learn from: give at least one labeled demonstration".into(),
        ));
    }
    Ok(Net::fit_observed(
        &s.inputs,
        s.in_dim,
        &s.targets,
        config,
        None,
        None,
        rng,
        &mut |p| observer.epoch("policy", p),
    )?)
}

/// Roll a policy out for whole episodes (with exploration noise if asked for).
pub fn rollouts(
    env_id: &str,
    policy: &Net,
    exploration: Option<ActionNoise>,
    episodes: usize,
    seed: u64,
) -> Result<Vec<Episode>, Error> {
    let spec = bco_envs::spec(env_id)?;
    let greedy = NetPolicy::new(policy.clone());
    let policy: Box<dyn Policy> = match exploration {
        None => Box::new(greedy),
        Some(noise) => {
            let space = spec.make()?.action_space().clone();
            Box::new(
                EpsilonExpert::new(greedy, noise, space)
                    .map_err(|e| Error::Config(format!("exploration noise: {e}")))?,
            )
        }
    };
    let config = RolloutConfig::new(episodes, seed);
    Ok(collect_episodes(|| spec.make(), &policy, &config, &|_| {})?)
}

/// Roll a policy out for whole episodes until at least `steps` steps are taken (BCO's
/// interaction budgets are counted in transitions, not episodes).
pub fn rollout_steps(
    env_id: &str,
    policy: &dyn Policy,
    steps: usize,
    seed: u64,
) -> Result<Vec<Episode>, Error> {
    let spec = bco_envs::spec(env_id)?;
    let mut episodes = Vec::new();
    let mut taken = 0;
    let mut chunk = 0u64;
    while taken < steps {
        // Enough episodes for the rest if each ran to its time limit, and at least one.
        let n = (steps - taken).div_ceil(spec.max_episode_steps).max(1);
        let config = RolloutConfig::new(n, seeded_rng(seed ^ chunk).next_u64());
        let more = collect_episodes(|| spec.make(), policy, &config, &|_| {})?;
        taken += more.iter().map(Episode::len).sum::<usize>();
        episodes.extend(more);
        chunk += 1;
    }
    Ok(episodes)
}
