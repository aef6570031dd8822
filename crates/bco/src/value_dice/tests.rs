use super::absorbing::*;
use super::checkpoint::*;
use super::reference::*;
use super::update::*;
use super::*;
use bco_demos::{Actions, Dataset};
use bco_nn::kernel::LayerGrad;
use bco_nn::mlp::Dense;
use bco_nn::{read, select_device, tensor2};
use rand_distr::StandardNormal;

#[test]
fn hidden_widths_are_bounded_as_every_net_is() {
    let config = ValueDiceConfig {
        hidden: vec![bco_nn::MAX_HIDDEN_WIDTH + 1],
        ..Default::default()
    };
    let e = config.validate().unwrap_err().to_string();
    assert!(e.contains("value-dice") && e.contains("hidden[0]"), "{e}");
}

/// A learner of `s` state inputs (with the indicator) and `a` actions (HalfCheetah's: 18 and
/// 6) whose orthogonal initial weights are perturbed and biases made nonzero, so that the
/// orthogonal regularization (zero at an orthogonal matrix) and the biases' paths count.
fn perturbed_learner(cfg: &ValueDiceConfig, s: usize, a: usize) -> ValueDice {
    let mut rng = bco_envs::seeded_rng(11);
    let vd = ValueDice::new(cfg, s, a, &mut rng).expect("learner");
    let perturb = |layers: Vec<Dense>, rng: &mut bco_envs::EnvRng| -> Vec<Dense> {
        layers
            .into_iter()
            .map(|mut l| {
                for w in &mut l.w {
                    *w += 0.02 * rng.sample::<f32, _>(StandardNormal);
                }
                for b in &mut l.b {
                    *b = 0.05 * rng.sample::<f32, _>(StandardNormal);
                }
                l
            })
            .collect()
    };
    let actor = perturb(vd.actor.clone(), &mut rng);
    let nu = perturb(vd.nu.clone(), &mut rng);
    ValueDice::from_parts(cfg, a, &actor, &nu, None).expect("learner")
}

/// A batch of `b` transitions with standard normal states (absorbing indicator 0 but for
/// a few absorbing rows) and uniform actions in [-1, 1].
fn random_batch(b: usize, rng: &mut bco_envs::EnvRng) -> Batch {
    random_batch_of(b, 18, 6, rng)
}

pub(super) fn random_batch_of(b: usize, s: usize, a: usize, rng: &mut bco_envs::EnvRng) -> Batch {
    let states = |rng: &mut bco_envs::EnvRng| -> Vec<f32> {
        (0..b * s)
            .map(|k| {
                let absorbing = (k / s).is_multiple_of(37);
                match (k % s == s - 1, absorbing) {
                    (true, true) => 1.0,
                    (false, true) | (true, false) => 0.0,
                    _ => rng.sample(StandardNormal),
                }
            })
            .collect()
    };
    let obs = states(rng);
    let next_obs = states(rng);
    Batch {
        size: b,
        obs,
        actions: (0..b * a)
            .map(|_| rng.random_range(-1.0f32..=1.0))
            .collect(),
        rewards: vec![0.0; b],
        next_obs,
        terminated: vec![0.0; b],
    }
}

/// One update's losses and gradients (`nu`'s, the actor's) of a [`perturbed_learner`]
/// (`dims`: state and action widths) on these batches with the draws of `seed`: through
/// burn's autodiff (`burn`) or by hand.
fn one_update_gradients(
    cfg: &ValueDiceConfig,
    dims: (usize, usize),
    (expert, replay): (&Batch, &Batch),
    seed: u64,
    burn: bool,
) -> (Losses, Vec<LayerGrad>, Vec<LayerGrad>) {
    let mut vd = perturbed_learner(cfg, dims.0, dims.1);
    let mut rng = bco_envs::seeded_rng(seed);
    let _flush = bco_nn::FlushSubnormals::new();
    if burn {
        return vd
            .burn_gradients(expert, replay, &mut rng)
            .expect("gradients");
    }
    let losses = vd.gradients(expert, replay, &mut rng).expect("gradients");
    let (nu, actor) = vd.last_gradients().expect("gradients");
    (losses, nu.to_vec(), actor.to_vec())
}

fn hidden_256() -> ValueDiceConfig {
    ValueDiceConfig {
        hidden: vec![256, 256],
        batch_size: 256,
        ..ValueDiceConfig::default()
    }
}

