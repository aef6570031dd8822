//! The matrix products of one update, listed from the networks' shapes: what
//! `benches/value_dice_bound.rs` times to give the update's own bound.

pub use bco_nn::kernel::Product;
use bco_nn::layer_dims;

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
    let (actor, nu) = (layer_dims(s, hidden, 2 * a), layer_dims(s + a, hidden, 1));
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
