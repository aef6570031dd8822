//! The learner's states (standardized with the expert's statistics, with the absorbing
//! indicator), the expert's transitions with their absorbing states, and the agent's steps
//! stored the same way.

use bco_demos::{Actions, Dataset};
use rand::Rng;
use rand::seq::SliceRandom;

use crate::Error;
use bco_nn::mlp::{STD_FLOOR, Standardizer};
use bco_rl::{Batch, ReplayBuffer};

/// Standardization with the expert's statistics and the absorbing indicator: what the
/// learner's networks see.
pub(super) struct States {
    pub(super) obs_dim: usize,
    pub(super) shift: Vec<f32>,
    pub(super) scale: Vec<f32>,
}

impl States {
    /// The release's `shift = -mean`, `scale = 1 / (std + 1e-3)` over the expert's states;
    /// with `unscaled_constant`, scale 1 where the std is under `STD_FLOOR`.
    pub(super) fn fit(
        expert: &[&Dataset],
        obs_dim: usize,
        normalize: bool,
        unscaled_constant: bool,
    ) -> Self {
        let rows: Vec<f32> = expert
            .iter()
            .flat_map(|d| d.episodes.iter())
            .flat_map(|e| e.observations[..e.len() * obs_dim].iter().copied())
            .collect();
        let n = rows.len() / obs_dim.max(1);
        let (shift, scale) = if normalize && n > 0 {
            let st = Standardizer::fit(&rows, obs_dim, 0..n);
            // Standardizer::fit floors a vanishing std to 1; the release adds 1e-3 instead.
            let scale = (0..obs_dim)
                .map(|k| {
                    let m = st.mean[k] as f64;
                    let var = (0..n)
                        .map(|r| (rows[r * obs_dim + k] as f64 - m).powi(2))
                        .sum::<f64>()
                        / n as f64;
                    let s = var.sqrt();
                    if unscaled_constant && s < STD_FLOOR {
                        1.0
                    } else {
                        (1.0 / (s + 1e-3)) as f32
                    }
                })
                .collect();
            (st.mean.iter().map(|m| -m).collect(), scale)
        } else {
            (vec![0.0; obs_dim], vec![1.0; obs_dim])
        };
        Self {
            obs_dim,
            shift,
            scale,
        }
    }

    pub(super) fn state_dim(&self) -> usize {
        self.obs_dim + 1
    }

    /// A non-absorbing state: standardized, indicator 0.
    pub(super) fn state(&self, obs: &[f32]) -> Vec<f32> {
        let mut s: Vec<f32> = obs
            .iter()
            .zip(self.shift.iter().zip(&self.scale))
            .map(|(&o, (&sh, &sc))| (o + sh) * sc)
            .collect();
        s.push(0.0);
        s
    }

    /// The absorbing state: zeros, indicator 1.
    pub(super) fn absorbing(&self) -> Vec<f32> {
        let mut s = vec![0.0; self.obs_dim];
        s.push(1.0);
        s
    }
}

/// `[low, high]` onto `[-1, 1]` (the release's action normalization).
pub(super) fn unsquash(a: &[f32], low: &[f32], high: &[f32]) -> Vec<f32> {
    a.iter()
        .zip(low.iter().zip(high))
        .map(|(&a, (&lo, &hi))| 2.0 * (a - lo) / (hi - lo) - 1.0)
        .collect()
}

/// The expert's transitions in the learner's terms, with one absorbing transition after each
/// episode that ended by termination.
pub(super) fn expert_transitions(
    demos: &Dataset,
    states: &States,
    low: &[f32],
    high: &[f32],
) -> Result<ReplayBuffer, Error> {
    let (o, a) = (states.obs_dim, low.len());
    let total: usize = demos.episodes.iter().map(|e| e.len() + 1).sum();
    let mut buffer = ReplayBuffer::new(states.state_dim(), a, total.max(1));
    for e in &demos.episodes {
        let Some(Actions::Continuous { dim, values }) = &e.actions else {
            return Err(Error::Config(
                "value-dice needs demonstrations with continuous actions: set labeled to the number of demonstrations".into(),
            ));
        };
        if *dim != a {
            return Err(Error::Config(format!(
                "value-dice: the demonstrations' actions have {dim} dimensions, the env's {a}"
            )));
        }
        for t in 0..e.len() {
            let terminal = e.terminations.get(t).copied().unwrap_or(false);
            let next = if terminal {
                states.absorbing()
            } else {
                states.state(e.observation(t + 1, o))
            };
            let action = unsquash(&values[t * a..(t + 1) * a], low, high);
            buffer.push(
                &states.state(e.observation(t, o)),
                &action,
                0.0,
                &next,
                false,
            );
            if terminal {
                buffer.push(&next, &vec![0.0; a], 0.0, &next, false);
            }
        }
    }
    if buffer.is_empty() {
        return Err(Error::Config(
            "value-dice: the demonstrations hold no transitions".into(),
        ));
    }
    Ok(buffer)
}

/// Expert batches: successive random permutations of the expert transitions, `batch_size`
/// at a time across permutation boundaries (the release's `repeat().shuffle(n).batch(b)`).
pub(super) struct ExpertStream {
    pub(super) order: Vec<usize>,
    pub(super) next: usize,
}

impl ExpertStream {
    pub(super) fn new(n: usize) -> Self {
        Self {
            order: (0..n).collect(),
            next: n,
        }
    }

    pub(super) fn batch(
        &mut self,
        data: &ReplayBuffer,
        size: usize,
        rng: &mut impl Rng,
        out: &mut Batch,
    ) {
        let rows: Vec<usize> = (0..size)
            .map(|_| {
                if self.next == self.order.len() {
                    self.order.shuffle(rng);
                    self.next = 0;
                }
                self.next += 1;
                self.order[self.next - 1]
            })
            .collect();
        data.gather(&rows, out);
    }
}

/// Store one of the agent's steps `(s, a, next observation)`, taken after `elapsed` steps of
/// its episode: a terminated step leads to the absorbing state, followed by up to
/// `absorbing_per_episode` absorbing-to-absorbing transitions with random actions (fewer
/// where the time limit `max_steps` would have come first: the release's rule).
pub(super) fn store_step(
    replay: &mut ReplayBuffer,
    states: &States,
    (s, a, next_obs): (&[f32], &[f32], &[f32]),
    terminated: bool,
    elapsed: usize,
    (absorbing_per_episode, max_steps): (usize, usize),
    rng: &mut impl Rng,
) {
    let next = if terminated {
        states.absorbing()
    } else {
        states.state(next_obs)
    };
    replay.push(s, a, 0.0, &next, false);
    if terminated {
        for _ in 0..absorbing_per_episode.min(max_steps.saturating_sub(elapsed)) {
            let random: Vec<f32> = (0..a.len())
                .map(|_| rng.random_range(-1.0f32..=1.0))
                .collect();
            replay.push(&next, &random, 0.0, &next, false);
        }
    }
}
