//! Consistency training on unlabeled inputs (UDA: Xie et al., "Unsupervised Data Augmentation
//! for Consistency Training", 2020), a second loss a [`Net::fit`](crate::Net::fit) may take.
//!
//! Each minibatch of labeled rows is joined by as many unlabeled rows, drawn at random with
//! replacement. For each, the net's output on the clean input is the target (no gradient flows
//! through it) of its output on the input perturbed by Gaussian noise of `noise` standard
//! deviations in every dimension (the fit standardizes its inputs, so this is each dimension's
//! own scale). The step minimizes
//!
//! ```text
//! supervised loss (mean over the labeled rows) + weight * consistency loss (mean over the unlabeled)
//! ```
//!
//! with the consistency loss the KL divergence of the perturbed input's softmax from the clean
//! one's for a discrete head, the mean squared difference of the outputs for a continuous one.
//! The validation loss, which picks the kept weights and stops the fit, stays the supervised
//! loss on held-out labeled rows.

use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

use crate::NnError;
use bco_envs::EnvRng;

/// The unlabeled inputs of a fit and the consistency loss's settings.
#[derive(Clone, Debug)]
pub struct Consistency<'a> {
    /// Unlabeled inputs, `[samples][in_dim]`, in the units of the labeled ones.
    pub inputs: &'a [f32],
    /// The consistency loss's weight against the supervised loss (UDA: 1).
    pub weight: f64,
    /// The perturbation's standard deviation, in standard deviations of each input dimension.
    pub noise: f64,
    /// The input dimensions perturbed (all: `0..in_dim`); the others are left as they are.
    pub perturbed: std::ops::Range<usize>,
    /// The seed of the unlabeled rows' and the perturbations' draws: a generator of their own,
    /// so that the fit's (its split, initial weights and shuffles) draws what it would without
    /// the consistency loss.
    pub seed: u64,
}

impl Consistency<'_> {
    /// The unlabeled rows, after checking them and the settings.
    pub(crate) fn check(&self, in_dim: usize) -> Result<usize, NnError> {
        let bad = |s: String| Err(NnError::BadConsistency(s));
        if !(self.weight.is_finite() && self.weight >= 0.0) {
            return bad(format!(
                "weight {} must be a finite number >= 0 (UDA's is 1)",
                self.weight
            ));
        }
        if !(self.noise.is_finite() && self.noise > 0.0) {
            return bad(format!(
                "noise {} must be a finite number > 0 (standard deviations of each input)",
                self.noise
            ));
        }
        if in_dim == 0 || !self.inputs.len().is_multiple_of(in_dim) {
            return bad(format!(
                "{} unlabeled input values are not a whole number of samples of dimension \
                 {in_dim}",
                self.inputs.len()
            ));
        }
        if self.perturbed.is_empty() || self.perturbed.end > in_dim {
            return bad(format!(
                "the perturbed dimensions {:?} are not a non-empty range of the {in_dim} inputs",
                self.perturbed
            ));
        }
        if self.inputs.is_empty() {
            return bad("no unlabeled inputs: give at least one, or no consistency loss".into());
        }
        crate::error::check_finite("unlabeled input", self.inputs, in_dim)?;
        Ok(self.inputs.len() / in_dim)
    }
}

/// A fit's unlabeled rows, standardized, and the consistency loss's settings as the step takes
/// them.
pub(crate) struct Unlabeled {
    /// `[rows][in_dim]`, standardized as the labeled inputs are.
    pub x: Vec<f32>,
    pub in_dim: usize,
    pub weight: f32,
    pub noise: f32,
    pub perturbed: std::ops::Range<usize>,
}

/// One step's unlabeled rows: clean and perturbed, `[rows][in_dim]` each.
pub(crate) struct UnlabeledBatch {
    pub clean: Vec<f32>,
    pub perturbed: Vec<f32>,
    pub rows: usize,
}

impl Unlabeled {
    /// The draws of one epoch, from a generator seeded by the consistency loss's own: drawn
    /// before the epoch trains, so that an epoch trained ahead on another thread draws what it
    /// would in turn.
    pub fn epoch_rng(rng: &mut EnvRng) -> EnvRng {
        EnvRng::seed_from_u64(rng.random())
    }

