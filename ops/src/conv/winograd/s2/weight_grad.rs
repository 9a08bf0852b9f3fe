//! The stride-2 Winograd's weight gradient: the forward's algorithm (`forward.rs`)
//! transposed. Per axis the forward computes `y0 = S0 + S1`, `y1 = S1 + S2` from its three
//! merged sums, so the output gradient `(g0, g1)` of a tile gives the sums' gradients
//! `D = (g0, g0 + g1, g1)`; in 3-D, 27 values a 2x2x2 tile of `dy`. Each merged product
//! `S_p = sum_{v in p, ci} U[v, ci, co] V[v, ci]` then takes `dU[v, ci, co] += sum_t
//! V[v, ci, t] D[co, p, t]`: one outer-product GEMM a product and chunk
//! (`outer_kernel.rs`, over the chunk's tiles, `V`'s rows as the forward's GEMMs read
//! them), 1.73x fewer multiply-adds than the direct weight gradient. Each group of chunks
//! sums its own `dU`; the groups are added in order, and the transposed weight transform
//! takes `dU` back to the 27 taps. The chunks and groups are the forward's, so the sums'
//! order depends on the sizes and the thread count only.

use std::mem::MaybeUninit;

use super::super::scheme::Tiling;
use super::{weight_point, ChunkV, Product};
use crate::conv::geometry::Geom;
use crate::conv::outer_kernel::{outer_gemm, padded};
use crate::conv::simd::{self, first, Isa, Kernel};
use crate::parallel::for_groups;

/// The weight gradient's part of a pass: `dy [B, cout, out]` and the layout of `dU`.
pub(super) struct Grad<'a> {
    g: &'a Geom,
    tl: &'a Tiling,
    dy: &'a [f32],
    products: &'a [Product],
    /// `dU`'s rows (one per point and input channel) hold `ldc` output channels
    ldc: usize,
    /// the first row of each product's block of `dU`
    rows: Vec<usize>,
    /// `D`'s channel stride: 27 rows of the chunk's tiles and a little more
    ds: usize,
    broken: bool,
}

/// One group's sums: `D` of its current chunk and `dU` of all its chunks so far.
pub(super) struct GradState {
    d: Vec<f32>,
    du: Vec<f32>,
}

