//! `update_products` (products.rs, which benches/value_dice_bound.rs includes as it is)
//! checked against the products the update itself calls.

use super::products::*;
use crate::value_dice::cpu::{Coefficients, CpuUpdate};
use bco_nn::kernel::record_products;
use bco_nn::mlp::Dense;
use bco_rl::Batch;

fn layers(widths: &[usize]) -> Vec<Dense> {
    widths
        .windows(2)
        .enumerate()
        .map(|(k, d)| Dense {
            in_dim: d[0],
            out_dim: d[1],
            w: (0..d[0] * d[1])
                .map(|j| ((j * 7 + k) % 13) as f32 * 0.02 - 0.12)
                .collect(),
            b: vec![0.01; d[1]],
        })
        .collect()
}

fn batch(b: usize, s: usize, a: usize, shift: usize) -> Batch {
    let v = |n: usize| -> Vec<f32> {
        (0..n)
            .map(|j| ((j * 5 + shift) % 11) as f32 * 0.1 - 0.5)
            .collect()
    };
    Batch {
        size: b,
        obs: v(b * s),
        actions: v(b * a),
        rewards: vec![0.0; b],
        next_obs: v(b * s + 3)[3..].to_vec(),
        terminated: vec![0.0; b],
    }
}

/// `update_products` lists the products `gradients` runs on one thread, shape for shape
/// (as multisets: the order differs), for one, two and three hidden layers, with and
/// without the orthogonal regularization.
#[test]
fn update_products_are_the_products_of_an_update() {
    let (s, a, b) = (5, 2, 8);
    for hidden in [vec![16], vec![16, 12], vec![16, 12, 10]] {
        for orthogonal in [0.0, 1e-4] {
            let actor = layers(&widths(s, &hidden, 2 * a));
            let nu = layers(&widths(s + a, &hidden, 1));
            let mut cpu = CpuUpdate::new(&actor, &nu, b, a);
            let (expert, replay) = (batch(b, s, a, 1), batch(b, s, a, 4));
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
