//! burn helpers the trainers share: Adam (with PyTorch's betas) and its saved state, the
//! global gradient-norm clip, PyTorch's orthogonal initialization, and a tensor from a `Vec`.

use burn::module::ParamId;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Bytes, Device, Tensor, TensorData};
use rand::Rng;
use rand_distr::StandardNormal;

use crate::NnError;
use crate::mlp::Dense;
use crate::train::read;

/// A `[rows, cols]` tensor of row-major `v` on `device`.
pub fn tensor2(v: Vec<f32>, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v, [rows, cols]), device)
}

/// Adam with PyTorch's betas and this `epsilon`, going on from `saved` (burn's optimizer
/// record as burnpack bytes) unless it is empty.
pub fn adam(epsilon: f64, saved: Vec<u8>) -> Result<ModuleOptimizer, NnError> {
    let optim = crate::adam::FusedAdam::module_optimizer(epsilon as f32);
    if saved.is_empty() {
        return Ok(optim);
    }
    optim
        .from_bytes(Bytes::from_bytes_vec(saved))
        .map_err(|e| NnError::Backend(format!("optimizer state: {e:?}")))
}

/// An optimizer's state as burnpack bytes, for a checkpoint.
pub fn adam_bytes(optim: &ModuleOptimizer) -> Result<Vec<u8>, NnError> {
    optim
        .into_bytes()
        .map(|b| b.to_vec())
        .map_err(|e| NnError::Backend(format!("optimizer state: {e:?}")))
}

/// The rank of a parameter tensor (weights are matrices, biases and log stds vectors).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamRank {
    One,
    Two,
}

/// Scale the gradients of the parameters `ids` so that their global L2 norm is at most
/// `max_norm` (PyTorch's `clip_grad_norm_`, which SB3 applies; burn's own clipping is per
/// tensor).
pub fn clip_grad_norm(
    grads: &mut GradientsParams,
    ids: &[(ParamId, ParamRank)],
    max_norm: f64,
) -> Result<(), NnError> {
    let mut sq = 0f64;
    for &(id, rank) in ids {
        let s = match rank {
            ParamRank::Two => grads.get::<2>(id).map(|g| g.square().sum()),
            ParamRank::One => grads.get::<1>(id).map(|g| g.square().sum()),
        };
        if let Some(s) = s {
            sq += read(s)?[0] as f64;
        }
    }
    // PyTorch: clip_coef = max_norm / (norm + 1e-6), applied when below 1.
    let coef = max_norm / (sq.sqrt() + 1e-6);
    if coef < 1.0 {
        for &(id, rank) in ids {
            match rank {
                ParamRank::Two => {
                    if let Some(g) = grads.remove::<2>(id) {
                        grads.register(id, g.mul_scalar(coef));
                    }
                }
                ParamRank::One => {
                    if let Some(g) = grads.remove::<1>(id) {
                        grads.register(id, g.mul_scalar(coef));
                    }
                }
            }
        }
    }
    Ok(())
}

/// Orthogonal `[in][out]` weights with `gain` (PyTorch's `orthogonal_` on the `[out, in]`
/// matrix: QR of a Gaussian matrix, signs fixed by R's diagonal), zero biases.
pub fn orthogonal(in_dim: usize, out_dim: usize, gain: f32, rng: &mut impl Rng) -> Dense {
    // Work on the taller orientation: columns to orthonormalize.
    let (rows, cols) = (out_dim.max(in_dim), out_dim.min(in_dim));
    let mut a: Vec<Vec<f64>> = (0..cols)
        .map(|_| {
            (0..rows)
                .map(|_| rng.sample::<f64, _>(StandardNormal))
                .collect()
        })
        .collect();
    // Modified Gram-Schmidt on the columns: the Q of a QR with R's diagonal positive.
    for j in 0..cols {
        let (done, rest) = a.split_at_mut(j);
        let col = &mut rest[0];
        for q in done.iter() {
            let dot: f64 = col.iter().zip(q).map(|(x, y)| x * y).sum();
            for (x, y) in col.iter_mut().zip(q) {
                *x -= dot * y;
            }
        }
        let norm = col.iter().map(|x| x * x).sum::<f64>().sqrt();
        for v in col.iter_mut() {
            *v /= norm;
        }
    }
    // a[j] is column j of Q (rows x cols); the [out, in] matrix is Q or its transpose.
    let mut w = vec![0f32; in_dim * out_dim];
    for (j, col) in a.iter().enumerate() {
        for (i, &v) in col.iter().enumerate() {
            // element (row i, col j) of Q
            let (o, inp) = if out_dim >= in_dim { (i, j) } else { (j, i) };
            w[inp * out_dim + o] = gain * v as f32;
        }
    }
    Dense {
        in_dim,
        out_dim,
        w,
        b: vec![0.0; out_dim],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Orthogonal init: the `[out, in]` matrix has orthonormal rows (wide) or columns (tall),
    /// scaled by the gain.
    #[test]
    fn orthogonal_weights_are_orthonormal_times_the_gain() {
        let mut rng = bco_envs::seeded_rng(1);
        for (i, o) in [(5, 3), (3, 5), (4, 4), (64, 1)] {
            let d = orthogonal(i, o, 2.0, &mut rng);
            // W[out][in] = d.w[in * o + out]
            let w = |out: usize, inp: usize| d.w[inp * o + out] as f64;
            let (short, long) = (i.min(o), i.max(o));
            for a in 0..short {
                for b in 0..short {
                    let dot: f64 = (0..long)
                        .map(|k| {
                            if o <= i {
                                w(a, k) * w(b, k)
                            } else {
                                w(k, a) * w(k, b)
                            }
                        })
                        .sum();
                    let want = if a == b { 4.0 } else { 0.0 };
                    assert!((dot - want).abs() < 1e-5, "{i}x{o}: <{a},{b}> = {dot}");
                }
            }
            assert!(d.b.iter().all(|&b| b == 0.0));
        }
    }
}
