//! burn's Adam as the trainers use it (PyTorch's betas, bco's fused step) and its saved
//! state.

use burn::optim::ModuleOptimizer;
use burn::tensor::Bytes;

use crate::NnError;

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
