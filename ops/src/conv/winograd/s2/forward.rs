//! The stride-2 Winograd's forward (also a transposed convolution's input gradient).
//!
//! **Along one axis.** `y[o] = w0 x[2o - 1] + w1 x[2o] + w2 x[2o + 1]`. A tile of two
//! outputs `y[2t], y[2t + 1]` reads `e = x[4t - 1 .. 4t + 4]` (five values, the last
//! shared with the next tile); its even taps `(w0, w2)` form a 2-tap correlation over
//! `e0, e2, e4`, which F(2, 2) takes in three products instead of four, and `w1` reads
//! `e1, e3`:
//! ```text
//! points      P0 = e0 - e2   P1 = e1   P2 = e2        P3 = e4 - e2   P4 = e3
//! weights          w0             w1        w0 + w2        w2             w1
//! outputs     y0 = P0 w0 + P1 w1 + P2 (w0 + w2)       y1 = P2 (w0 + w2) + P3 w2 + P4 w1
//! ```
//! (`y0 = w0 e0 + w1 e1 + w2 e2`, `y1 = w0 e2 + w1 e3 + w2 e4`): five products for two
//! outputs where the direct sum takes six.
//!
//! **Merged products.** The output transform only ever adds `P0 w0 + P1 w1` and `P3 w2 +
//! P4 w1`, so each pair is one GEMM over twice the channels: per axis three sums `S0 =
//! [P0, P1] . [w0, w1]`, `S1 = P2 (w0 + w2)`, `S2 = [P3, P4] . [w2, w1]`, and `y0 = S0 +
//! S1`, `y1 = S1 + S2`. In 3-D, per 2x2x2 tile of `y`: 125 input points of the 5x5x5
//! patch, 27 GEMMs (sums over 1, 2, 4 or 8 points' channels; 125 points' in all) and 8
//! outputs, 1.73x fewer multiply-adds than the direct convolution's 216. Unmerged, the
//! same products took 125 GEMMs and 125 values a tile and output channel for the output
//! transform to read (the design the module docs record as slower than the lane kernel);
//! merged, 27.

use std::mem::MaybeUninit;

use super::super::scheme::Tiling;
use super::super::transforms::line_masks;
use super::weight_grad::{Grad, GradState};
use super::{run_with, weight_point, ChunkV, Product, Side};
use crate::conv::geometry::Geom;
use crate::conv::simd::{self, first, Isa, Kernel};

/// Per axis: the input points each of the three sums `S0, S1, S2` adds.
const SUMS: [&[usize]; 3] = [&[0, 1], &[2], &[3, 4]];

/// `y [B, cout, out] = conv(x [B, cin, inp], w [cout, cin, 3, 3, 3]) + bias` of a
/// geometry that `plan.rs`'s forward shape, then `relu` of every output where `relu` is
/// set (the tape's `relu` bit for bit: the value, or `+0`).
pub fn forward(g: &Geom, batch: usize, x: &[f32], w: &[f32], bias: Option<&[f32]>, relu: bool) -> Vec<f32> {
    pass(g, batch, x, Some((w, bias, relu)), None).0.expect("the forward was asked for")
}

/// The weight gradient `dw [cout, cin, 3, 3, 3] = sum_positions dy x` of a geometry that
/// `plan.rs`'s forward shape (see `weight_grad.rs`).
pub fn weight_grad(g: &Geom, batch: usize, x: &[f32], dy: &[f32]) -> Vec<f32> {
    pass(g, batch, x, None, Some(dy)).1.expect("the weight gradient was asked for")
}

/// [`forward`] (without bias) and [`weight_grad`] in one pass over `x`: the two share its
/// input transform. The same chunks in the same groups as either alone: the same bits.
pub fn forward_and_weight_grad(g: &Geom, batch: usize, x: &[f32], w: &[f32], dy: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let (y, dw) = pass(g, batch, x, Some((w, None, false)), Some(dy));
    (y.expect("the forward was asked for"), dw.expect("the weight gradient was asked for"))
}

