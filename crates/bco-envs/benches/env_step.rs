//! Steps per second of MountainCar-v0 and CartPole-v1 through `make` (time limit included),
//! stepping fixed random actions and resetting when an episode ends. Compare with
//! `python3 tools/bench_gymnasium.py`, which does the same with `gym.make`.

use std::hint::black_box;

use bco_envs::{Action, make, seeded_rng};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn bench_steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("env_step");
    group.throughput(Throughput::Elements(1));
    for id in ["MountainCar-v0", "CartPole-v1"] {
        let mut env = make(id).expect("registered");
        let mut rng = seeded_rng(0);
        let actions: Vec<Action> = (0..4096)
            .map(|_| env.action_space().sample(&mut rng))
            .collect();
        env.reset(Some(0)).unwrap();
        let mut i = 0;
        group.bench_function(id, |b| {
            b.iter(|| {
                let step = env.step(&actions[i % actions.len()]).expect("valid action");
                i += 1;
                if step.done() {
                    black_box(env.reset(None).unwrap());
                }
                black_box(step)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_steps);
criterion_main!(benches);
