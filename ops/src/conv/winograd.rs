//! Winograd convolution for f32: F(2x2x2, 3x3x3) for a stride-1 3x3x3 kernel and
//! F(2x2, 3x3) for a 2-D 3x3 one (a 1x3x3 kernel, see `geometry.rs`).
//!
//! Along an axis of kernel 3, F(2, 3) computes two outputs of a 4-long input tile `d` as
//! `A^T [(G g) .* (B^T d)]` with
//! ```text
//! B^T = [1  0 -1  0]    G = [1    0   0 ]    A^T = [1 1  1  0]
//!       [0  1  1  0]        [1/2 1/2 1/2]          [0 1 -1 -1]
//!       [0 -1  1  0]        [1/2 -1/2 1/2]
//!       [0  1  0 -1]        [0    0   1 ]
//! ```
//! and the 3-D transform is that product on every axis (Lavin and Gray, "Fast Algorithms
//! for Convolutional Neural Networks", 2016). Per 2x2x2 output tile and channel pair it
//! takes 64 multiplies where the direct convolution takes 216 (3.4x fewer; 2.25x in 2-D):
//! - the weight, once: `U[p, ci, co]`, the 64 (16 in 2-D) transformed points `p` of
//!   `w[co, ci]`;
//! - per chunk of tiles: the input transform `V[p, ci, t]`, then for every point one GEMM
//!   `M[p, co, t] = sum_ci U[p, ci, co] V[p, ci, t]` on the tile kernel (`kernel.rs`, the
//!   rows of `V[p]` are its right operand as they lie), then the output transform of `M`.
//!
//! Tiles are grouped by rows (image, tile depth, tile row) of whole tile lines. The
//! transforms take 16 tiles of a row at once, one AVX-512 lane each, with the whole
//! 4x4x4 patch in registers: the input is read where it lies (masked loads supply the
//! zero padding, one permute splits a line's even and odd columns), and the outputs are
//! written straight into `y`. Each row belongs to one chunk, so every output is written
//! once and sums in a fixed order whatever the threads. f64 keeps the direct convolution,
//! so its parity stays exact; f32 differs from it by rounding only (the transforms'
//! coefficients are 0, +-1/2 and +-1).

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;
use std::cell::Cell;

use super::geometry::Geom;
#[cfg(target_arch = "x86_64")]
use crate::parallel::{for_groups, SharedMut};

/// Tiles per chunk, about: large enough for the tile kernel's 32-wide blocks, small
/// enough that a chunk's `V` and `M` (64 x channels x tiles each) stay in L2.
const CHUNK_TILES: usize = 128;

thread_local! {
    static ENABLED: Cell<bool> = const { Cell::new(true) };
    static BROKEN: Cell<bool> = const { Cell::new(false) };
}

/// Turns Winograd on (the default) or off for convolutions called from this thread; off,
/// they take the direct kernel. For benchmarks and tests.
pub fn set_enabled(on: bool) {
    ENABLED.with(|e| e.set(on));
}

/// A deliberately wrong output transform (one sign of `A^T` flipped) for convolutions
/// called from this thread: the tests use it to show that their comparison catches a
/// broken kernel. Never set outside tests.
#[doc(hidden)]
pub fn set_broken(on: bool) {
    BROKEN.with(|e| e.set(on));
}

/// Whether `g`, in f32, runs here: enabled, the tile kernel available (AVX-512, so
/// x86-64 only), stride 1, dilation 1 and a kernel of 3x3x3 or 1x3x3.
pub fn applies(g: &Geom) -> bool {
    cfg!(target_arch = "x86_64")
        && ENABLED.with(|e| e.get())
        && super::kernel::enabled()
        && g.stride == [1; 3]
        && g.dil == [1; 3]
        && (g.k == [3, 3, 3] || g.k == [1, 3, 3])
}

/// Tiles along an axis of output size `out` and kernel `k`, and outputs per tile.
#[cfg(target_arch = "x86_64")]
fn axis(out: usize, k: usize) -> (usize, usize) {
    if k == 3 {
        (out.div_ceil(2), 2)
    } else {
        (out, 1)
    }
}

