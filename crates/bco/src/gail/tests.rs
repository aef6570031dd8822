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
        acc = d.step(&e, &g, 1e-2).expect("step").1;
    }
    assert!(acc > 0.99, "accuracy {acc}");
    let r = d
        .rewards(&[1.0, 1.0, 1.0, 1.0, -1.0, -1.0, -1.0, -1.0], 2)
        .expect("rewards");
    assert!(r[0] > 1.0 && r[1] < 0.1, "{r:?}");
}

#[test]
fn gail_features_one_hot_discrete_actions() {
    let cfg = AdversarialConfig::default();
    let mut rng = bco_envs::seeded_rng(0);
    let d = Discriminator::new(
        &cfg,
        Input::StateAction,
        2,
        &Space::Discrete { n: 3 },
        &mut rng,
    )
    .expect("disc");
    let mut x = Vec::new();
    d.push(&[0.5, -0.5], &[2.0], &[9.0, 9.0], &mut x);
    assert_eq!(x, vec![0.5, -0.5, 0.0, 0.0, 1.0]);
    let d = Discriminator::new(
        &cfg,
        Input::StateNextState,
        2,
        &Space::Discrete { n: 3 },
        &mut rng,
    )
    .expect("disc");
    x.clear();
    d.push(&[0.5, -0.5], &[2.0], &[9.0, 8.0], &mut x);
    assert_eq!(x, vec![0.5, -0.5, 9.0, 8.0]);
}