/// A forward's weights, bias and whether its outputs go through `relu`.
type Fwd<'a> = (&'a [f32], Option<&'a [f32]>, bool);

/// The forward (where `fwd` is given) and the weight gradient (where `dy` is) of `x`, by
/// one chunk loop: each chunk's input transform serves the forward's products and the
/// weight gradient's.
fn pass(
    g: &Geom,
    batch: usize,
    x: &[f32],
    fwd: Option<Fwd>,
    dy: Option<&[f32]>,
) -> (Option<Vec<f32>>, Option<Vec<f32>>) {
    assert!(crate::conv::plan::s2_forward_shape(g), "the stride-2 Winograd forward on {g:?}");
    assert_eq!(x.len(), batch * g.cin * g.pin(), "x of {g:?}");
    let (cin, cout) = (g.cin, g.cout);
    let [od_n, oh_n, ow_n] = g.out;
    let [id_n, ih_n, iw_n] = g.inp;
    let (pin, pout) = (g.pin(), g.pout());
    let (from, to) = (Side { channels: cin, per_tile: 125 }, Side { channels: cout, per_tile: 27 });
    let tl = Tiling::of(g.out, [2; 3], batch, super::chunk_tiles(&from, &to));
    let products = merged_products_for(cin, cout);
    let broken = super::broken();
    let input = |ci: usize, row: usize, dst: *mut f32, pt: usize| {
        let (b, td, th) = tl.tile_row(row);
        let plane = &x[(b * cin + ci) * pin..][..pin];
        let mut lines = [[None; 5]; 5];
        for (i, li) in lines.iter_mut().enumerate() {
            for (j, l) in li.iter_mut().enumerate() {
                // depth 4 td - 1 + i, row 4 th - 1 + j (None in the padding)
                let (d, h) = ((4 * td + i).wrapping_sub(1), (4 * th + j).wrapping_sub(1));
                if d < id_n && h < ih_n {
                    *l = Some(&plane[(d * ih_n + h) * iw_n..][..iw_n]);
                }
            }
        }
        // SAFETY: the vector kernels are available (`plan.rs`); point v of tile j goes to
        // dst[v pt + j], which `run_with` gives this call
        unsafe { simd::run(InputRow { lines: &lines, tw_n: tl.tw, dst, stride: pt }) }
    };
    let grad = dy.map(|dy| Grad::new(g, batch, &tl, dy, &products, broken));
    let state = || grad.as_ref().map(Grad::state);
    let hook = |st: &mut Option<GradState>, cv: &ChunkV| {
        if let (Some(gr), Some(st)) = (&grad, st) {
            gr.chunk(st, cv)
        }
    };
    let (y, parts) = match fwd {
        Some((w, bias, relu)) => {
            assert!(w.len() == cout * g.ck() && bias.is_none_or(|b| b.len() == cout), "w or bias of {g:?}");
            let u = merged_weights(w, cout, cin, &products);
            let stream = simd::streams(batch * cout * pout * 4);
            let mut parts = Vec::new();
            // SAFETY: every value of y is written below, by the output transform of its
            // tile row
            let y = unsafe {
                crate::parallel::written(batch * cout * pout, |yp: crate::parallel::SharedMut<f32>| {
                    let output = |co: usize, row: usize, src: *const f32, t: usize| {
                        let (b, td, th) = tl.tile_row(row);
                        let mut out = [[std::ptr::null_mut(); 2]; 2];
                        for (a, oa) in out.iter_mut().enumerate() {
                            for (c, o) in oa.iter_mut().enumerate() {
                                let (d, h) = (2 * td + a, 2 * th + c);
                                if d < od_n && h < oh_n {
                                    *o = yp.get().wrapping_add((((b * cout + co) * od_n + d) * oh_n + h) * ow_n);
                                }
                            }
                        }
                        let bias = bias.map_or(0.0, |b| b[co]);
                        // SAFETY: the vector kernels are available; `run_with` gives this
                        // call the products of its tile row; the output lines lie inside y
                        // in tile row (b, td, th), which only this call writes for channel
                        // co, and ow_n <= 2 tw
                        simd::run(OutputRow {
                            src,
                            stride: t,
                            tw_n: tl.tw,
                            ow_n,
                            bias,
                            relu,
                            broken,
                            stream,
                            out: &out,
                        })
                    };
                    parts = run_with(&tl, from, to, &products, &u, input, output, state, hook);
                })
            };
            (Some(y), parts)
        }
        // SAFETY: `input` as above; no weights, so no products and no output
        None => (None, unsafe { run_with(&tl, from, to, &products, &[], input, |_, _, _, _| {}, state, hook) }),
    };
    let dw = grad.map(|gr| gr.finish(parts.into_iter().flatten().collect()));
    (y, dw)
}