/// max |x - y| / max |y| over the two gradients of each of the layers' parameters
/// (`biases`: how many layers have one), as (weights, biases).
fn gradient_gap(x: &[LayerGrad], y: &[LayerGrad], biases: usize) -> (f32, f32) {
    assert_eq!(x.len(), y.len());
    let gap = |a: &[f32], b: &[f32]| {
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(0f32, |m, v| m.max(v.abs()));
        let diff = a.iter().zip(b).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(scale > 0.0, "a zero gradient");
        diff / scale
    };
    let mut out = (0f32, 0f32);
    for (k, (a, b)) in x.iter().zip(y).enumerate() {
        out.0 = out.0.max(gap(&a.w, &b.w));
        if k < biases {
            out.1 = out.1.max(gap(&a.b, &b.b));
        }
    }
    out
}

/// The largest gap of a hand-written gradient to burn's, relative to each tensor's largest
/// entry.
const TOLERANCE: f32 = 2e-5;

/// The objective and the gradient penalty by hand (`cpu`) and through burn, to 1e-5 relative.
fn losses_agree(cpu: &Losses, burn: &Losses, what: &str) {
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-3);
    for (c, b) in [
        (cpu.objective, burn.objective),
        (cpu.gradient_penalty, burn.gradient_penalty),
    ] {
        assert!(rel(c, b) < 1e-5, "{what}: {cpu:?} {burn:?}");
    }
}

/// One update of a [`perturbed_learner`] `cfg` (`dims`: state and action widths) by hand
/// and through burn's autodiff on these batches and the draws of `seed`: the same losses to
/// 1e-5 relative and every gradient of both networks within [`TOLERANCE`]. Returns burn's.
fn kernel_agrees_with_burn(
    cfg: &ValueDiceConfig,
    dims: (usize, usize),
    batches: (&Batch, &Batch),
    seed: u64,
) -> (Losses, Vec<LayerGrad>, Vec<LayerGrad>) {
    let run = |burn: bool| one_update_gradients(cfg, dims, batches, seed, burn);
    let ((burn, burn_nu, burn_actor), (cpu, cpu_nu, cpu_actor)) = (run(true), run(false));
    let (hidden, layers) = (&cfg.hidden, cfg.hidden.len() + 1);
    eprintln!("{hidden:?}: losses: burn {burn:?}, cpu {cpu:?}");
    losses_agree(&cpu, &burn, &format!("{hidden:?}"));
    let nu_gap = gradient_gap(&cpu_nu, &burn_nu, layers - 1);
    let actor_gap = gradient_gap(&cpu_actor, &burn_actor, layers);
    eprintln!("{hidden:?}: gradient gaps: nu {nu_gap:?}, actor {actor_gap:?}");
    for gap in [nu_gap.0, nu_gap.1, actor_gap.0, actor_gap.1] {
        assert!(
            gap < TOLERANCE,
            "{hidden:?}: nu {nu_gap:?}, actor {actor_gap:?}"
        );
    }
    (burn, burn_nu, burn_actor)
}

/// The hand-written gradients (cpu.rs) against burn's autodiff on the same weights,
/// batches and draws, every term on: the losses, and each parameter's gradient of both
/// networks. Each term's own share of the gradients is far above the tolerance (checked
/// by switching it off), so a wrong term fails this. Observed (2026-12-18): losses within
/// 6e-8 relative; gradients within 7.3e-7 (nu's weights), 1.8e-7 (nu's biases), 2.3e-7 and
/// 8.3e-8 (the actor's) of each tensor's largest entry; switching off the penalty moves
/// nu's gradients by 1.02 of that scale, the orthogonal regularization the actor's by
/// 0.07.
#[test]
fn gradients_match_burn_autodiff() {
    let cfg = hidden_256();
    let mut data = bco_envs::seeded_rng(3);
    let (expert, replay) = (random_batch(256, &mut data), random_batch(256, &mut data));
    let (burn, burn_nu, burn_actor) = kernel_agrees_with_burn(&cfg, (18, 6), (&expert, &replay), 5);
    assert!(burn.gradient_penalty > 1e-2, "{burn:?}");
    // Each term's share: without the penalty nu's weight gradients move, without the
    // orthogonal regularization the actor's do, both far beyond the tolerance.
    let without = |gp: f64, ortho: f64| {
        let cfg = ValueDiceConfig {
            gradient_penalty: gp,
            orthogonal_regularization: ortho,
            ..cfg.clone()
        };
        one_update_gradients(&cfg, (18, 6), (&expert, &replay), 5, false)
    };
    let (_, no_gp_nu, _) = without(0.0, cfg.orthogonal_regularization);
    let (_, _, no_ortho_actor) = without(cfg.gradient_penalty, 0.0);
    let gp_share = gradient_gap(&no_gp_nu, &burn_nu, 2).0;
    let ortho_share = gradient_gap(&no_ortho_actor, &burn_actor, 3).0;
    eprintln!("shares: penalty {gp_share}, orthogonal {ortho_share}");
    assert!(gp_share > 100.0 * TOLERANCE && ortho_share > 100.0 * TOLERANCE);
}

