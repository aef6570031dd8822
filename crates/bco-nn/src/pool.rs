//! Where a CPU fit's work runs: the calling thread, rayon's current pool, or a pool of its own.

/// Where a CPU fit's epochs run ([`NetConfig::threads`]); Value-DICE's CPU update too.
pub enum FitPool {
    /// On the calling thread, every product too.
    Calling,
    /// On a worker of rayon's current pool, which has `threads` threads.
    Current { threads: usize },
    /// On a pool of its own.
    Own(rayon::ThreadPool),
}

impl FitPool {
    pub fn new(threads: Option<usize>) -> Self {
        match threads {
            None => match rayon::current_num_threads() {
                1 => FitPool::Calling,
                threads => FitPool::Current { threads },
            },
            Some(0 | 1) => FitPool::Calling,
            // A pool that cannot be made (no threads left) costs speed, not results.
            Some(n) => match rayon::ThreadPoolBuilder::new().num_threads(n).build() {
                Ok(pool) => FitPool::Own(pool),
                Err(_) => FitPool::Calling,
            },
        }
    }

    pub fn parallelism(&self) -> gemm::Parallelism {
        match self {
            FitPool::Calling => gemm::Parallelism::None,
            FitPool::Current { threads } => gemm::Parallelism::Rayon(*threads),
            FitPool::Own(pool) => gemm::Parallelism::Rayon(pool.current_num_threads()),
        }
    }

    /// Run `work` (an epoch, a validation pass) on a worker of the pool: gemm's split of a
    /// product then runs one part on the calling worker and leaves the other to be stolen,
    /// rather than waking two workers and blocking this thread on every product.
    pub fn run<R: Send>(&self, work: impl FnOnce() -> R + Send) -> R {
        match self {
            FitPool::Calling => work(),
            FitPool::Current { .. } => rayon::scope(|_| work()),
            FitPool::Own(pool) => pool.install(work),
        }
    }
}