/// The 27 merged products: `(S_d 3 + S_h) 3 + S_w`, each summing its points in the order
/// `(P_d, P_h, P_w)` of [`SUMS`], its weights from offset `u` of [`merged_weights`] (for
/// `cin x cout` channels: a block of `cin cout` values a point).
pub(super) fn merged_products_for(cin: usize, cout: usize) -> Vec<Product> {
    let mut u = 0;
    (0..27)
        .map(|p| {
            let mut points = Vec::new();
            for &pd in SUMS[p / 9] {
                for &ph in SUMS[(p / 3) % 3] {
                    for &pw in SUMS[p % 3] {
                        points.push((pd * 5 + ph) * 5 + pw);
                    }
                }
            }
            let pr = Product { p, u, points };
            u += pr.points.len() * cin * cout;
            pr
        })
        .collect()
}

/// The merged products' weights: for each product in turn, its points' `U[u, ci, co]`
/// blocks one after the other. `U` is [`super::weight_transform`] of `w` with its channel
/// axes swapped (the GEMMs sum over `ci`).
fn merged_weights(w: &[f32], cout: usize, cin: usize, products: &[Product]) -> Vec<f32> {
    let mut wt = vec![0f32; w.len()];
    for co in 0..cout {
        for ci in 0..cin {
            wt[(ci * cout + co) * 27..][..27].copy_from_slice(&w[(co * cin + ci) * 27..][..27]);
        }
    }
    let u4 = super::weight_transform(&wt, cin, cout);
    let block = cin * cout;
    let mut u = Vec::with_capacity(125 * block);
    for pr in products {
        debug_assert_eq!(u.len(), pr.u);
        for &v in &pr.points {
            u.extend_from_slice(&u4[weight_point(v) * block..][..block]);
        }
    }
    u
}

/// The input points of one axis from its five values `e0 .. e4`: `(e0 - e2, e1, e2,
/// e4 - e2, e3)`.
#[inline(always)]
unsafe fn points<I: Isa>(e: [I::V; 5]) -> [I::V; 5] {
    [I::sub(e[0], e[2]), e[1], e[2], I::sub(e[4], e[2]), e[3]]
}

/// The values of columns `c + 4j + q` (`q < 4`) of a line for `j < 16`: the 64 values
/// from offset `offs[0]` (`offs[k] = offs[0] + 16 k`) split by their column mod 4, each
/// load masked to the lanes inside the line.
#[inline(always)]
unsafe fn line_quarters<I: Isa>(l: *const f32, offs: &[isize], masks: &[I::M]) -> [I::V; 4] {
    let mut v = [I::zero(); 4];
    for k in 0..4 {
        v[k] = I::load_m(masks[k], l.wrapping_offset(offs[k]));
    }
    let ((e01, o01), (e23, o23)) = (I::split_even_odd(v[0], v[1]), I::split_even_odd(v[2], v[3]));
    let ((q0, q2), (q1, q3)) = (I::split_even_odd(e01, e23), I::split_even_odd(o01, o23));
    [q0, q1, q2, q3]
}

