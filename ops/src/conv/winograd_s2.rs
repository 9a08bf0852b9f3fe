//! Winograd for f32 3x3x3 convolutions of stride 2 and padding 1 (the hourglasses'
//! downsampling convolutions) and so, as their adjoint, for the transposed ones that
//! upsample: the input gradient (a transposed convolution's forward).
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
//! **In 3-D** the transforms are these on every axis: per 4x4x4 tile and channel pair
//! 125 products where the direct convolution takes 8 x 27 = 216 (1.73x fewer), 64 input
//! points and 64 weight points. Per chunk of tiles: the input transform `V[v, co, t]` of
//! `dy`, one GEMM per product `M[p, ci, t] = sum_co U[u(p), co, ci] V[v(p), co, t]` on the
//! tile kernel (`kernel.rs`, `V`'s rows its right operand as they lie; products in the
//! order of their weight points, so that each 8 KB block of `U` is read once a chunk), and
//! the output transform of `M` into `dx`. The coefficients are 0 and +-1: the results
//! differ from the direct convolution's by rounding only. Every value of `dx` is written
//! once, by the chunk that holds its tile, so the sums run in a fixed order whatever the
//! threads.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;
use std::cell::Cell;

use super::geometry::Geom;
#[cfg(target_arch = "x86_64")]
use super::winograd::{mask, split_even_odd, Tiling};
#[cfg(target_arch = "x86_64")]
use crate::parallel::{for_groups, SharedMut};

thread_local! {
    static ENABLED: Cell<bool> = const { Cell::new(true) };
    static BROKEN: Cell<bool> = const { Cell::new(false) };
}

/// Turns this path on (the default) or off for convolutions called from this thread;
/// off, they take the lane or the phase kernels. For benchmarks and tests.
pub fn set_enabled(on: bool) {
    ENABLED.with(|e| e.set(on));
}

/// A deliberately wrong variant (one sign of the output transform flipped) for
/// convolutions called from this thread: the tests use it to show that their comparison
/// catches a broken kernel. Never set outside tests.
#[doc(hidden)]
pub fn set_broken(on: bool) {
    BROKEN.with(|e| e.set(on));
}

/// Fewest channels on either side for which the transforms pay: they cost per channel,
/// the products they save per channel pair.
const MIN_CHANNELS: usize = 8;

/// Whether the input gradient of `g`, in f32, runs here: enabled (and Winograd with it),
/// the tile kernel available, a 3x3x3 kernel of stride 2, padding 1 and dilation 1 on
/// every axis, and [`MIN_CHANNELS`] each way.
pub fn applies(g: &Geom) -> bool {
    cfg!(target_arch = "x86_64")
        && ENABLED.with(|e| e.get())
        && super::winograd::enabled()
        && super::kernel::enabled()
        && g.k == [3; 3]
        && g.stride == [2; 3]
        && g.pad == [1; 3]
        && g.dil == [1; 3]
        && g.cin.min(g.cout) >= MIN_CHANNELS
}

/// Bytes of a chunk's `V` (64 points x `cout` rows) and `M` (125 products x `cin` rows)
/// together, about: they should stay in L2 beside the weights streaming past. Tiles per
/// chunk are this over a tile's bytes, between 16 and 32 (the tile kernel's register block
/// is 32 positions). Measured on the transposed convolution's forward (64 -> 32 channels
/// to 48x32x64, 32 KB a tile; same process, alternating, median of 20 against 32 tiles):
/// 16 tiles 1.07x the time, 48 1.08x, 64 1.12x, 128 1.48x on two threads; 16 1.16x, 48
/// 1.11x, 64 1.07x on one.
#[cfg(target_arch = "x86_64")]
const CHUNK_BYTES: usize = 1 << 20;

