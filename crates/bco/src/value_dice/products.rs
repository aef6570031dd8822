//! The matrix products of one update, listed from the networks' shapes: what
//! `benches/value_dice_bound.rs` times to give the update's own bound.

pub use bco_nn::kernel::Product;

/// The matrix products of one update on one thread ([`CpuUpdate::gradients`]), for networks
/// of these `hidden` widths on `s` state and `a` action inputs and batches of `b` rows, the
/// orthogonal regularization's included when it is on. On more threads the rows of the
/// forward passes are halved, the rest the same. What `benches/value_dice_bound.rs` times:
/// an update that did nothing but these products (a unit test checks the list against the
/// products [`CpuUpdate::gradients`] calls).
pub fn update_products(
    s: usize,
    a: usize,
    hidden: &[usize],
    b: usize,
    orthogonal: bool,
) -> Vec<Product> {
    let p = |m, k, n, a_strides, b_strides| Product {
        m,
        k,
        n,
        a_strides,
        b_strides,
    };
    let widths = |input: usize, output: usize| -> Vec<usize> {
        std::iter::once(input)
            .chain(hidden.iter().copied())
            .chain(std::iter::once(output))
            .collect()
    };
    let (actor, nu) = (widths(s, 2 * a), widths(s + a, 1));
    let layers = hidden.len() + 1;
    // A layer on `rows` rows: `x W`; below its output gradient `G`: `dW = X^T G`, `dX = G W^T`.
    let forward =
        |rows: usize, k: usize, d: &[usize]| p(rows, d[k], d[k + 1], (d[k], 1), (d[k + 1], 1));
    let weights =
        |rows: usize, k: usize, d: &[usize]| p(d[k], rows, d[k + 1], (1, d[k]), (d[k + 1], 1));
    let input =
        |rows: usize, k: usize, d: &[usize]| p(rows, d[k + 1], d[k], (d[k + 1], 1), (1, d[k + 1]));
    let mut out = Vec::new();
    // Both forward passes: the actor on 3b rows, nu on 5b.
    out.extend((0..layers).map(|k| forward(3 * b, k, &actor)));
    out.extend((0..layers).map(|k| forward(5 * b, k, &nu)));
    // nu's backward pass: every layer's weights, the input gradient above the first layer,
    // then d J / d (nu's action inputs) through the first layer's action rows.
    for k in 0..layers {
        out.push(weights(5 * b, k, &nu));
        if k > 0 {
            out.push(input(5 * b, k, &nu));
        }
    }
    out.push(p(5 * b, nu[1], a, (nu[1], 1), (1, nu[1])));
    // The actor's backward pass on its 3b rows.
    for k in 0..layers {
        out.push(weights(3 * b, k, &actor));
        if k > 0 {
            out.push(input(3 * b, k, &actor));
        }
    }
    // The orthogonal regularization: W^T W, then W M, per actor layer.
    if orthogonal {
        for k in 0..layers {
            let (i, o) = (actor[k], actor[k + 1]);
            out.push(p(o, i, o, (1, o), (o, 1)));
            out.push(p(i, o, o, (o, 1), (o, 1)));
        }
    }
    // The gradient penalty on 2b rows: the hidden layers' forward pass, the input-gradient
    // chain, then back through it: per hidden layer `D_k^T g_{k+1}` and `D_k W_k`.
    let rows = 2 * b;
    out.extend((0..layers - 1).map(|k| forward(rows, k, &nu)));
    out.extend((0..layers - 1).map(|k| input(rows, k, &nu)));
    for k in 0..layers - 1 {
        out.push(weights(rows, k, &nu));
        out.push(forward(rows, k, &nu));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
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
                let widths = |i: usize, o: usize| -> Vec<usize> {
                    std::iter::once(i)
                        .chain(hidden.iter().copied())
                        .chain(std::iter::once(o))
                        .collect()
                };
                let (actor, nu) = (layers(&widths(s, 2 * a)), layers(&widths(s + a, 1)));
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
}
