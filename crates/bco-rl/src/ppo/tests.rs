//! PPO's loss gradients on the kernel against burn's autodiff of the same loss written as
//! burn's operations (SB3's formulas), the reference.

use burn::module::{Module, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::{Tensor, TensorData, activation};
use rand::Rng;

use super::{Dist, Minibatch, Ppo, PpoConfig};
use crate::HALF_LOG_2PI;
use bco_envs::Space;
use bco_nn::BurnMlp;
use bco_nn::kernel::LayerGrad;

/// PPO's networks and log standard deviation as a burn module, for its autodiff.
#[derive(Module, Debug)]
struct ActorCritic {
    pi: BurnMlp,
    vf: BurnMlp,
    log_std: Option<Param<Tensor<1>>>,
}

/// The loss of [`Ppo::gradients`] on burn's autodiff device; returns the actor's and the
/// value net's gradients as the kernel's, and the log standard deviation's (empty for
/// categorical actions).
fn autodiff_gradients(ppo: &Ppo, mb: &Minibatch) -> (Vec<LayerGrad>, Vec<LayerGrad>, Vec<f32>) {
    let ad = bco_nn::select_device("cpu").expect("cpu").autodiff();
    let b = mb.advantages.len();
    let t = |v: &[f32], cols: usize| bco_nn::tensor2(v.to_vec(), b, cols, &ad);
    let net = |layers| BurnMlp::from_dense(layers, &ad).with_activation(ppo.cfg.activation);
    let model = &ActorCritic {
        pi: net(&ppo.pi),
        vf: net(&ppo.vf),
        log_std: (!ppo.log_std.is_empty()).then(|| {
            let n = ppo.log_std.len();
            let v = TensorData::new(ppo.log_std.clone(), [n]);
            Param::initialized(ParamId::new(), Tensor::from_data(v, &ad).require_grad())
        }),
    };
    let obs = t(&mb.obs, ppo.obs_dim);
    let out = model.pi.forward(obs.clone());
    let values = model.vf.forward(obs);
    let (log_prob, entropy) = match &ppo.dist {
        Dist::Categorical { n } => {
            let mut one_hot = vec![0f32; b * n];
            for (row, &a) in one_hot.chunks_exact_mut(*n).zip(&mb.actions) {
                row[a as usize] = 1.0;
            }
            let logp = activation::log_softmax(out, 1);
            let log_prob = (logp.clone() * t(&one_hot, *n)).sum_dim(1);
            (log_prob, (logp.clone().exp() * logp).sum_dim(1).neg())
        }
        Dist::Gaussian { low, .. } => {
            let d = low.len();
            let log_std = model
                .log_std
                .as_ref()
                .expect("log std")
                .val()
                .reshape([1, d]);
            let z = (t(&mb.actions, d) - out) / log_std.clone().exp();
            let log_prob =
                (z.square().mul_scalar(-0.5) - log_std.clone() - HALF_LOG_2PI).sum_dim(1);
            let entropy = log_std
                .add_scalar(0.5 + HALF_LOG_2PI)
                .sum_dim(1)
                .repeat_dim(0, b);
            (log_prob, entropy)
        }
    };
    let mean = mb.advantages.iter().map(|&a| a as f64).sum::<f64>() / b as f64;
    let var = mb
        .advantages
        .iter()
        .map(|&a| (a as f64 - mean).powi(2))
        .sum::<f64>()
        / (b - 1) as f64;
    let adv: Vec<f32> = mb
        .advantages
        .iter()
        .map(|&a| ((a as f64 - mean) / (var.sqrt() + 1e-8)) as f32)
        .collect();
    let adv = t(&adv, 1);
    let ratio = (log_prob - t(&mb.log_probs, 1)).exp();
    let c = ppo.cfg.clip_range as f32;
    let surrogate = (adv.clone() * ratio.clone()).min_pair(adv * ratio.clamp(1.0 - c, 1.0 + c));
    let loss = surrogate.mean().neg()
        + entropy.mean().mul_scalar(-ppo.cfg.ent_coef)
        + (t(&mb.returns, 1) - values)
            .square()
            .mean()
            .mul_scalar(ppo.cfg.vf_coef);
    let mut grads = GradientsParams::from_grads(loss.backward(), model);
    let log_std = model.log_std.as_ref().map_or(Ok(Vec::new()), |p| {
        bco_nn::read(grads.remove::<1>(p.id).expect("a log std gradient"))
    });
    (
        model
            .pi
            .layer_grads(&mut grads)
            .expect("the actor's gradients"),
        model
            .vf
            .layer_grads(&mut grads)
            .expect("the value net's gradients"),
        log_std.expect("read"),
    )
}

fn close(got: &[f32], want: &[f32], what: &str) {
    crate::assert_close(got, want, what, 2e-5, 1e-2);
}

fn compare(space: Space) {
    let cfg = PpoConfig {
        ent_coef: 0.01,
        ..PpoConfig::default()
    };
    let mut rng = bco_envs::seeded_rng(4);
    let obs_dim = 5;
    let mut ppo = Ppo::new(&cfg, obs_dim, &space, &mut rng).expect("ppo");
    // A log std away from 0, so that its gradient's terms do not cancel.
    ppo.log_std.fill(-0.4);
    let b = 48;
    let mut uniform =
        |n: usize, r: f32| -> Vec<f32> { (0..n).map(|_| rng.random_range(-r..r)).collect() };
    let obs = uniform(b * obs_dim, 2.0);
    let actions = match space {
        Space::Discrete { .. } => (0..b).map(|i| (i % 3) as f32).collect(),
        Space::Box { .. } => uniform(b * ppo.act_dim(), 1.0),
    };
    let (out, _) = ppo.outputs(&obs, b);
    let like = ppo.likelihood(&out, &actions, b);
    // Old log-probabilities around the new ones, some ratios outside the clip range.
    let shifts = uniform(b, 0.5);
    let mb = Minibatch {
        obs,
        actions,
        log_probs: like
            .log_prob
            .iter()
            .zip(&shifts)
            .map(|(l, s)| l + s)
            .collect(),
        advantages: uniform(b, 3.0),
        returns: uniform(b, 1.0),
    };
    let (_, pi, vf, d_log_std) = ppo.gradients(&mb);
    let (want_pi, want_vf, want_log_std) = autodiff_gradients(&ppo, &mb);
    for (grads, want, name) in [(&pi, &want_pi, "actor"), (&vf, &want_vf, "value")] {
        assert_eq!(grads.len(), want.len());
        for (k, (got, want)) in grads.iter().zip(want).enumerate() {
            close(&got.w, &want.w, &format!("{name} w{k}"));
            close(&got.b, &want.b, &format!("{name} b{k}"));
        }
    }
    close(&d_log_std, &want_log_std, "log_std");
}

/// Categorical actions (three), SB3's tanh nets, an entropy bonus; Gaussian actions (two)
/// with a learned log standard deviation.
#[test]
fn categorical_and_gaussian_gradients_agree_with_burns_autodiff() {
    let gaussian = Space::Box {
        low: vec![-1.0; 2],
        high: vec![1.0; 2],
        shape: vec![2],
    };
    for space in [Space::Discrete { n: 3 }, gaussian] {
        compare(space);
    }
}