/// `y [B, cout, out] = conv(x [B, cin, inp], w [cout, cin, k]) + bias` for a geometry
/// that [`applies`].
#[cfg(target_arch = "x86_64")]
pub fn forward(g: &Geom, batch: usize, x: &[f32], w: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    assert!(applies(g), "winograd::forward on {g:?}");
    assert!(x.len() == batch * g.cin * g.pin() && w.len() == g.cout * g.ck() && bias.is_none_or(|b| b.len() == g.cout));
    if g.k[0] == 3 {
        run::<4>(g, batch, x, w, bias)
    } else {
        run::<1>(g, batch, x, w, bias)
    }
}

/// The transform with `AD` input points along depth (4 for F(2, 3), 1 for a kernel of 1).
#[cfg(target_arch = "x86_64")]
fn run<const AD: usize>(g: &Geom, batch: usize, x: &[f32], w: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    let np = AD * 16;
    let (cin, cout) = (g.cin, g.cout);
    let [od_n, oh_n, ow_n] = g.out;
    let [dn, hn, wn] = g.inp;
    let (td_n, md) = axis(od_n, g.k[0]);
    let (th_n, _) = axis(oh_n, 3);
    let (tw_n, _) = axis(ow_n, 3);
    let u = weight_transform::<AD>(w, cin, cout);
    let rows = batch * td_n * th_n;
    let rows_per_chunk = (CHUNK_TILES / tw_n).max(1);
    let chunks = rows.div_ceil(rows_per_chunk);
    let n = batch * cout * g.pout();
    // uninitialised: the output transform writes every element
    let mut y: Vec<f32> = Vec::with_capacity(n);
    let yp = SharedMut(y.as_mut_ptr());
    let broken = BROKEN.with(|b| b.get());
    let plane = dn * hn * wn;
    for_groups(chunks, |_, range| {
        let tmax = rows_per_chunk * tw_n;
        // a point's block of V or M a little longer than its rows: blocks of a power of
        // two bytes would put all 64 points' lines of a tile row in one L1 set
        let (vs, ms) = (cin * tmax + 16, cout * tmax + 16);
        let mut v = vec![0f32; np * vs];
        let mut m = vec![0f32; np * ms];
        let (mut offs, mut offs_t) = (Vec::new(), 0);
        for c in range {
            let (r0, r1) = (c * rows_per_chunk, ((c + 1) * rows_per_chunk).min(rows));
            let t = (r1 - r0) * tw_n;
            let tile_row = |row: usize| (row / (td_n * th_n), (row / th_n) % td_n, row % th_n);
            // channel by channel, so that consecutive rows read overlapping input lines
            for ci in 0..cin {
                for row in r0..r1 {
                    let (b, td, th) = tile_row(row);
                    let xc = &x[(b * cin + ci) * plane..][..plane];
                    // input line (i, j) of the tile row: depth td md + i, row 2 th + j,
                    // both shifted by the padding; None in the padding
                    let mut lines = [[None; 4]; 4];
                    for (i, li) in lines.iter_mut().enumerate().take(AD) {
                        for (j, l) in li.iter_mut().enumerate() {
                            let d = (td * md + i).checked_sub(g.pad[0]).filter(|&d| d < dn);
                            let h = (th * 2 + j).checked_sub(g.pad[1]).filter(|&h| h < hn);
                            *l = d.zip(h).map(|(d, h)| &xc[(d * hn + h) * wn..][..wn]);
                        }
                    }
                    let dst = &mut v[ci * t + (row - r0) * tw_n..];
                    assert!(dst.len() > (np - 1) * vs + tw_n - 1);
                    // SAFETY: AVX-512F is available (`applies`); point p's tw_n values go
                    // to dst[p vs..], inside dst (asserted)
                    unsafe { input_row::<AD>(&lines, g.pad[2], tw_n, dst.as_mut_ptr(), vs) };
                }
            }
            if offs_t != t {
                (offs, offs_t) = (super::kernel::strided_rows(cin, t), t);
            }
            for p in 0..np {
                // SAFETY: the kernel is available (`applies`); V[p] holds cin rows of t
                // tiles, U[p] cin x cout weights, M[p] cout rows of t, all this group's own
                unsafe {
                    let up = &u[p * cin * cout..(p + 1) * cin * cout];
                    super::kernel::tile_gemm(
                        t,
                        v[p * vs..].as_ptr(),
                        &offs,
                        cout,
                        up,
                        None,
                        m[p * ms..].as_mut_ptr(),
                        t,
                    );
                }
            }
            for row in r0..r1 {
                let (b, td, th) = tile_row(row);
                for co in 0..cout {
                    let mut out = [[std::ptr::null_mut(); 2]; 2];
                    for (a, oa) in out.iter_mut().enumerate().take(md) {
                        for (cc, o) in oa.iter_mut().enumerate() {
                            let (od, oh) = (td * md + a, th * 2 + cc);
                            if od < od_n && oh < oh_n {
                                // SAFETY: line (b, co, od, oh) of W' lies inside y
                                *o = unsafe { yp.get().add(((b * cout + co) * od_n + od) * oh_n * ow_n + oh * ow_n) };
                            }
                        }
                    }
                    let src = &m[co * t + (row - r0) * tw_n..];
                    assert!(src.len() > (np - 1) * ms + tw_n - 1);
                    let bv = bias.map_or(0.0, |b| b[co]);
                    // SAFETY: AVX-512F is available; reads inside src (asserted); the
                    // output lines lie in tile row (b, td, th), which only this chunk
                    // holds, and W' <= 2 tw_n
                    unsafe { output_row::<AD>(src.as_ptr(), ms, tw_n, ow_n, bv, broken, &out) };
                }
            }
        }
    });
    // SAFETY: the tiles cover every (image, channel, position) of the output
    unsafe { y.set_len(n) };
    y
}

