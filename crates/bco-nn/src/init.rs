//! Initial weights: PyTorch's `nn.Linear` default and its orthogonal initialization.

use bco_envs::EnvRng;
use rand::Rng;
use rand_distr::StandardNormal;

use crate::mlp::Dense;

/// The widths of a net's layers' inputs and outputs: `in_dim`, the hidden widths, `out_dim`.
pub fn layer_dims(in_dim: usize, hidden: &[usize], out_dim: usize) -> Vec<usize> {
    std::iter::once(in_dim)
        .chain(hidden.iter().copied())
        .chain([out_dim])
        .collect()
}

/// PyTorch's default `nn.Linear` initialization: weights and biases `U(-k, k)`,
/// `k = 1/sqrt(fan_in)`.
pub fn init_layers(dims: &[usize], rng: &mut EnvRng) -> Vec<Dense> {
    dims.windows(2)
        .map(|d| {
            let (in_dim, out_dim) = (d[0], d[1]);
            let k = 1.0 / (in_dim as f32).sqrt();
            let mut draw = |len: usize| -> Vec<f32> {
                (0..len)
                    .map(|_| k * (2.0 * rng.random::<f32>() - 1.0))
                    .collect()
            };
            // The weights, then the biases.
            Dense {
                in_dim,
                out_dim,
                w: draw(in_dim * out_dim),
                b: draw(out_dim),
            }
        })
        .collect()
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
        col.iter_mut().for_each(|v| *v /= norm);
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
