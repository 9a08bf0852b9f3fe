//! The f32 convolution kernel on AVX-512 or AVX2 (`simd/`), a GEMM `out[o, p] = bias[o] + sum_s wt[s, o]
//! src_s[p]` whose right operand is given as rows `src_s` with positions contiguous, each
//! at its own offset. That covers, without a packing copy:
//! - the forward of any convolution on its phase-split input (`src_s` = the line of the
//!   split input under kernel tap s; see `phase.rs`), which also runs stride-1 input
//!   gradients (a stride-1 convolution of `dy`), and the strided ones phase by phase;
//! - Winograd's per-point products (`winograd/`);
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
//! On AVX2 (16 registers of 8 lanes) 16 positions by up to 6 outputs, the same 24
//! registers' worth; each output's sum runs in the same order, so the bits are the same.
//! The outputs are split into blocks of near-equal size (64 as 11, 11, 11, 11, 10, 10).
//! A tail of at most 16 positions takes a one-vector block.
//!
//! The taps `s` run in passes of [`taps_per_pass`], each pass over every block, so that a
//! pass's source rows (`32 x 4` bytes a tap) and weights (`no x 4` bytes a tap) stay in L1
//! while its blocks reuse them; a later pass starts its blocks from the partial sums in
//! `out`. Without the passes, a phase of the transposed convolution (64 channels x 8 taps)
//! reads 64 KB of rows and 64 KB of weights per 32 positions, and on a core with 32 KB of
//! L1 the 3-D direct convolutions ran 8-19% slower (same process, min of 12; 2-5% on
//! another CPU of this machine kind). A partial sum stored and loaded back is the same
//! f32, so each output is still summed in the order s = 0, 1, ... and the passes change
//! no bit; results do not depend on threads. A pass's first block prefetches its rows
//! [`PREFETCH_TAPS`] taps ahead.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
#[cfg(target_arch = "x86_64")]
use std::marker::PhantomData;

#[cfg(target_arch = "x86_64")]
use super::simd::{self, Isa, Kernel};

/// Output channels per register block.
const NR: usize = 12;
/// Bytes of L1 one pass's source rows and weights may fill (of 32 KB on the smallest
/// cores here; the rest holds the partial sums and the stack).
const PASS_BYTES: usize = 24 * 1024;
/// Bytes of L1 left beside a pass's rows and weights ([`PASS_BYTES`]) for the partial
/// sums the passes keep in `out`: a caller whose output rows are far apart (and so may
/// share L1 sets) gives the kernel a contiguous `out` of at most this size instead.
pub const SUMS_BYTES: usize = 8 * 1024;
/// 16-lane position vectors per register block.
const V: usize = 2;
/// Taps ahead that a pass's first register block prefetches its source rows. The rows of
/// one pass lie in different channels and phases, kilobytes apart, where the hardware
/// prefetchers do not follow; a tap takes about 12 cycles, so 8 taps ask about 100 cycles
/// before the load. Measured on the transposed 3-D convolution's forward and backward
/// (same process, min of 30, 2 threads): 45.3 -> 41.0 ms at 8 taps, 41.4 at 16, 42.2 at
/// 4; the Winograd paths unchanged.
const PREFETCH_TAPS: usize = 8;

/// Whether f32 convolutions called from this thread use the tile kernel: available and
/// not switched off (`knobs.rs`).
pub fn enabled() -> bool {
    super::knobs::get().tile_kernel && available()
}

/// Whether this CPU runs the kernel: AVX-512, or AVX2 with FMA (see `simd/`).
pub fn available() -> bool {
    super::simd::level().is_some()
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
    let per_pass = taps_per_pass(offs.len(), no);
    simd::run(TileGemm { len, src, offs, no, wt: wt.as_ptr(), bias, out, ldo, per_pass })
}

/// Taps per pass for `taps` taps of `no` outputs: all of them when their rows and
/// weights fit [`PASS_BYTES`], else passes of near-equal size (a last pass of a few taps
/// would pay the partial sums' loads and stores for little work). At least 1.
pub fn taps_per_pass(taps: usize, no: usize) -> usize {
    near_equal_passes(taps, (PASS_BYTES / (16 * V * 4 + 4 * no)).max(16))
}

/// Taps per pass for `taps` taps of which `fit` fit one pass: passes of near-equal size
/// (at least 1 tap each).
pub(super) fn near_equal_passes(taps: usize, fit: usize) -> usize {
    taps.div_ceil(taps.div_ceil(fit).max(1)).max(1)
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

/// The kernel's arguments (see [`tile_gemm`]), for [`simd::run`].
#[cfg(target_arch = "x86_64")]
struct TileGemm<'a> {
    len: usize,
    src: *const f32,
    offs: &'a [usize],
    no: usize,
    wt: *const f32,
    bias: Option<&'a [f32]>,
    out: *mut f32,
    ldo: usize,
    per_pass: usize,
}

