//! [`Lockstep`]: a batch of short tasks shared by the calling thread and a few helper threads
//! that spin briefly between batches, for vector envs stepped in lock step.
//!
//! Why not a rayon pool: a vector env's step is one batch of sub-env steps (tens to hundreds
//! of microseconds each) between two calls from Python. Through `ThreadPool::install` the
//! calling thread sleeps while the workers run, and the workers go to sleep once a batch is
//! done; every batch then pays for waking a worker (on a virtual machine an idle vCPU takes
//! 20-100 µs to wake) and waking the caller back. Here the caller takes tasks itself, waits for
//! the batch's last task by spinning (it waits at most about one task), and each helper keeps
//! spinning for [`SPIN`] after a batch has completed before it parks, which covers the time
//! Python takes between two steps. On the 2-core development machine this took the overhead
//! of a batch of 16 tasks from 25-100 µs to 2-20 µs (`docs/benchmarks.md`, issue 16).
//!
//! Tasks are claimed one at a time from a shared counter, so that the batch balances itself
//! when task costs vary (a MuJoCo step's cost varies with its contacts).

use std::any::Any;
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a helper keeps spinning for the next batch after one has completed, before it
/// parks: longer than the Python side of a vector env's step (about 10-30 µs), short enough
/// that a program doing something else between steps loses little of a core to it.
pub const SPIN: Duration = Duration::from_micros(100);

/// The bits of a task index, and of a batch's size, in [`Shared::state`].
const INDEX_BITS: u32 = 17;
const INDEX_MASK: u64 = (1 << INDEX_BITS) - 1;
/// The most tasks in one batch; [`Lockstep::for_each_mut`] splits larger slices.
const MAX_BATCH: usize = 1 << (INDEX_BITS - 1);
/// The bits of the batch generation (it wraps).
const GEN_MASK: u64 = (1 << (64 - 2 * INDEX_BITS)) - 1;

/// One task of the current batch: run item `i`.
type Task<'a> = dyn Fn(usize) + Sync + 'a;

/// What the caller and the helpers share.
struct Shared {
    /// The batch: generation, number of tasks and next unclaimed task, in one word, so that a
    /// task is claimed (compare-and-swap) only while its batch is the current one: a helper
    /// that wakes late cannot claim a task of a batch that is over (whose task reference may
    /// be gone).
    state: AtomicU64,
    /// The batch's `&Task`, pointed to on the caller's stack: valid while its batch has
    /// tasks unfinished (the caller returns only when all are done).
    task: AtomicPtr<()>,
    /// Tasks of the current batch finished.
    done: AtomicUsize,
    /// The first panic of a task of the current batch, resumed on the caller.
    panic: Mutex<Option<Box<dyn Any + Send>>>,
    /// Helpers parked (or about to), and what they wait on.
    sleepers: AtomicUsize,
    lock: Mutex<()>,
    wake: Condvar,
    stop: AtomicBool,
}

fn gen_of(state: u64) -> u64 {
    state >> (2 * INDEX_BITS)
}

fn len_of(state: u64) -> usize {
    ((state >> INDEX_BITS) & INDEX_MASK) as usize
}

