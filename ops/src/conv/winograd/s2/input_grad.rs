//! The stride-2 Winograd's input gradient (a transposed convolution's forward).
//!
//! **Along one axis.** The input gradient `dx[i] = sum_{o, k: 2o - 1 + k = i} w[k] dy[o]`
//! splits by the parity of `i`: `dx[2j] = w1 dy[j]` (one tap) and `dx[2j + 1] = w2 dy[j] +
//! w0 dy[j + 1]` (a 2-tap correlation). A tile of four inputs `dx[4t .. 4t + 4]` reads
//! `d = dy[2t .. 2t + 3]`; the odd pair by F(2, 2) takes three products instead of four,
//! the even pair two, so five in all where the direct sum takes six:
//! ```text
//! points      A = d0 - d1   B = d1        C = d2 - d1   D = d0
//! products    P0 = A w2     P1 = B (w0 + w2)  P2 = C w0  P3 = D w1  P4 = B w1
//! outputs     dx0 = P3      dx1 = P0 + P1     dx2 = P4   dx3 = P1 + P2
//! ```
//! (`dx1 = (d0 - d1) w2 + d1 (w0 + w2) = w2 d0 + w0 d1`, `dx3 = w2 d1 + w0 d2`.) Four
//! input points, four weight points (`w2, w0 + w2, w0, w1`: P3 and P4 share `w1`), five
//! products.
//!
//! In 3-D, per 4x4x4 tile of `dx`: 64 input points of `dy`'s 3x3x3 patch (each of
//! `dy`'s values read by up to eight tiles' patches), 125 products, 64 outputs.

use std::mem::MaybeUninit;

use super::super::scheme::Tiling;
use super::super::transforms::line_phases;
use super::{run_with, Side};
use crate::conv::geometry::Geom;
use crate::conv::simd::{self, first, Isa, Kernel};

/// Per axis: the input point each product reads (A, B, C, D = 0..4) and the weight point
/// it multiplies (`w2, w0 + w2, w0, w1` = 0..4).
pub(super) const POINT: [usize; 5] = [0, 1, 2, 3, 1];
pub(super) const WEIGHT: [usize; 5] = [0, 1, 2, 3, 3];
/// Per axis: the products each of a tile's four outputs sums (as [`outputs`] does).
#[cfg(test)]
const OUTPUTS: [&[usize]; 4] = [&[3], &[0, 1], &[4], &[1, 2]];

/// The input gradient `dx [B, cin, inp]` from `dy [B, cout, out]` of a geometry that
/// `plan.rs`'s stride-2 shape (the forward of the transposed convolution with the same weight).
pub fn input_grad(g: &Geom, batch: usize, w: &[f32], dy: &[f32]) -> Vec<f32> {
    assert!(crate::conv::plan::s2_shape(g), "winograd::s2::input_grad on {g:?}");
    assert!(w.len() == g.cout * g.ck() && dy.len() == batch * g.cout * g.pout());
    let (cin, cout) = (g.cin, g.cout);
    let [od_n, oh_n, ow_n] = g.out;
    let [id_n, ih_n, iw_n] = g.inp;
    let (pin, pout) = (g.pin(), g.pout());
    let (from, to) = (Side { channels: cout, per_tile: 64 }, Side { channels: cin, per_tile: 125 });
    let tl = Tiling::of(g.inp, [4; 3], batch, super::chunk_tiles(&from, &to));
    let u = super::weight_transform(w, cout, cin);
    let products = super::products(&POINT, 4, &WEIGHT, cout * cin);
    let broken = super::broken();
    let stream = simd::streams(batch * cin * pin * 4);
    // SAFETY: every value of dx is written below, by the output transform of its tile row
    unsafe {
        crate::parallel::written(batch * cin * pin, |dxp: crate::parallel::SharedMut<f32>| {
            let input = |co: usize, row: usize, dst: *mut f32, pt: usize| {
                let (b, td, th) = tl.tile_row(row);
                let plane = &dy[(b * cout + co) * pout..][..pout];
                let mut lines = [[None; 3]; 3];
                for (i, li) in lines.iter_mut().enumerate() {
                    for (j, l) in li.iter_mut().enumerate() {
                        let (d, h) = (2 * td + i, 2 * th + j);
                        if d < od_n && h < oh_n {
                            *l = Some(&plane[(d * oh_n + h) * ow_n..][..ow_n]);
                        }
                    }
                }
                // SAFETY: the vector kernels are available (`plan.rs`); point v of tile j
                // goes to dst[v pt + j], which `run_with` gives this call
                simd::run(InputRow { lines: &lines, tw_n: tl.tw, dst, stride: pt })
            };
            let output = |ci: usize, row: usize, src: *const f32, t: usize| {
                let (b, td, th) = tl.tile_row(row);
                let mut out = [[std::ptr::null_mut(); 4]; 4];
                for (a, oa) in out.iter_mut().enumerate() {
                    for (c, o) in oa.iter_mut().enumerate() {
                        let (d, h) = (4 * td + a, 4 * th + c);
                        if d < id_n && h < ih_n {
                            *o = dxp.get().wrapping_add((((b * cin + ci) * id_n + d) * ih_n + h) * iw_n);
                        }
                    }
                }
                // SAFETY: the vector kernels are available; `run_with` gives this call the
                // products of its tile row; the output lines lie inside dx in tile row
                // (b, td, th), which only this call writes for channel ci, and iw_n <= 4 tw
                simd::run(OutputRow { src, stride: t, tw_n: tl.tw, iw_n, broken, stream, out: &out })
            };
            run_with(&tl, from, to, &products, &u, input, output, || (), |_, _| {});
        })
    }
}

