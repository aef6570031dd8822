//! The discriminator `D(x)`: its input rows (`(s, a)` for GAIL, `(s, s')` for GAIfO), its
//! reward `softplus(D)`, its binary cross-entropy step (the loss's gradient through the net and
//! Adam, on bco's MLP kernel).

use bco_envs::Space;

use super::AdversarialConfig;
use crate::Error;
use bco_nn::kernel::{Parallelism, Pass};
use bco_nn::mlp::Dense;
use bco_nn::{Adam, init_layers};

/// What the discriminator looks at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Input {
    /// GAIL: `(s, a)`, a discrete action one-hot.
    StateAction,
    /// GAIfO: `(s, s')`.
    StateNextState,
}

/// The discriminator `D(x)` (a logit; high = expert) and its optimizer.
pub(super) struct Discriminator {
    pub(super) input: Input,
    pub(super) obs_dim: usize,
    /// Discrete actions: their count (one-hot); continuous: 0.
    pub(super) n_actions: usize,
    pub(super) in_dim: usize,
    pub(super) layers: Vec<Dense>,
    pub(super) adam: Adam,
    pass: Pass,
}

impl Discriminator {
    pub(super) fn new(
        cfg: &AdversarialConfig,
        input: Input,
        obs_dim: usize,
        actions: &Space,
        rng: &mut bco_envs::EnvRng,
    ) -> Result<Self, Error> {
        let in_dim = Self::in_dim(input, obs_dim, actions);
        let layers = init_layers(&bco_nn::layer_dims(in_dim, &cfg.disc_hidden, 1), rng);
        Self::from_parts(input, obs_dim, actions, &layers, None)
    }

    pub(super) fn in_dim(input: Input, obs_dim: usize, actions: &Space) -> usize {
        match (input, actions) {
            (Input::StateNextState, _) => 2 * obs_dim,
            (Input::StateAction, Space::Discrete { n }) => obs_dim + n,
            (Input::StateAction, Space::Box { low, .. }) => obs_dim + low.len(),
        }
    }

    pub(super) fn from_parts(
        input: Input,
        obs_dim: usize,
        actions: &Space,
        layers: &[Dense],
        adam: Option<Adam>,
    ) -> Result<Self, Error> {
        let n_actions = match actions {
            Space::Discrete { n } => *n,
            Space::Box { .. } => 0,
        };
        let in_dim = Self::in_dim(input, obs_dim, actions);
        if layers.first().map(|l| l.in_dim) != Some(in_dim) {
            return Err(Error::Config(format!(
                "gail/gaifo: the saved discriminator does not take {in_dim} inputs; remove the run directory to start again"
            )));
        }
        Ok(Self {
            input,
            obs_dim,
            n_actions,
            in_dim,
            adam: adam.unwrap_or_else(|| Adam::for_layers(1e-8, layers)),
            layers: layers.to_vec(),
            pass: Pass::default(),
        })
    }

    /// One feature row: `s` then `a` (one-hot if discrete) or `s'`.
    pub(super) fn push(&self, s: &[f32], a: &[f32], next: &[f32], out: &mut Vec<f32>) {
        out.extend_from_slice(s);
        match self.input {
            Input::StateNextState => out.extend_from_slice(next),
            Input::StateAction if self.n_actions > 0 => {
                let k = (a[0] as usize).min(self.n_actions - 1);
                out.extend((0..self.n_actions).map(|i| if i == k { 1.0 } else { 0.0 }));
            }
            Input::StateAction => out.extend_from_slice(a),
        }
    }

    /// The generator's rewards `softplus(D(x))` for `rows` feature rows.
    pub(super) fn rewards(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let mut pass = Pass::default();
        let logits = pass.forward(Parallelism::None, &self.layers, x, rows);
        logits.iter().map(|&l| softplus(l)).collect()
    }

    /// One step of binary cross-entropy, expert rows labelled 1, generator rows 0; returns
    /// the loss and the discriminator's accuracy on the batch.
    pub(super) fn step(&mut self, expert: &[f32], generator: &[f32], lr: f64) -> (f64, f64) {
        let _flush = bco_nn::FlushSubnormals::new();
        let loss_and_accuracy = self.gradients(expert, generator);
        self.adam
            .step_layers(lr, &mut self.layers, &self.pass.grads);
        loss_and_accuracy
    }

    /// The loss, the accuracy and (left in `self.pass.grads`) the gradients of a step.
    pub(super) fn gradients(&mut self, expert: &[f32], generator: &[f32]) -> (f64, f64) {
        let (ne, ng) = (expert.len() / self.in_dim, generator.len() / self.in_dim);
        let n = ne + ng;
        let mut x = expert.to_vec();
        x.extend_from_slice(generator);
        let z = self.pass.forward(Parallelism::None, &self.layers, &x, n);
        // BCE with logits, stably: softplus(z) - y z; its gradient at z is sigmoid(z) - y.
        let (mut loss, mut correct) = (0f64, 0usize);
        let mut d_z = vec![0f32; n];
        for (i, (&z, d)) in z.iter().zip(&mut d_z).enumerate() {
            let y = if i < ne { 1.0 } else { 0.0 };
            loss += (softplus(z) - y * z) as f64;
            correct += usize::from((z > 0.0) == (y > 0.5));
            *d = (sigmoid(z) - y) / n as f32;
        }
        self.pass.backward(Parallelism::None, &self.layers, n, &d_z);
        (loss / n as f64, correct as f64 / n as f64)
    }

    /// The gradients the last [`Discriminator::gradients`] left.
    #[cfg(test)]
    pub(super) fn last_gradients(&self) -> &[bco_nn::kernel::LayerGrad] {
        &self.pass.grads
    }
}

/// `1 / (1 + e^-x)`, without overflow.
fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// `log(1 + e^x)`, without overflow.
pub(super) fn softplus(x: f32) -> f32 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}
