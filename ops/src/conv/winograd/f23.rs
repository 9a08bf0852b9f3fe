//! F(2, 3) on every axis as a [`Scheme`]: F(2x2x2, 3x3x3) for 3x3x3 kernels and
//! F(2x2, 3x3) for 1x3x3 ones; the input transform (the forward's and the weight
//! gradient's), the output transform and the output gradient's, 16 tiles of a row at once.

use std::mem::MaybeUninit;

use super::scheme::{RowGrad, RowPoints, Scheme, Tiling};
use super::transforms::{a4, at, bt, line_masks, line_phases, weight_transform, G};
use crate::conv::geometry::Geom;
use crate::conv::simd::{self, Isa, Kernel};

/// Tiles per chunk of the 3-D forward (and so of the input gradient): no sum crosses
/// tiles, so any size gives the same bits, and smaller chunks keep `V` and `M` nearer the
/// core. Measured (min of 20, same process) on 3-D 3x3x3 maps against 128 tiles: 32
/// channels at 48x32x64 11.6 against 13.1 ms, 64 at 24x16x32 5.0 against 6.0 ms, 128 at
/// 12x8x16 3.75 against 4.4 ms (16 tiles: slower again, the tile kernel's blocks go
/// half empty).
const F23_CHUNK_TILES: usize = 32;

/// Tiles per chunk of the weight gradient, about: its dot kernel sums each chunk across
/// its lanes at the end (the longer the chunk, the less that costs), and a chunk's `V`
/// and `D` (64 x channels x tiles each) should stay in L2 (64, 128 and 256 measured within
/// a few per cent of each other, 32 and 512 slower).
const F23_GRAD_CHUNK_TILES: usize = 128;

/// F(2, 3) on every axis with `AD` points along depth: F(2x2x2, 3x3x3) (`AD` 4, 64 points
/// per tile of 2x2x2 outputs) or, for a kernel of depth 1, F(2x2, 3x3) in the plane (`AD`
/// 1, 16 points per 2x2 tile).
pub(super) struct F23<const AD: usize>;

impl<const AD: usize> Scheme for F23<AD> {
    const NP: usize = AD * 16;
    const TILE: [usize; 3] = [if AD == 4 { 2 } else { 1 }, 2, 2];
    const CHUNK_TILES: usize = F23_CHUNK_TILES;
    const GRAD_CHUNK_TILES: usize = F23_GRAD_CHUNK_TILES;
    const GM: &'static [[f32; 3]] = &G;
    fn weights(w: &[f32], cin: usize, cout: usize) -> Vec<f32> {
        weight_transform::<AD>(w, cin, cout, &G)
    }
    fn input(g: &Geom, tl: &Tiling, x: &[f32], rows: std::ops::Range<usize>, v: &mut [f32], vs: usize) {
        input_chunk::<AD>(g, tl, x, rows, v, vs)
    }
    unsafe fn output(g: &Geom, tl: &Tiling, y: *mut f32, r: &RowPoints) {
        let out = out_lines(g, tl, y, g.cout, tl.tile_row(r.row), r.co);
        let (src, stride, bias, broken, stream, relu) = (r.src, r.ms, r.bias, r.broken, r.stream, r.relu);
        simd::run(OutputRow::<AD> { src, stride, tw_n: tl.tw, ow_n: g.out[2], bias, broken, stream, relu, out: &out })
    }
    unsafe fn grad_output(g: &Geom, tl: &Tiling, dy: *const f32, r: &RowGrad) {
        let lines = out_lines(g, tl, dy.cast_mut(), g.cout, tl.tile_row(r.row), r.co);
        let (tw, ow_n, broken, dst, stride) = (tl.tw, g.out[2], r.broken, r.dst, r.stride);
        simd::run(GradRow::<AD> { lines: &lines, tw, ow_n, broken, dst, stride })
    }
}

