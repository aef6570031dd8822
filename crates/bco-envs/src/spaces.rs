//! Observation and action spaces, as Gymnasium's `Box` and `Discrete`.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::{Action, EnvError};

/// A Gymnasium space. Boxes are float32, as every environment here uses them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type")]
pub enum Space {
    /// `Discrete(n)`: the integers `0..n`.
    Discrete { n: usize },
    /// `Box(low, high, shape, float32)`; `low` and `high` are flattened, row-major.
    Box {
        low: Vec<f32>,
        high: Vec<f32>,
        shape: Vec<usize>,
    },
}

impl Space {
    /// A box with the given bounds and a one-dimensional shape.
    pub fn boxed(low: Vec<f32>, high: Vec<f32>) -> Self {
        assert_eq!(low.len(), high.len(), "box bounds of different lengths");
        let shape = vec![low.len()];
        Space::Box { low, high, shape }
    }

    /// A box whose every component lies in `[low, high]`.
    pub fn uniform_box(low: f32, high: f32, dim: usize) -> Self {
        Self::boxed(vec![low; dim], vec![high; dim])
    }

    /// Number of float components of a value of this space (1 for `Discrete`).
    pub fn flat_dim(&self) -> usize {
        match self {
            Space::Discrete { .. } => 1,
            Space::Box { low, .. } => low.len(),
        }
    }

    /// `Discrete`'s `n`, or `None` for a box.
    pub fn n(&self) -> Option<usize> {
        match self {
            Space::Discrete { n } => Some(*n),
            Space::Box { .. } => None,
        }
    }

    pub fn is_discrete(&self) -> bool {
        matches!(self, Space::Discrete { .. })
    }

    /// A short human description, as Gymnasium prints it: `Discrete(3)`, `Box(-1.0, 1.0, (1,), float32)`.
    pub fn describe(&self) -> String {
        match self {
            Space::Discrete { n } => format!("Discrete({n})"),
            Space::Box { low, high, shape } => {
                let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
                let shape = if dims.len() == 1 {
                    format!("({},)", dims[0])
                } else {
                    format!("({})", dims.join(", "))
                };
                let same = |v: &[f32]| v.iter().all(|x| x.to_bits() == v[0].to_bits());
                if !low.is_empty() && same(low) && same(high) {
                    format!("Box({:?}, {:?}, {shape}, float32)", low[0], high[0])
                } else {
                    format!("Box({low:?}, {high:?}, {shape}, float32)")
                }
            }
        }
    }

    /// Draw a value uniformly, as Gymnasium's `space.sample()` does for bounded spaces
    /// (unbounded box components: standard normal; half-bounded: shifted exponential).
    pub fn sample(&self, rng: &mut dyn rand::RngCore) -> Action {
        match self {
            Space::Discrete { n } => Action::Discrete(rng.random_range(0..*n)),
            Space::Box { low, high, .. } => Action::Continuous(
                low.iter()
                    .zip(high)
                    .map(|(&lo, &hi)| sample_interval(lo, hi, rng))
                    .collect(),
            ),
        }
    }

    /// Check that an action has this space's kind and size (and, for `Discrete`, is in range).
    /// Continuous values outside the bounds are accepted: environments clip them as Gymnasium's do.
    pub fn check_action(&self, env: &str, action: &Action) -> Result<(), EnvError> {
        match (self, action) {
            (Space::Discrete { n }, Action::Discrete(a)) => {
                if *a < *n {
                    Ok(())
                } else {
                    Err(EnvError::ActionOutOfRange {
                        n: *n,
                        got: *a as i64,
                    })
                }
            }
            (Space::Box { low, .. }, Action::Continuous(v)) => {
                if v.len() == low.len() {
                    Ok(())
                } else {
                    Err(EnvError::WrongActionDim {
                        env: env.to_string(),
                        expected: low.len(),
                        got: v.len(),
                    })
                }
            }
            _ => Err(EnvError::WrongActionKind {
                env: env.to_string(),
                expected: self.kind(),
                got: action.kind(),
            }),
        }
    }

    fn kind(&self) -> &'static str {
        match self {
            Space::Discrete { .. } => "discrete",
            Space::Box { .. } => "continuous",
        }
    }
}

fn sample_interval(lo: f32, hi: f32, rng: &mut dyn rand::RngCore) -> f32 {
    use rand_distr::{Distribution, Exp1, StandardNormal};
    match (lo.is_finite(), hi.is_finite()) {
        (true, true) => lo + (hi - lo) * rng.random::<f32>(),
        (false, false) => StandardNormal.sample(rng),
        (true, false) => lo + Distribution::<f32>::sample(&Exp1, rng),
        (false, true) => hi - Distribution::<f32>::sample(&Exp1, rng),
    }
}