/// The input transform of one row of `tw_n` tiles of one channel of `x`: point `v` of
/// tile t to `dst[v stride + t]`. `lines[i][j]` is `x`'s line at depth `4 td - 1 + i`, row
/// `4 th - 1 + j` of the tile row (None in the padding: zeros). Per 16 tiles: each line's
/// values from column `4t - 1` split by column mod 4 (tile t reads columns `4t - 1 ..
/// 4t + 4`; its fifth is the next tile's first, taken from four more loads at column
/// `4t + 3`), the points along columns, rows and depth, 125 stores.
///
/// Safety ([`simd::run`]): `dst` is valid for writes at `v stride + t`, `v < 125`,
/// `t < tw_n`.
struct InputRow<'a> {
    lines: &'a [[Option<&'a [f32]>; 5]; 5],
    tw_n: usize,
    dst: *mut f32,
    stride: usize,
}

impl Kernel for InputRow<'_> {
    type Out = ();
    #[inline(always)]
    unsafe fn run<I: Isa>(self) {
        let InputRow { lines, tw_n, dst, stride } = self;
        let width = lines.iter().flatten().flatten().next().map_or(0, |l| l.len()) as isize;
        let zero = I::zero();
        let mut t = 0;
        while t < tw_n {
            let c = 4 * t as isize - 1;
            let offs = [c, c + 16, c + 32, c + 48, c + 4, c + 20, c + 36, c + 52];
            let masks = line_masks::<I, 8>(&offs, width);
            // h[25 i + 5 r + q]: the points along columns (q) and rows (r) of patch depth
            // i, each written before it is read (zeroing them costs a memset a call)
            let mut h = [const { MaybeUninit::<I::V>::uninit() }; 125];
            for i in 0..5 {
                // col[j]: the points along columns of patch row j (zeros in the padding)
                let mut col = [const { MaybeUninit::<[I::V; 5]>::uninit() }; 5];
                for (j, cj) in col.iter_mut().enumerate() {
                    cj.write(match lines[i][j] {
                        Some(l) => {
                            let [e0, e1, e2, e3] = line_quarters::<I>(l.as_ptr(), &offs[..4], &masks[..4]);
                            let [e4, _, _, _] = line_quarters::<I>(l.as_ptr(), &offs[4..], &masks[4..]);
                            points::<I>([e0, e1, e2, e3, e4])
                        }
                        None => [zero; 5],
                    });
                }
                let col = simd::assume_init(col);
                for q in 0..5 {
                    let r = points::<I>([col[0][q], col[1][q], col[2][q], col[3][q], col[4][q]]);
                    for (rr, v) in r.into_iter().enumerate() {
                        h[25 * i + 5 * rr + q].write(v);
                    }
                }
            }
            let m = I::mask(first(tw_n - t));
            for rq in 0..25 {
                let mut e = [zero; 5];
                for (i, v) in e.iter_mut().enumerate() {
                    *v = h[25 * i + rq].assume_init();
                }
                for (s, v) in points::<I>(e).into_iter().enumerate() {
                    I::store_m(dst.add((s * 25 + rq) * stride + t), m, v);
                }
            }
            t += 16;
        }
    }
}

/// A tile's two outputs along one axis from its three sums: `(S0 + S1, S1 + S2)`, or
/// `S1 - S2` last in the broken variant.
#[inline(always)]
unsafe fn outputs<I: Isa>(s: [I::V; 3], broken: bool) -> [I::V; 2] {
    let last = if broken { I::sub(s[1], s[2]) } else { I::add(s[1], s[2]) };
    [I::add(s[0], s[1]), last]
}

/// The output transform of one row of `tw_n` tiles of one channel of `y`: product `p` of
/// tile t at `src[p stride + t]`; `y`'s line at depth `2 td + a`, row `2 th + c` of the
/// tile row to `out[a][c]` (null past `y`'s end), `ow_n` values. Per 16 tiles: the 27
/// sums loaded once, the outputs along depth, rows and columns, plus `bias` (and `relu`
/// where set); each line's two outputs of every tile interleaved into 32 consecutive
/// values.
///
/// Safety ([`simd::run`]): `src` is valid for reads at `p stride + t`, `p < 27`,
/// `t < tw_n`; every non-null `out[a][c]` is valid for `ow_n` writes that no other thread
/// makes; `ow_n <= 2 tw_n`.
struct OutputRow<'a> {
    src: *const f32,
    stride: usize,
    tw_n: usize,
    ow_n: usize,
    bias: f32,
    relu: bool,
    broken: bool,
    /// whether whole aligned vectors go past the caches (`simd::store_out`)
    stream: simd::Stream,
    out: &'a [[*mut f32; 2]; 2],
}

