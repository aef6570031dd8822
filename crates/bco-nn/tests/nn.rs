//! The networks: learning, saving and loading, determinism, early stopping, warm starts, bad
//! input.

use std::collections::HashMap;
use std::path::Path;

use bco_demos::Policy;
use bco_envs::{Action, seeded_rng};
use bco_nn::{FitReport, Head, Net, NetConfig, NetPolicy, NnError, Targets};
use rand::Rng;
use safetensors::{Dtype, SafeTensors, tensor::TensorView};

/// A small, quick config (the tests' nets are tiny; the paper's is 300-200).
fn small(hidden: &[usize], max_epochs: usize, patience: usize) -> NetConfig {
    NetConfig {
        hidden: hidden.to_vec(),
        max_epochs,
        patience,
        ..NetConfig::default()
    }
}

/// Three classes by angle around the origin (sectors of 120°), points at radius 1..3, with a
/// margin of ±10° left empty around the boundaries: linearly separable in pairs.
fn sectors(n: usize, seed: u64) -> (Vec<f32>, Vec<usize>) {
    let mut rng = seeded_rng(seed);
    let (x, y): (Vec<[f32; 2]>, _) = (0..n)
        .map(|_| {
            let class = rng.random_range(0..3usize);
            let deg = 120.0 * class as f32 + rng.random_range(10.0..110.0);
            let r = rng.random_range(1.0..3.0f32);
            let (s, c) = deg.to_radians().sin_cos();
            ([r * c, r * s], class)
        })
        .unzip();
    (x.concat(), y)
}

/// `Net::fit` without a warm start, seeded with `seed`.
fn fit(
    x: &[f32],
    in_dim: usize,
    targets: &Targets,
    cfg: &NetConfig,
    seed: u64,
) -> (Net, FitReport) {
    Net::fit(x, in_dim, targets, cfg, None, &mut seeded_rng(seed)).unwrap()
}

/// Class labels in `0..n` as targets.
fn classes(n: usize, labels: Vec<usize>) -> Targets {
    Targets::Discrete { n, labels }
}

/// Continuous targets of `dim` values a sample, bounded by `low` and `high`.
fn bounded(dim: usize, values: Vec<f32>, low: Vec<f32>, high: Vec<f32>) -> Targets {
    Targets::Continuous {
        dim,
        values,
        low,
        high,
    }
}

/// `n` points of [`sectors`] (seed 1), with their classes as targets.
fn labeled(n: usize) -> (Vec<f32>, Targets) {
    let (x, y) = sectors(n, 1);
    (x, classes(3, y))
}

fn accuracy(net: &Net, x: &[f32], y: &[usize]) -> f64 {
    let hits = net
        .predict(x)
        .iter()
        .zip(y)
        .filter(|(a, y)| a.as_discrete() == Some(**y))
        .count();
    hits as f64 / y.len() as f64
}

fn classifier(seed: u64) -> (Net, FitReport) {
    let (x, targets) = labeled(600);
    fit(&x, 2, &targets, &small(&[32, 32], 60, 10), seed)
}

#[test]
fn classifier_learns_separable_classes() {
    let (net, report) = classifier(7);
    let (xt, yt) = sectors(500, 2);
    let acc = accuracy(&net, &xt, &yt);
    assert!(acc >= 0.95, "held-out accuracy {acc}, report {report:?}");
    assert_eq!(report.train_samples + report.val_samples, 600);
    assert_eq!(report.val_samples, 180);
    assert_eq!(net.in_dim(), 2);
    assert_eq!(net.hidden(), vec![32, 32]);
    assert_eq!(net.head(), &Head::Discrete { n: 3 });
    assert!(report.best_val_loss.unwrap() < report.val_losses[0]);
}

fn wave(n: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
    let mut rng = seeded_rng(seed);
    let (x, y): (Vec<[f32; 2]>, _) = (0..n)
        .map(|_| {
            let a = rng.random_range(-2.0..2.0f32);
            let b = rng.random_range(-1.0..1.0f32);
            ([a, b], a.sin() + 0.5 * b)
        })
        .unzip();
    (x.concat(), y)
}

