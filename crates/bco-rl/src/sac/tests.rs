//! SAC's passes on the kernel against burn's autodiff.

use burn::optim::GradientsParams;
use burn::tensor::Tensor;
use rand::Rng;

use super::update::{Draws, split_backward};
use crate::HALF_LOG_2PI;
use crate::pair::Pair;
use bco_nn::kernel::LayerGrad;
use bco_nn::{BurnMlp, LOG_STD_MAX, LOG_STD_MIN, init_layers, read, select_device, tensor2};

/// The kernel's backward pass split over two threads (the actor's) gives burn autodiff's
/// parameter gradients to the bit, on one thread and on two, and so does the kernel's own
/// (the critics').
#[test]
fn kernel_backward_gives_autodiffs_bits() {
    let (dims, rows) = ([17, 64, 48, 12], 40);
    let mut rng = bco_envs::seeded_rng(21);
    let layers = init_layers(&dims, &mut rng);
    let mut uniform =
        |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0..1.0)).collect() };
    let (x_rows, c) = (uniform(rows * dims[0]), uniform(rows * dims[3]));
    let ad = select_device("cpu").expect("cpu").autodiff();
    let model = BurnMlp::from_dense(&layers, &ad);
    let x = tensor2(x_rows.clone(), rows, dims[0], &ad);
    // A loss whose gradient at the outputs is the fixed, uneven matrix `c`.
    let c = tensor2(c, rows, dims[3], &ad);
    let loss = (model.forward(x.clone()) * c.clone()).sum();
    let mut autodiff = GradientsParams::from_grads(loss.backward(), &model);
    let bits = |layers: &[LayerGrad]| -> Vec<u32> {
        let values = layers.iter().flat_map(|g| g.w.iter().chain(&g.b));
        values.map(|x| x.to_bits()).collect()
    };
    let want = bits(&model.layer_grads(&mut autodiff).expect("every gradient"));
    let none = bco_nn::kernel::Parallelism::None;
    let mut pass = bco_nn::kernel::Pass::default();
    pass.forward(none, &layers, &x_rows, rows);
    let d_out = read(c).expect("f32");
    let pair = Pair::new().expect("a thread");
    for par in [None, Some(&pair)] {
        let grads = split_backward(par, &layers, &mut pass, rows, &d_out);
        assert_eq!(bits(grads), want, "threads: {}", 1 + par.is_some() as usize);
    }
    assert_eq!(bits(pass.backward(none, &layers, rows, &d_out)), want);
}

/// [`Draws`] and its backward pass give what burn's operations and autodiff give for the
/// same squashed Gaussian (SB3's formula), the log std's clamp included.
#[test]
fn draws_and_their_gradients_agree_with_burns_autodiff() {
    let (rows, a) = (40, 6);
    let mut rng = bco_envs::seeded_rng(8);
    let mut out: Vec<f32> = Vec::new();
    let mut eps: Vec<f32> = Vec::new();
    for r in 0..rows {
        out.extend((0..a).map(|_| rng.random_range(-1.0f32..1.0)));
        // Some log stds beyond the clamp on either side (small noise where the std is
        // large, so that tanh does not saturate).
        let row: Vec<f32> = (0..a)
            .map(|j| match (r + j) % 7 {
                0 => -25.0,
                1 => 2.5,
                _ => rng.random_range(-3.0f32..1.0),
            })
            .collect();
        for &l in &row {
            let e: f32 = rng.random_range(-1.5f32..1.5);
            eps.push(if l > 1.0 { e * 0.1 } else { e });
        }
        out.extend(row);
    }
    let d_actions: Vec<f32> = (0..rows * a).map(|_| rng.random_range(-1.0..1.0)).collect();
    let d_log_prob: Vec<f32> = (0..rows).map(|_| rng.random_range(-1.0..1.0)).collect();

    let draws = Draws::new(&out, &eps, a);
    let d_out = draws.backward(&out, &eps, &d_actions, &d_log_prob);

    // The same with burn's operations (SB3's formula) and autodiff.
    let ad = select_device("cpu").expect("cpu").autodiff();
    let t = |v: &[f32], cols: usize| tensor2(v.to_vec(), v.len() / cols, cols, &ad);
    let out_leaf = t(&out, 2 * a).require_grad();
    let e = t(&eps, a);
    let mean = out_leaf.clone().narrow(1, 0, a);
    let log_std = out_leaf
        .clone()
        .narrow(1, a, a)
        .clamp(LOG_STD_MIN, LOG_STD_MAX);
    let actions = (mean + log_std.clone().exp() * e.clone()).tanh();
    let log_prob = (e.square().mul_scalar(-0.5)
        - log_std
        - HALF_LOG_2PI
        - (actions.clone().square().neg().add_scalar(1.0 + 1e-6)).log())
    .sum_dim(1);
    let loss =
        (actions.clone() * t(&d_actions, a)).sum() + (log_prob.clone() * t(&d_log_prob, 1)).sum();
    let want_d_out = out_leaf.grad(&loss.backward()).expect("a gradient");
    let close = |got: &[f32], want: Tensor<2>, what: &str| {
        crate::assert_close(got, &read(want).expect("f32"), what, 1e-5, 1.0);
    };
    close(&draws.actions, actions.inner(), "actions");
    close(&draws.log_prob, log_prob.inner(), "log_prob");
    close(&d_out, want_d_out, "d_out");
    // The clamp passes nothing outside its bounds (row 0: column 0's log std is -25).
    assert_eq!(d_out[a], 0.0);
}