/// As [`gradients_match_burn_autodiff`] at Pendulum's sizes and
/// configs/pendulum-value-dice.toml's networks (4 state inputs, 1 action, 64-64), every
/// term on; and with one and three hidden layers, whose nu backward passes the update
/// splits differently (cpu.rs: the last hidden layer's weight gradients go to the
/// penalty's side). Observed (2026-12-18, 64-64): gradients within 7.6e-7 of each tensor's
/// largest entry.
#[test]
fn gradients_match_burn_autodiff_on_small_networks() {
    let mut data = bco_envs::seeded_rng(13);
    let (expert, replay) = (
        random_batch_of(256, 4, 1, &mut data),
        random_batch_of(256, 4, 1, &mut data),
    );
    for hidden in [vec![64, 64], vec![64], vec![32, 64, 48]] {
        let cfg = ValueDiceConfig {
            hidden,
            ..ValueDiceConfig::default()
        };
        kernel_agrees_with_burn(&cfg, (4, 1), (&expert, &replay), 14);
    }
}

/// The hand-written gradients are the same bits whether the update runs on the calling
/// thread (`--threads 1`) or is split over two or four.
#[test]
fn gradients_do_not_depend_on_the_thread_count() {
    let cfg = hidden_256();
    let mut data = bco_envs::seeded_rng(8);
    let (expert, replay) = (random_batch(256, &mut data), random_batch(256, &mut data));
    let run = |threads: usize| {
        let mut vd = perturbed_learner(&cfg, 18, 6);
        let mut rng = bco_envs::seeded_rng(9);
        let losses =
            bco_demos::threads::install(Some(threads), || vd.gradients(&expert, &replay, &mut rng))
                .expect("gradients");
        let bits = |grads: &[LayerGrad]| -> Vec<u32> {
            let values = grads.iter().flat_map(|g| g.w.iter().chain(&g.b));
            values.map(|v| v.to_bits()).collect()
        };
        let (nu, actor) = vd.last_gradients().expect("gradients");
        (losses, bits(nu), bits(actor))
    };
    // Four: each half's products are split again, over two threads each.
    let one = run(1);
    for threads in [2, 4] {
        let many = run(threads);
        assert_eq!(one.0, many.0, "{threads} threads");
        assert!(
            one.1 == many.1 && one.2 == many.2,
            "gradients differ on {threads} threads"
        );
    }
}