impl Kernel for OutputRow<'_> {
    type Out = ();
    #[inline(always)]
    unsafe fn run<I: Isa>(self) {
        let OutputRow { src, stride, tw_n, ow_n, bias, relu, broken, stream, out } = self;
        let (zero, bias) = (I::zero(), I::splat(bias));
        let mut t = 0;
        while t < tw_n {
            let m = I::mask(first(tw_n - t));
            // z[a][sh][sw]: along depth, each written before it is read
            let mut z = [const { [[MaybeUninit::<I::V>::uninit(); 3]; 3] }; 2];
            for sh in 0..3 {
                for sw in 0..3 {
                    let mut s = [zero; 3];
                    for (sd, v) in s.iter_mut().enumerate() {
                        *v = I::load_m(m, src.add(((sd * 3 + sh) * 3 + sw) * stride + t));
                    }
                    let [a0, a1] = outputs::<I>(s, broken);
                    z[0][sh][sw].write(a0);
                    z[1][sh][sw].write(a1);
                }
            }
            for (a, oa) in out.iter().enumerate() {
                // r[c][sw]: along rows
                let mut r = [[zero; 3]; 2];
                for sw in 0..3 {
                    let [h0, h1] = outputs::<I>(
                        [z[a][0][sw].assume_init(), z[a][1][sw].assume_init(), z[a][2][sw].assume_init()],
                        broken,
                    );
                    r[0][sw] = h0;
                    r[1][sw] = h1;
                }
                for (c, &o) in oa.iter().enumerate() {
                    if o.is_null() {
                        continue;
                    }
                    let [mut y0, mut y1] = outputs::<I>(r[c], broken);
                    y0 = I::add(y0, bias);
                    y1 = I::add(y1, bias);
                    if relu {
                        y0 = I::relu(y0);
                        y1 = I::relu(y1);
                    }
                    // columns 2t, 2t + 1 of each tile, in order
                    simd::store_run::<I, 2>(o.wrapping_add(2 * t), ow_n - 2 * t, I::zip(y0, y1), stream);
                }
            }
            t += 16;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The per-axis algorithm against the direct sum.
    #[test]
    fn one_axis_matches_the_direct_sum() {
        let (e, w) = ([0.7f32, -1.3, 2.1, 0.4, -0.9], [0.5f32, -0.25, 1.5]);
        let p = [e[0] - e[2], e[1], e[2], e[4] - e[2], e[3]];
        let u = super::super::weight_points(w[0], w[1], w[2]);
        let s: Vec<f32> =
            SUMS.iter().map(|ps| ps.iter().map(|&q| p[q] * u[super::super::FORWARD_WEIGHT[q]]).sum()).collect();
        let got = [s[0] + s[1], s[1] + s[2]];
        let want = [w[0] * e[0] + w[1] * e[1] + w[2] * e[2], w[0] * e[2] + w[1] * e[3] + w[2] * e[4]];
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-5, "{got:?} against {want:?}");
        }
    }

    /// Every input point in exactly one merged product, with one weight block each.
    #[test]
    fn merged_products_cover_every_point_once() {
        let (cout, cin) = (3, 2);
        let w: Vec<f32> = (0..cout * cin * 27).map(|i| i as f32).collect();
        let ps = merged_products_for(cin, cout);
        let u = merged_weights(&w, cout, cin, &ps);
        let mut seen: Vec<usize> = ps.iter().flat_map(|p| p.points.clone()).collect();
        seen.sort_unstable();
        assert_eq!(seen, (0..125).collect::<Vec<_>>());
        assert_eq!(u.len(), 125 * cout * cin);
        assert!(ps.iter().enumerate().all(|(i, p)| p.p == i));
    }
}