/// The input transform of the rows `rows` of a chunk into `v` (point p, channel ci, tile t
/// at `v[p vs + ci t_n + t]`, `t_n` the chunk's tiles).
fn input_chunk<const AD: usize>(
    g: &Geom,
    tl: &Tiling,
    x: &[f32],
    rows: std::ops::Range<usize>,
    v: &mut [f32],
    vs: usize,
) {
    let np = AD * 16;
    let [dn, hn, wn] = g.inp;
    let plane = dn * hn * wn;
    let t_n = rows.len() * tl.tw;
    // channel by channel, so that consecutive rows read overlapping input lines
    for ci in 0..g.cin {
        for row in rows.clone() {
            let (b, td, th) = tl.tile_row(row);
            let xc = &x[(b * g.cin + ci) * plane..][..plane];
            // input line (i, j) of the tile row: depth td md + i, row 2 th + j, both
            // shifted by the padding; None in the padding
            let mut lines = [[None; 4]; 4];
            for (i, li) in lines.iter_mut().enumerate().take(AD) {
                for (j, l) in li.iter_mut().enumerate() {
                    let d = (td * tl.md + i).checked_sub(g.pad[0]).filter(|&d| d < dn);
                    let h = (th * 2 + j).checked_sub(g.pad[1]).filter(|&h| h < hn);
                    *l = d.zip(h).map(|(d, h)| &xc[(d * hn + h) * wn..][..wn]);
                }
            }
            let dst = &mut v[ci * t_n + (row - rows.start) * tl.tw..];
            assert!(dst.len() > (np - 1) * vs + tl.tw - 1);
            // SAFETY: AVX-512 or AVX2 is available (`plan.rs`); point p's tw values go to
            // dst[p vs..], inside dst (asserted)
            unsafe {
                simd::run(InputRow::<AD> {
                    lines: &lines,
                    pad: g.pad[2],
                    tw_n: tl.tw,
                    dst: dst.as_mut_ptr(),
                    stride: vs,
                })
            };
        }
    }
}

/// Output line (depth a, row c) of tile row (b, td, th) of channel `ch` in a `[B, C, out]`
/// buffer at `base`, or null where it falls outside the output.
fn out_lines<T>(
    g: &Geom,
    tl: &Tiling,
    base: *mut T,
    c_n: usize,
    (b, td, th): (usize, usize, usize),
    ch: usize,
) -> [[*mut T; 2]; 2] {
    let [od_n, oh_n, ow_n] = g.out;
    let mut out = [[std::ptr::null_mut(); 2]; 2];
    for (a, oa) in out.iter_mut().enumerate().take(tl.md) {
        for (cc, o) in oa.iter_mut().enumerate() {
            let (od, oh) = (td * tl.md + a, th * 2 + cc);
            if od < od_n && oh < oh_n {
                *o = base.wrapping_add(((b * c_n + ch) * od_n + od) * oh_n * ow_n + oh * ow_n);
            }
        }
    }
    out
}

/// The input transform of one row of `tw_n` tiles of one channel: point `p` of tile t to
/// `dst[p stride + t]`. `lines[i][j]` is the input line under patch depth i and row j
/// (None in the padding); tile t's window starts at column `2t - pad` of it, and columns
/// outside the line are padding too. Per 16 tiles: each line's 34 values split into even
/// and odd columns `e`, `o` (tile t's window is `e[t], o[t], e[t+1], o[t+1]`), `B^T` along
/// columns, rows and depth in registers, 64 (16) stores.
///
/// Safety ([`simd::run`]): `dst` is valid for writes at `p stride + t`, `p < 16 AD`,
/// `t < tw_n`.
struct InputRow<'a, const AD: usize> {
    lines: &'a [[Option<&'a [f32]>; 4]; 4],
    pad: usize,
    tw_n: usize,
    dst: *mut f32,
    stride: usize,
}

impl<const AD: usize> Kernel for InputRow<'_, AD> {
    type Out = ();
    #[inline(always)]
    unsafe fn run<I: Isa>(self) {
        let InputRow { lines, pad, tw_n, dst, stride } = self;
        // every line has the input's width: the lanes of 16 values from column c that lie
        // inside it, the same for all lines of a group
        let width = lines.iter().flatten().flatten().next().map_or(0, |l| l.len()) as isize;
        let zero = I::zero();
        let mut t = 0;
        while t < tw_n {
            let c = 2 * t as isize - pad as isize;
            let offs = [c, c + 16, c + 2, c + 18];
            let masks = line_masks::<I, 4>(&offs, width);
            // h[16 i + 4 r + q]: B^T along columns (q) and rows (r) of patch depth i, each
            // written before it is read (zeroing 64 vectors cost a memset a call: 13% of
            // the 2-D convolutions' time on AVX2)
            let mut h = [const { MaybeUninit::<I::V>::uninit() }; 64];
            for i in 0..AD {
                let mut col = [const { MaybeUninit::<[I::V; 4]>::uninit() }; 4];
                for (j, col) in col.iter_mut().enumerate() {
                    col.write(match lines[i][j] {
                        Some(l) => bt::<I>(line_phases::<I>(l.as_ptr(), offs, &masks)),
                        None => [zero; 4],
                    });
                }
                // SAFETY: all four written above
                let col = simd::assume_init(col);
                for q in 0..4 {
                    let r = bt::<I>([col[0][q], col[1][q], col[2][q], col[3][q]]);
                    for (rr, v) in r.into_iter().enumerate() {
                        h[16 * i + 4 * rr + q].write(v);
                    }
                }
            }
            let m = I::mask(simd::first(tw_n - t));
            for r in 0..4 {
                for q in 0..4 {
                    let rq = r * 4 + q;
                    if AD == 1 {
                        I::store_m(dst.add(rq * stride + t), m, h[rq].assume_init());
                    } else {
                        let d = [
                            h[rq].assume_init(),
                            h[16 + rq].assume_init(),
                            h[32 + rq].assume_init(),
                            h[48 + rq].assume_init(),
                        ];
                        let s = bt::<I>(d);
                        for (si, v) in s.into_iter().enumerate() {
                            I::store_m(dst.add((si * 16 + rq) * stride + t), m, v);
                        }
                    }
                }
            }
            t += 16;
        }
    }
}