#[test]
fn regressor_fits_a_smooth_function_and_clips() {
    let (x, y) = wave(1000, 3);
    let targets = bounded(1, y.clone(), vec![-10.0], vec![10.0]);
    let (net, report) = fit(&x, 2, &targets, &small(&[64, 64], 150, 20), 4);
    let (xt, yt) = wave(400, 5);
    let pred = net.predict(&xt);
    let mse: f64 = pred
        .iter()
        .zip(&yt)
        .map(|(p, y)| {
            let d = (p.as_continuous().unwrap()[0] - y) as f64;
            d * d
        })
        .sum::<f64>()
        / yt.len() as f64;
    assert!(mse < 5e-3, "held-out MSE {mse}, report {report:?}");
    assert!(report.best_val_loss.unwrap() < 5e-3);

    // The same data with tight bounds: every prediction lies within them, and the extremes
    // sit on them.
    let tight = bounded(1, y, vec![-0.5], vec![0.25]);
    let (net, _) = fit(&x, 2, &tight, &small(&[16], 20, 5), 4);
    let pred: Vec<f32> = net
        .predict(&xt)
        .iter()
        .map(|a| a.as_continuous().unwrap()[0])
        .collect();
    assert!(pred.iter().all(|p| (-0.5..=0.25).contains(p)), "{pred:?}");
    assert_eq!(net.predict_one(&[2.0, 1.0]), Action::Continuous(vec![0.25]));
    assert_eq!(
        net.predict_one(&[-2.0, -1.0]),
        Action::Continuous(vec![-0.5])
    );
}

#[test]
fn multi_output_regression_of_a_linear_map() {
    let mut rng = seeded_rng(11);
    let n = 500;
    let x: Vec<f32> = (0..3 * n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let y: Vec<f32> = x
        .chunks_exact(3)
        .flat_map(|v| [v[0] - 2.0 * v[1], 0.5 * v[2] + 1.0])
        .collect();
    let targets = bounded(2, y, vec![-5.0; 2], vec![5.0; 2]);
    // A linear model (no hidden layer) is exact here.
    let cfg = NetConfig {
        hidden: vec![],
        learning_rate: 1e-2,
        batch_size: 32,
        max_epochs: 200,
        ..NetConfig::default()
    };
    let (net, report) = fit(&x, 3, &targets, &cfg, 1);
    assert!(report.best_val_loss.unwrap() < 1e-4, "{report:?}");
    assert!(net.hidden().is_empty());
    let a = net.predict_one(&[0.5, 0.25, -1.0]);
    let v = a.as_continuous().unwrap();
    assert!(
        (v[0] - 0.0).abs() < 0.02 && (v[1] - 0.5).abs() < 0.02,
        "{v:?}"
    );
}

#[test]
fn save_load_round_trip_is_bit_exact() {
    let dir = tempfile::tempdir().unwrap();
    let (x, targets) = labeled(200);
    let (net, _) = fit(&x, 2, &targets, &small(&[8, 5], 5, 5), 0);
    let meta = serde_json::json!({"env": "Sectors-v0", "config": {"hidden": [8, 5]}});
    let path = dir.path().join("sub/policy.safetensors");
    net.save(&path, &meta).unwrap();
    let (loaded, meta2) = Net::load(&path).unwrap();
    assert_eq!(meta2, meta);
    assert_eq!(loaded, net);
    let (xt, _) = sectors(300, 9);
    assert_eq!(net.forward(&xt), loaded.forward(&xt));
    assert_eq!(net.predict(&xt), loaded.predict(&xt));

    // Continuous heads, with infinite bounds too.
    let (x, y) = wave(100, 3);
    let targets = bounded(1, y, vec![f32::NEG_INFINITY], vec![1.5]);
    let (net, _) = fit(&x, 2, &targets, &small(&[], 3, 5), 0);
    let path = dir.path().join("inverse.safetensors");
    net.save(&path, &serde_json::Value::Null).unwrap();
    let (loaded, meta) = Net::load(&path).unwrap();
    assert_eq!(meta, serde_json::Value::Null);
    assert_eq!(loaded, net);
    let (xt, _) = wave(50, 4);
    let bits = |v: Vec<f32>| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(net.forward(&xt)), bits(loaded.forward(&xt)));

    // A diverged net (a NaN weight) is not written: the error says so and names the tensor,
    // and the file already there stays.
    let mut diverged = net.clone();
    diverged.layers[0].w[0] = f32::NAN;
    let e = diverged
        .save(&path, &serde_json::Value::Null)
        .expect_err("NaN weights are not written")
        .to_string();
    assert!(
        e.contains("diverged") && e.contains("layers.0.weight") && e.contains("NaN"),
        "{e}"
    );
    assert_eq!(Net::load(&path).unwrap().0, net);
}