#[cfg(target_arch = "x86_64")]
impl Kernel for TileGemm<'_> {
    type Out = ();
    #[inline(always)]
    unsafe fn run<I: Isa>(self) {
        let TileGemm { len, src, offs, no, wt, bias, out, ldo, per_pass } = self;
        // 32 positions by up to 12 outputs in AVX-512's 32 registers, 16 by 6 in AVX2's 16
        let (nr_max, wide) = if I::WIDE { (NR, V) } else { (NR / 2, 1) };
        // the outputs in blocks of as equal sizes as fit: a last block of a few outputs
        // would run load-bound (its source vectors serve only a few broadcasts)
        let per_block = no.div_ceil(no.div_ceil(nr_max));
        let ns = offs.len();
        // one pass at least, so that a kernel without taps still writes its bias (or zeros)
        let mut k0 = 0;
        loop {
            let k1 = (k0 + per_pass).min(ns);
            let (offs, wt) = (&offs[k0..k1], wt.add(k0 * no));
            let mut p = 0;
            while p < len {
                let n = (len - p).min(16 * wide);
                let mut o = 0;
                while o < no {
                    let nr = (no - o).min(per_block);
                    let (src, wt, out) = (src.add(p), wt.add(o), out.add(o * ldo + p));
                    let start =
                        if k0 > 0 { Start::Out } else { bias.map_or(Start::Zero, |b| Start::Bias(&b[o..o + nr])) };
                    // the first block of a pass reads its rows from L2 or further (the later
                    // blocks find them in L1): it asks for them some taps ahead
                    let ahead = if o == 0 { PREFETCH_TAPS } else { 0 };
                    // a tail of at most 16 positions takes one vector, not two with one
                    // masked off: half the loads and multiplies for the same results
                    if n <= 16 || !I::WIDE {
                        Block::<I, 1> { src, offs, no, wt, out, ldo, n, ahead, _isa: PhantomData }.run_n(nr, start);
                    } else {
                        Block::<I, V> { src, offs, no, wt, out, ldo, n, ahead, _isa: PhantomData }.run_n(nr, start);
                    }
                    o += nr;
                }
                p += n;
            }
            k0 = k1;
            if k0 >= ns {
                break;
            }
        }
    }
}

/// Where a register block's sums start.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub(super) enum Start<'a> {
    Zero,
    Bias(&'a [f32]),
    /// the partial sums already in `out` (a later pass over the taps)
    Out,
}

/// One register block: `16 W` positions (the first `n` of them) from `src`, `N` outputs
/// from `wt`, into `out`.
#[cfg(target_arch = "x86_64")]
struct Block<'a, I, const W: usize> {
    src: *const f32,
    offs: &'a [usize],
    no: usize,
    wt: *const f32,
    out: *mut f32,
    ldo: usize,
    n: usize,
    /// How many taps ahead the block prefetches its source rows (0: not at all).
    ahead: usize,
    _isa: PhantomData<I>,
}

