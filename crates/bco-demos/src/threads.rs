//! The thread context: the worker threads bco's work runs on.
//!
//! Each entry point installs one rayon pool with [`install`]: a CLI command (`--threads`), a
//! Python call (`threads=`), an experiment or expert run (its config's `threads`), a sweep
//! task. Everything below it (rollouts, network fits, SAC's and Value-DICE's updates) runs on
//! rayon's current pool and asks it for its size ([`current`]); none takes a thread count of
//! its own. Results do not depend on the count.

/// The most worker threads a pool gets (each has a stack: a count in the thousands only
/// exhausts the machine).
pub const MAX_THREADS: usize = 1024;

/// A thread count a user gave: 1 ..= [`MAX_THREADS`], or an error that says so.
pub fn check(threads: usize) -> Result<usize, String> {
    if (1..=MAX_THREADS).contains(&threads) {
        return Ok(threads);
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    Err(format!(
        "{threads} is not a thread count from 1 to {MAX_THREADS} (this machine has {cores} \
         cores; leave the thread count out to use them all)"
    ))
}

/// Run `work` on a pool of `threads` workers. `None`, or a pool of that size already current:
/// in place (rayon's global pool, of all cores or `RAYON_NUM_THREADS`, outside any other). A
/// count past the bounds is taken as the nearest bound ([`check`] is the place to refuse it),
/// and a pool that cannot be started costs speed, not results: `work` then runs in place.
///
/// A pool outlives its call, as rayon's global pool does: the next call of its size takes it
/// again, and calls at the same time get pools of their own. Its workers never end before the
/// process does, because a worker that stepped a Python env keeps a Python thread state (see
/// bco-gym's interpreter), and a thread ending while the interpreter finalizes (the `bco`
/// command run inside Python, exiting) would free that state under it.
pub fn install<T: Send>(threads: Option<usize>, work: impl FnOnce() -> T + Send) -> T {
    let Some(n) = threads.map(|n| n.clamp(1, MAX_THREADS)) else {
        return work();
    };
    if rayon::current_thread_index().is_some() && rayon::current_num_threads() == n {
        return work();
    }
    match Lent::take(n) {
        Some(lent) => lent.pool().install(work),
        None => work(),
    }
}

/// The pools no call is running on, to be lent again.
static IDLE: std::sync::Mutex<Vec<rayon::ThreadPool>> = std::sync::Mutex::new(Vec::new());

/// A pool lent to one call of [`install`]; back among the idle ones when the call ends,
/// unwinding included.
struct Lent(Option<rayon::ThreadPool>);

impl Lent {
    /// An idle pool of `n` workers, else a new one (`None` where none can be started).
    fn take(n: usize) -> Option<Lent> {
        let idle = {
            // A poisoned lock only means a panic elsewhere; the list itself stays whole.
            let mut idle = IDLE.lock().unwrap_or_else(|e| e.into_inner());
            idle.iter()
                .position(|p| p.current_num_threads() == n)
                .map(|i| idle.swap_remove(i))
        };
        let pool = match idle {
            Some(pool) => pool,
            None => rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .ok()?,
        };
        Some(Lent(Some(pool)))
    }

    fn pool(&self) -> &rayon::ThreadPool {
        self.0.as_ref().expect("a lent pool is held until dropped")
    }
}

impl Drop for Lent {
    fn drop(&mut self) {
        if let Some(pool) = self.0.take() {
            IDLE.lock().unwrap_or_else(|e| e.into_inner()).push(pool);
        }
    }
}

/// Run `work` on `n` plain threads at once (at least one) and return when every one has
/// ended, its thread-local destructors included; a panic in one is raised here after.
///
/// For whole runs side by side (`bco run --seeds`, a local sweep), each thread taking its
/// next run off a shared counter: a run waiting on its own rollouts inside a rayon pool would
/// let that worker start another run on top of it. The threads are joined one by one because
/// `std::thread::scope` waits for their closures only, and a thread that stepped a Python env
/// releases its Python thread state afterwards (bco-gym's interpreter): the `bco` command run
/// inside Python would otherwise exit, finalizing the interpreter, under that release.
pub fn side_by_side(n: usize, work: impl Fn() + Sync) {
    let work = &work;
    let panic = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..n.max(1)).map(|_| scope.spawn(work)).collect();
        let mut panic = None;
        for handle in handles {
            if let Err(payload) = handle.join() {
                panic.get_or_insert(payload);
            }
        }
        panic
    });
    if let Some(payload) = panic {
        std::panic::resume_unwind(payload);
    }
}

