//! The weight gradient of the stride-1 Winograd convolutions, F(2, 3) on every axis: the
//! forward's input transform, the output gradient transformed by `A`, one GEMM per point
//! over the tiles, and `G^T` back to the taps.

use std::mem::MaybeUninit;

use super::f23::{input_chunk, out_lines};
use super::scheme::Tiling;
use super::transforms::{block_ld, BLOCK_CHANNELS, G};
use crate::conv::geometry::Geom;
use crate::conv::lane_kernel::store_transposed;
use crate::conv::simd::{self, Isa, Kernel};
use crate::parallel::{for_groups, Scratch, SharedMut};

/// Tiles per chunk of the weight gradient, about: its dot kernel sums each chunk across
/// its lanes at the end (the longer the chunk, the less that costs), and a chunk's `V`
/// and `D` (64 x channels x tiles each) should stay in L2 (64, 128 and 256 measured within
/// a few per cent of each other, 32 and 512 slower). The chunks fix the order of the
/// tiles' sums, so this sets the weight gradient's rounding.
const GRAD_CHUNK_TILES: usize = 128;

/// The weight gradient with `AD` input points along depth.
pub(super) fn grad_run<const AD: usize>(g: &Geom, batch: usize, x: &[f32], dy: &[f32]) -> Vec<f32> {
    let np = AD * 16;
    let (cin, cout) = (g.cin, g.cout);
    let tl = Tiling::new(g, batch, GRAD_CHUNK_TILES);
    let broken = crate::conv::knobs::get().broken_winograd;
    // the outer-product kernel where its lanes are full and it has enough rows of V to
    // pay for transposing D (measured faster from 32 channels each way, by 7% at 32 to 25%
    // at 128; slower at 16, or at 20 output channels in 32 lanes)
    let outer = cout >= 32 && cout % 16 == 0 && cin >= 32;
    let parts = for_groups(tl.chunks(), |_, range| {
        let (vs, ds) = (cin * tl.chunk_tiles() + 16, cout * tl.chunk_tiles() + 16);
        // every value of V and D that is read is written first in its chunk
        let mut scratch = Scratch::take(np * (vs + ds));
        let (v, d) = scratch.split_at_mut(np * vs);
        let mut du = vec![0f32; np * cin * cout];
        for c in range {
            let rows = tl.chunk(c);
            let t = rows.len() * tl.tw;
            input_chunk::<AD>(g, &tl, x, rows.clone(), v, vs);
            for row in rows.clone() {
                for co in 0..cout {
                    let lines = out_lines(g, &tl, dy.as_ptr() as *mut f32, cout, tl.tile_row(row), co);
                    let dst = &mut d[co * t + (row - rows.start) * tl.tw..];
                    assert!(dst.len() > (np - 1) * ds + tl.tw - 1);
                    // SAFETY: AVX-512 or AVX2 is available; the non-null lines are lines of dy
                    // (W' values each), only read; point p's tw values go to dst[p ds..]
                    unsafe {
                        let (tw, ow_n) = (tl.tw, g.out[2]);
                        simd::run(GradRow::<AD> { lines: &lines, tw, ow_n, broken, dst: dst.as_mut_ptr(), stride: ds })
                    };
                }
            }
            // dU[p][ci, co] += sum over the chunk's tiles of V[p][ci, t] D[p][co, t]: on the
            // outer-product kernel with the lanes across output channels (D as A, which the
            // kernel transposes; V's rows as B; dU[p] as its C transposed, [ci, co] again),
            // else on the dot kernel (V as A, D's rows as B)
            let ((kernel, m), (a, a_pitch), (b, b_pitch, b_rows)) = if outer {
                let k = crate::conv::outer_kernel::outer_gemm as crate::conv::GradKernel;
                ((k, cout), (&*d, ds), (&*v, vs, crate::conv::kernel::strided_rows(cin, t)))
            } else {
                let k = crate::conv::dot_kernel::dot_gemm as crate::conv::GradKernel;
                ((k, cin), (&*v, vs), (&*d, ds, crate::conv::kernel::strided_rows(cout, t)))
            };
            for p in 0..np {
                // SAFETY: the kernel is available (`plan.rs`); V[p] holds cin rows of t
                // values, D[p] cout rows, dU[p] is this group's [cin, cout] block (and on
                // the outer kernel cout is a whole number of vectors)
                unsafe {
                    kernel(
                        m,
                        t,
                        a[p * a_pitch..].as_ptr(),
                        t,
                        &[0],
                        b[p * b_pitch..].as_ptr(),
                        &b_rows,
                        &[0],
                        du[p * cin * cout..].as_mut_ptr(),
                        cout,
                    )
                };
            }
        }
        du
    });
    let mut parts = parts.into_iter();
    let mut du = parts.next().expect("at least one group");
    for part in parts {
        du.iter_mut().zip(&part).for_each(|(a, &b)| *a += b);
    }
    weight_untransform::<AD>(&du, cin, cout)
}

