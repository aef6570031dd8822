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
pub fn install<T: Send>(threads: Option<usize>, work: impl FnOnce() -> T + Send) -> T {
    let Some(n) = threads.map(|n| n.clamp(1, MAX_THREADS)) else {
        return work();
    };
    if rayon::current_thread_index().is_some() && rayon::current_num_threads() == n {
        return work();
    }
    match rayon::ThreadPoolBuilder::new().num_threads(n).build() {
        Ok(pool) => pool.install(work),
        Err(_) => work(),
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
}
