//! The transforms every Winograd kernel here shares: `G` of F(2, 3) and the weight
//! transform by any `G` (F(2, 3)'s or F(4, 3)'s), `B^T` and `A^T` of F(2, 3) on vectors of
//! 16 tiles, and the masked loads that read an input line where it lies, padding included.

use std::mem::MaybeUninit;

use crate::conv::lane_kernel::store_transposed;
use crate::conv::simd::{self, Isa};
use crate::parallel::{for_groups, SharedMut};

/// `G` of F(2, 3): four points from three taps.
pub(super) const G: [[f32; 3]; 4] = [[1.0, 0.0, 0.0], [0.5, 0.5, 0.5], [0.5, -0.5, 0.5], [0.0, 0.0, 1.0]];

/// `U[p, ci, co]`: `w[co, ci]` (3x3x3, or 1x3x3 when `AD` is 1) transformed by `G` on
/// each axis of kernel 3, one axis at a time. In parallel over input channels; each
/// first gathers its taps as `[tap][co]` (a block of [`BLOCK_CHANNELS`] channels at a
/// time), so that every stage runs over contiguous output channels and the last writes
/// `U`'s rows directly. `gm` is the transform along rows and columns (`R` points from three
/// taps: [`G`] of F(2, 3), or F(4, 3)'s in `f43.rs`); depth takes [`G`]. `U` has
/// `AD R^2` points, `(s, r, q)` at `(s R + r) R + q`.
pub(super) fn weight_transform<const AD: usize>(w: &[f32], cin: usize, cout: usize, gm: &[[f32; 3]]) -> Vec<f32> {
    let kd_n = if AD == 4 { 3 } else { 1 };
    let kvol = kd_n * 9;
    let (r_n, plane) = (gm.len(), gm.len() * gm.len());
    // uninitialised: every (point, input channel) row is written below (zeroing the 2.4
    // MB of 128 -> 128 channels in 2-D took 5% of that forward)
    let n = AD * plane * cin * cout;
    let mut u: Vec<f32> = Vec::with_capacity(n);
    let up = SharedMut(u.as_mut_ptr());
    // inlined into `for_groups`' vectorised frame, so that the loops over output channels
    // run on the CPU's vector unit (the same IEEE products and sums, so the same bits)
    for_groups(
        cin,
        #[inline(always)]
        |_, cis| {
            let ld = block_ld(cout);
            let mut block = vec![0f32; BLOCK_CHANNELS * kvol * ld];
            let mut taps = vec![0f32; kvol * cout];
            let mut cols = vec![0f32; kd_n * 3 * r_n * cout];
            let mut rows = vec![0f32; kd_n * plane * cout];
            for ci in cis.clone() {
                let c0 = ci - (ci - cis.start) % BLOCK_CHANNELS;
                if ci == c0 {
                    // block[j ld + co] = w[(co cin + c0) kvol + j], transposed in registers
                    let n = BLOCK_CHANNELS.min(cis.end - c0);
                    // SAFETY: the vector kernels are available (`plan.rs`); w holds cout
                    // rows of cin kvol values, of which these read n kvol from c0 kvol on;
                    // block holds n kvol lines of ld >= cout values
                    unsafe {
                        let src = w.as_ptr().add(c0 * kvol);
                        store_transposed(src, cin * kvol, cout, n * kvol, block.as_mut_ptr(), ld)
                    };
                }
                for t in 0..kvol {
                    taps[t * cout..][..cout].copy_from_slice(&block[((ci - c0) * kvol + t) * ld..][..cout]);
                }
                // columns: (kd, kh, kw) -> (kd, kh, q); rows: (kd, kh, q) -> (kd, r, q)
                for kdh in 0..kd_n * 3 {
                    let cols = &mut cols[kdh * r_n * cout..][..r_n * cout];
                    g_rows(&taps[kdh * 3 * cout..][..3 * cout], 1, cols, 1, cout, gm);
                }
                for kd in 0..kd_n {
                    for q in 0..r_n {
                        let (src, dst) = (&cols[(kd * 3 * r_n + q) * cout..], &mut rows[(kd * plane + q) * cout..]);
                        g_rows(src, r_n, dst, r_n, cout, gm);
                    }
                }
                for rq in 0..plane {
                    for s in 0..AD {
                        // SAFETY: row (p, ci) of U, inside it (uninitialised: a MaybeUninit
                        // slice); input channel ci is this group's
                        let dst = unsafe {
                            let at = up.get().add(((s * plane + rq) * cin + ci) * cout);
                            std::slice::from_raw_parts_mut(at.cast::<std::mem::MaybeUninit<f32>>(), cout)
                        };
                        let l = |kd: usize| &rows[(kd * plane + rq) * cout..][..cout];
                        if AD == 1 {
                            for (o, &v) in dst.iter_mut().zip(l(0)) {
                                o.write(v);
                            }
                        } else {
                            let g = G[s];
                            for (o, ((a, b), c)) in dst.iter_mut().zip(l(0).iter().zip(l(1)).zip(l(2))) {
                                o.write(g[0] * a + g[1] * b + g[2] * c);
                            }
                        }
                    }
                }
            }
        },
    );
    // SAFETY: written above, every point of every input channel
    unsafe { u.set_len(n) };
    u
}