fn load_err(path: &Path) -> String {
    let Err(e) = Net::load(path) else {
        panic!("{} loaded", path.display())
    };
    let msg = e.to_string();
    assert!(
        msg.contains(&path.display().to_string()),
        "the error does not name the file: {msg}"
    );
    msg
}

#[test]
fn loading_bad_files_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let (x, targets) = labeled(50);
    let (net, _) = fit(&x, 2, &targets, &small(&[4], 1, 1), 0);
    let good = dir.path().join("good.safetensors");
    net.save(&good, &serde_json::json!({"a": 1})).unwrap();
    let bytes = std::fs::read(&good).unwrap();

    let missing = dir.path().join("missing.safetensors");
    assert!(matches!(Net::load(&missing), Err(NnError::Read { .. })));
    load_err(&missing);

    for cut in [0, 4, 8, 50, bytes.len() / 2, bytes.len() - 1] {
        let p = dir.path().join(format!("truncated{cut}.safetensors"));
        std::fs::write(&p, &bytes[..cut]).unwrap();
        let msg = load_err(&p);
        assert!(
            matches!(Net::load(&p), Err(NnError::Corrupt { .. })),
            "{msg}"
        );
    }

    let mut rng = seeded_rng(5);
    for k in 0..20 {
        let len = rng.random_range(0..2000);
        let mut junk: Vec<u8> = (0..len).map(|_| rng.random()).collect();
        if k % 2 == 0 && len >= 8 {
            // A plausible header length, then garbage.
            junk[..8].copy_from_slice(&((len as u64 - 8) / 2).to_le_bytes());
        }
        let p = dir.path().join(format!("random{k}.safetensors"));
        std::fs::write(&p, &junk).unwrap();
        load_err(&p);
    }

    let p = dir.path().join("json.safetensors");
    std::fs::write(&p, br#"{"format": "bco-nn", "in_dim": 2}"#).unwrap();
    load_err(&p);

    // A well-formed safetensors file of someone else's.
    let p = dir.path().join("foreign.safetensors");
    let data = [0u8; 16];
    let view = TensorView::new(Dtype::F32, vec![4], &data).unwrap();
    std::fs::write(&p, safetensors::serialize([("w", view)], None).unwrap()).unwrap();
    let msg = load_err(&p);
    assert!(msg.contains("not a bco network"), "{msg}");

    // Our header, with tensors of the wrong shapes, a missing one, an extra one, a NaN, a
    // wrong dtype, a future version.
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
    let info = meta.metadata().clone().unwrap();
    type Tensors = Vec<(String, Vec<usize>, Vec<u8>)>;
    let tensors: Tensors = st
        .tensors()
        .into_iter()
        .map(|(n, v)| (n, v.shape().to_vec(), v.data().to_vec()))
        .collect();
    fn named<'t>(t: &'t mut Tensors, name: &str) -> &'t mut (String, Vec<usize>, Vec<u8>) {
        t.iter_mut().find(|t| t.0 == name).unwrap()
    }
    /// Tensor `name`'s first value set to `v`.
    fn set_first(t: &mut Tensors, name: &str, v: f32) {
        named(t, name).2[..4].copy_from_slice(&v.to_le_bytes());
    }
    type Edit = fn(&mut Tensors);
    let edits: [(&str, Edit, &str); 5] = [
        (
            "shape",
            |t| named(t, "layers.0.weight").1.reverse(),
            "shape",
        ),
        (
            "missing",
            |t| t.retain(|t| t.0 != "layers.1.bias"),
            "missing tensor",
        ),
        (
            "extra",
            |t| t.push(("surprise".into(), vec![1], vec![0; 4])),
            "surprise",
        ),
        ("nan", |t| set_first(t, "layers.1.bias", f32::NAN), "NaN"),
        (
            "std",
            |t| set_first(t, "standardizer.std", 0.0),
            "standardizer.std",
        ),
    ];
    let write = |name: &str, t: &Tensors, dtype: Dtype, info: &HashMap<String, String>| {
        let views: Vec<_> = t
            .iter()
            .map(|(n, s, d)| {
                let mut s = s.clone();
                if dtype != Dtype::F32 {
                    // Same bytes as twice as many f16s.
                    *s.last_mut().unwrap() *= 2;
                }
                (n.clone(), TensorView::new(dtype, s, d).unwrap())
            })
            .collect();
        let p = dir.path().join(format!("{name}.safetensors"));
        let file = safetensors::serialize(views, Some(info.clone())).unwrap();
        std::fs::write(&p, file).unwrap();
        p
    };
    // The untouched rewrite loads: the edits are what breaks them.
    let p = write("rewritten", &tensors, Dtype::F32, &info);
    assert_eq!(Net::load(&p).unwrap().0, net);
    for (name, edit, expect) in &edits {
        let mut t = tensors.clone();
        edit(&mut t);
        let p = write(name, &t, Dtype::F32, &info);
        let msg = load_err(&p);
        assert!(msg.contains(expect), "{name}: {msg}");
    }
    let mut future = info.clone();
    let header = future.get_mut("bco_nn").unwrap();
    *header = header.replace("\"format_version\":1", "\"format_version\":99");
    let mut bad_header = info.clone();
    bad_header.insert("bco_nn".into(), "{\"format_version\":1}".into());
    // A wrong dtype, a future version, a header without its fields (any error naming the file).
    for (name, dtype, info, expect) in [
        ("f16", Dtype::F16, &info, "F16"),
        ("future", Dtype::F32, &future, "version 99"),
        ("header", Dtype::F32, &bad_header, ""),
    ] {
        let msg = load_err(&write(name, &tensors, dtype, info));
        assert!(msg.contains(expect), "{name}: {msg}");
    }
}

