//! `update_products` (products.rs, which benches/value_dice_bound.rs includes as it is)
//! checked against the products the update itself calls.

use super::ValueDiceConfig;
use super::products::*;
use super::tests::random_batch_of;
use super::update::ValueDice;
use crate::value_dice::cpu::{Coefficients, CpuUpdate};
use bco_nn::kernel::record_products;

/// `update_products` lists the products `gradients` runs on one thread, shape for shape
/// (as multisets: the order differs), for one, two and three hidden layers, with and
/// without the orthogonal regularization.
#[test]
fn update_products_are_the_products_of_an_update() {
    let (s, a, b) = (5, 2, 8);
    let mut rng = bco_envs::seeded_rng(1);
    for hidden in [vec![16], vec![16, 12], vec![16, 12, 10]] {
        for orthogonal in [0.0, 1e-4] {
            let cfg = ValueDiceConfig {
                hidden: hidden.clone(),
                ..ValueDiceConfig::default()
            };
            let ValueDice { actor, nu, .. } =
                ValueDice::new(&cfg, s, a, &mut rng).expect("learner");
            let mut cpu = CpuUpdate::new(&actor, &nu, b, a);
            let (expert, replay) = (
                random_batch_of(b, s, a, &mut rng),
                random_batch_of(b, s, a, &mut rng),
            );
            let noise = vec![0.3; 3 * b * a];
            let alpha = vec![0.4; b];
            let c = Coefficients {
                gamma: 0.99,
                r: 0.1,
                gradient_penalty: 10.0,
                orthogonal_regularization: orthogonal,
            };
            let (_, mut ran) = record_products(|| {
                cpu.gradients(&actor, &nu, &expert, &replay, &noise, &alpha, &c);
            });
            let mut listed = update_products(s, a, &hidden, b, orthogonal != 0.0);
            assert!(!ran.is_empty(), "no product recorded");
            ran.sort();
            listed.sort();
            assert_eq!(ran, listed, "hidden {hidden:?}, orthogonal {orthogonal}");
        }
    }
}
