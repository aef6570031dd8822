//! How close an Adam step is to the limit its matrix products set.
//!
//! For each of the paper's MLPs at batch 128 (2-300-200-3, MountainCar's policy; 4-300-200-3,
//! its inverse dynamics model; 54-300-200-8, an Ant-sized inverse model) this times, on one
//! thread:
//!
//! * every matrix product of one training step, alone (the same shapes and the same
//!   transposed views as the backward pass: `x W`, `x^T g`, `g W^T`; the first layer's input
//!   gradient is not computed, its input needs none), through the gemm crate on buffers made
//!   once (`bco_nn::kernel::product`) and, for comparison, through burn-flex's `matmul` (which
//!   also allocates its output). The sum of the first is the time of a step that did nothing
//!   but its products: the **gemm-bound limit** in steps per second, and the step's
//!   multiply-adds over it the gemm rate for these shapes;
//! * Adam steps per second of [`Net::fit`] (5 epochs of 20 minibatches of 128, no validation
//!   split: the work `benches/nn.rs` measures, set-up included), and its share of the limit
//!   (goal: 70%).
//!
//! Then the core's practical peak: a 1024 x 1024 x 1024 product through the same gemm call.
//!
//! With `CBLAS=/path/to/libopenblas.so.0` (any library exporting `cblas_sgemm`; apt
//! `libopenblas-dev`) every product is also timed through that BLAS on one thread, alternated
//! with gemm in each round: the check that another library would not make these shapes cheaper.
//!
//! `cargo bench -p bco-nn --bench gemm_bound` (`-- --quick` for fewer repetitions). Each round
//! times every product, then the fit, so that both meet the same load on a shared machine; the
//! share of the limit is the median over the rounds of (products' time / fit's time per step),
//! the other columns medians over the rounds.

use std::hint::black_box;
use std::time::Instant;

use libloading::{Library, Symbol};

use bco_envs::seeded_rng;
use bco_nn::kernel::{Parallelism, product};
use bco_nn::{Device, Net, NetConfig, Targets, tensor2};
use burn::tensor::Tensor;
use rand::Rng;

const BATCH: usize = 128;
/// Minibatches per epoch, and epochs per timed fit.
const STEPS: usize = 20;
const EPOCHS: usize = 5;

/// `(median, low)` seconds per call of `f` over `rounds` rounds of `calls` calls.
fn time(rounds: usize, calls: usize, mut f: impl FnMut()) -> (f64, f64) {
    for _ in 0..calls.min(50) {
        f();
    }
    let mut t: Vec<f64> = (0..rounds)
        .map(|_| {
            let start = Instant::now();
            for _ in 0..calls {
                f();
            }
            start.elapsed().as_secs_f64() / calls as f64
        })
        .collect();
    t.sort_by(f64::total_cmp);
    (t[t.len() / 2], t[0])
}

/// `cblas_sgemm(order, transa, transb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc)`.
type Sgemm = unsafe extern "C" fn(
    i32,
    i32,
    i32,
    i32,
    i32,
    i32,
    f32,
    *const f32,
    i32,
    *const f32,
    i32,
    f32,
    *mut f32,
    i32,
);

/// A CBLAS loaded at run time (the `CBLAS` variable), set to one thread.
struct Cblas {
    _lib: Library,
    sgemm: Sgemm,
}

impl Cblas {
    fn from_env() -> Option<Cblas> {
        let path = std::env::var_os("CBLAS")?;
        // SAFETY: loading a BLAS runs its initializers, which have no preconditions; the
        // symbols are looked up with the C signatures CBLAS and OpenBLAS document.
        unsafe {
            let lib = Library::new(&path)
                .unwrap_or_else(|e| panic!("CBLAS={}: {e}", path.to_string_lossy()));
            let sgemm: Symbol<Sgemm> = lib
                .get(b"cblas_sgemm")
                .expect("the CBLAS library exports no cblas_sgemm");
            let sgemm = *sgemm;
            if let Ok(set) = lib.get::<unsafe extern "C" fn(i32)>(b"openblas_set_num_threads") {
                set(1);
            }
            Some(Cblas { _lib: lib, sgemm })
        }
    }

    /// `out = a b` (row-major `[m, n]`), `a` and `b` stored as `bco_nn::kernel::product` takes them.
    fn matmul(&self, out: &mut [f32], p: &Product, a: &[f32], b: &[f32]) {
        let (m, k, n) = (p.m as i32, p.k as i32, p.n as i32);
        let (ta, lda) = if p.lhs_transposed { (112, m) } else { (111, k) };
        let (tb, ldb) = if p.rhs_transposed { (112, k) } else { (111, n) };
        assert!(out.len() >= p.m * p.n && a.len() >= p.m * p.k && b.len() >= p.k * p.n);
        // SAFETY: the sizes asserted above are those the leading dimensions address.
        unsafe {
            (self.sgemm)(
                101,
                ta,
                tb,
                m,
                n,
                k,
                1.0,
                a.as_ptr(),
                lda,
                b.as_ptr(),
                ldb,
                0.0,
                out.as_mut_ptr(),
                n,
            )
        }
    }
}