/// `dw [cout, cin, k]` from `dU[p, ci, co]`: `G^T` on each axis of kernel 3 (points to
/// taps), the adjoint of [`weight_transform`]; in parallel over input channels, each over
/// contiguous output channels, written to `dw` a block of [`BLOCK_CHANNELS`] at a time.
fn weight_untransform<const AD: usize>(du: &[f32], cin: usize, cout: usize) -> Vec<f32> {
    let kd_n = if AD == 4 { 3 } else { 1 };
    let kvol = kd_n * 9;
    let mut dw = vec![0f32; cout * cin * kvol];
    let dwp = SharedMut(dw.as_mut_ptr());
    // inlined into `for_groups`' vectorised frame, so that the loops over output channels
    // run on the CPU's vector unit (the same IEEE products and sums, so the same bits)
    for_groups(
        cin,
        #[inline(always)]
        |_, cis| {
            // per channel: points [s][r][q][co], then depth -> [kd][r][q], rows -> [kd][kh][q],
            // columns -> [kd][kh][kw]
            let mut pts = vec![0f32; AD * 16 * cout];
            let mut e = vec![0f32; kd_n * 16 * cout];
            let mut f = vec![0f32; kd_n * 12 * cout];
            let mut taps = vec![0f32; kvol * cout];
            let ld = block_ld(cout);
            let mut block = vec![0f32; BLOCK_CHANNELS * kvol * ld];
            for ci in cis.clone() {
                for p in 0..AD * 16 {
                    pts[p * cout..][..cout].copy_from_slice(&du[(p * cin + ci) * cout..][..cout]);
                }
                if AD == 4 {
                    for rq in 0..16 {
                        gt_rows(&pts[rq * cout..], 16, &mut e[rq * cout..], 16, cout);
                    }
                } else {
                    e.copy_from_slice(&pts);
                }
                for kd in 0..kd_n {
                    for q in 0..4 {
                        gt_rows(&e[(kd * 16 + q) * cout..], 4, &mut f[(kd * 12 + q) * cout..], 4, cout);
                    }
                }
                for kdh in 0..kd_n * 3 {
                    gt_rows(&f[kdh * 4 * cout..], 1, &mut taps[kdh * 3 * cout..], 1, cout);
                }
                let c0 = ci - (ci - cis.start) % BLOCK_CHANNELS;
                for t in 0..kvol {
                    block[((ci - c0) * kvol + t) * ld..][..cout].copy_from_slice(&taps[t * cout..][..cout]);
                }
                if ci + 1 == cis.end || ci + 1 - c0 == BLOCK_CHANNELS {
                    // dw[(co cin + c0) kvol + j] = block[j ld + co], transposed in registers
                    let n = ci + 1 - c0;
                    // SAFETY: the vector kernels are available (`plan.rs`); block holds n
                    // kvol lines of ld >= cout values; the writes lie inside dw, in input
                    // channels c0..=ci, this group's alone
                    unsafe {
                        let dst = dwp.get().add(c0 * kvol);
                        store_transposed(block.as_ptr(), ld, n * kvol, cout, dst, cin * kvol)
                    };
                }
            }
        },
    );
    dw
}

