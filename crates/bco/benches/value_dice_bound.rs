//! The limit Value-DICE's update sets by its matrix products alone, the yardstick for its speed.
//!
//! At HalfCheetah-v5's sizes by default (18 state inputs with the absorbing indicator, 6
//! actions, 256-256 networks, batch 256) this runs every matrix product of one update
//! (`update_products` of `src/value_dice/products.rs`, which this bench includes and a unit test
//! checks against the products the update calls) in turn through the gemm crate ([`bco_nn::kernel::product`], the call the
//! update makes on one thread), on buffers made once and shared by all products, so that they
//! stay in cache more than the update's own do: a ceiling, not an estimate. It times that list
//!
//! * on one thread: the **gemm-bound limit** of a one-thread update in updates per second;
//! * on two threads side by side, each running the whole list: the most two cores give when
//!   each does nothing but products, the ceiling of any split of an update over two threads.
//!
//! Each round times both, one after the other (the machine's speed moves); medians over the
//! rounds. tools/bench_value_dice.sh runs it beside bco's update and the PyTorch port.
//!
//! `cargo bench -p bco --bench value_dice_bound [-- --rounds N --obs S --act A --batch B
//! --hidden 256,256]`; `-- --each` times each product alone instead (its median over the
//! rounds, and the sum); `-- --list` prints the products instead, one a line as `m k n a_rs a_cs
//! b_rs b_cs` (`out (m x n) = A (m x k) B (k x n)`, each operand's row and column strides),
//! which `tools/bench_value_dice.py --products FILE` times through PyTorch (MKL).

use std::time::Instant;

#[path = "../src/value_dice/products.rs"]
mod products;

use bco_nn::kernel::{Parallelism, product};
use products::{Product, update_products};

struct Args {
    obs: usize,
    act: usize,
    batch: usize,
    hidden: Vec<usize>,
    rounds: usize,
    list: bool,
    each: bool,
}

fn args() -> Result<Args, String> {
    let mut a = Args {
        obs: 18,
        act: 6,
        batch: 256,
        hidden: vec![256, 256],
        rounds: 11,
        list: false,
        each: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = |name: &str| it.next().ok_or_else(|| format!("{name} needs a value"));
        let number = |v: String, name: &str| {
            v.parse::<usize>()
                .ok()
                .filter(|&n| n > 0)
                .ok_or_else(|| format!("{name} takes a positive integer, got {v:?}"))
        };
        match flag.as_str() {
            "--obs" => a.obs = number(value("--obs")?, "--obs")?,
            "--act" => a.act = number(value("--act")?, "--act")?,
            "--batch" => a.batch = number(value("--batch")?, "--batch")?,
            "--rounds" => a.rounds = number(value("--rounds")?, "--rounds")?,
            "--hidden" => {
                a.hidden = value("--hidden")?
                    .split(',')
                    .map(|w| number(w.to_string(), "--hidden"))
                    .collect::<Result<_, _>>()?
            }
            "--list" => a.list = true,
            "--each" => a.each = true,
            // What `cargo bench` passes to every bench binary.
            "--bench" => {}
            other => return Err(format!("unknown option {other:?}")),
        }
    }
    Ok(a)
}

/// The elements an operand of `rows x cols` with these strides spans.
fn extent(rows: usize, cols: usize, (rs, cs): (usize, usize)) -> usize {
    (rows - 1) * rs + (cols - 1) * cs + 1
}

/// Buffers that every product of `list` can read and write.
struct Buffers {
    a: Vec<f32>,
    b: Vec<f32>,
    out: Vec<f32>,
}

impl Buffers {
    fn new(list: &[Product]) -> Self {
        let most = |f: &dyn Fn(&Product) -> usize| list.iter().map(f).max().unwrap_or(1);
        let filled = |n: usize, shift: usize| -> Vec<f32> {
            (0..n)
                .map(|j| ((j * 7 + shift) % 23) as f32 / 23.0 - 0.5)
                .collect()
        };
        Self {
            a: filled(most(&|p| extent(p.m, p.k, p.a_strides)), 1),
            b: filled(most(&|p| extent(p.k, p.n, p.b_strides)), 5),
            out: vec![0.0; most(&|p| p.m * p.n)],
        }
    }