/// `U[p, ci, co]`: `w[co, ci]` (3x3x3, or 1x3x3 when `AD` is 1) transformed by `G` on
/// each axis of kernel 3, one axis at a time. In parallel over input channels; each
/// first gathers its taps as `[tap][co]`, so that every stage runs over contiguous output
/// channels and the last writes `U`'s rows directly.
#[cfg(target_arch = "x86_64")]
fn weight_transform<const AD: usize>(w: &[f32], cin: usize, cout: usize) -> Vec<f32> {
    let kd_n = if AD == 4 { 3 } else { 1 };
    let kvol = kd_n * 9;
    let mut u = vec![0f32; AD * 16 * cin * cout];
    let up = SharedMut(u.as_mut_ptr());
    for_groups(cin, |_, cis| {
        let mut taps = vec![0f32; kvol * cout];
        let mut cols = vec![0f32; kd_n * 12 * cout];
        let mut rows = vec![0f32; kd_n * 16 * cout];
        for ci in cis {
            for co in 0..cout {
                for t in 0..kvol {
                    taps[t * cout + co] = w[(co * cin + ci) * kvol + t];
                }
            }
            // columns: (kd, kh, kw) -> (kd, kh, q); rows: (kd, kh, q) -> (kd, r, q)
            for kdh in 0..kd_n * 3 {
                g_rows(&taps[kdh * 3 * cout..][..3 * cout], 1, &mut cols[kdh * 4 * cout..][..4 * cout], 1, cout);
            }
            for kd in 0..kd_n {
                for q in 0..4 {
                    g_rows(&cols[(kd * 12 + q) * cout..], 4, &mut rows[(kd * 16 + q) * cout..], 4, cout);
                }
            }
            for rq in 0..16 {
                for s in 0..AD {
                    // SAFETY: row (p, ci) of U, inside it; input channel ci is this group's
                    let dst = unsafe {
                        std::slice::from_raw_parts_mut(up.get().add(((s * 16 + rq) * cin + ci) * cout), cout)
                    };
                    if AD == 1 {
                        dst.copy_from_slice(&rows[rq * cout..][..cout]);
                    } else {
                        let l = |kd: usize| &rows[(kd * 16 + rq) * cout..][..cout];
                        let g = G[s];
                        for (o, ((a, b), c)) in dst.iter_mut().zip(l(0).iter().zip(l(1)).zip(l(2))) {
                            *o = g[0] * a + g[1] * b + g[2] * c;
                        }
                    }
                }
            }
        }
    });
    u
}