/// Input channels whose taps the weight transforms move between `w`'s layout
/// `[cout, cin, k]` and their per-channel `[tap][co]` lines at once. One channel's taps lie
/// `cin kvol` values apart across `co`; gathered alone, 128 channels' 128 output channels
/// at 4.5 KB apart fall into 8 of L1's 64 sets and miss on every channel. A block reads
/// `BLOCK_CHANNELS kvol` contiguous values per output channel. Measured (2-D forward at
/// 32x64, 2 threads, alternating in one process, median of 30): 128 channels 3.82 -> 3.64
/// ms, with dilation 2 4.18 -> 4.01, 320 -> 128 channels 7.26 -> 7.20. The same values
/// in the same order, so the same bits. A block moves by 16x16 transposes in registers
/// (`lane_kernel::store_transposed`) rather than one value at a time: the forward (same
/// process, alternating, median of 21) at 128 channels in 2-D 2.13 -> 2.07 ms, 320 -> 128
/// 6.57 -> 6.27, 3-D 128 channels at 12x8x16 6.22 -> 5.96.
pub(super) const BLOCK_CHANNELS: usize = 8;

/// The line stride of a block's `[channel, tap][co]` lines: a cache line longer than
/// `cout`, so that lines of a power-of-two length do not share L1 sets.
pub(super) const fn block_ld(cout: usize) -> usize {
    cout + 16
}

/// `gm` along one axis over lines of `n` output channels: input lines `k step` (k < 3) of
/// `src` to output lines `r dstep` (r < `gm.len()`) of `dst`.
#[inline(always)]
fn g_rows(src: &[f32], step: usize, dst: &mut [f32], dstep: usize, n: usize, gm: &[[f32; 3]]) {
    let l = |k: usize| &src[k * step * n..][..n];
    let (a, b, c) = (l(0), l(1), l(2));
    for (r, g) in gm.iter().enumerate() {
        // zipped, so that no bounds check keeps the loop from vectorising
        for (o, ((a, b), c)) in dst[r * dstep * n..][..n].iter_mut().zip(a.iter().zip(b).zip(c)) {
            *o = g[0] * a + g[1] * b + g[2] * c;
        }
    }
}

/// `B^T` of four vectors: `(d0 - d2, d1 + d2, d2 - d1, d1 - d3)`.
#[inline(always)]
pub(super) unsafe fn bt<I: Isa>(d: [I::V; 4]) -> [I::V; 4] {
    [I::sub(d[0], d[2]), I::add(d[1], d[2]), I::sub(d[2], d[1]), I::sub(d[1], d[3])]
}

/// `A^T` of four vectors: `(m0 + m1 + m2, m1 - m2 - s3 m3)`; `s3` is 1 (-1 in the broken
/// variant).
#[inline(always)]
pub(super) unsafe fn at<I: Isa>(m: [I::V; 4], s3: I::V) -> [I::V; 2] {
    [I::add(I::add(m[0], m[1]), m[2]), I::fnmadd(s3, m[3], I::sub(m[1], m[2]))]
}

/// `A` of F(2, 3) on two vectors: `(y0, y0 + y1, y0 - y1, -s3 y1)` (`s3` is 1, -1 in the
/// broken variant).
#[inline(always)]
pub(super) unsafe fn a4<I: Isa>(y0: I::V, y1: I::V, s3: I::V) -> [I::V; 4] {
    [y0, I::add(y0, y1), I::sub(y0, y1), I::mul(I::sub(I::zero(), s3), y1)]
}

/// A line's values split by column parity, `(e0, o0, e1, o1)`: the even and odd columns of
/// the 32 values from offset `offs[0]` (`offs[1] = offs[0] + 16`) and of the 32 from
/// `offs[2]` (`offs[3] = offs[2] + 16`), each load masked to the lanes inside the line.
/// Both Winograd input transforms read their lines so.
///
/// # Safety
/// The vector kernels are available, and every masked lane lies inside the line.
#[inline(always)]
pub(super) unsafe fn line_phases<I: Isa>(l: *const f32, offs: [isize; 4], masks: &[I::M; 4]) -> [I::V; 4] {
    let (a_lo, a_hi) =
        (I::load_m(masks[0], l.wrapping_offset(offs[0])), I::load_m(masks[1], l.wrapping_offset(offs[1])));
    let (b_lo, b_hi) =
        (I::load_m(masks[2], l.wrapping_offset(offs[2])), I::load_m(masks[3], l.wrapping_offset(offs[3])));
    let ((e0, o0), (e1, o1)) = (I::split_even_odd(a_lo, a_hi), I::split_even_odd(b_lo, b_hi));
    [e0, o0, e1, o1]
}

/// The masks of the 16 values from each column of `offs` in lines of `width` (the lanes
/// that lie inside them), for the input transforms' masked loads. A plain loop: a closure
/// through `std::array` would be compiled without the vector instruction set, and the
/// intrinsics in it would become calls.
///
/// # Safety
/// The vector kernels are available.
#[inline(always)]
pub(super) unsafe fn line_masks<I: Isa, const N: usize>(offs: &[isize; N], width: isize) -> [I::M; N] {
    let mut masks = [const { MaybeUninit::<I::M>::uninit() }; N];
    for (m, &o) in masks.iter_mut().zip(offs) {
        m.write(I::mask(inside(o, width)));
    }
    // SAFETY: one mask for each of the N offsets, all written above
    simd::assume_init(masks)
}

/// The lanes of 16 values from column `c` of a line of `width` that lie inside it.
#[inline(always)]
fn inside(c: isize, width: isize) -> u16 {
    let (lo, hi) = ((-c).clamp(0, 16), (width - c).clamp(0, 16));
    if hi > lo {
        (((1u32 << hi) - 1) & !((1u32 << lo) - 1)) as u16
    } else {
        0
    }
}