/// `G^T` along one axis over lines of `n` output channels: input lines `p step` (p < 4) of
/// `src` to output lines `k dstep` (k < 3) of `dst`.
#[inline(always)]
fn gt_rows(src: &[f32], step: usize, dst: &mut [f32], dstep: usize, n: usize) {
    let l = |p: usize| &src[p * step * n..][..n];
    let pts = [l(0), l(1), l(2), l(3)];
    for k in 0..3 {
        let o = &mut dst[k * dstep * n..][..n];
        let g = [G[0][k], G[1][k], G[2][k], G[3][k]];
        for i in 0..n {
            o[i] = g[0] * pts[0][i] + g[1] * pts[1][i] + g[2] * pts[2][i] + g[3] * pts[3][i];
        }
    }
}

/// `A` of F(2, 3) on two vectors: `(y0, y0 + y1, y0 - y1, -s3 y1)` (`s3` is 1, -1 in the
/// broken variant).
#[inline(always)]
unsafe fn a4<I: Isa>(y0: I::V, y1: I::V, s3: I::V) -> [I::V; 4] {
    [y0, I::add(y0, y1), I::sub(y0, y1), I::mul(I::sub(I::zero(), s3), y1)]
}

/// The output gradient's transform of one row of `tw` tiles of one channel: `A` along
/// columns, rows and depth of each tile's 2x2x2 (1x2x2) values; point `p` of tile t to
/// `dst[p stride + t]`. `lines[a][c]` is the gradient's line (depth a, row c) of the row,
/// `ow_n` values (null outside the output: zeros).
///
/// Safety ([`simd::run`]): non-null lines are valid for `ow_n` reads; `dst` is valid for
/// writes at `p stride + t`, `p < 16 AD`, `t < tw`; `ow_n <= 2 tw`.
struct GradRow<'a, const AD: usize> {
    lines: &'a [[*mut f32; 2]; 2],
    tw: usize,
    ow_n: usize,
    broken: bool,
    dst: *mut f32,
    stride: usize,
}

impl<const AD: usize> Kernel for GradRow<'_, AD> {
    type Out = ();
    #[inline(always)]
    unsafe fn run<I: Isa>(self) {
        let GradRow { lines, tw, ow_n, broken, dst, stride } = self;
        let s3 = I::splat(if broken { -1.0 } else { 1.0 });
        let zero = I::zero();
        let md = if AD == 4 { 2 } else { 1 };
        let mut t = 0;
        while t < tw {
            let left = ow_n - 2 * t;
            let (m_lo, m_hi) = (I::mask(simd::first(left)), I::mask(simd::first(left.saturating_sub(16))));
            // cols[2 a + c][q]: A along columns of line (a, c) (zeros outside the output,
            // and for a = 1 with a kernel of depth 1)
            let mut cols = [const { MaybeUninit::<[I::V; 4]>::uninit() }; 4];
            for (ac, col) in cols.iter_mut().enumerate() {
                let (a, c) = (ac / 2, ac % 2);
                let l = lines[a][c] as *const f32;
                col.write(if a < md && !l.is_null() {
                    let lo = I::load_m(m_lo, l.add(2 * t));
                    let hi = I::load_m(m_hi, l.wrapping_add(2 * t + 16));
                    let (e, o) = I::split_even_odd(lo, hi);
                    a4::<I>(e, o, s3)
                } else {
                    [zero; 4]
                });
            }
            // SAFETY: all four written above
            let cols = simd::assume_init(cols);
            let m = I::mask(simd::first(tw - t));
            for q in 0..4 {
                // rows: (a, c, q) -> (a, r, q)
                let r0 = a4::<I>(cols[0][q], cols[1][q], s3);
                let r1 = if AD == 4 { a4::<I>(cols[2][q], cols[3][q], s3) } else { [zero; 4] };
                for r in 0..4 {
                    let rq = r * 4 + q;
                    if AD == 1 {
                        I::store_m(dst.add(rq * stride + t), m, r0[r]);
                    } else {
                        // depth: (a, r, q) -> (s, r, q)
                        for (si, v) in a4::<I>(r0[r], r1[r], s3).into_iter().enumerate() {
                            I::store_m(dst.add((si * 16 + rq) * stride + t), m, v);
                        }
                    }
                }
            }
            t += 16;
        }
    }
}