/// Five updates (Adam included) from the same weights and draws, by hand and through
/// burn's autodiff: the same losses and weights. Observed (2026-12-18): losses within
/// 8e-7 relative; weights within 1.5e-8 of the burn path's, but nu's 256x256 layer's
/// 5.0e-7 (Adam's first steps divide by small second moments), against 5e-5 (actor) and
/// 5e-3 (nu) moved by the updates and weight scales of about 0.3.
#[test]
fn updates_match_burn_autodiff_updates() {
    let cfg = hidden_256();
    let mut data = bco_envs::seeded_rng(4);
    let batches: Vec<(Batch, Batch)> = (0..5)
        .map(|_| (random_batch(256, &mut data), random_batch(256, &mut data)))
        .collect();
    let run = |burn: bool| {
        let mut vd = perturbed_learner(&cfg, 18, 6);
        let mut rng = bco_envs::seeded_rng(6);
        let losses: Vec<Losses> = batches
            .iter()
            .map(|(e, r)| {
                if burn {
                    let _flush = bco_nn::FlushSubnormals::new();
                    let (l, nu, actor) = vd.burn_gradients(e, r, &mut rng).expect("update");
                    vd.step(&nu, &actor);
                    l
                } else {
                    vd.update(e, r, &mut rng).expect("update")
                }
            })
            .collect();
        (losses, [vd.actor, vd.nu])
    };
    let (burn_losses, burn_weights) = run(true);
    let (cpu_losses, cpu_weights) = run(false);
    for (c, b) in cpu_losses.iter().zip(&burn_losses) {
        eprintln!("losses: cpu {c:?}, burn {b:?}");
        losses_agree(c, b, "an update");
    }
    let initial = perturbed_learner(&cfg, 18, 6);
    let initial = [initial.actor.clone(), initial.nu.clone()];
    for ((cpu, burn), init) in cpu_weights.iter().zip(&burn_weights).zip(&initial) {
        for ((c, b), i) in cpu.iter().zip(burn).zip(init) {
            let scale = b.w.iter().fold(0f32, |m, v| m.max(v.abs()));
            let gap =
                |x: &[f32], y: &[f32]| x.iter().zip(y).fold(0f32, |m, (x, y)| m.max((x - y).abs()));
            let (diff, moved) = (gap(&c.w, &b.w), gap(&i.w, &b.w));
            let bias = gap(&c.b, &b.b);
            eprintln!(
                "layer {}x{}: weights {diff:e} (moved {moved:e}, scale {scale}), biases {bias:e}",
                b.in_dim, b.out_dim
            );
            assert!(
                diff < 1e-5 * scale && bias < 1e-5 * scale,
                "{diff} {bias} {scale}"
            );
            assert!(moved > 100.0 * diff.max(1e-7), "{moved} {diff}");
        }
    }
}

#[test]
fn weighted_softmax_is_the_weighted_normalized_exponential() {
    let p = weighted_softmax(&[0.0, 1.0, 1000.0], &[0.5, 0.5, 0.0]);
    let e = std::f32::consts::E;
    assert!((p[0] - 1.0 / (1.0 + e)).abs() < 1e-6, "{p:?}");
    assert!((p[1] - e / (1.0 + e)).abs() < 1e-6, "{p:?}");
    assert_eq!(p[2], 0.0);
}

#[test]
fn reversed_gradient_keeps_values_and_flips_gradients() {
    let device = select_device("cpu").expect("cpu").autodiff();
    let x = tensor2(vec![1.5, -2.0], 1, 2, &device).require_grad();
    let y = reverse_gradient(x.clone());
    assert_eq!(read(y.clone().detach()).expect("read"), vec![1.5, -2.0]);
    let grads = y.mul_scalar(3.0).sum().backward();
    let g = x.grad(&grads).expect("grad");
    assert_eq!(read(g).expect("read"), vec![-3.0, -3.0]);
}

/// A dataset `test` of `episodes` on `env_id`: `obs` state dimensions in [-10, 10], one action
/// in [-high, high].
fn dataset(env_id: &str, obs: usize, high: f32, episodes: Vec<bco_demos::Episode>) -> Dataset {
    Dataset {
        env_id: env_id.into(),
        observation_space: Space::Box {
            low: vec![-10.0; obs],
            high: vec![10.0; obs],
            shape: vec![obs],
        },
        action_space: Space::Box {
            low: vec![-high],
            high: vec![high],
            shape: vec![1],
        },
        episodes,
        info: bco_demos::DatasetInfo {
            dataset_id: "test".into(),
            ..Default::default()
        },
    }
}

/// Absorbing states: a terminated episode's last transition leads to the absorbing state,
/// which leads to itself with a zero action; a truncated one bootstraps from its last
/// observation.
#[test]
fn expert_transitions_add_absorbing_states_after_termination_only() {
    let episode = |terminated: bool| bco_demos::Episode {
        seed: None,
        observations: vec![0.0, 1.0, 2.0],
        actions: Some(Actions::Continuous {
            dim: 1,
            values: vec![2.0, -2.0],
        }),
        rewards: vec![0.0, 0.0],
        terminations: vec![false, terminated],
        truncations: vec![false, !terminated],
    };
    let mut demos = dataset("Pendulum-v1", 1, 2.0, vec![episode(true), episode(false)]);
    let states = States::fit(&[&demos], 1, false, false);
    let buffer = expert_transitions(&demos, &states, &[-2.0], &[2.0]).expect("transitions");
    // 2 + 1 absorbing, then 2.
    assert_eq!(buffer.len(), 5);
    let mut b = Batch::default();
    buffer.gather(&[0, 1, 2, 3, 4], &mut b);
    assert_eq!(
        b.obs,
        vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0]
    );
    assert_eq!(
        b.next_obs,
        vec![1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 2.0, 0.0]
    );
    assert_eq!(b.actions, vec![1.0, -1.0, 0.0, 1.0, -1.0]);
    demos.episodes[0].actions = None;
    assert!(expert_transitions(&demos, &states, &[-2.0], &[2.0]).is_err());
}

