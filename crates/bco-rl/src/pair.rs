//! A second thread that runs one closure beside the caller's, for the twin critics of SAC.
//!
//! Why not `rayon::join`: SAC's gradient step splits into four pairs of 0.2-0.6 ms halves with
//! about a millisecond of serial work between them, long enough for rayon's workers to fall
//! asleep, and on 2 cores waking one costs about as much as the work being split (measured on
//! two 55 µs halves: 145 µs with `rayon::join`, 110 µs with `chili`'s join, 57 µs with this).
//! This thread spins for a while after each job instead of sleeping at once, then parks until
//! the next.

use std::any::Any;
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long the helper spins for a next job before parking.
const SPIN: Duration = Duration::from_millis(5);

const IDLE: u8 = 0;
const POSTED: u8 = 1;
const DONE: u8 = 2;
const STOP: u8 = 3;

type Job = Box<dyn FnOnce() + Send + 'static>;

struct Shared {
    state: AtomicU8,
    job: Mutex<Option<Job>>,
    panic: Mutex<Option<Box<dyn Any + Send>>>,
}

/// The caller's thread and one helper thread, joined by [`Pair::join`].
pub struct Pair {
    shared: Arc<Shared>,
    helper: Option<JoinHandle<()>>,
}

impl Pair {
    /// Start the helper thread (`None` if the system refuses a thread).
    pub fn new() -> Option<Self> {
        let shared = Arc::new(Shared {
            state: AtomicU8::new(IDLE),
            job: Mutex::new(None),
            panic: Mutex::new(None),
        });
        let theirs = shared.clone();
        let helper = std::thread::Builder::new()
            .name("bco-pair".into())
            .spawn(move || helper_loop(&theirs))
            .ok()?;
        Some(Self {
            shared,
            helper: Some(helper),
        })
    }

    /// `(a(), b())` with `b` on the helper thread and `a` on this one. A panic in either is
    /// raised here, after both have finished.
    pub fn join<RA, RB: Send>(
        &self,
        a: impl FnOnce() -> RA,
        b: impl FnOnce() -> RB + Send,
    ) -> (RA, RB) {
        let mut result_b: Option<RB> = None;
        let slot = &mut result_b;
        let job: Box<dyn FnOnce() + Send + '_> = Box::new(move || *slot = Some(b()));
        // SAFETY: the job borrows `result_b` and whatever `b` borrows; this function does not
        // return or unwind before the helper has finished the job (the wait below runs
        // whether `a` panicked or not), so the borrows outlive every use.
        let job: Job = unsafe { std::mem::transmute::<Box<dyn FnOnce() + Send + '_>, Job>(job) };
        *lock(&self.shared.job) = Some(job);
        self.shared.state.store(POSTED, Ordering::Release);
        if let Some(helper) = &self.helper {
            helper.thread().unpark();
        }
        let result_a = catch_unwind(AssertUnwindSafe(a));
        while self.shared.state.load(Ordering::Acquire) != DONE {
            std::hint::spin_loop();
        }
        self.shared.state.store(IDLE, Ordering::Relaxed);
        if let Some(payload) = lock(&self.shared.panic).take() {
            resume_unwind(payload);
        }
        let result_a = result_a.unwrap_or_else(|payload| resume_unwind(payload));
        let result_b = result_b.expect("the helper ran the job before setting DONE");
        (result_a, result_b)
    }
}

impl Drop for Pair {
    fn drop(&mut self) {
        self.shared.state.store(STOP, Ordering::Release);
        if let Some(helper) = self.helper.take() {
            helper.thread().unpark();
            let _ = helper.join();
        }
    }
}

/// A poisoned lock only means a job panicked; the data (an `Option`) is still whole.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn helper_loop(shared: &Shared) {
    let mut idle_since = Instant::now();
    loop {
        match shared.state.load(Ordering::Acquire) {
            POSTED => {
                if let Some(job) = lock(&shared.job).take()
                    && let Err(payload) = catch_unwind(AssertUnwindSafe(job))
                {
                    *lock(&shared.panic) = Some(payload);
                }
                shared.state.store(DONE, Ordering::Release);
                idle_since = Instant::now();
            }
            STOP => return,
            _ if idle_since.elapsed() < SPIN => std::hint::spin_loop(),
            // `unpark` before `park` makes `park` return at once, so no job is missed; the
            // timeout is only a safety net.
            _ => std::thread::park_timeout(Duration::from_millis(50)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Pair;

    #[test]
    fn join_returns_both_results_and_borrows_the_callers_data() {
        let pair = Pair::new().expect("a thread");
        let data: Vec<u64> = (0..1000).collect();
        for k in 0..200u64 {
            let (a, b) = pair.join(
                || data.iter().map(|x| x * k).sum::<u64>(),
                || data.iter().map(|x| x + k).sum::<u64>(),
            );
            assert_eq!(a, 499_500 * k);
            assert_eq!(b, 499_500 + 1000 * k);
            if k % 50 == 0 {
                // Long enough for the helper to park: the next job must wake it.
                std::thread::sleep(std::time::Duration::from_millis(8));
            }
        }
    }

    #[test]
    fn a_panic_on_either_side_reaches_the_caller_and_the_pair_goes_on() {
        let pair = Pair::new().expect("a thread");
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            pair.join(|| 1, || -> u32 { panic!("helper side") })
        }));
        assert!(r.is_err());
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            pair.join(|| -> u32 { panic!("caller side") }, || 2)
        }));
        assert!(r.is_err());
        assert_eq!(pair.join(|| 3, || 4), (3, 4));
    }
}
