//! The f32 convolution kernel on AVX-512 or AVX2 (`simd/`) with the lanes across output channels:
//! `out[i, c] = bias[c] + sum_k wt[wrow_k, c] src[pos_i + off_k]`, every position `i` at
//! its own offset `pos_i` and every tap `k` at its own offset `off_k` (signed: a tap may
//! lie before the position's anchor). The source is read where it lies, one value at a
//! time, broadcast across the channels: any stride and dilation read as cheaply as
//! stride 1, so a strided convolution needs neither its input split into phases nor a
//! padded copy (`lanes.rs` leaves out the taps that fall into the padding).
//!
//! The tile kernel (`kernel.rs`) has the lanes along the positions instead: it needs each
//! tap's positions contiguous (hence the phase split of a strided input), and per tap it
//! loads two source vectors and broadcasts 11 weights for 22 multiply-adds. Here a tap
//! loads up to 4 weight vectors (64 channels) and broadcasts 6 source values for 24, fewer
//! loads and instructions a multiply-add. On the transposed 3-D convolution's input
//! gradient (a stride-2 convolution from 32 to 64 channels at 48x32x64, one thread, min and
//! median of 15) it ran 1.12x and 1.20x faster than the tile kernel, before counting the
//! split that the tile kernel needs.
//!
//! With 32 output channels and a stride-1 source (the strided input gradient, which is
//! the transposed convolution's forward) it ran 1.3-1.45x slower than the tile kernel:
//! there a pass's 128 taps each want their own source line per block of positions, and
//! those lines and the weights together overflow L1, where the tile kernel loads a tap's
//! row once for all its outputs. That case stays on the tile kernel.
//!
//! Register block: `16 C` channels by `P` positions, `C P <= 24` accumulators (6 positions
//! at 64 channels, 12 at 32; on AVX2 16 channels by 6 positions). The taps run in passes
//! whose weights for one group of `C` channel vectors fit [`PASS_BYTES`] of L1, each pass
//! over every channel group and, per group, every position block of the call, so the
//! weights stay in L1 while the source values stream past (and stay near for the next
//! group); a later pass starts from the partial sums in `out`. A
//! partial sum stored and loaded back is the same f32, so each output is summed in tap
//! order whatever the passes, and the results do not depend on threads.
//!
//! x86-64 only (the module is compiled there alone): elsewhere no caller reaches it, as
//! [`super::kernel::enabled`] is false.

use super::kernel::Start;
use super::simd::{self, block_tail, register_block, Isa, Kernel};

/// Channel vectors of the widest register block (64 channels).
const CMAX: usize = 4;
/// Bytes of L1 one pass's weights may fill. Measured on the transposed convolution's
/// input gradient (64 channels, 864 taps, one thread): passes of 64 taps (16 KB) 19.1 ms,
/// of 32 20.4, of 96 20.0, of 144 20.9, all taps in one pass 32.4.
const PASS_BYTES: usize = 16 * 1024;

/// Taps per pass at `vecs` channel vectors: as many as fit [`PASS_BYTES`] (at least 8), in
/// passes of near-equal size.
pub fn taps_per_pass(taps: usize, vecs: usize) -> usize {
    super::kernel::near_equal_passes(taps, (PASS_BYTES / (64 * vecs.max(1))).max(8))
}

/// The taps of one kernel call: source offsets from a position's base and the weight row
/// of each (offsets into `wt` of `ldo` values each).
pub struct Taps<'a> {
    pub offs: &'a [usize],
    pub wrows: &'a [usize],
}

/// `out[i * ldo + c] = bias[c] + sum_k wt[wrows[k] * ldo + c] * src[pos[i] + offs[k]]` for
/// `i < pos.len()`, `c < ldo`. `src` may lie before the caller's buffer (a base below
/// every position's lowest tap, as `lanes.rs` gives it): only the sums are read.
///
/// # Safety
/// The vector kernels are available; `ldo` is a multiple of 16; every `src[pos[i] + offs[k]]` is valid
/// for reads, `wt` holds rows `wrows[k]` of `ldo` values, `bias` (if any) `ldo` values, and
/// `out` is valid for writes of `pos.len() * ldo` values that no other thread touches.
pub unsafe fn lane_gemm(
    src: *const f32,
    pos: &[usize],
    taps: &Taps<'_>,
    wt: *const f32,
    ldo: usize,
    bias: Option<&[f32]>,
    out: *mut f32,
) {
    debug_assert!(ldo.is_multiple_of(16) && taps.offs.len() == taps.wrows.len());
    debug_assert!(bias.is_none_or(|b| b.len() >= ldo));
    simd::run(LaneGemm { src, pos, taps, wt, ldo, bias, out })
}

/// [`lane_gemm`]'s arguments, for [`simd::run`].
struct LaneGemm<'a> {
    src: *const f32,
    pos: &'a [usize],
    taps: &'a Taps<'a>,
    wt: *const f32,
    ldo: usize,
    bias: Option<&'a [f32]>,
    out: *mut f32,
}