impl<'a> Grad<'a> {
    pub(super) fn new(
        g: &'a Geom,
        batch: usize,
        tl: &'a Tiling,
        dy: &'a [f32],
        products: &'a [Product],
        broken: bool,
    ) -> Grad<'a> {
        assert_eq!(dy.len(), batch * g.cout * g.pout(), "dy of {g:?}");
        let mut rows = Vec::with_capacity(products.len());
        let mut r = 0;
        for pr in products {
            rows.push(r);
            r += pr.points.len() * g.cin;
        }
        Grad { g, tl, dy, products, ldc: padded(g.cout), rows, ds: 27 * tl.chunk_tiles() + 16, broken }
    }

    pub(super) fn state(&self) -> GradState {
        // D: every value the GEMMs read is written first in its chunk (`GradRow` writes
        // all 27 of every tile); dU: sums, so zeros
        GradState { d: vec![0.0; self.g.cout * self.ds], du: vec![0.0; 125 * self.g.cin * self.ldc] }
    }

    /// One chunk: `D` of its tile rows, then every product's `dU` block.
    pub(super) fn chunk(&self, st: &mut GradState, cv: &ChunkV) {
        let (g, tl, t) = (self.g, self.tl, cv.t);
        let [od_n, oh_n, ow_n] = g.out;
        let pout = g.pout();
        for row in cv.rows.clone() {
            let (b, td, th) = tl.tile_row(row);
            for co in 0..g.cout {
                let plane = &self.dy[(b * g.cout + co) * pout..][..pout];
                let mut lines = [[None; 2]; 2];
                for (a, la) in lines.iter_mut().enumerate() {
                    for (c, l) in la.iter_mut().enumerate() {
                        let (d, h) = (2 * td + a, 2 * th + c);
                        if d < od_n && h < oh_n {
                            *l = Some(&plane[(d * oh_n + h) * ow_n..][..ow_n]);
                        }
                    }
                }
                let dst = &mut st.d[co * self.ds + (row - cv.rows.start) * tl.tw..];
                assert!(dst.len() > 26 * t + tl.tw - 1);
                // SAFETY: the vector kernels are available (`plan.rs`); sum p of tile j
                // goes to dst[p t + j], inside dst (asserted)
                unsafe {
                    simd::run(GradRow {
                        lines: &lines,
                        tw_n: tl.tw,
                        dst: dst.as_mut_ptr(),
                        stride: t,
                        broken: self.broken,
                    })
                };
            }
        }
        for ((pr, &r), offs) in self.products.iter().zip(&self.rows).zip(cv.offs) {
            // SAFETY: the kernel is available; D's rows of product p (`cout`, ds apart)
            // hold t tiles, V's rows at `offs` t each, and the product's block of dU
            // (`offs.len()` rows of ldc) is this group's own
            unsafe {
                outer_gemm(
                    g.cout,
                    t,
                    st.d.as_ptr(),
                    self.ds,
                    &[pr.p * t],
                    cv.v.as_ptr(),
                    offs,
                    &[0],
                    st.du[r * self.ldc..].as_mut_ptr(),
                    self.ldc,
                )
            };
        }
    }

    /// `dw [cout, cin, 27]` from the groups' `dU`, added in group order: per input channel,
    /// the points' sums added into their 64 weight points, then the weight transform
    /// transposed along columns, rows and depth.
    pub(super) fn finish(&self, parts: Vec<GradState>) -> Vec<f32> {
        let (cin, cout, ldc) = (self.g.cin, self.g.cout, self.ldc);
        let mut parts = parts.into_iter();
        let mut du = parts.next().expect("one group at least").du;
        for p in parts {
            du.iter_mut().zip(&p.du).for_each(|(a, b)| *a += b);
        }
        let mut dw = vec![0f32; cout * cin * 27];
        let dwp = crate::parallel::SharedMut(dw.as_mut_ptr());
        for_groups(cin, |_, cis| {
            let mut u4 = vec![0f32; 64 * ldc];
            let (mut a, mut b) = (vec![0f32; 48 * ldc], vec![0f32; 36 * ldc]);
            let mut taps = vec![0f32; 27 * ldc];
            for ci in cis {
                u4.iter_mut().for_each(|v| *v = 0.0);
                for (pr, &r) in self.products.iter().zip(&self.rows) {
                    for (j, &vp) in pr.points.iter().enumerate() {
                        let src = &du[(r + j * cin + ci) * ldc..][..ldc];
                        let dst = &mut u4[weight_point(vp) * ldc..][..ldc];
                        dst.iter_mut().zip(src).for_each(|(d, s)| *d += s);
                    }
                }
                // (ud, uh, uw) -> (ud, uh, kw) -> (ud, kh, kw) -> (kd, kh, kw)
                for udh in 0..16 {
                    taps_of_axis(&u4[udh * 4 * ldc..], 1, &mut a[udh * 3 * ldc..], 1, ldc);
                }
                for ud in 0..4 {
                    for kw in 0..3 {
                        taps_of_axis(&a[(ud * 12 + kw) * ldc..], 3, &mut b[(ud * 9 + kw) * ldc..], 3, ldc);
                    }
                }
                for khw in 0..9 {
                    taps_of_axis(&b[khw * ldc..], 9, &mut taps[khw * ldc..], 9, ldc);
                }
                for co in 0..cout {
                    // SAFETY: dw's row (co, ci), which only ci's group writes
                    let row = unsafe { std::slice::from_raw_parts_mut(dwp.get().add((co * cin + ci) * 27), 27) };
                    for (k, v) in row.iter_mut().enumerate() {
                        *v = taps[k * ldc + co];
                    }
                }
            }
        });
        dw
    }
}

/// The weight transform of one axis transposed over lines of `n` values: the gradients
/// of the weight points `(w2, w0 + w2, w0, w1)` at lines `u step` (u < 4) of `src` to
/// those of the taps `(g1 + g2, g3, g0 + g1)` at lines `k dstep` (k < 3) of `dst`.
fn taps_of_axis(src: &[f32], step: usize, dst: &mut [f32], dstep: usize, n: usize) {
    let l = |u: usize| &src[u * step * n..][..n];
    let (g0, g1, g2, g3) = (l(0), l(1), l(2), l(3));
    for i in 0..n {
        dst[i] = g1[i] + g2[i];
        dst[dstep * n + i] = g3[i];
        dst[2 * dstep * n + i] = g0[i] + g1[i];
    }
}

