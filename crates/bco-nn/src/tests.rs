//! Unit tests of the internals: the plain forward pass against burn's, and the blocked path
//! against the batch-1 one.

use bco_envs::seeded_rng;
use rand::Rng;

use super::BurnMlp;
use super::mlp::{Dense, Head, Net, Standardizer};
use super::{NnError, select_device};

fn random_net(dims: &[usize], seed: u64) -> Net {
    let mut rng = seeded_rng(seed);
    let layers = dims
        .windows(2)
        .map(|d| Dense {
            in_dim: d[0],
            out_dim: d[1],
            w: (0..d[0] * d[1])
                .map(|_| rng.random_range(-0.5..0.5))
                .collect(),
            b: (0..d[1]).map(|_| rng.random_range(-0.5..0.5)).collect(),
        })
        .collect();
    let in_dim = dims[0];
    Net {
        layers,
        standardizer: Standardizer {
            mean: (0..in_dim).map(|_| rng.random_range(-1.0..1.0)).collect(),
            std: (0..in_dim).map(|_| rng.random_range(0.5..2.0)).collect(),
        },
        head: Head::Discrete {
            n: *dims.last().unwrap(),
        },
        activation: Default::default(),
    }
}

/// Every weight and bias of `layers` as bits, layer by layer.
pub(crate) fn bits(layers: &[Dense]) -> Vec<u32> {
    layers
        .iter()
        .flat_map(|l| l.w.iter().chain(&l.b).map(|x| x.to_bits()))
        .collect()
}

fn random_inputs(rows: usize, dim: usize, seed: u64) -> Vec<f32> {
    let mut rng = seeded_rng(seed);
    (0..rows * dim)
        .map(|_| rng.random_range(-3.0..3.0))
        .collect()
}

/// A classifier's and a regressor's targets for `rows` samples, with their input sizes
/// `in_dims`: three classes, and two continuous values in [-1, 1].
fn both_kinds_of_targets(
    rows: usize,
    in_dims: (usize, usize),
    seed: u64,
) -> [(usize, super::Targets); 2] {
    use super::Targets;
    let mut rng = seeded_rng(seed);
    [
        (
            in_dims.0,
            Targets::Discrete {
                n: 3,
                labels: (0..rows).map(|_| rng.random_range(0..3)).collect(),
            },
        ),
        (
            in_dims.1,
            Targets::Continuous {
                dim: 2,
                values: (0..rows * 2).map(|_| rng.random_range(-1.0..1.0)).collect(),
                low: vec![-1.0; 2],
                high: vec![1.0; 2],
            },
        ),
    ]
}

#[test]
fn plain_forward_matches_burn() {
    for dims in [
        vec![5, 17, 9, 4],
        vec![2, 300, 200, 3],
        vec![3, 2],
        vec![7, 1, 1],
    ] {
        let net = random_net(&dims, 1);
        let rows = 37;
        let x = random_inputs(rows, dims[0], 2);
        let ours = net.forward(&x);

        let device = select_device("cpu").unwrap();
        let model = BurnMlp::from_dense(&net.layers, &device);
        let xs = net.standardizer.apply_rows(&x, dims[0]);
        let xt = super::tensor2(xs, rows, dims[0], &device);
        let theirs: Vec<f32> = model.forward(xt).into_data().try_into_vec().unwrap();
        assert_eq!(ours.len(), theirs.len());
        let worst = ours
            .iter()
            .zip(&theirs)
            .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
            .fold(0f32, f32::max);
        assert!(worst < 1e-5, "{dims:?}: plain and burn differ by {worst}");

        // And the weights read back from burn are the ones put in.
        assert_eq!(model.to_dense().unwrap(), net.layers);
    }
}

