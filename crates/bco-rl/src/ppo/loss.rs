//! PPO's loss, Stable-Baselines3's: the clipped surrogate, the value loss and the entropy
//! bonus, and their gradients at the actor's and the value network's outputs (written out,
//! checked against burn's autodiff of the same loss in the tests), then through the networks
//! on bco's MLP kernel.

use bco_nn::kernel::LayerGrad;

use super::{Dist, Minibatch, ONE, Ppo};
use crate::HALF_LOG_2PI;

/// A minibatch's log-probabilities and entropies, row by row, and what their gradients need.
pub(super) struct Likelihood {
    pub(super) log_prob: Vec<f32>,
    pub(super) entropy: Vec<f32>,
    /// Categorical: `log softmax` of the logits (`[b, n]`); Gaussian: `(a - mean) / std`.
    inner: Vec<f32>,
}

impl Ppo {
    /// `log pi(a|s)` and the entropy of `pi(.|s)` row by row, from the actor's outputs `out`
    /// (`[b, n]` logits, or `[b, d]` means) and the actions (discrete: indices as floats).
    pub(super) fn likelihood(&self, out: &[f32], actions: &[f32], b: usize) -> Likelihood {
        let mut like = Likelihood {
            log_prob: vec![0.0; b],
            entropy: vec![0.0; b],
            inner: vec![0.0; out.len()],
        };
        match &self.dist {
            Dist::Categorical { n } => {
                for (r, (z, logp)) in out
                    .chunks_exact(*n)
                    .zip(like.inner.chunks_exact_mut(*n))
                    .enumerate()
                {
                    let max = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    let lse = max + z.iter().map(|&v| (v - max).exp()).sum::<f32>().ln();
                    for (l, &v) in logp.iter_mut().zip(z) {
                        *l = v - lse;
                    }
                    like.log_prob[r] = logp[(actions[r] as usize).min(n - 1)];
                    like.entropy[r] = -logp.iter().map(|&l| l.exp() * l).sum::<f32>();
                }
            }
            Dist::Gaussian { low, .. } => {
                let d = low.len();
                let h: f32 = self.log_std.iter().map(|&ls| ls + 0.5 + HALF_LOG_2PI).sum();
                for r in 0..b {
                    let mut lp = 0f32;
                    for j in 0..d {
                        let i = r * d + j;
                        let ls = self.log_std[j];
                        let z = (actions[i] - out[i]) / ls.exp();
                        like.inner[i] = z;
                        lp += -0.5 * z * z - ls - HALF_LOG_2PI;
                    }
                    like.log_prob[r] = lp;
                    like.entropy[r] = h;
                }
            }
        }
        like
    }

    /// The gradients at the actor's outputs and at the log standard deviation of a loss whose
    /// gradient is `g_lp` at each row's log-probability and `g_h` at its entropy.
    pub(super) fn likelihood_backward(
        &self,
        like: &Likelihood,
        out: &[f32],
        actions: &[f32],
        g_lp: &[f32],
        g_h: &[f32],
    ) -> (Vec<f32>, Vec<f32>) {
        let mut d_out = vec![0f32; out.len()];
        let mut d_log_std = vec![0f32; self.log_std.len()];
        match &self.dist {
            Dist::Categorical { n } => {
                let rows = d_out.chunks_exact_mut(*n).zip(like.inner.chunks_exact(*n));
                for (r, (d, logp)) in rows.enumerate() {
                    // d log p_a / d z_j = 1[j = a] - p_j; d H / d z_j = -p_j (log p_j + H).
                    let a = (actions[r] as usize).min(n - 1);
                    for (j, (d, &l)) in d.iter_mut().zip(logp).enumerate() {
                        let p = l.exp();
                        let hit = if j == a { 1.0 } else { 0.0 };
                        *d = g_lp[r] * (hit - p) - g_h[r] * p * (l + like.entropy[r]);
                    }
                }
            }
            Dist::Gaussian { low, .. } => {
                let d = low.len();
                let rows = d_out.chunks_exact_mut(d).zip(like.inner.chunks_exact(d));
                for (r, (d_out, z)) in rows.enumerate() {
                    let per_dim = d_out.iter_mut().zip(z).zip(&mut d_log_std);
                    for (((d_mean, &z), d_ls), &ls) in per_dim.zip(&self.log_std) {
                        // log p = -z^2 / 2 - log std - c, z = (a - mean) / std.
                        *d_mean = g_lp[r] * z / ls.exp();
                        *d_ls += g_lp[r] * (z * z - 1.0) + g_h[r];
                    }
                }
            }
        }
        (d_out, d_log_std)
    }