/// The input points of one axis from `dy` values `(d0, d1, d2)` of 16 tiles:
/// `(d0 - d1, d1, d2 - d1, d0)`.
#[inline(always)]
unsafe fn points<I: Isa>(d0: I::V, d1: I::V, d2: I::V) -> [I::V; 4] {
    [I::sub(d0, d1), d1, I::sub(d2, d1), d0]
}

/// The input transform of one row of `tw_n` tiles of one channel of `dy`: point `v` of
/// tile t to `dst[v stride + t]`. `lines[i][j]` is `dy`'s line at depth `2 td + i`, row
/// `2 th + j` of the tile row (None past `dy`'s end: zeros). Per 16 tiles: each line's
/// values from column `2t` split into even and odd columns (tile t reads columns `2t,
/// 2t + 1, 2t + 2`), the points along columns, rows and depth in registers, 64 stores.
///
/// Safety ([`simd::run`]): `dst` is valid for writes at `v stride + t`, `v < 64`,
/// `t < tw_n`.
struct InputRow<'a> {
    lines: &'a [[Option<&'a [f32]>; 3]; 3],
    tw_n: usize,
    dst: *mut f32,
    stride: usize,
}

impl Kernel for InputRow<'_> {
    type Out = ();
    #[inline(always)]
    unsafe fn run<I: Isa>(self) {
        let InputRow { lines, tw_n, dst, stride } = self;
        let width = lines.iter().flatten().flatten().next().map_or(0, |l| l.len());
        let zero = I::zero();
        let mut t = 0;
        while t < tw_n {
            let c = 2 * t;
            let offs = [c, c + 16, c + 2, c + 18];
            // the lanes of 16 values from each offset that lie inside the line
            let mut masks = [I::mask(0); 4];
            for (m, &o) in masks.iter_mut().zip(&offs) {
                *m = I::mask(first(width.saturating_sub(o)));
            }
            let offs_i = [c as isize, c as isize + 16, c as isize + 2, c as isize + 18];
            // h[16 i + 4 r + q]: the points along columns (q) and rows (r) of patch depth i,
            // each written before it is read (zeroing them costs a memset a call)
            let mut h = [const { MaybeUninit::<I::V>::uninit() }; 48];
            for i in 0..3 {
                let mut col = [[zero; 4]; 3];
                for j in 0..3 {
                    if let Some(l) = lines[i][j] {
                        // columns 2t, 2t + 1, 2t + 2 of the tiles: even, odd, and the next even
                        let [d0, d1, d2, _] = line_phases::<I>(l.as_ptr(), offs_i, &masks);
                        col[j] = points::<I>(d0, d1, d2);
                    }
                }
                for q in 0..4 {
                    let r = points::<I>(col[0][q], col[1][q], col[2][q]);
                    for (rr, v) in r.into_iter().enumerate() {
                        h[16 * i + 4 * rr + q].write(v);
                    }
                }
            }
            let m = I::mask(first(tw_n - t));
            for r in 0..4 {
                for q in 0..4 {
                    for (s, v) in points::<I>(
                        h[4 * r + q].assume_init(),
                        h[16 + 4 * r + q].assume_init(),
                        h[32 + 4 * r + q].assume_init(),
                    )
                    .into_iter()
                    .enumerate()
                    {
                        I::store_m(dst.add(((s * 4 + r) * 4 + q) * stride + t), m, v);
                    }
                }
            }
            t += 16;
        }
    }
}

/// A tile's four outputs along one axis from its five products: `(P3, P0 + P1, P4, P1 +
/// P2)`, or `P1 - P2` last in the broken variant.
#[inline(always)]
unsafe fn outputs<I: Isa>(p: [I::V; 5], broken: bool) -> [I::V; 4] {
    let last = if broken { I::sub(p[1], p[2]) } else { I::add(p[1], p[2]) };
    [p[3], I::add(p[0], p[1]), p[4], last]
}