#[test]
fn batched_forward_is_bitwise_batch_one() {
    let net = random_net(&[6, 33, 20, 5], 3);
    for rows in [1, 15, 16, 17, 40] {
        let x = random_inputs(rows, 6, rows as u64);
        let batched = net.forward(&x);
        let actions = net.predict(&x);
        for (r, xr) in x.chunks_exact(6).enumerate() {
            let one = net.forward_one(xr);
            let b = &batched[r * 5..(r + 1) * 5];
            assert!(
                one.iter().zip(b).all(|(p, q)| p.to_bits() == q.to_bits()),
                "row {r} of {rows}: {one:?} vs {b:?}"
            );
            assert_eq!(actions[r], net.predict_one(xr));
        }
    }
}

#[test]
fn standardizer_floors_constant_inputs() {
    // Column 0 varies, column 1 is constant.
    let x = [1.0, 5.0, 3.0, 5.0, 2.0, 5.0];
    let s = Standardizer::fit(&x, 2, 0..3);
    assert_eq!(s.mean, vec![2.0, 5.0]);
    assert!((s.std[0] - (2.0f32 / 3.0).sqrt()).abs() < 1e-6);
    assert_eq!(s.std[1], 1.0);
    let mut out = [0.0; 2];
    s.apply(&[5.0, 5.0], &mut out);
    assert_eq!(out[1], 0.0);
}

#[test]
fn argmax_takes_the_first_of_ties() {
    let head = Head::Discrete { n: 4 };
    assert_eq!(
        head.action(&[1.0, 3.0, 3.0, -1.0]),
        bco_envs::Action::Discrete(1)
    );
    let head = Head::Continuous {
        dim: 2,
        low: vec![-1.0, 0.0],
        high: vec![1.0, f32::INFINITY],
    };
    assert_eq!(
        head.action(&[-7.0, 1e30]),
        bco_envs::Action::Continuous(vec![-1.0, 1e30])
    );
}

#[test]
fn device_names() {
    assert!(select_device("cpu").is_ok());
    assert!(select_device("flex").is_ok());
    for bad in ["gpu", "cuda:x", "", "cpu:0"] {
        let e = select_device(bad).unwrap_err();
        assert!(matches!(e, NnError::UnknownDevice { .. }), "{bad}: {e}");
        assert!(e.to_string().contains("cpu"), "{e}");
    }
    #[cfg(not(feature = "cuda"))]
    assert!(select_device("cuda").is_err());
}