/// The output transform of F(2x2x2, 3x3x3) for one row of `tw_n` tiles of one output
/// channel: point `p` of tile t at `src[p stride + t]`; output line (depth a, row c) of
/// the row to `out[a][c]` (null where it falls outside the output), `ow_n` values with
/// `bias` added. Per 16 tiles: `A^T` along depth, rows and columns in registers, each
/// tile's two column outputs interleaved by one permute per 16.
///
/// Safety ([`simd::run`]): `src` is valid for reads at `p stride + t`, `p < 64`,
/// `t < tw_n`; every non-null `out[a][c]` is valid for `ow_n` writes that no other thread
/// makes; `ow_n <= 2 tw_n`.
struct OutputRow<'a, const AD: usize> {
    src: *const f32,
    stride: usize,
    tw_n: usize,
    ow_n: usize,
    bias: f32,
    broken: bool,
    stream: simd::Stream,
    relu: bool,
    out: &'a [[*mut f32; 2]; 2],
}

impl<const AD: usize> Kernel for OutputRow<'_, AD> {
    type Out = ();
    #[inline(always)]
    unsafe fn run<I: Isa>(self) {
        let OutputRow { src, stride, tw_n, ow_n, bias, broken, stream, relu, out } = self;
        let md = if AD == 4 { 2 } else { 1 };
        let (b, s3) = (I::splat(bias), I::splat(if broken { -1.0 } else { 1.0 }));
        let zero = I::zero();
        let mut t = 0;
        while t < tw_n {
            let m = I::mask(simd::first(tw_n - t));
            let load = |p: usize| I::load_m(m, src.add(p * stride + t));
            // z[16 a + 4 r + q]: A^T along depth, each written before it is read
            let mut z = [const { MaybeUninit::<I::V>::uninit() }; 32];
            for rq in 0..16 {
                if AD == 1 {
                    z[rq].write(load(rq));
                } else {
                    let [a0, a1] = at::<I>([load(rq), load(16 + rq), load(32 + rq), load(48 + rq)], s3);
                    z[rq].write(a0);
                    z[16 + rq].write(a1);
                }
            }
            let left = ow_n - 2 * t;
            let (m_lo, m_hi) = (I::mask(simd::first(left)), I::mask(simd::first(left.saturating_sub(16))));
            for a in 0..md {
                // A^T along rows, then columns
                let za = |r: usize, q: usize| z[16 * a + 4 * r + q].assume_init();
                let mut hc = [[zero; 4]; 2];
                for q in 0..4 {
                    let [c0, c1] = at::<I>([za(0, q), za(1, q), za(2, q), za(3, q)], s3);
                    (hc[0][q], hc[1][q]) = (c0, c1);
                }
                for (c, h) in hc.iter().enumerate() {
                    let o = out[a][c];
                    if o.is_null() {
                        continue;
                    }
                    let [v0, v1] = at::<I>(*h, s3);
                    let (mut v0, mut v1) = (I::add(v0, b), I::add(v1, b));
                    if relu {
                        (v0, v1) = (I::relu(v0), I::relu(v1));
                    }
                    let [lo, hi] = I::zip(v0, v1);
                    simd::store_out::<I>(o.add(2 * t), m_lo, left >= 16, lo, stream);
                    simd::store_out::<I>(o.wrapping_add(2 * t + 16), m_hi, left >= 32, hi, stream);
                }
            }
            t += 16;
        }
    }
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
