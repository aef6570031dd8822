//! burn's Adam as the trainers use it (PyTorch's betas, bco's fused step) and its saved
//! state, and the global gradient-norm clip.

use burn::module::ParamId;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::Bytes;

use crate::NnError;
use crate::burn_mlp::{ParamRank, read};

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
