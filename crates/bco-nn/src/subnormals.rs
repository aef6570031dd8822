//! Flushing subnormal floats to zero during gradient steps.

/// Subnormal floats flushed to zero (x86's FTZ and DAZ bits) while this guard lives, the
/// previous mode restored when it drops.
///
/// Why: the moments of a parameter whose gradient stays zero (a dead ReLU unit) decay
/// geometrically through the subnormal range, and on x86 each arithmetic operation on a
/// subnormal takes a microcode assist of about a hundred cycles; in SAC on HalfCheetah that
/// made Adam a fifth of the gradient step (the whole step ran 120 steps/s with IEEE
/// subnormals, 150 with them flushed). TensorFlow and XLA train with these bits set; PyTorch
/// offers `torch.set_flush_denormal`. Held by each gradient step (and by [`crate::Adam`]'s), never
/// around environment steps, so that the physics keeps IEEE arithmetic (its agreement with
/// Gymnasium is exact).
/// Written by hand: two instructions, no maintained crate for it in the registries here.
pub struct FlushSubnormals {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

impl FlushSubnormals {
    /// No `Default`: a guard that changes the thread's float modes is taken on purpose.
    #[allow(clippy::new_without_default)]
    pub fn new() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            // FTZ (bit 15): subnormal results become zero; DAZ (bit 6): subnormal inputs read
            // as zero.
            const FTZ_DAZ: u32 = 0x8040;
            #[allow(deprecated)]
            // SAFETY: reading and writing MXCSR only changes this thread's float modes; the
            // previous value is restored on drop.
            let saved = unsafe {
                let saved = std::arch::x86_64::_mm_getcsr();
                std::arch::x86_64::_mm_setcsr(saved | FTZ_DAZ);
                saved
            };
            Self { saved }
        }
        #[cfg(not(target_arch = "x86_64"))]
        Self {}
    }

    /// `rayon::join` with subnormals flushed on both sides, as on a calling thread that holds
    /// a guard: the float modes are per thread, and a worker that runs a side does not have
    /// the caller's.
    pub fn join<RA: Send, RB: Send>(
        a: impl FnOnce() -> RA + Send,
        b: impl FnOnce() -> RB + Send,
    ) -> (RA, RB) {
        rayon::join(
            || {
                let _flush = Self::new();
                a()
            },
            || {
                let _flush = Self::new();
                b()
            },
        )
    }
}

impl Drop for FlushSubnormals {
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        #[allow(deprecated)]
        // SAFETY: restores the mode read in `new`.
        unsafe {
            std::arch::x86_64::_mm_setcsr(self.saved);
        }
    }
}
