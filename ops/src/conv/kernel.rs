//! The f32 convolution kernel on AVX-512, a GEMM `out[o, p] = bias[o] + sum_s wt[s, o]
//! src_s[p]` whose right operand is given as rows `src_s` with positions contiguous, each
//! at its own offset. That covers, without a packing copy:
//! - the forward of any convolution on its phase-split input (`src_s` = the line of the
//!   split input under kernel tap s; see `phase.rs`), which also runs stride-1 input
//!   gradients (a stride-1 convolution of `dy`), and the strided ones phase by phase;
//! - Winograd's per-point products (`winograd.rs`);
//! - with the phase kernels off, the forward on an im2col tile (`src_s` = the tile's rows)
//!   and the input gradients' `w^T dy` (`src_s` = the rows of `dy`), before col2im.
//!
//! A general GEMM would first copy the operand into its packed panel layout (about a third
//! of the multiply's own time); here the rows already are that layout for a kernel that
//! vectorises over positions, and the bias is the accumulators' start instead of a pass
//! over the output.
//!
//! Register block: 32 positions (two 16-lane vectors) by up to [`NR`] outputs, 24
//! accumulators; each step over `s` loads two source vectors and broadcasts `NR` weights.
//! The outputs are split into blocks of near-equal size (64 as 11, 11, 11, 11, 10, 10).
//! A tail of at most 16 positions takes a one-vector block.
//! Each output is summed in the order s = 0, 1, ..., so results do not depend on threads.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;
use std::cell::Cell;

/// Output channels per register block.
const NR: usize = 12;
/// 16-lane position vectors per register block.
const V: usize = 2;

thread_local! {
    static ENABLED: Cell<bool> = const { Cell::new(true) };
}

/// Turns the tile kernel on (the default) or off for convolutions called from this
/// thread; off, f32 convolutions take the general GEMM like f64 ones. For comparing the
/// two (benchmarks, tests).
pub fn set_enabled(on: bool) {
    ENABLED.with(|e| e.set(on));
}

/// Whether f32 convolution forwards called from this thread use the tile kernel: enabled
/// and available.
pub fn enabled() -> bool {
    ENABLED.with(|e| e.get()) && available()
}

/// Whether this CPU runs the kernel (checked once by the standard library's cache).
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `out[o * ldo + p] = bias[o] + sum_{s < offs.len()} wt[s * no + o] * src[offs[s] + p]`
/// for `o < no`, `p < len`.
///
/// # Safety
/// [`available`] must be true; `src` is valid for reads at `offs[s] + p` for every `s` and
/// `p < len`, `wt` holds `offs.len() * no` values, and `out` is valid for writes at
/// `o * ldo + p` for every `o < no`, `p < len`, with no other thread touching those.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn tile_gemm(
    len: usize,
    src: *const f32,
    offs: &[usize],
    no: usize,
    wt: &[f32],
    bias: Option<&[f32]>,
    out: *mut f32,
    ldo: usize,
) {
    debug_assert!(wt.len() >= offs.len() * no && bias.is_none_or(|b| b.len() >= no));
    tile_gemm_avx512(len, src, offs, no, wt.as_ptr(), bias, out, ldo)
}

/// The kernel's stand-in off x86-64, where [`available`] is false and no caller reaches it.
///
/// # Safety
/// Never called: callers check [`enabled`] first.
#[cfg(not(target_arch = "x86_64"))]
#[allow(clippy::too_many_arguments)]
pub unsafe fn tile_gemm(
    _: usize,
    _: *const f32,
    _: &[usize],
    _: usize,
    _: &[f32],
    _: Option<&[f32]>,
    _: *mut f32,
    _: usize,
) {
    unreachable!("the tile kernel runs on x86-64 only, and callers check `enabled` first")
}

/// Row offsets `0, ld, 2 ld, ...` of `n` rows at a fixed stride.
pub fn strided_rows(n: usize, ld: usize) -> Vec<usize> {
    (0..n).map(|s| s * ld).collect()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn tile_gemm_avx512(
    len: usize,
    src: *const f32,
    offs: &[usize],
    no: usize,
    wt: *const f32,
    bias: Option<&[f32]>,
    out: *mut f32,
    ldo: usize,
) {
    // the outputs in blocks of as equal sizes as fit NR: a last block of a few outputs
    // would run load-bound (its two source vectors serve only a few broadcasts)
    let per_block = no.div_ceil(no.div_ceil(NR));
    let mut p = 0;
    while p < len {
        let n = (len - p).min(16 * V);
        let mut o = 0;
        while o < no {
            let nr = (no - o).min(per_block);
            let (src, wt, out, b) = (src.add(p), wt.add(o), out.add(o * ldo + p), bias.map(|b| &b[o..o + nr]));
            // a tail of at most 16 positions takes one vector, not two with one masked
            // off: half the loads and multiplies for the same results
            if n <= 16 {
                Block::<1> { src, offs, no, wt, out, ldo, m: masks(n) }.run_n(nr, b);
            } else {
                Block::<V> { src, offs, no, wt, out, ldo, m: masks(n) }.run_n(nr, b);
            }
            o += nr;
        }
        p += n;
    }
}

/// The lane masks of `W` vectors holding the first `n` positions.
#[cfg(target_arch = "x86_64")]
fn masks<const W: usize>(n: usize) -> [__mmask16; W] {
    std::array::from_fn(|v| {
        let lanes = n.saturating_sub(16 * v).min(16);
        ((1u32 << lanes) - 1) as u16
    })
}

/// One register block: `16 W` positions from `src`, `N` outputs from `wt`, into `out`.
#[cfg(target_arch = "x86_64")]
struct Block<'a, const W: usize> {
    src: *const f32,
    offs: &'a [usize],
    no: usize,
    wt: *const f32,
    out: *mut f32,
    ldo: usize,
    m: [__mmask16; W],
}

#[cfg(target_arch = "x86_64")]
impl<const W: usize> Block<'_, W> {
    /// [`Block::run`] for `nr` (at most [`NR`]) outputs.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn run_n(&self, nr: usize, b: Option<&[f32]>) {
        match nr {
            12 => self.run::<12>(b),
            11 => self.run::<11>(b),
            10 => self.run::<10>(b),
            9 => self.run::<9>(b),
            8 => self.run::<8>(b),
            7 => self.run::<7>(b),
            6 => self.run::<6>(b),
            5 => self.run::<5>(b),
            4 => self.run::<4>(b),
            3 => self.run::<3>(b),
            2 => self.run::<2>(b),
            _ => self.run::<1>(b),
        }
    }

    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn run<const N: usize>(&self, bias: Option<&[f32]>) {
        let mut acc = [[_mm512_setzero_ps(); W]; N];
        if let Some(b) = bias {
            for j in 0..N {
                acc[j] = [_mm512_set1_ps(b[j]); W];
            }
        }
        for (k, &off) in self.offs.iter().enumerate() {
            let row = self.src.add(off);
            let mut a = [_mm512_setzero_ps(); W];
            for v in 0..W {
                a[v] = _mm512_maskz_loadu_ps(self.m[v], row.add(16 * v));
            }
            let w = self.wt.add(k * self.no);
            for j in 0..N {
                let b = _mm512_set1_ps(*w.add(j));
                for v in 0..W {
                    acc[j][v] = _mm512_fmadd_ps(a[v], b, acc[j][v]);
                }
            }
        }
        for (j, a) in acc.iter().enumerate() {
            let o = self.out.add(j * self.ldo);
            for v in 0..W {
                _mm512_mask_storeu_ps(o.add(16 * v), self.m[v], a[v]);
            }
        }
    }
}