/// The analytic input gradient of a ReLU network (what gradient penalties are built from)
/// agrees with central differences of the forward pass.
#[test]
fn input_gradient_matches_finite_differences() {
    let net = random_net(&[3, 7, 5, 1], 11);
    let device = select_device("cpu").expect("cpu");
    let burn = BurnMlp::from_dense(&net.layers, &device);
    let rows = 6;
    let x = random_inputs(rows, 3, 12);
    let g = super::tensor2(x.clone(), rows, 3, &device);
    let g: Vec<f32> = super::read(burn.input_gradient(g)).expect("read");
    // The raw layers (no standardizer), in f64.
    let f = |v: &[f64]| -> f64 {
        let mut h = v.to_vec();
        for (k, l) in net.layers.iter().enumerate() {
            let mut out: Vec<f64> = l.b.iter().map(|&b| b as f64).collect();
            for (i, &hi) in h.iter().enumerate() {
                for (o, out_o) in out.iter_mut().enumerate() {
                    *out_o += hi * l.w[i * l.out_dim + o] as f64;
                }
            }
            if k + 1 < net.layers.len() {
                out.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            h = out;
        }
        h[0]
    };
    for r in 0..rows {
        for i in 0..3 {
            let mut p: Vec<f64> = x[r * 3..(r + 1) * 3].iter().map(|&v| v as f64).collect();
            let mut m = p.clone();
            p[i] += 1e-5;
            m[i] -= 1e-5;
            let fd = (f(&p) - f(&m)) / 2e-5;
            let got = g[r * 3 + i] as f64;
            assert!((fd - got).abs() < 1e-4, "row {r} input {i}: {got} vs {fd}");
        }
    }
}

/// The CPU trainer (`cpu_fit`) and burn's autodiff on the same data, split and draws: the
/// same epochs, the same kept epoch, weights and losses equal to float rounding (the products
/// are the same gemm calls; the loss gradient is written out instead of taken by autodiff);
/// with and without a consistency loss.
#[test]
fn the_cpu_trainer_follows_burns_autodiff() {
    use super::{Consistency, NetConfig};
    let rows = 700;
    let cases = both_kinds_of_targets(rows, (3, 4), 5);
    for (&(in_dim, ref targets), consistent) in cases.iter().flat_map(|c| [(c, false), (c, true)]) {
        let x = random_inputs(rows, in_dim, 6);
        let u = random_inputs(300, in_dim, 8);
        let c = Consistency {
            inputs: &u,
            weight: 2.0,
            noise: 0.3,
            perturbed: 1..in_dim,
            seed: 9,
        };
        let cfg = NetConfig {
            hidden: vec![32, 16],
            batch_size: 64,
            max_epochs: 6,
            ..NetConfig::default()
        };
        let fit = |burn: bool| {
            Net::fit_with(
                &x,
                in_dim,
                targets,
                &cfg,
                None,
                consistent.then_some(&c),
                &mut seeded_rng(7),
                &mut |_| {},
                burn,
            )
            .expect("fit")
        };
        let (cpu, cpu_report) = fit(false);
        let (burn, burn_report) = fit(true);
        let close = |a: &[f64], b: &[f64]| {
            for (a, b) in a.iter().zip(b) {
                assert!((a - b).abs() <= 1e-5 * b.abs().max(1.0), "{a} vs {b}");
            }
        };
        assert_eq!(
            cpu_report.consistency_losses.len(),
            usize::from(consistent) * 6
        );
        close(
            &cpu_report.consistency_losses,
            &burn_report.consistency_losses,
        );
        assert_eq!(cpu_report.epochs, burn_report.epochs);
        assert_eq!(cpu_report.best_epoch, burn_report.best_epoch);
        close(&cpu_report.val_losses, &burn_report.val_losses);
        close(&cpu_report.train_losses, &burn_report.train_losses);
        for (la, lb) in cpu.layers.iter().zip(&burn.layers) {
            for (a, b) in la.w.iter().chain(&la.b).zip(lb.w.iter().chain(&lb.b)) {
                assert!((a - b).abs() <= 1e-4, "{a} vs {b}");
            }
        }
    }
}

/// gemm's split of a product over threads leaves its bits alone, at the shapes of a fit's
/// large products (above gemm's threading threshold), their transposed views, and shapes that
/// are not multiples of the kernel's tiles or that block the inner dimension (k above 512).
#[test]
fn a_product_gives_the_same_bits_on_one_and_two_threads() {
    use super::kernel::{Parallelism, product};
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("a two-thread pool");
    let mut rng = seeded_rng(11);
    for (m, k, n, a_t, b_t) in [
        (128, 300, 200, false, false),
        (300, 128, 200, true, false),
        (128, 200, 300, false, true),
        (131, 613, 97, false, false),
        (97, 131, 613, true, true),
    ] {
        let a: Vec<f32> = (0..m * k).map(|_| rng.random_range(-1.0..1.0)).collect();
        let b: Vec<f32> = (0..k * n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let a_s = if a_t { (1, m) } else { (k, 1) };
        let b_s = if b_t { (1, k) } else { (n, 1) };
        let mut one = vec![0f32; m * n];
        product(&mut one, (m, k, n), &a, a_s, &b, b_s, Parallelism::None);
        let mut two = vec![f32::NAN; m * n];
        pool.install(|| {
            let par = Parallelism::Rayon(2);
            product(&mut two, (m, k, n), &a, a_s, &b, b_s, par)
        });
        let slice_bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(slice_bits(&one), slice_bits(&two), "{m}x{k}x{n}");
        // And it is the product.
        let (i, j) = (m / 2, n - 1);
        let exact: f64 = (0..k)
            .map(|p| f64::from(a[i * a_s.0 + p * a_s.1]) * f64::from(b[p * b_s.0 + j * b_s.1]))
            .sum();
        assert!(
            (f64::from(one[i * n + j]) - exact).abs() < 1e-3,
            "{m}x{k}x{n}"
        );
    }
}

/// A fit on the CPU gives the same weights and report, bit for bit, on pools of one, two and
/// three threads and on rayon's global pool: the paper's 300-200 net at batch 128, whose hidden
/// products are above gemm's threading threshold, with a validation split and early stopping;
/// with and without a consistency loss.
#[test]
fn a_fit_gives_the_same_bits_on_one_and_two_threads() {
    use super::{Consistency, NetConfig};
    let rows = 900;
    let cases = both_kinds_of_targets(rows, (4, 6), 12);
    for (&(in_dim, ref targets), consistent) in cases.iter().flat_map(|c| [(c, false), (c, true)]) {
        let x = random_inputs(rows, in_dim, 13);
        let u = random_inputs(500, in_dim, 15);
        let c = Consistency {
            inputs: &u,
            weight: 1.0,
            noise: 0.1,
            perturbed: 0..in_dim,
            seed: 9,
        };
        let fit = |threads: Option<usize>| {
            let cfg = NetConfig {
                max_epochs: 8,
                patience: 2,
                ..NetConfig::default()
            };
            let mut rng = seeded_rng(14);
            let (net, report) = bco_demos::threads::install(threads, || {
                let c = consistent.then_some(&c);
                Net::fit_observed(&x, in_dim, targets, &cfg, None, c, &mut rng, &mut |_| {})
            })
            .expect("fit");
            // The caller's generator is left where a one-thread fit leaves it.
            (net, report, rng.random::<u64>())
        };
        let (net1, report1, after1) = fit(Some(1));
        // Random targets: the validation loss soon rises, and the fit stops early, so the
        // epoch the two-thread fit trains ahead is dropped (and its shuffle undone).
        assert!(report1.stopped_early, "{report1:?}");
        for threads in [Some(2), Some(3), None] {
            let (net, report, after) = fit(threads);
            assert_eq!(report, report1, "{threads:?}");
            assert_eq!(after, after1, "{threads:?}");
            assert_eq!(bits(&net.layers), bits(&net1.layers), "{threads:?}");
        }
    }
}

/// A fit's work runs with subnormals flushed on whichever thread runs it: called from a
/// thread outside any pool, it runs on a worker of rayon's global pool, and both sides of a
/// join, stolen or not, flush as the caller's gradient step does.
#[test]
fn a_fits_work_flushes_subnormals_on_the_threads_it_runs_on() {
    use super::{FitPool, FlushSubnormals};
    let flushed = || std::hint::black_box(f32::MIN_POSITIVE) * std::hint::black_box(0.5) == 0.0;
    let ran = std::thread::spawn(move || {
        let pool = FitPool::Current { threads: 2 };
        pool.run(|| (flushed(), FlushSubnormals::join(flushed, flushed)))
    })
    .join()
    .expect("the thread");
    if cfg!(target_arch = "x86_64") {
        assert_eq!(ran, (true, (true, true)));
    }
    assert!(!flushed(), "the caller's own float modes are left alone");
}

/// Every count and size of a net's config is bounded before anything is allocated: a batch
/// past a million rows, a batch whose activations would not fit in memory, epochs without
/// end, each refused naming the key, what was given and what is allowed.
#[test]
fn a_configs_batch_size_and_epochs_are_bounded() {
    use super::{MAX_BATCH_ACTIVATIONS, MAX_BATCH_SIZE, NetConfig};
    let with = |change: fn(&mut NetConfig)| {
        let mut c = NetConfig::default();
        change(&mut c);
        c
    };
    let activations = MAX_BATCH_ACTIVATIONS.to_string();
    for (cfg, words) in [
        (
            with(|c| c.batch_size = 1 << 40),
            &[
                "[bco_star.policy_net]",
                "batch_size = 1099511627776",
                "1 ..= 1048576",
            ][..],
        ),
        (with(|c| c.batch_size = 0), &["batch_size = 0"]),
        (
            with(|c| c.max_epochs = 1 << 40),
            &["max_epochs = 1099511627776", "past 1000000"],
        ),
        (
            with(|c| (c.batch_size, c.hidden) = (MAX_BATCH_SIZE, vec![1024, 1024])),
            &["2048 hidden units", &activations, "smaller batch"],
        ),
    ] {
        let e = cfg
            .validate("bco_star.policy_net")
            .expect_err("refused")
            .to_string();
        for w in words {
            assert!(e.contains(w), "{e} lacks {w}");
        }
    }
    // The paper's net at its batch sizes is well inside.
    for batch_size in [32, 128, 65_536] {
        let cfg = NetConfig {
            batch_size,
            ..NetConfig::default()
        };
        cfg.validate("policy_net").expect("within bounds");
    }
}

/// The global-norm clip scales gradients above the bound onto it (PyTorch's coefficient
/// `max_norm / (norm + 1e-6)`) and leaves those below it untouched.
#[test]
fn clip_grad_norm_bounds_the_global_norm() {
    use crate::kernel::{LayerGrad, clip_grad_norm};
    let norm = |g: &[LayerGrad]| -> f64 {
        g.iter()
            .flat_map(|l| l.w.iter().chain(&l.b))
            .map(|&v| (v as f64).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let grads = vec![
        LayerGrad {
            w: vec![3.0, 0.0, -1.0, 2.0],
            b: vec![1.0, -1.0],
        },
        LayerGrad {
            w: vec![0.5, -4.0],
            b: vec![2.0],
        },
    ];
    let before = norm(&grads);
    let mut clipped = grads.clone();
    clip_grad_norm(clipped.iter_mut().flat_map(LayerGrad::parts), 2.0);
    assert!((norm(&clipped) - 2.0 * before / (before + 1e-6)).abs() < 1e-5);
    let ratio = clipped[1].w[1] / grads[1].w[1];
    assert!((ratio as f64 - 2.0 / (before + 1e-6)).abs() < 1e-6);
    let mut kept = grads.clone();
    clip_grad_norm(kept.iter_mut().flat_map(LayerGrad::parts), before * 2.0);
    assert_eq!(kept, grads);
}

/// The consistency loss is minimized: with a weight, the net's outputs on perturbed unlabeled
/// inputs end closer to its outputs on the clean ones than with weight 0 (where the loss is
/// measured but not followed), for both heads; and it is measured against the unlabeled
/// inputs, which a fit refuses when they do not fit the labeled ones.
#[test]
fn a_consistency_loss_is_followed() {
    use super::{Consistency, NetConfig};
    let rows = 600;
    for (in_dim, targets) in both_kinds_of_targets(rows, (3, 5), 21) {
        let x = random_inputs(rows, in_dim, 22);
        let u = random_inputs(400, in_dim, 23);
        let cfg = NetConfig {
            hidden: vec![64, 64],
            max_epochs: 30,
            validation_fraction: 0.0,
            ..NetConfig::default()
        };
        let fit = |inputs: &[f32], weight: f64| {
            let c = Consistency {
                inputs,
                weight,
                noise: 0.5,
                perturbed: 0..in_dim,
                seed: 9,
            };
            Net::fit_observed(
                &x,
                in_dim,
                &targets,
                &cfg,
                None,
                Some(&c),
                &mut seeded_rng(24),
                &mut |_| {},
            )
        };
        let last = |weight: f64| {
            let (_, report) = fit(&u, weight).expect("fit");
            assert_eq!(report.consistency_losses.len(), 30);
            report.consistency_losses[29]
        };
        let (free, followed) = (last(0.0), last(5.0));
        assert!(followed < 0.5 * free, "{followed} vs {free}");
        let e = fit(&u[..in_dim * 3 - 1], 1.0).unwrap_err().to_string();
        assert!(e.contains("not a whole number"), "{e}");
    }
}