impl Kernel for LaneGemm<'_> {
    type Out = ();
    #[inline(always)]
    unsafe fn run<I: Isa>(self) {
        let LaneGemm { src, pos, taps, wt, ldo, bias, out } = self;
        let vecs = ldo / 16;
        let ns = taps.offs.len();
        // AVX2's 16 registers of 8 lanes hold a quarter of the accumulators: one channel
        // vector at a time (`register_block`)
        let cmax = if I::WIDE { CMAX } else { 1 };
        // passes outside the channel groups: a pass's source values, read once per group,
        // stay in cache for the next group (on the strided convolution above, min of 20
        // alternating at 2 threads: 15.2 against 16.6 ms with the groups outside)
        let per_pass = taps_per_pass(ns, vecs.min(cmax));
        // one pass at least, so that a call without taps still writes its bias (or zeros)
        let mut k0 = 0;
        loop {
            let k1 = (k0 + per_pass).min(ns);
            let mut v0 = 0;
            while v0 < vecs {
                let c = (vecs - v0).min(cmax);
                let block = Block {
                    src,
                    offs: &taps.offs[k0..k1],
                    wrows: &taps.wrows[k0..k1],
                    wt: wt.add(16 * v0),
                    ldo,
                    start: if k0 > 0 { Start::Out } else { bias.map_or(Start::Zero, |b| Start::Bias(&b[16 * v0..])) },
                };
                let out = out.add(16 * v0);
                register_block!(I::WIDE, c, |C, P| block.positions::<I, C, P>(pos, out));
                v0 += c;
            }
            k0 = k1;
            if k0 >= ns {
                break;
            }
        }
    }
}

/// One pass of taps for one group of channel vectors.
struct Block<'a> {
    src: *const f32,
    offs: &'a [usize],
    wrows: &'a [usize],
    /// the group's first channel of weight row 0
    wt: *const f32,
    ldo: usize,
    start: Start<'a>,
}

impl Block<'_> {
    /// Every position in blocks of `P`, the last block of its own count.
    #[inline(always)]
    unsafe fn positions<I: Isa, const C: usize, const P: usize>(&self, pos: &[usize], out: *mut f32) {
        let mut i = 0;
        while i + P <= pos.len() {
            self.run::<I, C, P>(&pos[i..], out.add(i * self.ldo));
            i += P;
        }
        let (rest, out) = (&pos[i..], out.add(i * self.ldo));
        block_tail!(rest.len(), P, |R| self.run::<I, C, R>(rest, out));
    }

    /// Positions `pos[..P]` by channels `16 C`, into `out` (rows `ldo` apart).
    #[inline(always)]
    unsafe fn run<I: Isa, const C: usize, const P: usize>(&self, pos: &[usize], out: *mut f32) {
        let mut acc = [[I::zero(); C]; P];
        match self.start {
            Start::Zero => {}
            Start::Bias(b) => {
                let mut bv = [I::zero(); C];
                for (c, v) in bv.iter_mut().enumerate() {
                    *v = I::load(b[16 * c..].as_ptr());
                }
                acc = [bv; P];
            }
            Start::Out => {
                for (p, acc) in acc.iter_mut().enumerate() {
                    for (c, a) in acc.iter_mut().enumerate() {
                        *a = I::load(out.add(p * self.ldo + 16 * c));
                    }
                }
            }
        }
        // wrapping: `src` may lie before the buffer, and so may a position's base
        let at: [*const f32; P] = std::array::from_fn(|p| self.src.wrapping_add(pos[p]));
        for (&off, &wrow) in self.offs.iter().zip(self.wrows) {
            let w = self.wt.add(wrow * self.ldo);
            let mut wv = [I::zero(); C];
            for (c, v) in wv.iter_mut().enumerate() {
                *v = I::load(w.add(16 * c));
            }
            for p in 0..P {
                let x = I::splat(*at[p].wrapping_add(off));
                for c in 0..C {
                    acc[p][c] = I::fmadd(wv[c], x, acc[p][c]);
                }
            }
        }
        for (p, acc) in acc.iter().enumerate() {
            for (c, a) in acc.iter().enumerate() {
                I::store(out.add(p * self.ldo + 16 * c), *a);
            }
        }
    }
}

/// `dst[c * pitch + i] = rows[i * ldo + c]` for `i < n`, `c < channels`: a call's outputs
/// (positions outer, `n` of them consecutive in the destination) written channel by
/// channel, 16 x 16 blocks transposed in registers; also the Winograd weight transforms'
/// moves between `[cout, cin, k]` and their `[tap][co]` blocks (`winograd/transforms.rs`). Only the
/// values named are read: a block's columns past `channels` are masked out.
///
/// # Safety
/// The vector kernels are available; `rows` holds `n` rows of `ldo` (at least `channels`)
/// values, and `dst` is valid for writes at every `c * pitch + i` above.
pub unsafe fn store_transposed(rows: *const f32, ldo: usize, n: usize, channels: usize, dst: *mut f32, pitch: usize) {
    simd::run(StoreTransposed { rows, ldo, n, channels, dst, pitch })
}

