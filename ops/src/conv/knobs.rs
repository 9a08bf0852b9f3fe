//! Switches for tests and benchmarks: routes turned off, F(2x4x4) forced, and the
//! deliberately broken kernels with which the tests show that their comparisons catch a
//! wrong one. They exist only with the `test-hooks` cargo feature (the test suite turns it
//! on; `cargo build --release` leaves it off): without it every query below is a constant
//! (all routes on, nothing forced or broken) and no production build holds a switch.
//!
//! [`Knobs`] hold the per-thread switches (each test sets its own); the vector width and
//! the streaming stores are process-wide (the kernels run on rayon's threads), and only
//! change speed or, in the broken variant, a test binary of their own.

/// Per-thread switches of the convolution routes ([`super::plan`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Knobs {
    /// The f32 tile kernel and every route on it (off: f32 takes the general GEMM as f64).
    pub tile_kernel: bool,
    /// Winograd, stride 1 and (with it) dilated and stride 2.
    pub winograd: bool,
    /// The stride-2 Winograd.
    pub winograd_s2: bool,
    /// The lane kernel for strided forwards and weight gradients.
    pub lanes: bool,
    /// The phase kernels (and the lane kernel, which needs them).
    pub phase: bool,
    /// The whole-batch GEMMs for few output positions.
    pub gemm: bool,
    /// Every 3x3x3 Winograd forward on F(2x4x4, 3x3x3), whatever its shape.
    pub f244_forced: bool,
    /// One sign of Winograd's `A^T` (and `A`) flipped.
    pub broken_winograd: bool,
    /// One sign of the stride-2 Winograd's output transform flipped.
    pub broken_winograd_s2: bool,
    /// Every phase-kernel call drops its last tap.
    pub broken_phase: bool,
}

impl Knobs {
    /// Every route on, nothing forced or broken: production's only setting.
    pub const DEFAULT: Knobs = Knobs {
        tile_kernel: true,
        winograd: true,
        winograd_s2: true,
        lanes: true,
        phase: true,
        gemm: true,
        f244_forced: false,
        broken_winograd: false,
        broken_winograd_s2: false,
        broken_phase: false,
    };
}

impl Default for Knobs {
    fn default() -> Self {
        Knobs::DEFAULT
    }
}

#[cfg(any(test, feature = "test-hooks"))]
mod hooks {
    use std::cell::Cell;
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

    use super::Knobs;

    thread_local! {
        static KNOBS: Cell<Knobs> = const { Cell::new(Knobs::DEFAULT) };
    }
    pub(super) static AVX2_ONLY: AtomicBool = AtomicBool::new(false);
    pub(super) static STREAMING: AtomicBool = AtomicBool::new(true);
    pub(super) static STREAM_MIN: AtomicUsize = AtomicUsize::new(crate::conv::simd::STREAM_BYTES);
    pub(super) static STREAM_BROKEN: AtomicBool = AtomicBool::new(false);

    /// Sets the switches of convolutions called from this thread.
    pub fn set(k: Knobs) {
        KNOBS.with(|c| c.set(k));
    }

    /// Runs `f` with the switches `k` on this thread, then restores the previous ones.
    pub fn with<R>(k: Knobs, f: impl FnOnce() -> R) -> R {
        let before = KNOBS.with(|c| c.replace(k));
        let r = f();
        KNOBS.with(|c| c.set(before));
        r
    }

    /// The switches of this thread.
    pub fn get() -> Knobs {
        KNOBS.with(|c| c.get())
    }

    /// Changes this thread's switches: `knobs::tweak(|k| k.lanes = false)`.
    pub fn tweak(f: impl FnOnce(&mut Knobs)) {
        KNOBS.with(|c| {
            let mut k = c.get();
            f(&mut k);
            c.set(k)
        });
    }

    /// Makes every thread's kernels run on AVX2 although the CPU has AVX-512 (`on`), or on
    /// the widest set again. Process-wide; both sets give the same bits, so other work
    /// running meanwhile only changes speed.
    pub fn set_avx2_only(on: bool) {
        AVX2_ONLY.store(on, Ordering::Relaxed);
    }

    /// Turns streaming stores of large outputs on (the default) or off, process-wide. The
    /// same values either way.
    pub fn set_streaming(on: bool) {
        STREAMING.store(on, Ordering::Relaxed);
    }

    /// Streams outputs from `min_bytes` on (instead of `simd::STREAM_BYTES`), the
    /// streamed vectors negated where `broken`: so that a test reaches the streaming stores
    /// with small outputs and shows that its comparison catches a wrong one. Process-wide:
    /// only for a test binary of its own.
    pub fn set_stream_test(min_bytes: usize, broken: bool) {
        STREAM_MIN.store(min_bytes, Ordering::Relaxed);
        STREAM_BROKEN.store(broken, Ordering::Relaxed);
    }
}

#[cfg(any(test, feature = "test-hooks"))]
pub use hooks::{set, set_avx2_only, set_stream_test, set_streaming, tweak, with};

/// The switches in force for convolutions called from this thread.
#[inline]
#[cfg(not(any(test, feature = "test-hooks")))]
pub(crate) fn get() -> Knobs {
    Knobs::DEFAULT
}

#[cfg(any(test, feature = "test-hooks"))]
pub use hooks::get;

/// Whether the kernels are held to AVX2 on an AVX-512 CPU.
#[inline]
pub(crate) fn avx2_only() -> bool {
    #[cfg(any(test, feature = "test-hooks"))]
    return hooks::AVX2_ONLY.load(std::sync::atomic::Ordering::Relaxed);
    #[cfg(not(any(test, feature = "test-hooks")))]
    false
}

/// Whether large outputs are streamed, from how many bytes, and whether broken.
#[inline]
pub(crate) fn streaming() -> (bool, usize, bool) {
    #[cfg(any(test, feature = "test-hooks"))]
    {
        use std::sync::atomic::Ordering::Relaxed;
        return (hooks::STREAMING.load(Relaxed), hooks::STREAM_MIN.load(Relaxed), hooks::STREAM_BROKEN.load(Relaxed));
    }
    #[cfg(not(any(test, feature = "test-hooks")))]
    (true, super::simd::STREAM_BYTES, false)
}