    /// One update's products, in turn, on this thread.
    fn run(&mut self, list: &[Product]) {
        for p in list {
            product(
                &mut self.out,
                (p.m, p.k, p.n),
                &self.a,
                p.a_strides,
                &self.b,
                p.b_strides,
                Parallelism::None,
            );
        }
    }
}

/// Seconds for `updates` updates' products on each of `threads` threads side by side.
fn timed(list: &[Product], threads: usize, updates: usize) -> f64 {
    std::thread::scope(|scope| {
        let start = Instant::now();
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let _flush = bco_nn::FlushSubnormals::new();
                    let mut buffers = Buffers::new(list);
                    buffers.run(list);
                    for _ in 0..updates {
                        buffers.run(list);
                    }
                })
            })
            .collect();
        for w in workers {
            let _ = w.join();
        }
        start.elapsed().as_secs_f64()
    })
}

fn median(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[0], v[v.len() - 1])
}

fn main() {
    let a = args().unwrap_or_else(|e| {
        eprintln!("value_dice_bound: {e}");
        std::process::exit(2)
    });
    let list = update_products(a.obs, a.act, &a.hidden, a.batch, true);
    if a.list {
        for p in &list {
            let ((ar, ac), (br, bc)) = (p.a_strides, p.b_strides);
            println!("{} {} {} {ar} {ac} {br} {bc}", p.m, p.k, p.n);
        }
        return;
    }
    let macs: usize = list.iter().map(Product::multiply_adds).sum();
    if a.each {
        // Each product alone, repeated: its median time over the rounds.
        let _flush = bco_nn::FlushSubnormals::new();
        let mut buffers = Buffers::new(&list);
        let mut total = 0.0;
        for p in &list {
            let one = std::slice::from_ref(p);
            let calls = (2e7 / p.multiply_adds() as f64).clamp(5.0, 2000.0) as usize;
            buffers.run(one);
            let times: Vec<f64> = (0..a.rounds)
                .map(|_| {
                    let start = Instant::now();
                    for _ in 0..calls {
                        buffers.run(one);
                    }
                    start.elapsed().as_secs_f64() / calls as f64
                })
                .collect();
            let (t, _, _) = median(times);
            total += t;
            println!(
                "{:>5} x {:>5} x {:>5}  a {:?} b {:?}: {:>8.1} us, {:>5.1} G multiply-adds/s",
                p.m,
                p.k,
                p.n,
                p.a_strides,
                p.b_strides,
                t * 1e6,
                p.multiply_adds() as f64 / t / 1e9
            );
        }
        println!("sum: {:.3} ms, {:.1} updates/s", total * 1e3, 1.0 / total);
        return;
    }
    let hidden: Vec<String> = a.hidden.iter().map(usize::to_string).collect();
    println!(
        "value-dice update's products (obs {}, act {}, hidden {}, batch {}): {} products, {:.3} G multiply-adds",
        a.obs,
        a.act,
        hidden.join("-"),
        a.batch,
        list.len(),
        macs as f64 / 1e9
    );
    // About a second a timing at the machine's speed.
    let updates = 30;
    let (mut one, mut two) = (Vec::new(), Vec::new());
    for _ in 0..a.rounds {
        one.push(updates as f64 / timed(&list, 1, updates));
        two.push(2.0 * updates as f64 / timed(&list, 2, updates));
    }
    for (name, rates) in [("1 thread", one), ("2 threads side by side", two)] {
        let (m, lo, hi) = median(rates);
        println!(
            "gemm-bound limit, {name}: {m:.1} updates/s ({:.1} G multiply-adds/s; rounds {lo:.1}-{hi:.1})",
            m * macs as f64 / 1e9
        );
    }
}