struct StoreTransposed {
    rows: *const f32,
    ldo: usize,
    n: usize,
    channels: usize,
    dst: *mut f32,
    pitch: usize,
}

impl Kernel for StoreTransposed {
    type Out = ();
    #[inline(always)]
    unsafe fn run<I: Isa>(self) {
        let StoreTransposed { rows, ldo, n, channels, dst, pitch } = self;
        for i0 in (0..n).step_by(16) {
            let cols = (n - i0).min(16);
            let mask = I::mask(simd::first(cols));
            for c0 in (0..channels).step_by(16) {
                let inside = I::mask(simd::first(channels - c0));
                let mut r = [const { std::mem::MaybeUninit::<I::V>::uninit() }; 16];
                for (i, v) in r.iter_mut().enumerate() {
                    v.write(if i < cols { I::load_m(inside, rows.add((i0 + i) * ldo + c0)) } else { I::zero() });
                }
                // SAFETY: all 16 written above
                let t = I::transpose16(&simd::assume_init(r));
                for (c, v) in t.iter().enumerate().take(channels - c0) {
                    I::store_m(dst.add((c0 + c) * pitch + i0), mask, *v);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against a plain f64 sum, for channel counts across the register blocks' widths
    /// and beyond 64, position counts across every block tail, tap counts across passes,
    /// a base before the source and repeated weight rows; with and without bias; then the
    /// transposed store against the plain loop.
    #[test]
    fn matches_the_plain_sum() {
        if !super::super::kernel::available() {
            return;
        }
        let val = |i: usize| ((i * 7919) % 101) as f32 / 101.0 - 0.5;
        for (ch, npos, ntaps) in
            [(16, 1, 1), (32, 13, 300), (48, 17, 5), (64, 23, 700), (80, 7, 40), (128, 6, 70), (20, 31, 9)]
        {
            let ldo = super::super::outer_kernel::padded(ch);
            let src: Vec<f32> = (0..4000).map(val).collect();
            // anchors in the middle, taps before and after them
            let pos: Vec<usize> = (0..npos).map(|i| 1500 + (i * 37) % 900).collect();
            // taps up to 1200 before and after the positions, from a base 1200 before them
            let offs: Vec<usize> = (0..ntaps).map(|k| (k * 53) % 2400).collect();
            let base = src.as_ptr().wrapping_sub(1200);
            let nrows = ntaps / 2 + 1;
            let wrows: Vec<usize> = (0..ntaps).map(|k| (k * 7) % nrows).collect();
            let wt: Vec<f32> = (0..nrows * ldo).map(|i| val(i + 17)).collect();
            let bias: Vec<f32> = (0..ldo).map(|i| val(i + 3)).collect();
            for b in [None, Some(bias.as_slice())] {
                let mut out = vec![f32::NAN; npos * ldo];
                let taps = Taps { offs: &offs, wrows: &wrows };
                unsafe { lane_gemm(base, &pos, &taps, wt.as_ptr(), ldo, b, out.as_mut_ptr()) };
                for i in 0..npos {
                    for c in 0..ldo {
                        let want = b.map_or(0.0, |b| b[c] as f64)
                            + (0..ntaps)
                                .map(|k| wt[wrows[k] * ldo + c] as f64 * src[pos[i] + offs[k] - 1200] as f64)
                                .sum::<f64>();
                        let got = out[i * ldo + c] as f64;
                        assert!(
                            (got - want).abs() < 1e-4,
                            "{ch} channels, {ntaps} taps: out[{i}, {c}] {got} vs {want}"
                        );
                    }
                }
                let pitch = npos + 3;
                let mut dst = vec![f32::NAN; ch * pitch];
                unsafe { store_transposed(out.as_ptr(), ldo, npos, ch, dst.as_mut_ptr(), pitch) };
                for c in 0..ch {
                    for i in 0..pitch {
                        let got = dst[c * pitch + i];
                        if i < npos {
                            assert_eq!(got.to_bits(), out[i * ldo + c].to_bits(), "channel {c}, position {i}");
                        } else {
                            assert!(got.is_nan(), "channel {c}: wrote past the positions at {i}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn passes_are_near_equal_and_fit() {
        assert_eq!(taps_per_pass(0, 4), 1);
        assert_eq!(taps_per_pass(64, 4), 64);
        let per = taps_per_pass(864, 4);
        assert!(per * 256 <= PASS_BYTES && 864usize.div_ceil(per) == 864usize.div_ceil(PASS_BYTES / 256));
    }
}