/// The number of threads of the current pool.
pub fn current() -> usize {
    rayon::current_num_threads()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn install_gives_a_pool_of_the_count_asked_for() {
        assert_eq!(install(Some(3), current), 3);
        assert_eq!(install(Some(1), current), 1);
        // Nested: the inner count wins; the same count runs in place.
        assert_eq!(install(Some(2), || install(Some(3), current)), 3);
        let outer = install(Some(2), || rayon::current_thread_index().is_some());
        assert!(outer);
        assert_eq!(install(None, current), rayon::current_num_threads());
        assert_eq!(install(Some(0), current), 1);
    }

    /// The ids of the current pool's workers' threads, by index.
    fn workers() -> Vec<std::thread::ThreadId> {
        let n = current();
        let ids = std::sync::Mutex::new(vec![None; n]);
        rayon::broadcast(|ctx| {
            ids.lock().unwrap()[ctx.index()] = Some(std::thread::current().id());
        });
        ids.into_inner()
            .unwrap()
            .into_iter()
            .map(Option::unwrap)
            .collect()
    }

    #[test]
    fn a_pool_is_lent_again_and_never_shared_by_two_calls_at_once() {
        // Sizes no other test here asks for, so that tests running beside this one do not
        // borrow these pools.
        let first = install(Some(7), workers);
        let again = install(Some(7), workers);
        assert_eq!(first.len(), 7);
        // The same threads: the pool lived on, its workers did not end.
        assert_eq!(first, again);
        // Two calls at once: two pools.
        let (outer, inner) = install(Some(5), || {
            let outer = workers();
            let inner =
                std::thread::scope(|s| s.spawn(|| install(Some(5), workers)).join().unwrap());
            (outer, inner)
        });
        assert!(outer.iter().all(|t| !inner.contains(t)));
    }

    #[test]
    fn check_refuses_zero_and_huge_counts_with_the_bounds() {
        assert_eq!(check(4), Ok(4));
        for bad in [0, MAX_THREADS + 1, 100_000] {
            let e = check(bad).expect_err("refused");
            assert!(
                e.contains(&bad.to_string()) && e.contains("from 1 to 1024"),
                "{e}"
            );
        }
    }

    /// What a thread leaves to its end (a Python thread state's release, in bco-gym) is done
    /// when `side_by_side` returns, however slow; a panic in one thread is raised after all.
    #[test]
    fn side_by_side_returns_after_its_threads_have_ended() {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static ENDED: AtomicUsize = AtomicUsize::new(0);
        struct SlowEnd;
        impl Drop for SlowEnd {
            fn drop(&mut self) {
                std::thread::sleep(std::time::Duration::from_millis(200));
                ENDED.fetch_add(1, Ordering::SeqCst);
            }
        }
        thread_local! {
            static END: SlowEnd = const { SlowEnd };
        }
        let ran = AtomicUsize::new(0);
        side_by_side(3, || {
            END.with(|_| ());
            ran.fetch_add(1, Ordering::SeqCst);
        });
        assert_eq!(ran.load(Ordering::SeqCst), 3);
        assert_eq!(ENDED.load(Ordering::SeqCst), 3);

        let others = AtomicUsize::new(0);
        let first = AtomicUsize::new(0);
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            side_by_side(2, || {
                if first.fetch_add(1, Ordering::SeqCst) == 0 {
                    std::panic::panic_any("one run's bug");
                }
                std::thread::sleep(std::time::Duration::from_millis(100));
                others.fetch_add(1, Ordering::SeqCst);
            })
        }));
        let payload = outcome.expect_err("the panic is raised");
        assert_eq!(payload.downcast_ref::<&str>(), Some(&"one run's bug"));
        assert_eq!(
            others.load(Ordering::SeqCst),
            1,
            "the other thread ran to its end"
        );
        side_by_side(0, || {
            ran.fetch_add(1, Ordering::SeqCst);
        });
        assert_eq!(
            ran.load(Ordering::SeqCst),
            4,
            "no count still gives one thread"
        );
    }
}