#[cfg(target_arch = "x86_64")]
/// Per axis: the input point each product reads (A, B, C, D = 0..4) and the weight point
/// it multiplies (`w2, w0 + w2, w0, w1` = 0..4).
const POINT: [usize; 5] = [0, 1, 2, 3, 1];
#[cfg(target_arch = "x86_64")]
const WEIGHT: [usize; 5] = [0, 1, 2, 3, 3];
/// Per axis: the products each of a tile's four outputs sums (as [`outputs`] does).
#[cfg(all(test, target_arch = "x86_64"))]
const OUTPUTS: [&[usize]; 4] = [&[3], &[0, 1], &[4], &[1, 2]];

/// The input gradient `dx [B, cin, inp]` from `dy [B, cout, out]` of a geometry that
/// [`applies`] (the forward of the transposed convolution with the same weight).
#[cfg(target_arch = "x86_64")]
pub fn input_grad(g: &Geom, batch: usize, w: &[f32], dy: &[f32]) -> Vec<f32> {
    assert!(applies(g), "winograd_s2::input_grad on {g:?}");
    assert!(w.len() == g.cout * g.ck() && dy.len() == batch * g.cout * g.pout());
    let (cin, cout) = (g.cin, g.cout);
    let [od_n, oh_n, ow_n] = g.out;
    let [id_n, ih_n, iw_n] = g.inp;
    let (pin, pout) = (g.pin(), g.pout());
    let chunk_tiles = (CHUNK_BYTES / ((64 * cout + 125 * cin) * 4)).clamp(16, 32);
    let tl = Tiling::of(g.inp, [4; 3], batch, chunk_tiles);
    let u = weight_transform(w, cout, cin);
    let products = products();
    let n = batch * cin * pin;
    // uninitialised: the output transform writes every element
    let mut dx: Vec<f32> = Vec::with_capacity(n);
    let dxp = SharedMut(dx.as_mut_ptr());
    let broken = BROKEN.with(|b| b.get());
    for_groups(tl.chunks(), |_, range| {
        // per channel, its points' (products') rows one after the other: the transforms
        // read and write one contiguous block per channel and row of tiles; a block a
        // little longer than its rows, so that the channels' rows do not all start in one
        // L1 set
        let (vs, ms) = (64 * tl.chunk_tiles() + 16, 125 * tl.chunk_tiles() + 16);
        let mut v = vec![0f32; cout * vs];
        let mut m = vec![0f32; cin * ms];
        let offs = super::kernel::strided_rows(cout, vs);
        for c in range {
            let rows = tl.chunk(c);
            let t = rows.len() * tl.tw;
            // channel by channel, so that consecutive rows read overlapping lines of dy
            for co in 0..cout {
                for row in rows.clone() {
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
                    let dst = &mut v[co * vs + (row - rows.start) * tl.tw..];
                    assert!(dst.len() > 63 * t + tl.tw - 1);
                    // SAFETY: AVX-512F is available (`applies`); point p's tw values go to
                    // dst[p t..], inside dst (asserted)
                    unsafe { input_row(&lines, tl.tw, dst.as_mut_ptr(), t) };
                }
            }
            for &(p, vp, up) in &products {
                // SAFETY: the kernel is available (`applies`); V's rows of point vp (cout,
                // vs apart) hold t tiles each, U[up] cout x cin weights, M's rows of
                // product p (cin, ms apart) t each, all this group's own
                unsafe {
                    super::kernel::tile_gemm(
                        t,
                        v[vp * t..].as_ptr(),
                        &offs,
                        cin,
                        &u[up * cout * cin..(up + 1) * cout * cin],
                        None,
                        m[p * t..].as_mut_ptr(),
                        ms,
                    );
                }
            }
            for row in rows.clone() {
                let (b, td, th) = tl.tile_row(row);
                for ci in 0..cin {
                    let mut out = [[std::ptr::null_mut(); 4]; 4];
                    for (a, oa) in out.iter_mut().enumerate() {
                        for (cc, o) in oa.iter_mut().enumerate() {
                            let (d, h) = (4 * td + a, 4 * th + cc);
                            if d < id_n && h < ih_n {
                                *o = dxp.get().wrapping_add((((b * cin + ci) * id_n + d) * ih_n + h) * iw_n);
                            }
                        }
                    }
                    let src = &m[ci * ms + (row - rows.start) * tl.tw..];
                    assert!(src.len() > 124 * t + tl.tw - 1);
                    // SAFETY: AVX-512F is available; reads inside src (asserted); the
                    // output lines lie inside dx in tile row (b, td, th), which only this
                    // chunk holds, and iw_n <= 4 tw
                    unsafe { output_row(src.as_ptr(), t, tl.tw, iw_n, broken, &out) };
                }
            }
        }
    });
    // SAFETY: the tiles cover every (image, channel, position) of dx
    unsafe { dx.set_len(n) };
    dx
}