    /// `rows` unlabeled rows drawn with replacement, and their perturbed copies.
    pub fn batch(&self, rows: usize, rng: &mut EnvRng) -> UnlabeledBatch {
        let (d, n) = (self.in_dim, self.x.len() / self.in_dim);
        let mut clean = Vec::with_capacity(rows * d);
        let mut perturbed = Vec::with_capacity(rows * d);
        for _ in 0..rows {
            let i = rng.random_range(0..n);
            let row = &self.x[i * d..(i + 1) * d];
            clean.extend_from_slice(row);
            perturbed.extend_from_slice(row);
            let at = perturbed.len() - d;
            for v in &mut perturbed[at + self.perturbed.start..at + self.perturbed.end] {
                *v += self.noise * rng.sample::<f32, _>(StandardNormal);
            }
        }
        UnlabeledBatch {
            clean,
            perturbed,
            rows,
        }
    }
}

/// The consistency loss of the rows of `out` against the clean rows' `target` (both `[rows][n]`,
/// logits for `discrete`), summed over the rows; writes `scale * d loss / d out` into `grad`.
pub(crate) fn loss_and_grad(
    out: &[f32],
    target: &[f32],
    n: usize,
    discrete: bool,
    scale: f32,
    grad: &mut [f32],
) -> f64 {
    let mut total = 0f64;
    let rows = out.chunks_exact(n).zip(target.chunks_exact(n));
    for ((o, t), g) in rows.zip(grad.chunks_exact_mut(n)) {
        if discrete {
            let (log_p, log_q) = (log_softmax(t), log_softmax(o));
            for ((g, &lp), &lq) in g.iter_mut().zip(&log_p).zip(&log_q) {
                let p = lp.exp();
                total += f64::from(p * (lp - lq));
                // d KL(p || softmax(o)) / d o = softmax(o) - p.
                *g = (lq.exp() - p) * scale;
            }
        } else {
            let f = 2.0 / n as f32 * scale;
            let mut sq = 0f32;
            for ((g, &v), &c) in g.iter_mut().zip(o).zip(t) {
                sq += (v - c) * (v - c);
                *g = (v - c) * f;
            }
            total += f64::from(sq / n as f32);
        }
    }
    total
}

fn log_softmax(z: &[f32]) -> Vec<f32> {
    let max = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let log_sum = z.iter().map(|&v| (v - max).exp()).sum::<f32>().ln();
    z.iter().map(|&v| v - max - log_sum).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The written gradient is the loss's own, by central differences, for both heads.
    #[test]
    fn the_gradient_is_the_losss() {
        let out = [0.3f32, -1.2, 0.8, 2.0, 0.1, -0.4];
        let target = [1.0f32, 0.0, -0.5, 0.2, 0.2, 0.9];
        for discrete in [true, false] {
            let mut g = [0f32; 6];
            loss_and_grad(&out, &target, 3, discrete, 0.5, &mut g);
            for k in 0..6 {
                let at = |h: f32| {
                    let mut o = out;
                    o[k] += h;
                    loss_and_grad(&o, &target, 3, discrete, 1.0, &mut [0f32; 6])
                };
                let fd = (at(1e-3) - at(-1e-3)) / 2e-3 * 0.5;
                assert!((fd - f64::from(g[k])).abs() < 1e-3, "{discrete} {k}");
            }
        }
        // Agreement is no loss.
        let mut g = [0f32; 6];
        assert!(loss_and_grad(&out, &out, 3, true, 1.0, &mut g).abs() < 1e-6);
        assert!(g.iter().all(|v| v.abs() < 1e-6));
    }

    #[test]
    fn bad_settings_are_refused_naming_them() {
        let x = [0f32; 6];
        let c = |weight, noise, inputs| Consistency {
            inputs,
            weight,
            noise,
            perturbed: 0..3,
            seed: 0,
        };
        for (bad, word) in [
            (c(-1.0, 0.1, &x), "weight"),
            (c(f64::NAN, 0.1, &x), "weight"),
            (c(1.0, 0.0, &x), "noise"),
            (c(1.0, f64::INFINITY, &x), "noise"),
            (c(1.0, 0.1, &x[..5]), "whole number"),
            (c(1.0, 0.1, &[]), "no unlabeled inputs"),
        ] {
            let e = bad.check(3).unwrap_err().to_string();
            assert!(e.contains(word), "{e}");
        }
        let e = c(1.0, 0.1, &[0.0, f32::NAN, 0.0])
            .check(3)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unlabeled input of sample 0, component 1"),
            "{e}"
        );
        assert_eq!(c(1.0, 0.1, &x).check(3).unwrap(), 2);
        for perturbed in [0..0, 2..4] {
            let e = Consistency {
                perturbed,
                ..c(1.0, 0.1, &x)
            }
            .check(3)
            .unwrap_err();
            assert!(e.to_string().contains("perturbed dimensions"), "{e}");
        }
    }
}
