//! The networks of BCO*: a multilayer perceptron trained with Adam, used both as the policy
//! (observation -> action) and as the inverse dynamics model ((s, s') -> action).
//!
//! * [`Net::fit`] trains an MLP (ReLU hidden layers) on standardized inputs: a softmax
//!   classifier with cross-entropy for discrete actions, a regressor with mean squared error for
//!   continuous ones. A random validation split is held out; the weights of the best validation
//!   loss are kept and training stops early once it has not improved for `patience` epochs.
//! * [`Net::predict`] / [`Net::predict_one`] turn inputs into [`Action`]s: the greedy argmax for
//!   discrete heads, the regression output clipped to the action bounds for continuous ones.
//!
//! [`Action`]: bco_envs::Action
//! [`EnvRng`]: bco_envs::EnvRng
//! * [`Net::save`] / [`Net::load`] write and read one `.safetensors` file.
//! * [`NetPolicy`] wraps a [`Net`] as a [`bco_demos::Policy`].
//!
//! # Training and inference engines
//!
//! Training runs on burn (0.22: the backend is chosen by the [`Device`], see [`select_device`];
//! `"cpu"`, burn's pure-Rust flex backend, is the default). Inference does not: once fitted, a
//! [`Net`] keeps its weights as plain `f32` matrices and runs its own forward pass. That is
//!
//! * thread-safe by construction (`Net` is plain data, so `Send + Sync` and cheap to share
//!   across rayon rollout threads), whatever the backend's tensor handles are;
//! * fast at batch 1, which is what every environment step of every rollout asks for: no
//!   tensor allocation, no dispatch, no device round trip;
//! * the same on every backend, so a net trained on a GPU predicts identically on any CPU.
//!
//! The two forward passes agree to about 1e-6 (checked in the tests).
//!
//! # Reproducibility
//!
//! Everything random in [`Net::fit`] is drawn from the caller's [`EnvRng`], in this order: the
//! validation split, the initial weights (PyTorch's default `nn.Linear` initialization,
//! `U(-1/sqrt(fan_in), 1/sqrt(fan_in))` for weights and biases; skipped on a warm start), then
//! one shuffle of the training split per epoch. The burn device's own generator is never used
//! (its seed may be process-global), so concurrent fits on several threads stay reproducible.

pub mod adam;
mod burn_mlp;
mod config;
pub mod consistency;
pub mod cpu_fit;
mod device;
mod error;
mod fit;
mod init;
mod io;
pub mod kernel;
pub mod mlp;
mod policy;
mod pool;
mod subnormals;

#[cfg(test)]
mod tests;

pub use adam::Adam;
pub use burn::tensor::Device;
pub use burn_mlp::{BurnMlp, read, tensor2};
pub use config::{
    EpochProgress, FitReport, MAX_BATCH_ACTIVATIONS, MAX_BATCH_SIZE, MAX_EPOCHS, MAX_HIDDEN_LAYERS,
    MAX_HIDDEN_PARAMETERS, MAX_HIDDEN_WIDTH, MIN_SAMPLES_FOR_VALIDATION, NetConfig, Targets,
    check_hidden,
};
pub use consistency::Consistency;
pub use device::{available_devices, host_device, select_device};
pub use error::NnError;
pub use init::{init_layers, layer_dims, orthogonal};
pub use io::{FORMAT_VERSION, bytes_of, f32s};
pub use mlp::{Activation, Head, LOG_STD_MAX, LOG_STD_MIN, Net, polyak, sample_squashed, squash};
pub use policy::NetPolicy;
pub use pool::FitPool;
pub use subnormals::FlushSubnormals;
