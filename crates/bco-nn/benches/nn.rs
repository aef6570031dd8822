//! The networks' speed: Adam steps per second at batch 128 (one epoch of `Net::fit` over
//! 20 minibatches, no validation split) and batch-1 `predict_one` latency, for the paper's
//! MLP on MountainCar's policy (2-300-200-3, classifier) and on an Ant-sized inverse dynamics
//! model (54-300-200-8, regressor). Compare with `python3 tools/bench_torch.py`, which does
//! the same in PyTorch on one thread.

use std::hint::black_box;

use bco_envs::seeded_rng;
use bco_nn::{Net, NetConfig, Targets};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::Rng;

const BATCH: usize = 128;
const STEPS: usize = 20;

struct Case {
    name: &'static str,
    in_dim: usize,
    targets: Targets,
    inputs: Vec<f32>,
}

fn cases() -> Vec<Case> {
    let mut rng = seeded_rng(0);
    let n = BATCH * STEPS;
    let mut inputs =
        |d: usize| -> Vec<f32> { (0..n * d).map(|_| rng.random_range(-1.0..1.0)).collect() };
    let x2 = inputs(2);
    let x54 = inputs(54);
    let mut rng = seeded_rng(1);
    vec![
        Case {
            name: "2-300-200-3",
            in_dim: 2,
            targets: Targets::Discrete {
                n: 3,
                labels: (0..n).map(|_| rng.random_range(0..3)).collect(),
            },
            inputs: x2,
        },
        Case {
            name: "54-300-200-8",
            in_dim: 54,
            targets: Targets::Continuous {
                dim: 8,
                values: (0..n * 8).map(|_| rng.random_range(-1.0..1.0)).collect(),
                low: vec![-1.0; 8],
                high: vec![1.0; 8],
            },
            inputs: x54,
        },
    ]
}

fn bench_nn(c: &mut Criterion) {
    // BCO_DEVICE picks the training backend (`tch` with `--features tch`, ...); default cpu.
    let cfg = NetConfig {
        batch_size: BATCH,
        validation_fraction: 0.0,
        max_epochs: 1,
        device: std::env::var("BCO_DEVICE").unwrap_or_else(|_| "cpu".into()),
        ..NetConfig::default()
    };
    let cases = cases();
    let fit = |case: &Case| {
        Net::fit(
            &case.inputs,
            case.in_dim,
            &case.targets,
            &cfg,
            None,
            &mut seeded_rng(0),
        )
        .expect("fit")
    };

    let mut group = c.benchmark_group("adam_step_batch128");
    group.throughput(Throughput::Elements(STEPS as u64));
    group.sample_size(20);
    for case in &cases {
        group.bench_function(case.name, |b| b.iter(|| black_box(fit(case))));
    }
    group.finish();

    let mut group = c.benchmark_group("predict_one");
    group.throughput(Throughput::Elements(1));
    for case in &cases {
        let (net, _) = fit(case);
        let rows = case.inputs.len() / case.in_dim;
        let mut i = 0;
        group.bench_function(case.name, |b| {
            b.iter(|| {
                let r = i % rows;
                i += 1;
                black_box(net.predict_one(black_box(
                    &case.inputs[r * case.in_dim..(r + 1) * case.in_dim],
                )))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_nn);
criterion_main!(benches);