/// The release's standardization scales a dimension the expert never varies by 1000;
/// `unscaled_constant_states` leaves it at scale 1 and the others as the release has them.
#[test]
fn constant_state_dimensions_are_unscaled_on_request() {
    let episode = bco_demos::Episode {
        seed: None,
        // Two dimensions: the first varies (0, 2, 4), the second is always 0.
        observations: vec![0.0, 0.0, 2.0, 0.0, 4.0, 0.0],
        actions: None,
        rewards: vec![0.0, 0.0],
        terminations: vec![false, false],
        truncations: vec![false, true],
    };
    let demos = dataset("test", 2, 1.0, vec![episode]);
    // Over the first two observations (the last is only a next state): mean 1, std 1.
    let release = States::fit(&[&demos], 2, true, false);
    let unscaled = States::fit(&[&demos], 2, true, true);
    let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-4);
    // A state the expert never shows: 0.5 in the constant dimension.
    let s = [3.0, 0.5];
    assert!(close(&release.state(&s), &[2.0 / 1.001, 500.0, 0.0]));
    assert!(close(&unscaled.state(&s), &[2.0 / 1.001, 0.5, 0.0]));
}

/// The agent's terminated step leads to the absorbing state and 10 absorbing transitions
/// (fewer near the time limit); a truncated or ordinary step to its next state.
#[test]
fn agent_steps_add_absorbing_transitions_after_termination() {
    let states = States {
        obs_dim: 1,
        shift: vec![0.0],
        scale: vec![1.0],
    };
    let mut rng = bco_envs::seeded_rng(0);
    let mut replay = ReplayBuffer::new(2, 1, 100);
    let step = (&[0.5f32, 0.0][..], &[0.1f32][..], &[0.7f32][..]);
    store_step(&mut replay, &states, step, false, 0, (10, 50), &mut rng);
    assert_eq!(replay.len(), 1);
    store_step(&mut replay, &states, step, true, 5, (10, 50), &mut rng);
    assert_eq!(replay.len(), 12);
    // 3 steps before the limit: the transition and 3 absorbing ones.
    store_step(&mut replay, &states, step, true, 47, (10, 50), &mut rng);
    assert_eq!(replay.len(), 16);
    let mut b = Batch::default();
    replay.gather(&(0..16).collect::<Vec<_>>(), &mut b);
    let indicator = |v: &[f32], i: usize| v[2 * i + 1];
    assert_eq!((indicator(&b.next_obs, 0), b.next_obs[0]), (0.0, 0.7));
    for i in [1, 12] {
        assert_eq!(indicator(&b.obs, i), 0.0);
        assert_eq!(&b.next_obs[2 * i..2 * i + 2], &[0.0, 1.0]);
    }
    for i in (2..12).chain(13..16) {
        assert_eq!(&b.obs[2 * i..2 * i + 2], &[0.0, 1.0]);
        assert_eq!(&b.next_obs[2 * i..2 * i + 2], &[0.0, 1.0]);
        assert!(b.actions[i].abs() <= 1.0);
    }
}

/// The exported policy acts on raw observations as the actor does on standardized states.
#[test]
fn exported_policy_folds_in_the_standardization() {
    let cfg = ValueDiceConfig {
        hidden: vec![8],
        ..ValueDiceConfig::default()
    };
    let states = States {
        obs_dim: 2,
        shift: vec![-1.0, 0.5],
        scale: vec![2.0, 0.25],
    };
    let mut rng = bco_envs::seeded_rng(5);
    let vd = ValueDice::new(&cfg, 3, 1, &mut rng).expect("learner");
    let net = export_policy(&vd, &states, &[-2.0], &[2.0]);
    let obs = [0.3f32, -1.7];
    let want = 2.0 * vd.mean_action(&states.state(&obs))[0];
    let Action::Continuous(got) = net.predict_one(&obs) else {
        panic!("continuous action expected");
    };
    assert!((got[0] - want).abs() < 1e-5, "{got:?} vs {want}");
}