/// The output transform of one row of `tw_n` tiles of one channel of `dx`: product `p` of
/// tile t at `src[p stride + t]`; `dx`'s line at depth `4 td + a`, row `4 th + c` of the
/// tile row to `out[a][c]` (null past `dx`'s end), `iw_n` values. Per 16 tiles: the
/// outputs along depth and rows column product by column product (each product loaded
/// once; the 16 lines' five column values kept on the stack), then along columns line by
/// line, the four outputs of each tile interleaved into 64 consecutive values by two
/// rounds of permutes.
///
/// Safety ([`simd::run`]): `src` is valid for reads at `p stride + t`, `p < 125`,
/// `t < tw_n`; every non-null `out[a][c]` is valid for `iw_n` writes that no other thread
/// makes; `iw_n <= 4 tw_n`.
struct OutputRow<'a> {
    src: *const f32,
    stride: usize,
    tw_n: usize,
    iw_n: usize,
    broken: bool,
    /// whether whole aligned vectors go past the caches (`simd::store_out`)
    stream: simd::Stream,
    out: &'a [[*mut f32; 4]; 4],
}

impl Kernel for OutputRow<'_> {
    type Out = ();
    #[inline(always)]
    unsafe fn run<I: Isa>(self) {
        let OutputRow { src, stride, tw_n, iw_n, broken, stream, out } = self;
        let zero = I::zero();
        let mut t = 0;
        while t < tw_n {
            let m = I::mask(first(tw_n - t));
            // cols[a][c][pw]: line (a, c)'s value of column product pw (all written before
            // they are read: zeroing them costs a memset a call)
            let mut cols = [const { [[MaybeUninit::<I::V>::uninit(); 5]; 4] }; 4];
            for pw in 0..5 {
                // z[a][ph]: along depth, each written before it is read
                let mut z = [const { [MaybeUninit::<I::V>::uninit(); 5] }; 4];
                for ph in 0..5 {
                    let mut p = [zero; 5];
                    for (pd, v) in p.iter_mut().enumerate() {
                        *v = I::load_m(m, src.add(((pd * 5 + ph) * 5 + pw) * stride + t));
                    }
                    for (a, v) in outputs::<I>(p, broken).into_iter().enumerate() {
                        z[a][ph].write(v);
                    }
                }
                for (a, za) in z.into_iter().enumerate() {
                    // SAFETY: all five written above
                    for (c, v) in outputs::<I>(simd::assume_init(za), broken).into_iter().enumerate() {
                        cols[a][c][pw].write(v);
                    }
                }
            }
            for (a, oa) in out.iter().enumerate() {
                for (c, &o) in oa.iter().enumerate() {
                    if o.is_null() {
                        continue;
                    }
                    let y = outputs::<I>(cols[a][c].map(|v| v.assume_init()), broken);
                    // columns 4l, 4l + 2 (even) and 4l + 1, 4l + 3 (odd), then all 64 in order
                    let ([e_lo, e_hi], [o_lo, o_hi]) = (I::zip(y[0], y[2]), I::zip(y[1], y[3]));
                    let ([v0, v1], [v2, v3]) = (I::zip(e_lo, o_lo), I::zip(e_hi, o_hi));
                    simd::store_run::<I, 4>(o.wrapping_add(4 * t), iw_n - 4 * t, [v0, v1, v2, v3], stream);
                }
            }
            t += 16;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The per-axis algorithm against the direct sum, on every pattern of `dy` and taps.
    #[test]
    fn one_axis_matches_the_direct_sum() {
        let (d, w) = ([0.7f32, -1.3, 2.1], [0.5f32, -0.25, 1.5]);
        let a = [d[0] - d[1], d[1], d[2] - d[1], d[0]];
        let u = super::super::weight_points(w[0], w[1], w[2]);
        let prod: Vec<f32> = (0..5).map(|p| a[POINT[p]] * u[WEIGHT[p]]).collect();
        let got: Vec<f32> = OUTPUTS.iter().map(|o| o.iter().map(|&p| prod[p]).sum()).collect();
        // dx[i] = sum over 2o - 1 + k = i of w[k] d[o], for i = 0..4
        let want: Vec<f32> = (0..4)
            .map(|i| {
                (0..3)
                    .flat_map(|o| (0..3).map(move |k| (o, k)))
                    .filter(|&(o, k)| 2 * o + k == i + 1)
                    .map(|(o, k)| w[k] * d[o])
                    .sum()
            })
            .collect();
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-5, "{got:?} against {want:?}");
        }
    }
}