    /// A minibatch's losses (policy, value, entropy) and their gradients: the actor's, the
    /// value network's, the log standard deviation's.
    #[allow(clippy::type_complexity)]
    pub(super) fn gradients(
        &mut self,
        mb: &Minibatch,
    ) -> ((f64, f64, f64), Vec<LayerGrad>, Vec<LayerGrad>, Vec<f32>) {
        let b = mb.advantages.len();
        let [mut pi_pass, mut vf_pass] = std::mem::take(&mut self.passes);
        let out = pi_pass.forward(ONE, &self.pi, &mb.obs, b);
        let values = vf_pass.forward(ONE, &self.vf, &mb.obs, b);
        let like = self.likelihood(out, &mb.actions, b);
        let mut adv = mb.advantages.clone();
        if self.cfg.normalize_advantage && b > 1 {
            let mean = adv.iter().map(|&a| a as f64).sum::<f64>() / b as f64;
            // torch.std: the unbiased estimate.
            let var = adv.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / (b - 1) as f64;
            let sd = var.sqrt();
            for a in &mut adv {
                *a = ((*a as f64 - mean) / (sd + 1e-8)) as f32;
            }
        }
        // The loss: -mean min(A r, A clip(r, 1 - c, 1 + c)) - ent_coef mean H
        // + vf_coef mean (R - V)^2, r = exp(log pi - log pi_old); its gradient row by row.
        let c = self.cfg.clip_range as f32;
        let (vf_coef, ent_coef) = (self.cfg.vf_coef as f32, self.cfg.ent_coef as f32);
        let (mut policy_loss, mut value_loss) = (0f64, 0f64);
        let mut g_lp = vec![0f32; b];
        let mut d_values = vec![0f32; b];
        for r in 0..b {
            let ratio = (like.log_prob[r] - mb.log_probs[r]).exp();
            let clipped = ratio.clamp(1.0 - c, 1.0 + c);
            let (a, inside) = (adv[r], (1.0 - c..=1.0 + c).contains(&ratio));
            // The clipped term passes a gradient only inside the clip range.
            let (surrogate, slope) = if a * ratio <= a * clipped {
                (a * ratio, a * ratio)
            } else {
                (a * clipped, if inside { a * ratio } else { 0.0 })
            };
            policy_loss -= surrogate as f64;
            g_lp[r] = -slope / b as f32;
            let diff = values[r] - mb.returns[r];
            value_loss += (diff * diff) as f64;
            d_values[r] = vf_coef * 2.0 * diff / b as f32;
        }
        let entropy = like.entropy.iter().map(|&h| h as f64).sum::<f64>() / b as f64;
        let g_h = vec![-ent_coef / b as f32; b];
        let (d_out, d_log_std) = self.likelihood_backward(&like, out, &mb.actions, &g_lp, &g_h);
        let pi = pi_pass.backward(ONE, &self.pi, b, &d_out).to_vec();
        let vf = vf_pass.backward(ONE, &self.vf, b, &d_values).to_vec();
        self.passes = [pi_pass, vf_pass];
        let losses = (policy_loss / b as f64, value_loss / b as f64, entropy);
        (losses, pi, vf, d_log_std)
    }
}
