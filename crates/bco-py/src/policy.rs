//! A trained network for Python: `PolicyCore`, behind `bco.Policy`.

use std::path::PathBuf;
use std::sync::Mutex;

use bco_nn::{Head, Net};
use numpy::ndarray::Array2;
use numpy::{AllowTypeChange, IntoPyArray, PyArrayLike2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::{guard, to_py};

/// A policy network file (a run's `policy.safetensors`, a learner's or an expert's)
/// with the generator its stochastic actions draw from.
#[pyclass(module = "bco._bco", frozen)]
pub struct PolicyCore {
    net: Net,
    /// The file's JSON metadata (env id, spaces, training config), as text.
    #[pyo3(get)]
    metadata: String,
    rng: Mutex<ChaCha8Rng>,
}

#[pymethods]
impl PolicyCore {
    #[staticmethod]
    #[pyo3(signature = (path, seed = 0))]
    fn load(path: PathBuf, seed: u64) -> PyResult<Self> {
        guard(|| {
            let (net, meta) = Net::load(&path).map_err(to_py)?;
            if meta.get("role").and_then(|v| v.as_str()) == Some("inverse_model") {
                return Err(PyValueError::new_err(format!(
                    "{} is an inverse dynamics model, not a policy; load the run's policy.safetensors",
                    path.display()
                )));
            }
            Ok(Self {
                net,
                metadata: meta.to_string(),
                rng: Mutex::new(ChaCha8Rng::seed_from_u64(seed)),
            })
        })
    }

    /// Restart the generator of stochastic actions.
    fn seed(&self, seed: u64) {
        *self.rng.lock().unwrap_or_else(|p| p.into_inner()) = ChaCha8Rng::seed_from_u64(seed);
    }

    #[getter]
    fn in_dim(&self) -> usize {
        self.net.in_dim()
    }

    /// `"discrete"`, `"continuous"` or `"tanh_gaussian"`.
    #[getter]
    fn head(&self) -> &'static str {
        match self.net.head() {
            Head::Discrete { .. } => "discrete",
            Head::Continuous { .. } => "continuous",
            Head::TanhGaussian { .. } => "tanh_gaussian",
        }
    }

    /// Actions for a batch of observations `(rows, in_dim)`: `(rows,)` int64 for a discrete
    /// head, `(rows, dim)` float32 otherwise. `deterministic`: the argmax / the (squashed)
    /// mean; else a draw (softmax for discrete heads, the squashed Gaussian for SAC's actor; a
    /// regression head has nothing to draw and gives its output).
    fn predict<'py>(
        &self,
        py: Python<'py>,
        observations: PyArrayLike2<'py, f32, AllowTypeChange>,
        deterministic: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        guard(|| {
            let obs = observations.as_array();
            let in_dim = self.net.in_dim();
            if obs.ncols() != in_dim {
                return Err(PyValueError::new_err(format!(
                    "observations of {} values; this policy takes {in_dim}",
                    obs.ncols()
                )));
            }
            let rows = obs.nrows();
            let flat: Vec<f32> = match obs.as_slice() {
                Some(s) => s.to_vec(),
                None => obs.iter().copied().collect(),
            };
            let out = if rows == 0 {
                Vec::new()
            } else {
                self.net.forward(&flat)
            };
            let k = self.net.out_dim();
            let mut rng = self.rng.lock().unwrap_or_else(|p| p.into_inner());
            match self.net.head() {
                Head::Discrete { .. } => {
                    let actions: Vec<i64> = out
                        .chunks_exact(k)
                        .map(|logits| {
                            if deterministic {
                                // The network's own argmax, as `bco eval` acts.
                                self.net.head().action(logits).as_discrete().unwrap_or(0) as i64
                            } else {
                                softmax_draw(logits, &mut *rng) as i64
                            }
                        })
                        .collect();
                    Ok(actions.into_pyarray(py).into_any())
                }
                Head::Continuous { dim, .. } | Head::TanhGaussian { dim, .. } => {
                    let dim = *dim;
                    let mut values = Vec::with_capacity(rows * dim);
                    for o in out.chunks_exact(k) {
                        match self.net.head() {
                            Head::TanhGaussian { low, high, .. } if !deterministic => values
                                .extend(bco_nn::squash(
                                    bco_nn::sample_squashed(o, &mut *rng).into_iter(),
                                    low,
                                    high,
                                )),
                            head => {
                                if let bco_envs::Action::Continuous(v) = head.action(o) {
                                    values.extend(v);
                                }
                            }
                        }
                    }
                    let a = Array2::from_shape_vec((rows, dim), values)
                        .map_err(|e| PyValueError::new_err(e.to_string()))?;
                    Ok(a.into_pyarray(py).into_any())
                }
            }
        })
    }
}

/// A draw from the softmax of `logits`.
fn softmax_draw(logits: &[f32], rng: &mut impl Rng) -> usize {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let weights: Vec<f64> = logits.iter().map(|&l| f64::from(l - max).exp()).collect();
    let total: f64 = weights.iter().sum();
    let mut u = rng.random::<f64>() * total;
    for (i, w) in weights.iter().enumerate() {
        if u < *w {
            return i;
        }
        u -= w;
    }
    logits.len() - 1
}