#[cfg(target_arch = "x86_64")]
/// Every product `(p, v(p), u(p))` of the 3-D transform (indices `(d 5 + h) 5 + w`, and
/// `(d 4 + h) 4 + w` for the points), in the order of their weight points.
fn products() -> Vec<(usize, usize, usize)> {
    let mut ps: Vec<(usize, usize, usize)> = (0..125)
        .map(|p| {
            let (d, h, w) = (p / 25, (p / 5) % 5, p % 5);
            let at = |t: &[usize; 5]| (t[d] * 4 + t[h]) * 4 + t[w];
            (p, at(&POINT), at(&WEIGHT))
        })
        .collect();
    ps.sort_by_key(|&(p, _, u)| (u, p));
    ps
}

#[cfg(target_arch = "x86_64")]
/// `U[u, co, ci]`: the taps of `w[co, ci]` (3x3x3) transformed by [`weight_points`] on each axis, for
/// the 64 weight points `u = (d 4 + h) 4 + w`. In parallel over output channels; each
/// first gathers its taps as `[tap][ci]`, so that every stage runs over contiguous input
/// channels and the last writes `U`'s rows directly.
fn weight_transform(w: &[f32], cout: usize, cin: usize) -> Vec<f32> {
    let mut u = vec![0f32; 64 * cout * cin];
    let up = crate::parallel::SharedMut(u.as_mut_ptr());
    crate::parallel::for_groups(cout, |_, cos| {
        let mut taps = vec![0f32; 27 * cin];
        let mut cols = vec![0f32; 36 * cin];
        let mut rows = vec![0f32; 48 * cin];
        for co in cos {
            for ci in 0..cin {
                for (t, &v) in w[(co * cin + ci) * 27..][..27].iter().enumerate() {
                    taps[t * cin + ci] = v;
                }
            }
            // along columns, rows, then depth: (kd, kh, kw) -> (kd, kh, q) -> (kd, r, q)
            // -> (s, r, q), each line `cin` values
            for kdh in 0..9 {
                axis(&taps[kdh * 3 * cin..], 1, &mut cols[kdh * 4 * cin..], 1, cin);
            }
            for kd in 0..3 {
                for q in 0..4 {
                    axis(&cols[(kd * 12 + q) * cin..], 4, &mut rows[(kd * 16 + q) * cin..], 4, cin);
                }
            }
            for rq in 0..16 {
                // SAFETY: the rows (s, rq, co) of U, inside it; output channel co is this
                // group's alone
                let mut dst: [&mut [f32]; 4] = std::array::from_fn(|s| unsafe {
                    std::slice::from_raw_parts_mut(up.get().add(((s * 16 + rq) * cout + co) * cin), cin)
                });
                let l = |kd: usize| &rows[(kd * 16 + rq) * cin..][..cin];
                for ci in 0..cin {
                    let [a, b, c] = [l(0)[ci], l(1)[ci], l(2)[ci]];
                    let pts = weight_points(a, b, c);
                    for (d, v) in dst.iter_mut().zip(pts) {
                        d[ci] = v;
                    }
                }
            }
        }
    });
    u
}

#[cfg(target_arch = "x86_64")]
/// The weight points of one axis from its taps: `(w2, w0 + w2, w0, w1)`.
#[inline(always)]
fn weight_points(w0: f32, w1: f32, w2: f32) -> [f32; 4] {
    [w2, w0 + w2, w0, w1]
}