/// `G` of F(2, 3): four points from three taps.
const G: [[f32; 3]; 4] = [[1.0, 0.0, 0.0], [0.5, 0.5, 0.5], [0.5, -0.5, 0.5], [0.0, 0.0, 1.0]];

/// `G` along one axis over lines of `n` output channels: input lines `k step` (k < 3) of
/// `src` to output lines `r step` (r < 4) of `dst`.
#[cfg(target_arch = "x86_64")]
fn g_rows(src: &[f32], step: usize, dst: &mut [f32], dstep: usize, n: usize) {
    let l = |k: usize| &src[k * step * n..][..n];
    let (a, b, c) = (l(0), l(1), l(2));
    for (r, g) in G.iter().enumerate() {
        let o = &mut dst[r * dstep * n..][..n];
        for i in 0..n {
            o[i] = g[0] * a[i] + g[1] * b[i] + g[2] * c[i];
        }
    }
}

/// `B^T` of four vectors: `(d0 - d2, d1 + d2, d2 - d1, d1 - d3)`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn bt(d: [__m512; 4]) -> [__m512; 4] {
    [_mm512_sub_ps(d[0], d[2]), _mm512_add_ps(d[1], d[2]), _mm512_sub_ps(d[2], d[1]), _mm512_sub_ps(d[1], d[3])]
}

/// `A^T` of four vectors: `(m0 + m1 + m2, m1 - m2 - s3 m3)`; `s3` is 1 (-1 in the broken
/// variant).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn at(m: [__m512; 4], s3: __m512) -> [__m512; 2] {
    [_mm512_add_ps(_mm512_add_ps(m[0], m[1]), m[2]), _mm512_fnmadd_ps(s3, m[3], _mm512_sub_ps(m[1], m[2]))]
}

/// The first `min(k, 16)` lanes.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn mask(k: usize) -> u16 {
    let k = k.min(16) as u32;
    ((1u32 << k) - 1) as u16
}

/// The input transform of one row of `tw_n` tiles of one channel: point `p` of tile t to
/// `dst[p stride + t]`. `lines[i][j]` is the input line under patch depth i and row j
/// (None in the padding); tile t's window starts at column `2t - pad` of it, and columns
/// outside the line are padding too. Per 16 tiles: each line's 34 values split into even
/// and odd columns `e`, `o` (tile t's window is `e[t], o[t], e[t+1], o[t+1]`), `B^T` along
/// columns, rows and depth in registers, 64 (16) stores.
///
/// # Safety
/// AVX-512F is available; `dst` is valid for writes at `p stride + t`, `p < 16 AD`,
/// `t < tw_n`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn input_row<const AD: usize>(
    lines: &[[Option<&[f32]>; 4]; 4],
    pad: usize,
    tw_n: usize,
    dst: *mut f32,
    stride: usize,
) {
    let even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    let odd = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
    // 16 values of `line` from column c, zero where c + lane lies outside it
    // every line has the input's width: the lanes of 16 values from column c that lie
    // inside it, the same for all lines of a group
    let width = lines.iter().flatten().flatten().next().map_or(0, |l| l.len()) as isize;
    let lanes = |c: isize| {
        let (lo, hi) = ((-c).clamp(0, 16), (width - c).clamp(0, 16));
        if hi > lo {
            (((1u32 << hi) - 1) & !((1u32 << lo) - 1)) as u16
        } else {
            0
        }
    };
    let zero = _mm512_setzero_ps();
    let mut t = 0;
    while t < tw_n {
        let c = 2 * t as isize - pad as isize;
        let offs = [c, c + 16, c + 2, c + 18];
        let masks = offs.map(lanes);
        // h[i][r][q]: B^T along columns (q) and rows (r) of patch depth i
        let mut h = [[[zero; 4]; 4]; 4];
        for i in 0..AD {
            let mut col = [[zero; 4]; 4];
            for j in 0..4 {
                if let Some(l) = lines[i][j] {
                    let [a_lo, a_hi, b_lo, b_hi] =
                        [0, 1, 2, 3].map(|k| _mm512_maskz_loadu_ps(masks[k], l.as_ptr().wrapping_offset(offs[k])));
                    let (e0, o0) = (_mm512_permutex2var_ps(a_lo, even, a_hi), _mm512_permutex2var_ps(a_lo, odd, a_hi));
                    let (e1, o1) = (_mm512_permutex2var_ps(b_lo, even, b_hi), _mm512_permutex2var_ps(b_lo, odd, b_hi));
                    col[j] = bt([e0, o0, e1, o1]);
                }
            }
            for q in 0..4 {
                let r = bt([col[0][q], col[1][q], col[2][q], col[3][q]]);
                for (rr, v) in r.into_iter().enumerate() {
                    h[i][rr][q] = v;
                }
            }
        }
        let m = mask(tw_n - t);
        for r in 0..4 {
            for q in 0..4 {
                let rq = r * 4 + q;
                if AD == 1 {
                    _mm512_mask_storeu_ps(dst.add(rq * stride + t), m, h[0][r][q]);
                } else {
                    let s = bt([h[0][r][q], h[1][r][q], h[2][r][q], h[3][r][q]]);
                    for (si, v) in s.into_iter().enumerate() {
                        _mm512_mask_storeu_ps(dst.add((si * 16 + rq) * stride + t), m, v);
                    }
                }
            }
        }
        t += 16;
    }
}