fn index_of(state: u64) -> usize {
    (state & INDEX_MASK) as usize
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // Tasks' panics are caught before they reach a lock; a poisoned lock holds nothing broken.
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl Shared {
    /// The next task of batch `generation`, if that batch is current and has one left.
    fn claim(&self, generation: u64) -> Option<usize> {
        let mut s = self.state.load(Ordering::Acquire);
        loop {
            if gen_of(s) != generation || index_of(s) >= len_of(s) {
                return None;
            }
            match self
                .state
                .compare_exchange_weak(s, s + 1, Ordering::AcqRel, Ordering::Acquire)
            {
                Ok(_) => return Some(index_of(s)),
                Err(now) => s = now,
            }
        }
    }

    /// Run tasks of batch `generation` until none is left to claim.
    fn work(&self, generation: u64) {
        while let Some(i) = self.claim(generation) {
            // SAFETY: a task claimed from the current batch keeps the batch open (its `done`
            // is not yet counted), and the caller keeps the `&Task` this points to alive
            // until every task of the batch is done.
            let task = unsafe { &*(self.task.load(Ordering::Acquire) as *const &Task<'_>) };
            if let Err(payload) = catch_unwind(AssertUnwindSafe(|| task(i))) {
                lock(&self.panic).get_or_insert(payload);
            }
            self.done.fetch_add(1, Ordering::Release);
        }
    }

    /// A helper's life: work on each new batch; between batches spin, then park.
    fn helper(&self) {
        let mut seen = gen_of(self.state.load(Ordering::Acquire));
        loop {
            let mut completed_at = None;
            let generation = loop {
                let s = self.state.load(Ordering::Acquire);
                if self.stop.load(Ordering::Acquire) {
                    return;
                }
                if gen_of(s) != seen {
                    break gen_of(s);
                }
                // The spin's clock starts when the batch is complete, not when this helper ran
                // out of tasks: the caller's last task may take as long as the whole spin.
                if self.done.load(Ordering::Acquire) >= len_of(s) {
                    let since = *completed_at.get_or_insert_with(Instant::now);
                    if since.elapsed() > SPIN {
                        self.park(seen);
                        completed_at = None;
                        continue;
                    }
                }
                std::hint::spin_loop();
            };
            seen = generation;
            self.work(generation);
        }
    }

    /// Sleep until a batch other than `seen` is published or the pool stops.
    fn park(&self, seen: u64) {
        let guard = lock(&self.lock);
        // SeqCst on both sides: either the caller sees this sleeper after publishing and
        // notifies (under the lock, so not before the wait), or this sees the new batch.
        self.sleepers.fetch_add(1, Ordering::SeqCst);
        let guard = if gen_of(self.state.load(Ordering::SeqCst)) == seen
            && !self.stop.load(Ordering::SeqCst)
        {
            self.wake
                .wait(guard)
                .unwrap_or_else(PoisonError::into_inner)
        } else {
            guard
        };
        self.sleepers.fetch_sub(1, Ordering::SeqCst);
        drop(guard);
    }
}

/// The calling thread and `threads - 1` helpers, running batches of tasks in lock step.
pub struct Lockstep {
    shared: Arc<Shared>,
    helpers: Vec<JoinHandle<()>>,
    /// One batch at a time (`for_each_mut` takes `&self`).
    running: Mutex<()>,
}

impl Lockstep {
    /// `threads` in all, the caller of [`Lockstep::for_each_mut`] included (so `threads - 1`
    /// helper threads are started; at least none).
    pub fn new(threads: usize) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            state: AtomicU64::new(0),
            task: AtomicPtr::new(std::ptr::null_mut()),
            done: AtomicUsize::new(0),
            panic: Mutex::new(None),
            sleepers: AtomicUsize::new(0),
            lock: Mutex::new(()),
            wake: Condvar::new(),
            stop: AtomicBool::new(false),
        });
        let mut pool = Self {
            shared,
            helpers: Vec::new(),
            running: Mutex::new(()),
        };
        for k in 1..threads.max(1) {
            let shared = Arc::clone(&pool.shared);
            // On an error `pool` drops here and stops the helpers already started.
            pool.helpers.push(
                std::thread::Builder::new()
                    .name(format!("bco-lockstep-{k}"))
                    .spawn(move || shared.helper())?,
            );
        }
        Ok(pool)
    }

    /// The threads that run tasks, the caller's included.
    pub fn threads(&self) -> usize {
        self.helpers.len() + 1
    }

    /// `f(item)` for every item, each exactly once, on this thread and the helpers; returns
    /// when all are done. A panic of `f` is resumed here once the batch is over.
    pub fn for_each_mut<T: Send>(&self, items: &mut [T], f: &(dyn Fn(&mut T) + Sync)) {
        let _one_batch = lock(&self.running);
        for chunk in items.chunks_mut(MAX_BATCH) {
            self.batch(chunk, f);
        }
    }

    fn batch<T: Send>(&self, items: &mut [T], f: &(dyn Fn(&mut T) + Sync)) {
        let n = items.len();
        if n == 0 {
            return;
        }
        // Items by address, so that the task is `Sync`; each index is claimed once, so each
        // `&mut` below is the only one to its item.
        let base = items.as_mut_ptr() as usize;
        let run = move |i: usize| {
            debug_assert!(i < n);
            // SAFETY: `i < n` (claims stop at the batch's size) and no other task gets `i`;
            // `items` is borrowed mutably until this batch returns.
            f(unsafe { &mut *(base as *mut T).add(i) })
        };
        let task: &Task<'_> = &run;
        let sh = &*self.shared;
        sh.task
            .store(&task as *const &Task<'_> as *mut (), Ordering::Relaxed);
        sh.done.store(0, Ordering::Relaxed);
        let generation = (gen_of(sh.state.load(Ordering::Relaxed)) + 1) & GEN_MASK;
        // Publishes the task and the reset `done` with it.
        sh.state.store(
            (generation << (2 * INDEX_BITS)) | ((n as u64) << INDEX_BITS),
            Ordering::SeqCst,
        );
        if sh.sleepers.load(Ordering::SeqCst) > 0 {
            let _guard = lock(&sh.lock);
            sh.wake.notify_all();
        }
        sh.work(generation);
        // The helpers' last tasks: at most about one task's time, unless a helper lost its
        // core; then yield, in case it waits for this one.
        let waiting = Instant::now();
        while sh.done.load(Ordering::Acquire) < n {
            if waiting.elapsed() > SPIN {
                std::thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
        }
        if let Some(payload) = lock(&sh.panic).take() {
            resume_unwind(payload);
        }
    }
}

impl Drop for Lockstep {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        {
            let _guard = lock(&self.shared.lock);
            self.shared.wake.notify_all();
        }
        for helper in self.helpers.drain(..) {
            // A helper catches its tasks' panics, so it ends normally.
            let _ = helper.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_once_over_many_batches() {
        for threads in [1, 2, 3, 8] {
            let pool = Lockstep::new(threads).unwrap();
            assert_eq!(pool.threads(), threads);
            for n in [0, 1, 2, 5, 16, 100] {
                let mut items: Vec<(usize, u32)> = (0..n).map(|i| (i, 0)).collect();
                for round in 1..=50 {
                    pool.for_each_mut(&mut items, &|(i, count)| {
                        *count += 1;
                        *i = i.wrapping_mul(31).wrapping_add(7);
                    });
                    assert!(items.iter().all(|&(_, c)| c == round));
                }
            }
        }
    }

    #[test]
    fn larger_than_one_batch() {
        let pool = Lockstep::new(2).unwrap();
        let mut items = vec![0u8; MAX_BATCH * 2 + 3];
        pool.for_each_mut(&mut items, &|x| *x += 1);
        assert!(items.iter().all(|&x| x == 1));
    }

    #[test]
    fn after_the_helpers_parked() {
        let pool = Lockstep::new(2).unwrap();
        let mut items = vec![0u32; 8];
        for round in 1..=3 {
            // Past the spin: the helper is parked and must be woken.
            std::thread::sleep(SPIN * 20);
            pool.for_each_mut(&mut items, &|x| *x += 1);
            assert!(items.iter().all(|&x| x == round));
        }
    }

    #[test]
    fn a_panic_reaches_the_caller_and_the_pool_goes_on() {
        let pool = Lockstep::new(2).unwrap();
        let mut items: Vec<usize> = (0..16).collect();
        let caught = catch_unwind(AssertUnwindSafe(|| {
            pool.for_each_mut(&mut items, &|x| {
                if *x == 11 {
                    panic!("task 11");
                }
            })
        }));
        let payload = caught.unwrap_err();
        assert_eq!(payload.downcast_ref::<&str>(), Some(&"task 11"));
        pool.for_each_mut(&mut items, &|x| *x += 1);
        assert_eq!(items, (1..17).collect::<Vec<_>>());
    }
}
