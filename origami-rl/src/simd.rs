//! Wider vectors for the host SAC update's element-wise loops.
//!
//! The crate is compiled for the x86-64 baseline (SSE2), so a loop over a layer's values runs
//! four lanes at a time; on a CPU with AVX-512 the same loop, compiled inside a function with
//! that target feature, runs sixteen. Results are the same bit for bit: the loops use only
//! IEEE operations (add, multiply, divide, square root, compare), which are exact to the
//! rounding at any width, and Rust never fuses a multiply and an add on its own.

/// Runs `f`, compiled for AVX-512 where the CPU has it (the closure is inlined into a function
/// with that target feature), and as it is otherwise.
#[inline(always)]
pub(crate) fn wide<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F, checked just above.
            return unsafe { avx512(f) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            return unsafe { avx2(f) };
        }
    }
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}