#[test]
fn same_seed_same_net_other_seed_other_net() {
    let (a, ra) = classifier(7);
    let (b, rb) = classifier(7);
    assert_eq!(a, b);
    assert_eq!(ra, rb);
    let (c, rc) = classifier(8);
    assert_ne!(a, c);
    assert_ne!(ra.val_losses, rc.val_losses);
    let (xt, _) = sectors(100, 3);
    assert_eq!(a.forward(&xt), b.forward(&xt));
    assert_ne!(a.forward(&xt), c.forward(&xt));
}

#[test]
fn early_stopping_keeps_the_best_weights() {
    // Random labels: nothing to learn, so the validation loss soon stops improving.
    let mut rng = seeded_rng(21);
    let n = 300;
    let x: Vec<f32> = (0..4 * n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let labels: Vec<usize> = (0..n).map(|_| rng.random_range(0..2)).collect();
    let targets = classes(2, labels);
    let cfg = small(&[64, 64], 500, 5);
    let (net, report) = fit(&x, 4, &targets, &cfg, 3);
    assert!(report.stopped_early, "{report:?}");
    assert!(report.epochs < 500);
    assert_eq!(report.epochs - report.best_epoch, 5);
    assert_eq!(report.val_losses.len(), report.epochs + 1);
    assert_eq!(report.train_losses.len(), report.epochs);
    let best = report
        .val_losses
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    assert_eq!(report.best_val_loss, Some(best));
    assert_eq!(report.val_losses[report.best_epoch], best);

    // The kept weights are those after `best_epoch` epochs: a rerun that stops there ends
    // with the same network.
    let cfg = NetConfig {
        max_epochs: report.best_epoch,
        patience: 1000,
        ..cfg
    };
    let (again, report2) = fit(&x, 4, &targets, &cfg, 3);
    assert_eq!(report2.best_epoch, report.best_epoch);
    assert!(!report2.stopped_early);
    assert_eq!(again, net);
}

#[test]
fn tiny_data_trains_on_everything() {
    let x = [0.0, 1.0, 2.0, 3.0, 4.0];
    let targets = classes(2, vec![0, 0, 1, 1, 1]);
    let (net, report) = fit(&x, 1, &targets, &small(&[8], 7, 1), 0);
    assert_eq!(report.val_samples, 0);
    assert_eq!(report.train_samples, 5);
    assert_eq!(report.epochs, 7);
    assert_eq!(report.best_epoch, 7);
    assert_eq!(report.best_val_loss, None);
    assert!(report.val_losses.is_empty());
    assert!(report.final_train_loss.unwrap().is_finite());
    assert_eq!(net.predict(&x).len(), 5);
    // validation_fraction 0 does the same on more data.
    let (x, targets) = labeled(100);
    let cfg = NetConfig {
        validation_fraction: 0.0,
        ..small(&[8], 3, 1)
    };
    let (_, report) = fit(&x, 2, &targets, &cfg, 0);
    assert_eq!((report.train_samples, report.val_samples), (100, 0));
    assert_eq!(report.epochs, 3);
}

#[test]
fn warm_start_continues_from_init() {
    let (x, targets) = labeled(600);
    let (prev, prev_report) = classifier(7);

    // Zero epochs: the warm start returns its init, whose validation loss is the first one.
    let cfg = small(&[32, 32], 0, 10);
    let (same, report) = Net::fit(&x, 2, &targets, &cfg, Some(&prev), &mut seeded_rng(99)).unwrap();
    assert_eq!(same, prev);
    assert_eq!(report.epochs, 0);
    assert_eq!(report.best_epoch, 0);
    assert_eq!(report.val_losses.len(), 1);
    assert_eq!(report.best_val_loss, Some(report.val_losses[0]));
    assert_eq!(report.final_train_loss, None);

    // A few epochs: starts where the trained net is, far below a fresh net's start.
    let cfg = small(&[32, 32], 3, 10);
    let (warm, report) = Net::fit(&x, 2, &targets, &cfg, Some(&prev), &mut seeded_rng(99)).unwrap();
    assert!(
        report.val_losses[0] < 0.5 * prev_report.val_losses[0],
        "warm start {:?} vs fresh {:?}",
        report.val_losses,
        prev_report.val_losses
    );
    assert_eq!(warm.standardizer(), prev.standardizer());

    // Mismatches: the hidden layers, the inputs, the head.
    let x3: Vec<f32> = x.chunks_exact(2).flat_map(|v| [v[0], v[1], 0.0]).collect();
    let four = classes(4, vec![0; 600]);
    for (x, in_dim, targets, cfg) in [
        (&x, 2, &targets, &small(&[16], 1, 1)),
        (&x3, 3, &targets, &cfg),
        (&x, 2, &four, &cfg),
    ] {
        let e = Net::fit(x, in_dim, targets, cfg, Some(&prev), &mut seeded_rng(0)).unwrap_err();
        assert!(matches!(e, NnError::InitMismatch(_)), "{e}");
    }
}

#[test]
fn bad_input_is_an_error() {
    let cfg = small(&[4], 2, 1);
    let fit = |x: &[f32], in_dim: usize, t: &Targets, cfg: &NetConfig| {
        Net::fit(x, in_dim, t, cfg, None, &mut seeded_rng(0)).unwrap_err()
    };
    let labels = |v: &[usize]| classes(2, v.to_vec());
    let e = fit(&[0.0, f32::NAN, 1.0, 2.0], 2, &labels(&[0, 1]), &cfg);
    assert!(
        matches!(
            e,
            NnError::NonFinite {
                what: "input",
                sample: 0,
                component: 1,
                ..
            }
        ),
        "{e}"
    );
    let e = fit(&[0.0, 1.0, 2.0, 3.0], 2, &labels(&[0, 2]), &cfg);
    assert!(
        matches!(
            e,
            NnError::LabelOutOfRange {
                sample: 1,
                label: 2,
                n: 2
            }
        ),
        "{e}"
    );
    let e = fit(&[0.0, 1.0, 2.0], 2, &labels(&[0]), &cfg);
    assert!(matches!(e, NnError::InputLength { .. }), "{e}");
    let e = fit(&[0.0, 1.0, 2.0, 3.0], 2, &labels(&[0]), &cfg);
    assert!(
        matches!(
            e,
            NnError::TargetCount {
                inputs: 2,
                targets: 1
            }
        ),
        "{e}"
    );
    let e = fit(&[], 2, &labels(&[]), &cfg);
    assert!(matches!(e, NnError::EmptyData), "{e}");
    let e = fit(&[1.0], 0, &labels(&[0]), &cfg);
    assert!(matches!(e, NnError::ZeroInputDim), "{e}");

    let infinite = bounded(1, vec![0.0, f32::INFINITY], vec![-1.0], vec![1.0]);
    let e = fit(&[0.0, 1.0], 1, &infinite, &cfg);
    assert!(
        matches!(
            e,
            NnError::NonFinite {
                what: "target",
                sample: 1,
                ..
            }
        ),
        "{e}"
    );
    // Bounds the wrong way round, ragged values, no classes.
    for bad in [
        bounded(1, vec![0.0], vec![1.0], vec![-1.0]),
        bounded(2, vec![0.0; 3], vec![-1.0; 2], vec![1.0; 2]),
        classes(0, vec![0]),
    ] {
        let e = fit(&[0.0], 1, &bad, &cfg);
        assert!(matches!(e, NnError::BadTargets(_)), "{bad:?}: {e}");
    }

    let ok = labels(&[0, 1]);
    let x = [0.0, 1.0];
    let with = |change: fn(&mut NetConfig)| {
        let mut c = cfg.clone();
        change(&mut c);
        c
    };
    for bad in [
        with(|c| c.batch_size = 0),
        with(|c| c.validation_fraction = 1.0),
        with(|c| c.validation_fraction = -0.1),
        with(|c| c.validation_fraction = f64::NAN),
        with(|c| c.learning_rate = 0.0),
        with(|c| c.hidden = vec![4, 0]),
    ] {
        let e = fit(&x, 1, &ok, &bad);
        assert!(matches!(e, NnError::BadConfig(_)), "{bad:?}: {e}");
    }
    let e = fit(&x, 1, &ok, &with(|c| c.device = "tpu".into()));
    assert!(matches!(e, NnError::UnknownDevice { .. }), "{e}");
}

#[test]
fn config_serde_defaults_and_strictness() {
    let d: NetConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(d, NetConfig::default());
    assert_eq!(d.hidden, vec![300, 200]);
    assert_eq!(d.learning_rate, 1e-3);
    assert_eq!(d.batch_size, 128);
    let c: NetConfig = serde_json::from_str(r#"{"hidden": [], "patience": 3}"#).unwrap();
    assert!(c.hidden.is_empty());
    assert_eq!(c.patience, 3);
    assert!(serde_json::from_str::<NetConfig>(r#"{"hiden": [3]}"#).is_err());
    let back: NetConfig = serde_json::from_str(&serde_json::to_string(&d).unwrap()).unwrap();
    assert_eq!(back, d);
}

#[test]
fn net_policy_is_shared_across_threads() {
    fn assert_send_sync<T: Send + Sync + Clone>() {}
    assert_send_sync::<Net>();
    assert_send_sync::<NetPolicy>();

    let (net, _) = classifier(7);
    let policy = NetPolicy::new(net.clone());
    let (xt, _) = sectors(64, 4);
    let expected = net.predict(&xt);
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..4)
            .map(|_| {
                s.spawn(|| {
                    let mut rng = seeded_rng(0);
                    xt.chunks_exact(2)
                        .map(|o| policy.act(o, &mut rng))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for h in handles {
            assert_eq!(h.join().unwrap(), expected);
        }
    });
}

#[test]
fn concurrent_fits_are_reproducible() {
    // Fits on several threads at once (as rayon over seeds would run them) give exactly what
    // they give alone: nothing is drawn from a shared generator.
    let alone: Vec<Net> = (0..3).map(|s| classifier(s).0).collect();
    let together: Vec<Net> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..3).map(|k| s.spawn(move || classifier(k).0)).collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert_eq!(alone, together);
}