/// The sums' gradients of one axis from a tile's two output gradients: `(g0, g0 + g1,
/// g1)`, or `g0 - g1` in the middle in the broken variant.
#[inline(always)]
unsafe fn sums<I: Isa>(g0: I::V, g1: I::V, broken: bool) -> [I::V; 3] {
    [g0, if broken { I::sub(g0, g1) } else { I::add(g0, g1) }, g1]
}

/// `D` of one row of `tw_n` tiles of one channel of `dy`: sum `p = (s_d 3 + s_h) 3 + s_w`
/// of tile t to `dst[p stride + t]`. `lines[a][c]` is `dy`'s line at depth `2 td + a`, row
/// `2 th + c` of the tile row (None past its end: zeros). Per 16 tiles: each line's 32
/// values from column `2t` split into even and odd columns, the sums along columns, rows
/// and depth, 27 stores.
///
/// Safety ([`simd::run`]): `dst` is valid for writes at `p stride + t`, `p < 27`,
/// `t < tw_n`.
struct GradRow<'a> {
    lines: &'a [[Option<&'a [f32]>; 2]; 2],
    tw_n: usize,
    dst: *mut f32,
    stride: usize,
    broken: bool,
}

impl Kernel for GradRow<'_> {
    type Out = ();
    #[inline(always)]
    unsafe fn run<I: Isa>(self) {
        let GradRow { lines, tw_n, dst, stride, broken } = self;
        let width = lines.iter().flatten().flatten().next().map_or(0, |l| l.len());
        let zero = I::zero();
        let mut t = 0;
        while t < tw_n {
            let c = 2 * t;
            let (m0, m1) = (I::mask(first(width.saturating_sub(c))), I::mask(first(width.saturating_sub(c + 16))));
            // w[a][c]: line (a, c)'s sums along columns, each written before it is read
            let mut w = [const { [MaybeUninit::<[I::V; 3]>::uninit(); 2] }; 2];
            for (a, wa) in w.iter_mut().enumerate() {
                for (cc, wc) in wa.iter_mut().enumerate() {
                    wc.write(match lines[a][cc] {
                        Some(l) => {
                            let (lo, hi) = (
                                I::load_m(m0, l.as_ptr().wrapping_add(c)),
                                I::load_m(m1, l.as_ptr().wrapping_add(c + 16)),
                            );
                            let (g0, g1) = I::split_even_odd(lo, hi);
                            sums::<I>(g0, g1, broken)
                        }
                        None => [zero; 3],
                    });
                }
            }
            let m = I::mask(first(tw_n - t));
            for sw in 0..3 {
                // along rows, then depth
                let mut r = [[zero; 3]; 2];
                for (a, ra) in r.iter_mut().enumerate() {
                    *ra = sums::<I>(w[a][0].assume_init()[sw], w[a][1].assume_init()[sw], broken);
                }
                for sh in 0..3 {
                    for (sd, v) in sums::<I>(r[0][sh], r[1][sh], broken).into_iter().enumerate() {
                        I::store_m(dst.add(((sd * 3 + sh) * 3 + sw) * stride + t), m, v);
                    }
                }
            }
            t += 16;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The transposed weight transform of one axis against the forward's: `<U(w), g> =
    /// <w, U^T(g)>` for the weight points `(w2, w0 + w2, w0, w1)`.
    #[test]
    fn taps_of_axis_is_the_weight_transform_transposed() {
        let (w, gu) = ([0.5f32, -1.25, 2.0], [0.75f32, -0.5, 1.5, -2.0]);
        let u = super::super::weight_points(w[0], w[1], w[2]);
        let mut gk = [0f32; 3];
        taps_of_axis(&gu, 1, &mut gk, 1, 1);
        let lhs: f32 = u.iter().zip(&gu).map(|(a, b)| a * b).sum();
        let rhs: f32 = w.iter().zip(&gk).map(|(a, b)| a * b).sum();
        assert!((lhs - rhs).abs() < 1e-6, "{lhs} against {rhs}");
    }
}
