//! SAC's passes on the kernel against burn's autodiff, and the critics' Adam from a record of both.

use burn::module::{Module, ParamId};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Tensor, TensorData};
use rand::Rng;

use super::checkpoint::LEGACY_CRITIC_IDS;
use super::update::{Draws, HALF_LOG_2PI, split_backward};
use crate::pair::Pair;
use bco_nn::adam::{burn_ids, slice_sizes};
use bco_nn::kernel::LayerGrad;
use bco_nn::{Adam, BurnMlp, LOG_STD_MAX, LOG_STD_MIN, init_layers, select_device};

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
    let model = BurnMlp::from_dense(&layers, &ad, 100);
    let x = Tensor::<2>::from_data(TensorData::new(x_rows.clone(), [rows, dims[0]]), &ad);
    // A loss whose gradient at the outputs is the fixed, uneven matrix `c`.
    let c = Tensor::<2>::from_data(TensorData::new(c, [rows, dims[3]]), &ad);
    let loss = (model.forward(x.clone()) * c.clone()).sum();
    let mut autodiff = GradientsParams::from_grads(loss.backward(), &model);

    let bits = |grads: &mut GradientsParams| -> Vec<Vec<u32>> {
        let to_bits = |v: Vec<f32>| v.iter().map(|x| x.to_bits()).collect();
        (0..layers.len() as u64)
            .flat_map(|k| {
                let w = grads
                    .remove::<2>(ParamId::from(100 + 2 * k))
                    .expect("weight");
                let b = grads.remove::<1>(ParamId::from(101 + 2 * k)).expect("bias");
                [w.flatten::<1>(0, 1), b]
                    .map(|t| to_bits(t.into_data().try_into_vec().expect("f32")))
            })
            .collect()
    };
    let want = bits(&mut autodiff);
    let none = bco_nn::kernel::Parallelism::None;
    let mut pass = bco_nn::kernel::Pass::default();
    pass.forward(none, &layers, &x_rows, rows);
    let d_out: Vec<f32> = c.into_data().try_into_vec().expect("f32");
    let plain = model.valid();
    let device = select_device("cpu").expect("cpu");
    let pair = Pair::new().expect("a thread");
    for par in [None, Some(&pair)] {
        let grads = split_backward(par, &layers, &mut pass, rows, &d_out);
        assert_eq!(
            bits(&mut plain.gradients(grads, &device)),
            want,
            "threads: {}",
            1 + par.is_some() as usize
        );
    }
    let grads = pass.backward(none, &layers, rows, &d_out);
    assert_eq!(bits(&mut plain.gradients(grads, &device)), want);
}

/// A checkpoint with one burn Adam record for both critics (`critic_optim.bpk`) resumes each
/// critic's moments: each critic's next step is the one burn's Adam over both takes.
#[test]
fn a_record_saved_for_both_critics_resumes_each_critics_adam() {
    #[derive(Module, Debug)]
    struct TwinCritic {
        q1: BurnMlp,
        q2: BurnMlp,
    }
    let ad = select_device("cpu").expect("cpu").autodiff();
    let mut rng = bco_envs::seeded_rng(5);
    let layers = [
        init_layers(&[5, 8, 1], &mut rng),
        init_layers(&[5, 8, 1], &mut rng),
    ];
    let xs: Vec<Tensor<2>> = (0..2)
        .map(|_| {
            let v = (0..15).map(|_| rng.random_range(-1.0..1.0)).collect();
            Tensor::from_data(TensorData::new(v, [3, 5]), &ad)
        })
        .collect();
    let grads = |c: &TwinCritic, x: &Tensor<2>| {
        let loss = c.q1.forward(x.clone()).sum() + c.q2.forward(x.clone()).sum();
        GradientsParams::from_grads(loss.backward(), c)
    };
    let lr = 1e-2;
    let twin = TwinCritic {
        q1: BurnMlp::from_dense(&layers[0], &ad, LEGACY_CRITIC_IDS[0]),
        q2: BurnMlp::from_dense(&layers[1], &ad, LEGACY_CRITIC_IDS[1]),
    };
    let mut burn_adam: ModuleOptimizer = AdamConfig::new().with_epsilon(1e-8).init();
    let g = grads(&twin, &xs[0]);
    let after_one = burn_adam.step(lr, twin, g);
    let dir = tempfile::tempdir().expect("tempdir");
    let record = dir.path().join("critic_optim.bpk");
    let bytes = burn_adam.into_bytes().expect("save");
    std::fs::write(&record, bytes.to_vec()).expect("write");
    let g = grads(&after_one, &xs[1]);
    let after_two = burn_adam.step(lr, after_one.clone(), g);
    let mut g = grads(&after_one, &xs[1]);

    for (k, (net, want)) in [
        (&after_one.q1, &after_two.q1),
        (&after_one.q2, &after_two.q2),
    ]
    .into_iter()
    .enumerate()
    {
        let mut dense = net.to_dense().expect("weights");
        let sizes: Vec<usize> = slice_sizes(&dense).collect();
        let ids = burn_ids(LEGACY_CRITIC_IDS[k], sizes.len());
        let mut adam = Adam::from_burn_record(&record, 1e-8, &ids, &sizes).expect("record");
        let layer_grads: Vec<LayerGrad> = (0..dense.len() as u64)
            .map(|l| {
                let id = |i: u64| ParamId::from(ids[(2 * l + i) as usize]);
                let read = |t: Tensor<1>| t.into_data().try_into_vec::<f32>().expect("f32");
                let w = g.remove::<2>(id(0)).expect("weight");
                LayerGrad {
                    w: read(w.flatten::<1>(0, 1)),
                    b: read(g.remove::<1>(id(1)).expect("bias")),
                }
            })
            .collect();
        adam.step_layers(lr, &mut dense, &layer_grads);
        let bits = |d: &[bco_nn::mlp::Dense]| -> Vec<u32> {
            d.iter()
                .flat_map(|l| l.w.iter().chain(&l.b).map(|x| x.to_bits()))
                .collect()
        };
        let want = want.to_dense().expect("weights");
        assert_eq!(bits(&dense), bits(&want), "critic {}", k + 1);
    }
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
    let t = |v: &[f32], cols: usize| {
        Tensor::<2>::from_data(TensorData::new(v.to_vec(), [v.len() / cols, cols]), &ad)
    };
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
    let read = |x: Tensor<2>| -> Vec<f32> { x.into_data().try_into_vec().expect("f32") };
    let close = |got: &[f32], want: &[f32], what: &str| {
        assert_eq!(got.len(), want.len());
        for (k, (g, w)) in got.iter().zip(want).enumerate() {
            assert!(
                (g - w).abs() <= 1e-5 * w.abs().max(1.0),
                "{what}[{k}]: {g} against burn's {w}"
            );
        }
    };
    close(&draws.actions, &read(actions.inner()), "actions");
    close(&draws.log_prob, &read(log_prob.inner()), "log_prob");
    close(&d_out, &read(want_d_out), "d_out");
    // The clamp passes nothing outside its bounds (row 0: column 0's log std is -25).
    assert_eq!(d_out[a], 0.0);
}
