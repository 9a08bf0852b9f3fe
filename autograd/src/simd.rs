//! Runs a closure compiled for the widest vector unit the CPU has.
//!
//! The crates are built for baseline x86-64 (SSE2), where the compiler vectorises the
//! fused elementwise kernels only 4 wide in f32 and cannot vectorise `round` at all
//! (`fastmath::exp_f32` would call libm's scalar `roundf` per element). [`vectorised`]
//! calls its closure from a function compiled with AVX-512 (or AVX2) enabled, detected at
//! run time; the closure, and what it inlines, is then compiled for that unit.
//!
//! Results are bit-identical on every path: the compiler never reassociates or contracts
//! float arithmetic (no fast-math), so wider vectors only run the same IEEE operations
//! more at a time, and `round` is exact everywhere.

/// `f()`, compiled for AVX-512 or AVX2 when the CPU has it (see the module docs). Use it
/// around a loop nest that is hot and self-contained, and pass the closure as
/// `#[inline(always)] || ...`: the compiler inlines a large closure called from three
/// places (one per path) only when told to, and a call that is not inlined (a rayon job,
/// a function that is not `#[inline]`) runs compiled for baseline x86-64.
#[inline(always)]
pub fn vectorised<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx512bw") {
            // SAFETY: the features were detected on this CPU
            return unsafe { with_avx512(f) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: as above
            return unsafe { with_avx2(f) };
        }
    }
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma,sse4.1,sse4.2,ssse3,popcnt")]
unsafe fn with_avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,sse4.1,sse4.2,ssse3,popcnt")]
unsafe fn with_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}