#[cfg(target_arch = "x86_64")]
/// [`weight_points`] along one axis over lines of `n` values: taps at lines `k step`
/// (k < 3) of `src` to points at lines `q dstep` (q < 4) of `dst`.
fn axis(src: &[f32], step: usize, dst: &mut [f32], dstep: usize, n: usize) {
    let l = |k: usize| &src[k * step * n..][..n];
    let (a, b, c) = (l(0), l(1), l(2));
    for i in 0..n {
        for (q, v) in weight_points(a[i], b[i], c[i]).into_iter().enumerate() {
            dst[q * dstep * n + i] = v;
        }
    }
}

/// The input points of one axis from `dy` values `(d0, d1, d2)` of 16 tiles:
/// `(d0 - d1, d1, d2 - d1, d0)`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn points(d0: __m512, d1: __m512, d2: __m512) -> [__m512; 4] {
    [_mm512_sub_ps(d0, d1), d1, _mm512_sub_ps(d2, d1), d0]
}

/// The input transform of one row of `tw_n` tiles of one channel of `dy`: point `v` of
/// tile t to `dst[v stride + t]`. `lines[i][j]` is `dy`'s line at depth `2 td + i`, row
/// `2 th + j` of the tile row (None past `dy`'s end: zeros). Per 16 tiles: each line's
/// values from column `2t` split into even and odd columns (tile t reads columns `2t,
/// 2t + 1, 2t + 2`), the points along columns, rows and depth in registers, 64 stores.
///
/// # Safety
/// AVX-512F is available; `dst` is valid for writes at `v stride + t`, `v < 64`,
/// `t < tw_n`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn input_row(lines: &[[Option<&[f32]>; 3]; 3], tw_n: usize, dst: *mut f32, stride: usize) {
    let width = lines.iter().flatten().flatten().next().map_or(0, |l| l.len());
    let zero = _mm512_setzero_ps();
    let mut t = 0;
    while t < tw_n {
        let c = 2 * t;
        let offs = [c, c + 16, c + 2, c + 18];
        // the lanes of 16 values from each offset that lie inside the line
        let masks = offs.map(|o| mask(width.saturating_sub(o)));
        // h[i][r][q]: the points along columns (q) and rows (r) of patch depth i
        let mut h = [[[zero; 4]; 4]; 3];
        for i in 0..3 {
            let mut col = [[zero; 4]; 3];
            for j in 0..3 {
                if let Some(l) = lines[i][j] {
                    let [a_lo, a_hi, b_lo, b_hi] =
                        [0, 1, 2, 3].map(|k| _mm512_maskz_loadu_ps(masks[k], l.as_ptr().wrapping_add(offs[k])));
                    let ((d0, d1), (d2, _)) = (split_even_odd(a_lo, a_hi), split_even_odd(b_lo, b_hi));
                    col[j] = points(d0, d1, d2);
                }
            }
            for q in 0..4 {
                let r = points(col[0][q], col[1][q], col[2][q]);
                for (rr, v) in r.into_iter().enumerate() {
                    h[i][rr][q] = v;
                }
            }
        }
        let m = mask(tw_n - t);
        for r in 0..4 {
            for q in 0..4 {
                for (s, v) in points(h[0][r][q], h[1][r][q], h[2][r][q]).into_iter().enumerate() {
                    _mm512_mask_storeu_ps(dst.add(((s * 4 + r) * 4 + q) * stride + t), m, v);
                }
            }
        }
        t += 16;
    }
}

/// A tile's four outputs along one axis from its five products: `(P3, P0 + P1, P4, P1 +
/// P2)`, or `P1 - P2` last in the broken variant.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn outputs(p: [__m512; 5], broken: bool) -> [__m512; 4] {
    let last = if broken { _mm512_sub_ps(p[1], p[2]) } else { _mm512_add_ps(p[1], p[2]) };
    [p[3], _mm512_add_ps(p[0], p[1]), p[4], last]
}

