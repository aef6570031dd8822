//! Where a CPU fit's work runs: the calling thread, or rayon's current pool
//! ([`bco_demos::threads`]).

use crate::FlushSubnormals;

/// Where a CPU fit's epochs run; Value-DICE's CPU update too.
pub enum FitPool {
    /// On the calling thread, every product too (a pool of one thread).
    Calling,
    /// On a worker of rayon's current pool, which has `threads` threads.
    Current { threads: usize },
}

impl FitPool {
    /// The current pool's ([`bco_demos::threads::install`]).
    pub fn current() -> Self {
        match bco_demos::threads::current() {
            1 => FitPool::Calling,
            threads => FitPool::Current { threads },
        }
    }

    pub fn parallelism(&self) -> gemm::Parallelism {
        match self {
            FitPool::Calling => gemm::Parallelism::None,
            FitPool::Current { threads } => gemm::Parallelism::Rayon(*threads),
        }
    }

    /// Run `work` (an epoch, a validation pass) on a worker of the pool, with subnormals
    /// flushed there ([`FlushSubnormals`]: a caller outside the pool holds its guard on
    /// another thread): gemm's split of a product then runs one part on the calling worker
    /// and leaves the other to be stolen, rather than waking two workers and blocking this
    /// thread on every product.
    pub fn run<R: Send>(&self, work: impl FnOnce() -> R + Send) -> R {
        let work = || {
            let _flush = FlushSubnormals::new();
            work()
        };
        match self {
            FitPool::Calling => work(),
            FitPool::Current { .. } => rayon::scope(|_| work()),
        }
    }
}