#[cfg(target_arch = "x86_64")]
impl<I: Isa, const W: usize> Block<'_, I, W> {
    /// [`Block::run`] for `nr` (at most [`NR`], half that on AVX2) outputs, with plain
    /// loads where all `16 W` positions are there.
    #[inline(always)]
    unsafe fn run_n(&self, nr: usize, b: Start) {
        if self.n == 16 * W {
            self.run_nr::<true>(nr, b)
        } else {
            self.run_nr::<false>(nr, b)
        }
    }

    #[inline(always)]
    unsafe fn run_nr<const FULL: bool>(&self, nr: usize, b: Start) {
        match nr {
            12 if I::WIDE => self.run::<12, FULL>(b),
            11 if I::WIDE => self.run::<11, FULL>(b),
            10 if I::WIDE => self.run::<10, FULL>(b),
            9 if I::WIDE => self.run::<9, FULL>(b),
            8 if I::WIDE => self.run::<8, FULL>(b),
            7 if I::WIDE => self.run::<7, FULL>(b),
            6 => self.run::<6, FULL>(b),
            5 => self.run::<5, FULL>(b),
            4 => self.run::<4, FULL>(b),
            3 => self.run::<3, FULL>(b),
            2 => self.run::<2, FULL>(b),
            _ => self.run::<1, FULL>(b),
        }
    }

    #[inline(always)]
    unsafe fn run<const N: usize, const FULL: bool>(&self, start: Start) {
        // a loop, not `from_fn`: a closure is not always inlined, and then runs its
        // intrinsics as calls
        let mut m = [I::mask(0); W];
        for (v, m) in m.iter_mut().enumerate() {
            *m = I::mask(simd::first(self.n.saturating_sub(16 * v)));
        }
        let mut acc = [[I::zero(); W]; N];
        match start {
            Start::Zero => {}
            Start::Bias(b) => {
                for j in 0..N {
                    acc[j] = [I::splat(b[j]); W];
                }
            }
            Start::Out => {
                for j in 0..N {
                    for v in 0..W {
                        acc[j][v] = I::load_m(m[v], self.out.add(j * self.ldo + 16 * v));
                    }
                }
            }
        }
        for (k, &off) in self.offs.iter().enumerate() {
            let row = self.src.add(off);
            if self.ahead > 0 {
                if let Some(&next) = self.offs.get(k + self.ahead) {
                    // every cache line of that row's 64 W bytes, wherever it starts; in a
                    // masked tail these may point past the buffer, hence the wrapping
                    // arithmetic (a prefetch never faults)
                    let r = self.src.wrapping_add(next) as *const i8;
                    for line in 0..W {
                        _mm_prefetch::<_MM_HINT_T0>(r.wrapping_add(64 * line));
                    }
                    _mm_prefetch::<_MM_HINT_T0>(r.wrapping_add(64 * W - 4));
                }
            }
            let mut a = [I::zero(); W];
            for v in 0..W {
                a[v] = if FULL { I::load(row.add(16 * v)) } else { I::load_m(m[v], row.add(16 * v)) };
            }
            let w = self.wt.add(k * self.no);
            for j in 0..N {
                let b = I::splat(*w.add(j));
                for v in 0..W {
                    acc[j][v] = I::fmadd(a[v], b, acc[j][v]);
                }
            }
        }
        for (j, a) in acc.iter().enumerate() {
            let o = self.out.add(j * self.ldo);
            for v in 0..W {
                if FULL {
                    I::store(o.add(16 * v), a[v]);
                } else {
                    I::store_m(o.add(16 * v), m[v], a[v]);
                }
            }
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    /// Against a plain f64 sum, and bit for bit against one pass over all taps, for pass
    /// sizes that leave a short last pass, output counts across the register blocks and
    /// position counts across both block widths; with and without bias.
    #[test]
    fn passes_over_the_taps_change_no_bit() {
        if !available() {
            return;
        }
        let val = |i: usize| ((i * 7919) % 101) as f32 / 101.0 - 0.5;
        for (taps, no, len, per_pass) in
            [(5, 1, 7, 2), (40, 13, 33, 16), (97, 24, 50, 24), (64, 7, 16, 63), (3, 12, 64, 1)]
        {
            let ld = len + 5;
            let src: Vec<f32> = (0..taps * ld + 3).map(val).collect();
            // rows out of order and overlapping, as the phase kernels' taps are
            let offs: Vec<usize> = (0..taps).map(|s| (s * 37) % taps * ld + s % 3).collect();
            let wt: Vec<f32> = (0..taps * no).map(|i| val(i + 11)).collect();
            let bias: Vec<f32> = (0..no).map(|i| val(i + 5)).collect();
            for b in [None, Some(bias.as_slice())] {
                let run = |per: usize| {
                    let mut out = vec![f32::NAN; no * len];
                    // SAFETY: the offsets and lengths lie inside `src`, `wt` and `out`
                    unsafe {
                        let (src, wt, out) = (src.as_ptr(), wt.as_ptr(), out.as_mut_ptr());
                        simd::run(TileGemm { len, src, offs: &offs, no, wt, bias: b, out, ldo: len, per_pass: per })
                    };
                    out
                };
                let (passes, whole) = (run(per_pass), run(taps));
                assert!(
                    passes.iter().zip(&whole).all(|(a, c)| a.to_bits() == c.to_bits()),
                    "{taps} taps in {per_pass}s"
                );
                for o in 0..no {
                    for p in 0..len {
                        let want = b.map_or(0.0, |b| b[o] as f64)
                            + (0..taps).map(|s| wt[s * no + o] as f64 * src[offs[s] + p] as f64).sum::<f64>();
                        let got = passes[o * len + p] as f64;
                        assert!(
                            (got - want).abs() < 1e-4,
                            "{taps} taps, output {o}, position {p}: {got} against {want}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn passes_are_near_equal_and_fit() {
        assert_eq!(taps_per_pass(0, 32), 1);
        assert_eq!(taps_per_pass(27, 32), 27);
        // 64 channels x 8 taps of 32 outputs: 512 taps of 256 bytes, in 6 passes of 86
        let per = taps_per_pass(512, 32);
        assert!(per * (128 + 4 * 32) <= PASS_BYTES && 512usize.div_ceil(per) == 512usize.div_ceil(PASS_BYTES / 256));
    }
}