/// The output transform of one row of `tw_n` tiles of one channel of `dx`: product `p` of
/// tile t at `src[p stride + t]`; `dx`'s line at depth `4 td + a`, row `4 th + c` of the
/// tile row to `out[a][c]` (null past `dx`'s end), `iw_n` values. Per 16 tiles: the
/// outputs along depth and rows column product by column product (each product loaded
/// once; the 16 lines' five column values kept on the stack), then along columns line by
/// line, the four outputs of each tile interleaved into 64 consecutive values by two
/// rounds of permutes.
///
/// # Safety
/// AVX-512F is available; `src` is valid for reads at `p stride + t`, `p < 125`,
/// `t < tw_n`; every non-null `out[a][c]` is valid for `iw_n` writes that no other thread
/// makes; `iw_n <= 4 tw_n`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn output_row(src: *const f32, stride: usize, tw_n: usize, iw_n: usize, broken: bool, out: &[[*mut f32; 4]; 4]) {
    let lo = _mm512_setr_epi32(0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23);
    let hi = _mm512_setr_epi32(8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31);
    let zero = _mm512_setzero_ps();
    let mut t = 0;
    while t < tw_n {
        let m = mask(tw_n - t);
        // cols[a][c][pw]: line (a, c)'s value of column product pw
        let mut cols = [[[zero; 5]; 4]; 4];
        for pw in 0..5 {
            // z[a][ph]: along depth
            let mut z = [[zero; 5]; 4];
            for ph in 0..5 {
                let p: [__m512; 5] =
                    std::array::from_fn(|pd| _mm512_maskz_loadu_ps(m, src.add(((pd * 5 + ph) * 5 + pw) * stride + t)));
                for (a, v) in outputs(p, broken).into_iter().enumerate() {
                    z[a][ph] = v;
                }
            }
            for a in 0..4 {
                for (c, v) in outputs(z[a], broken).into_iter().enumerate() {
                    cols[a][c][pw] = v;
                }
            }
        }
        for (a, oa) in out.iter().enumerate() {
            for (c, &o) in oa.iter().enumerate() {
                if o.is_null() {
                    continue;
                }
                let y = outputs(cols[a][c], broken);
                // columns 4l, 4l + 2 (even) and 4l + 1, 4l + 3 (odd), then all 64 in order
                let (e_lo, e_hi) = (_mm512_permutex2var_ps(y[0], lo, y[2]), _mm512_permutex2var_ps(y[0], hi, y[2]));
                let (o_lo, o_hi) = (_mm512_permutex2var_ps(y[1], lo, y[3]), _mm512_permutex2var_ps(y[1], hi, y[3]));
                let vals = [
                    _mm512_permutex2var_ps(e_lo, lo, o_lo),
                    _mm512_permutex2var_ps(e_lo, hi, o_lo),
                    _mm512_permutex2var_ps(e_hi, lo, o_hi),
                    _mm512_permutex2var_ps(e_hi, hi, o_hi),
                ];
                let left = iw_n - 4 * t;
                for (k, v) in vals.into_iter().enumerate() {
                    _mm512_mask_storeu_ps(o.wrapping_add(4 * t + 16 * k), mask(left.saturating_sub(16 * k)), v);
                }
            }
        }
        t += 16;
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    /// The per-axis algorithm against the direct sum, on every pattern of `dy` and taps.
    #[test]
    fn one_axis_matches_the_direct_sum() {
        let (d, w) = ([0.7f32, -1.3, 2.1], [0.5f32, -0.25, 1.5]);
        let a = [d[0] - d[1], d[1], d[2] - d[1], d[0]];
        let u = weight_points(w[0], w[1], w[2]);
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

    #[test]
    fn products_cover_every_index_once_by_weight_point() {
        let ps = products();
        let mut seen: Vec<usize> = ps.iter().map(|p| p.0).collect();
        seen.sort_unstable();
        assert_eq!(seen, (0..125).collect::<Vec<_>>());
        assert!(ps.windows(2).all(|w| w[0].2 <= w[1].2));
        assert!(ps.iter().all(|&(_, v, u)| v < 64 && u < 64));
    }
}
