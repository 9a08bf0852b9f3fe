//! The weight gradient of the stride-1 Winograd convolutions, by any [`Scheme`] (F(2, 3)
//! on every axis, or F(4, 3) in the plane): the forward's input transform, the output
//! gradient transformed by `A`, one GEMM per point over the tiles, and `G^T` back to the
//! taps.

use super::scheme::{RowGrad, Scheme, Tiling};
use super::transforms::{block_ld, BLOCK_CHANNELS, G};
use crate::conv::geometry::Geom;
use crate::conv::lane_kernel::store_transposed;
use crate::parallel::{for_groups, group_sums, Scratch, SharedMut};

/// The weight gradient by scheme `S`.
pub(super) fn grad_run<S: Scheme>(g: &Geom, batch: usize, x: &[f32], dy: &[f32]) -> Vec<f32> {
    let np = S::NP;
    let (cin, cout) = (g.cin, g.cout);
    let tl = Tiling::of(g.out, S::TILE, batch, S::GRAD_CHUNK_TILES);
    let broken = crate::conv::knobs::get().broken_winograd;
    // the outer-product kernel where its lanes are full and it has enough rows of V to
    // pay for transposing D (measured faster from 32 channels each way, by 7% at 32 to 25%
    // at 128; slower at 16, or at 20 output channels in 32 lanes)
    let outer = cout >= 32 && cout % 16 == 0 && cin >= 32;
    let du = group_sums(tl.chunks(), np * cin * cout, |_, range, du| {
        let (vs, ds) = (cin * tl.chunk_tiles() + 16, cout * tl.chunk_tiles() + 16);
        // every value of V and D that is read is written first in its chunk
        let mut scratch = Scratch::take(np * (vs + ds));
        let (v, d) = scratch.split_at_mut(np * vs);
        for c in range {
            let rows = tl.chunk(c);
            let t = rows.len() * tl.tw;
            S::input(g, &tl, x, rows.clone(), v, vs);
            for row in rows.clone() {
                for co in 0..cout {
                    let dst = &mut d[co * t + (row - rows.start) * tl.tw..];
                    assert!(dst.len() > (np - 1) * ds + tl.tw - 1);
                    // SAFETY: AVX-512 or AVX2 is available (`plan.rs`); dy is the whole
                    // output gradient (asserted by the caller), only read; point p's tw
                    // values go to dst[p ds..], inside dst (asserted)
                    unsafe {
                        S::grad_output(
                            g,
                            &tl,
                            dy.as_ptr(),
                            &RowGrad { row, co, dst: dst.as_mut_ptr(), stride: ds, broken },
                        )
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
    });
    weight_untransform(&du, g.k[0], cin, cout, S::GM)
}

/// `dw [cout, cin, k]` from `dU[p, ci, co]` for a kernel of depth `kd_n` (3, or 1):
/// `G^T` on each axis of kernel 3 (points to taps; `gm` along rows and columns, `R` points
/// each, F(2, 3)'s `G` along depth), the adjoint of `transforms::weight_transform`; in
/// parallel over input channels, each over contiguous output channels, written to `dw` a
/// block of [`BLOCK_CHANNELS`] at a time.
fn weight_untransform(du: &[f32], kd_n: usize, cin: usize, cout: usize, gm: &[[f32; 3]]) -> Vec<f32> {
    let (r_n, plane) = (gm.len(), gm.len() * gm.len());
    let ad = if kd_n == 3 { 4 } else { 1 };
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
            let mut pts = vec![0f32; ad * plane * cout];
            let mut e = vec![0f32; kd_n * plane * cout];
            let mut f = vec![0f32; kd_n * 3 * r_n * cout];
            let mut taps = vec![0f32; kvol * cout];
            let ld = block_ld(cout);
            let mut block = vec![0f32; BLOCK_CHANNELS * kvol * ld];
            for ci in cis.clone() {
                for p in 0..ad * plane {
                    pts[p * cout..][..cout].copy_from_slice(&du[(p * cin + ci) * cout..][..cout]);
                }
                if ad == 4 {
                    for rq in 0..plane {
                        gt_rows(&pts[rq * cout..], plane, &mut e[rq * cout..], plane, cout, &G);
                    }
                } else {
                    e.copy_from_slice(&pts);
                }
                for kd in 0..kd_n {
                    for q in 0..r_n {
                        let (src, dst) = (&e[(kd * plane + q) * cout..], &mut f[(kd * 3 * r_n + q) * cout..]);
                        gt_rows(src, r_n, dst, r_n, cout, gm);
                    }
                }
                for kdh in 0..kd_n * 3 {
                    gt_rows(&f[kdh * r_n * cout..], 1, &mut taps[kdh * 3 * cout..], 1, cout, gm);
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

/// `gm^T` along one axis over lines of `n` output channels: input lines `p step`
/// (p < `gm.len()`) of `src` to output lines `k dstep` (k < 3) of `dst`, each summed from
/// point 0 up.
#[inline(always)]
fn gt_rows(src: &[f32], step: usize, dst: &mut [f32], dstep: usize, n: usize, gm: &[[f32; 3]]) {
    let l = |p: usize| &src[p * step * n..][..n];
    for k in 0..3 {
        let o = &mut dst[k * dstep * n..][..n];
        let g0 = gm[0][k];
        for (o, &a) in o.iter_mut().zip(l(0)) {
            *o = g0 * a;
        }
        for (p, g) in gm.iter().enumerate().skip(1) {
            let gp = g[k];
            for (o, &a) in o.iter_mut().zip(l(p)) {
                *o += gp * a;
            }
        }
    }
}