/// The output transform of one row of `tw_n` tiles of one output channel: point `p` of
/// tile t at `src[p stride + t]`; output line (depth a, row c) of the row to `out[a][c]`
/// (null where it falls outside the output), `ow_n` values with `bias` added. Per 16
/// tiles: `A^T` along depth, rows and columns in registers, each tile's two column
/// outputs interleaved by one permute per 16.
///
/// # Safety
/// AVX-512F is available; `src` is valid for reads at `p stride + t`, `p < 16 AD`,
/// `t < tw_n`; every non-null `out[a][c]` is valid for `ow_n` writes that no other thread
/// makes; `ow_n <= 2 tw_n`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn output_row<const AD: usize>(
    src: *const f32,
    stride: usize,
    tw_n: usize,
    ow_n: usize,
    bias: f32,
    broken: bool,
    out: &[[*mut f32; 2]; 2],
) {
    let lo_idx = _mm512_setr_epi32(0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23);
    let hi_idx = _mm512_setr_epi32(8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31);
    let (b, s3) = (_mm512_set1_ps(bias), _mm512_set1_ps(if broken { -1.0 } else { 1.0 }));
    let zero = _mm512_setzero_ps();
    let md = if AD == 4 { 2 } else { 1 };
    let mut t = 0;
    while t < tw_n {
        let m = mask(tw_n - t);
        let load = |p: usize| _mm512_maskz_loadu_ps(m, src.add(p * stride + t));
        // z[a][r][q]: A^T along depth
        let mut z = [[[zero; 4]; 4]; 2];
        for r in 0..4 {
            for q in 0..4 {
                let rq = r * 4 + q;
                if AD == 1 {
                    z[0][r][q] = load(rq);
                } else {
                    let [a0, a1] = at([load(rq), load(16 + rq), load(32 + rq), load(48 + rq)], s3);
                    (z[0][r][q], z[1][r][q]) = (a0, a1);
                }
            }
        }
        for (a, za) in z.iter().enumerate().take(md) {
            // A^T along rows, then columns
            let mut hc = [[zero; 4]; 2];
            for q in 0..4 {
                let [c0, c1] = at([za[0][q], za[1][q], za[2][q], za[3][q]], s3);
                (hc[0][q], hc[1][q]) = (c0, c1);
            }
            for (c, h) in hc.iter().enumerate() {
                let o = out[a][c];
                if o.is_null() {
                    continue;
                }
                let [v0, v1] = at(*h, s3);
                let (v0, v1) = (_mm512_add_ps(v0, b), _mm512_add_ps(v1, b));
                let left = ow_n - 2 * t;
                _mm512_mask_storeu_ps(o.add(2 * t), mask(left), _mm512_permutex2var_ps(v0, lo_idx, v1));
                _mm512_mask_storeu_ps(
                    o.wrapping_add(2 * t + 16),
                    mask(left.saturating_sub(16)),
                    _mm512_permutex2var_ps(v0, hi_idx, v1),
                );
            }
        }
        t += 16;
    }
}
