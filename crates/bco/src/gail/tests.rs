use super::discriminator::*;
use super::*;
use bco_envs::Space;

/// The discriminator learns to tell two clouds apart, and its reward `softplus(D)` is then
/// higher on the expert's side.
#[test]
fn discriminator_separates_expert_from_generator() {
    let cfg = AdversarialConfig::default();
    let space = Space::Discrete { n: 2 };
    let mut rng = bco_envs::seeded_rng(3);
    let mut d = Discriminator::new(&cfg, Input::StateNextState, 2, &space, &mut rng).expect("disc");
    let cloud = |c: f32, rng: &mut bco_envs::EnvRng| -> Vec<f32> {
        (0..64 * 4)
            .map(|_| c + rng.random_range(-0.5..0.5))
            .collect()
    };
    let mut acc = 0.0;
    for _ in 0..200 {
        let (e, g) = (cloud(1.0, &mut rng), cloud(-1.0, &mut rng));
        acc = d.step(&e, &g, 1e-2).1;
    }
    assert!(acc > 0.99, "accuracy {acc}");
    let r = d.rewards(&[1.0, 1.0, 1.0, 1.0, -1.0, -1.0, -1.0, -1.0], 2);
    assert!(r[0] > 1.0 && r[1] < 0.1, "{r:?}");
}

#[test]
fn gail_features_one_hot_discrete_actions() {
    let cfg = AdversarialConfig::default();
    let mut rng = bco_envs::seeded_rng(0);
    let space = Space::Discrete { n: 3 };
    for (input, next, want) in [
        (
            Input::StateAction,
            [9.0, 9.0],
            vec![0.5, -0.5, 0.0, 0.0, 1.0],
        ),
        (Input::StateNextState, [9.0, 8.0], vec![0.5, -0.5, 9.0, 8.0]),
    ] {
        let d = Discriminator::new(&cfg, input, 2, &space, &mut rng).expect("disc");
        let mut x = Vec::new();
        d.push(&[0.5, -0.5], &[2.0], &next, &mut x);
        assert_eq!(x, want);
    }
}

/// A step's gradients (the kernel's, from `sigmoid(z) - y` at the logits) agree with burn's
/// autodiff of the binary cross-entropy written as burn's operations, the reference.
#[test]
fn the_discriminators_gradients_agree_with_burns_autodiff() {
    use burn::tensor::{Tensor, TensorData};
    let mut rng = bco_envs::seeded_rng(3);
    let space = bco_envs::Space::Box {
        low: vec![-1.0; 2],
        high: vec![1.0; 2],
        shape: vec![2],
    };
    let cfg = AdversarialConfig::default();
    let mut d = Discriminator::new(&cfg, Input::StateNextState, 2, &space, &mut rng).expect("disc");
    let (ne, ng) = (20, 12);
    let mut uniform = |n: usize| -> Vec<f32> {
        use rand::Rng;
        (0..n).map(|_| rng.random_range(-3.0f32..3.0)).collect()
    };
    let (expert, generator) = (uniform(ne * 4), uniform(ng * 4));
    let (loss, _) = d.gradients(&expert, &generator);

    let ad = bco_nn::select_device("cpu").expect("cpu").autodiff();
    let net = bco_nn::BurnMlp::from_dense(&d.layers, &ad);
    let n = ne + ng;
    let x: Vec<f32> = expert.iter().chain(&generator).copied().collect();
    let y: Vec<f32> = (0..n).map(|i| if i < ne { 1.0 } else { 0.0 }).collect();
    let x = Tensor::<2>::from_data(TensorData::new(x, [n, 4]), &ad);
    let y = Tensor::<2>::from_data(TensorData::new(y, [n, 1]), &ad);
    let z = net.forward(x);
    let bce = (z.clone().clamp_min(0.0) - z.clone() * y
        + z.abs().neg().exp().add_scalar(1.0).log())
    .mean();
    let want_loss = bco_nn::read(bce.clone().detach()).expect("loss")[0] as f64;
    assert!(
        (loss - want_loss).abs() < 1e-5,
        "{loss} against {want_loss}"
    );
    let mut want = burn::optim::GradientsParams::from_grads(bce.backward(), &net);
    let want = net.layer_grads(&mut want).expect("every gradient");
    assert_eq!(d.last_gradients().len(), want.len());
    for (k, (got, want)) in d.last_gradients().iter().zip(&want).enumerate() {
        for (g, w) in got.w.iter().chain(&got.b).zip(want.w.iter().chain(&want.b)) {
            assert!(
                (g - w).abs() <= 1e-6 * w.abs().max(1e-2),
                "layer {k}: {g} against {w}"
            );
        }
    }
}