/// One matrix product of a training step: `[m, k] x [k, n]`, each side optionally the
/// transposed view of a stored `[k, m]` / `[n, k]` matrix, as the backward pass takes them.
struct Product {
    what: String,
    m: usize,
    k: usize,
    n: usize,
    lhs_transposed: bool,
    rhs_transposed: bool,
}

/// The products of one step of an MLP with layer widths `dims` at batch `b` (the first layer's
/// input gradient is not computed: its input needs none).
fn products(dims: &[usize], b: usize) -> Vec<Product> {
    let mut p = Vec::new();
    for (l, w) in dims.windows(2).enumerate() {
        let (i, o) = (w[0], w[1]);
        let step = [
            ("forward", "x W", (b, i, o), (false, false)),
            ("backward", "x^T g", (i, b, o), (true, false)),
            ("backward", "g W^T", (b, o, i), (false, true)),
        ];
        for (pass, what, (m, k, n), (lhs_transposed, rhs_transposed)) in step {
            if l > 0 || what != "g W^T" {
                p.push(Product {
                    what: format!("{pass} {l}: {what}"),
                    m,
                    k,
                    n,
                    lhs_transposed,
                    rhs_transposed,
                });
            }
        }
    }
    p
}

/// Each net's name, input and output widths, targets and inputs.
fn cases() -> [(&'static str, usize, usize, Targets, Vec<f32>); 3] {
    let mut rng = seeded_rng(0);
    let n = BATCH * STEPS;
    let mut inputs =
        |d: usize| -> Vec<f32> { (0..n * d).map(|_| rng.random_range(-1.0..1.0)).collect() };
    let (x2, x4, x54) = (inputs(2), inputs(4), inputs(54));
    let mut rng = seeded_rng(1);
    let mut labels = |n_classes: usize| Targets::Discrete {
        n: n_classes,
        labels: (0..n).map(|_| rng.random_range(0..n_classes)).collect(),
    };
    let (l2, l4) = (labels(3), labels(3));
    let mut rng = seeded_rng(2);
    let values = Targets::Continuous {
        dim: 8,
        values: (0..n * 8).map(|_| rng.random_range(-1.0..1.0)).collect(),
        low: vec![-1.0; 8],
        high: vec![1.0; 8],
    };
    [
        ("2-300-200-3", 2, 3, l2, x2),
        ("4-300-200-3", 4, 3, l4, x4),
        ("54-300-200-8", 54, 8, values, x54),
    ]
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let (rounds, scale) = if quick { (5, 1) } else { (15, 4) };
    // One thread: burn-flex hands products above 192^3 multiply-adds to rayon's pool.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a one-thread pool");
    pool.install(|| run(rounds, scale));
}

fn run(rounds: usize, scale: usize) {
    let cblas = Cblas::from_env();
    let device = Device::flex();
    let mut rng = seeded_rng(3);
    let cfg = NetConfig {
        batch_size: BATCH,
        validation_fraction: 0.0,
        max_epochs: EPOCHS,
        ..NetConfig::default()
    };
    println!(
        "| net | multiply-adds per step | gemm time per step (us) | gemm rate (G multiply-adds/s) \
         | gemm-bound limit (steps/s) | the same through burn's matmul (steps/s) \
         | Adam steps/s | share of the limit (per round: range) |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    let mut detail = Vec::new();
    for (name, in_dim, out_dim, targets, inputs) in cases() {
        let dims = [in_dim, 300, 200, out_dim];
        // Each product's operands, for burn's matmul and for the raw gemm.
        struct Operands {
            p: Product,
            lhs: Tensor<2>,
            rhs: Tensor<2>,
            a: (Vec<f32>, (usize, usize)),
            b: (Vec<f32>, (usize, usize)),
            out: Vec<f32>,
            calls: usize,
        }
        let mut ops: Vec<Operands> = products(&dims, BATCH)
            .into_iter()
            .map(|p| {
                // A `[rows, cols]` operand, or the transposed view of a stored `[cols, rows]`: as
                // a burn tensor, and as the stored matrix with its strides for
                // bco_nn::kernel::product (gemm on buffers made once, what the CPU trainer calls).
                let mut operand = |rows: usize, cols: usize, transposed: bool| {
                    let v: Vec<f32> = (0..rows * cols)
                        .map(|_| rng.random_range(-1.0..1.0))
                        .collect();
                    if transposed {
                        let t = tensor2(v.clone(), cols, rows, &device).swap_dims(0, 1);
                        (t, (v, (1, rows)))
                    } else {
                        (tensor2(v.clone(), rows, cols, &device), (v, (cols, 1)))
                    }
                };
                let (lhs, a) = operand(p.m, p.k, p.lhs_transposed);
                let (rhs, b) = operand(p.k, p.n, p.rhs_transposed);
                // About 5 ms of products per round whatever the size.
                let calls = (scale * 1_000_000_000 / 200 / (p.m * p.k * p.n)).clamp(20, 20_000);
                Operands {
                    out: vec![0f32; p.m * p.n],
                    p,
                    lhs,
                    rhs,
                    a,
                    b,
                    calls,
                }
            })
            .collect();
        let macs: usize = ops.iter().map(|o| o.p.m * o.p.k * o.p.n).sum();
        // Rounds alternate the products and the fits, so that both meet the same load.
        let mut raw_rounds = Vec::new();
        let mut burn_rounds = Vec::new();
        let mut fit_rounds = Vec::new();
        let mut per_product = vec![Vec::new(); ops.len()];
        for _ in 0..rounds {
            let (mut raw, mut burn) = (0f64, 0f64);
            for (o, times) in ops.iter_mut().zip(&mut per_product) {
                let (t, _) = time(1, o.calls, || {
                    product(
                        &mut o.out,
                        (o.p.m, o.p.k, o.p.n),
                        &o.a.0,
                        o.a.1,
                        &o.b.0,
                        o.b.1,
                        Parallelism::None,
                    );
                    black_box(&o.out);
                });
                let (tb, _) = time(1, o.calls, || {
                    black_box(o.lhs.clone().matmul(o.rhs.clone()));
                });
                let tc = cblas.as_ref().map(|c| {
                    time(1, o.calls, || {
                        c.matmul(&mut o.out, &o.p, &o.a.0, &o.b.0);
                        black_box(&o.out);
                    })
                    .0
                });
                raw += t;
                burn += tb;
                times.push((t, tb, tc));
            }
            let (t, _) = time(1, scale, || {
                let fit = Net::fit(&inputs, in_dim, &targets, &cfg, None, &mut seeded_rng(0));
                black_box(fit.expect("fit"));
            });
            raw_rounds.push(raw);
            burn_rounds.push(burn);
            fit_rounds.push(t / (STEPS * EPOCHS) as f64);
        }
        let median = |v: &[f64]| {
            let mut v = v.to_vec();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let shares: Vec<f64> = raw_rounds
            .iter()
            .zip(&fit_rounds)
            .map(|(g, f)| g / f)
            .collect();
        let (raw, burn, step) = (
            median(&raw_rounds),
            median(&burn_rounds),
            median(&fit_rounds),
        );
        let mut sorted = shares.clone();
        sorted.sort_by(f64::total_cmp);
        println!(
            "| {} | {:.1} M | {:.0} | {:.1} | {:.0} | {:.0} | {:.0} | {:.0}% ({:.0}-{:.0}%) |",
            name,
            macs as f64 / 1e6,
            raw * 1e6,
            macs as f64 / raw / 1e9,
            1.0 / raw,
            1.0 / burn,
            1.0 / step,
            100.0 * median(&shares),
            100.0 * sorted[0],
            100.0 * sorted[sorted.len() - 1],
        );
        for (o, times) in ops.iter().zip(&per_product) {
            let raw: Vec<f64> = times.iter().map(|t| t.0).collect();
            let burn: Vec<f64> = times.iter().map(|t| t.1).collect();
            let (t, tb) = (median(&raw), median(&burn));
            let m = (o.p.m * o.p.k * o.p.n) as f64;
            let blas: Vec<f64> = times.iter().filter_map(|t| t.2).collect();
            let blas = if blas.is_empty() {
                String::new()
            } else {
                let tc = median(&blas);
                format!("; CBLAS {:>7.2} us, {:>5.1} G/s", tc * 1e6, m / tc / 1e9)
            };
            detail.push(format!(
                "{} {:<22} [{:>3} x {:>3}] x [{:>3} x {:>3}]: gemm {:>7.2} us, {:>5.1} G/s; burn's matmul {:>7.2} us, {:>5.1} G/s{blas}",
                name, o.p.what, o.p.m, o.p.k, o.p.k, o.p.n, t * 1e6, m / t / 1e9, tb * 1e6, m / tb / 1e9
            ));
        }
    }
    println!();
    for d in detail {
        println!("{d}");
    }
    // The core's practical peak: a product large enough that packing and edges do not count.
    let n = 1024;
    let a: Vec<f32> = (0..n * n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let b: Vec<f32> = (0..n * n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut out = vec![0f32; n * n];
    let (t, lo) = time(rounds, 2 * scale, || {
        product(
            &mut out,
            (n, n, n),
            &a,
            (n, 1),
            &b,
            (n, 1),
            Parallelism::None,
        );
        black_box(&out);
    });
    let macs = (n * n * n) as f64;
    println!(
        "\npeak: [{n} x {n}] x [{n} x {n}] through gemm: {:.1} G multiply-adds/s (median; best {:.1})",
        macs / t / 1e9,
        macs / lo / 1e9
    );
    if let Some(c) = &cblas {
        // The forward product of an n-to-n layer at batch n.
        let square = products(&[n, n], n).remove(0);
        let (t, lo) = time(rounds, 2 * scale, || {
            c.matmul(&mut out, &square, &a, &b);
            black_box(&out);
        });
        println!(
            "peak: the same through CBLAS: {:.1} G multiply-adds/s (median; best {:.1})",
            macs / t / 1e9,
            macs / lo / 1e9
        );
    }
}
