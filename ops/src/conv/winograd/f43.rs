//! Winograd F(4x4, 3x3) in the plane for the forward of a stride-1 f32 convolution
//! (and so for its input gradient, a forward too): a 1x3x3 kernel (a 2-D 3x3 one, see
//! `geometry.rs`, or a 3-D one of depth 1, each output depth a plane of its own) takes
//! F(4x4, 3x3), a 3x3x3 one F(2, 3) along depth by F(4x4, 3x3): F(2x4x4, 3x3x3).
//!
//! Along an axis, F(4, 3) computes four outputs of a 6-long input tile `d` as
//! `A^T [(G g) .* (B^T d)]` at the points 0, -1, 1, 1/2, -2 and infinity:
//! ```text
//! B^T = [2 -3 -4  3  2  0]   G = [  1/2     0     0  ]   A^T = [1  1  1  1    1  0]
//!       [0  2 -5  1  2  0]       [ -1/6   1/6  -1/6  ]         [0 -1  1 1/2  -2  0]
//!       [0 -2  1  5  2  0]       [  1/6   1/6   1/6  ]         [0  1  1 1/4   4  0]
//!       [0 -2 -1  2  1  0]       [-16/15 -8/15 -4/15 ]         [0 -1  1 1/8  -8  1]
//!       [0  1 -2 -1  2  0]       [ 1/30  -1/15  2/15 ]
//!       [0  2 -3 -4  3  2]       [   0      0    1/2 ]
//! ```
//! (the Cook-Toom construction, each row of `B^T` scaled to integers and its row of `G`
//! inversely). These points, rather than Lavin and Gray's 0, 1, -1, 2, -2, are the ones
//! Barabasz, Anderson, Soodhalter and Gregg ("Error analysis and improving the accuracy of
//! Winograd convolution for deep neural networks", 2020) found most accurate for F(4, 3):
//! on the parity op cases they bring the f32 error of the 2-D forward from 21x PyTorch's
//! direct f32 convolution's to 7.4x (docs/testing.md), at a few more additions in the
//! transforms and the same speed. Depth takes F(2, 3) of `f23.rs`. Per 4x4 output tile and channel pair the plane takes 36
//! multiplies where the direct convolution takes 144 (4x fewer) and F(2x2, 3x3) 64; per
//! 2x4x4 tile F(2x4x4, 3x3x3) takes 144 where the direct one takes 864 and F(2x2x2,
//! 3x3x3) 256. The per-point GEMMs, the bulk of the work, shrink 1.78x against F(2, 3) on
//! every axis, and the transformed input and products per output shrink alike.
//!
//! The rounding is larger than F(2, 3)'s (coefficients up to 5 in `B^T` and 8 in `A^T`
//! against 1), still within the f32 checks against the direct f64 convolution (`tests/`).
//! The weight gradient where the forward takes this scheme is this one transposed
//! (`weight_grad.rs`): this input transform, the output gradient by `A` ([`a6`]), and `G`
//! transposed back to the taps, 1.78x fewer products than on F(2, 3) there too.
//!
//! Tiles are grouped by rows of whole tile lines as in `f23.rs`; the transforms take
//! 16 tiles of a row at once, one vector lane each: the six input columns of every tile
//! come from two runs of 64 values of a line split four ways (two levels of even and odd
//! splits), and the four outputs of every tile are interleaved back by two levels of
//! zips, so the input is read and the output written where they lie.

use std::mem::MaybeUninit;

use super::scheme::{RowGrad, RowPoints, Scheme, Tiling};
use super::transforms::{a4, at, bt, line_masks, weight_transform};
use crate::conv::geometry::Geom;
use crate::conv::simd::{self, Isa, Kernel};

/// `G` of F(4, 3): six points from three taps.
const G43: [[f32; 3]; 6] = [
    [0.5, 0.0, 0.0],
    [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
    [1.0 / 6.0, 1.0 / 6.0, 1.0 / 6.0],
    [-16.0 / 15.0, -8.0 / 15.0, -4.0 / 15.0],
    [1.0 / 30.0, -1.0 / 15.0, 2.0 / 15.0],
    [0.0, 0.0, 0.5],
];

/// Tiles per chunk, about: no sum crosses tiles, so any size gives the same bits. Measured
/// on the 2-D forward (2 threads, alternating in one process, median of 25; 32 to 320
/// channels at 32x64 and 64x128): 16, 32 and 64 tiles within 5% of each other, 8 slower
/// with dilation 2 (its phases' short rows).
const CHUNK_TILES: usize = 32;

/// Tiles per chunk of the weight gradient, about: each has 2.25x F(2, 3)'s points, so
/// fewer tiles than its 128 keep a chunk's `V` and `D` near the core. Measured (forward +
/// weight gradient, 2 threads, alternating processes, min of 5, noisy host): 32 -> 32
/// channels at 48x32x64 22.8 ms at 64 tiles, 26.6 at 128, 40 at 256; 128 -> 128 at 32x64
/// and 192 -> 48 at 128x256 within the noise of each other at 64 and 128.
const GRAD_CHUNK_TILES: usize = 64;

/// Whether every 3x3x3 forward is to take F(2x4x4, 3x3x3) (a test switch, `knobs.rs`).
pub(super) fn f244_forced() -> bool {
    crate::conv::knobs::get().f244_forced
}

/// Whether a 3x3x3 forward takes F(2x4x4, 3x3x3) rather than F(2x2x2, 3x3x3): output lines
/// of 64 or more (16 tiles a row, every lane of the transforms busy) and 512 tiles or more
/// (a guard for its weight transform, 2.25x F(2x2x2)'s, to be spread over enough tiles:
/// every shape measured with lines of 64 had 768 or more and paid; the bound itself was not
/// measured finer). Measured (2 threads, alternating
/// in one process, median of 15; time of F(2x2x2) / time of F(2x4x4)): 32 -> 32 channels
/// at 48x32x64 1.55x, 64 -> 32 1.40x, 64 -> 64 1.41x, 32 -> 1 1.31x, 64 -> 64 at 24x16x64
/// 1.23x; with lines of 32, 64 channels at 24x16x32 1.00x; 128 at 12x8x16 0.73x.
pub(super) fn f244_pays(g: &Geom, batch: usize) -> bool {
    if crate::conv::accuracy() == crate::conv::Accuracy::Accurate {
        return false;
    }
    let tiles = batch * g.out[0].div_ceil(2) * g.out[1].div_ceil(4) * g.out[2].div_ceil(4);
    f244_forced() || (g.out[2] >= 64 && tiles >= 512)
}

/// F(4x4, 3x3) in the plane with `AD` points along depth: 1 for a kernel of depth 1, 4 for
/// F(2, 3) along a depth of 3. `AD 36` points per tile of `md x 4 x 4` outputs (`md` 1 or 2).
pub(super) struct F43<const AD: usize>;

impl<const AD: usize> F43<AD> {
    /// Output depths per tile.
    const MD: usize = if AD == 4 { 2 } else { 1 };
}

impl<const AD: usize> Scheme for F43<AD> {
    const NP: usize = AD * 36;
    const TILE: [usize; 3] = [Self::MD, 4, 4];
    const CHUNK_TILES: usize = CHUNK_TILES;
    const GRAD_CHUNK_TILES: usize = GRAD_CHUNK_TILES;
    const GM: &'static [[f32; 3]] = &G43;
    fn weights(w: &[f32], cin: usize, cout: usize) -> Vec<f32> {
        weight_transform::<AD>(w, cin, cout, &G43)
    }
    fn input(g: &Geom, tl: &Tiling, x: &[f32], rows: std::ops::Range<usize>, v: &mut [f32], vs: usize) {
        let [dn, hn, wn] = g.inp;
        let plane = dn * hn * wn;
        let t_n = rows.len() * tl.tw;
        // channel by channel, so that consecutive rows read overlapping input lines
        for ci in 0..g.cin {
            for row in rows.clone() {
                let (b, td, th) = tl.tile_row(row);
                let xc = &x[(b * g.cin + ci) * plane..][..plane];
                // input line (i, j) of the tile row: depth md td + i, row 4 th + j, both
                // shifted by the padding; None in it
                let mut lines = [[None; 6]; AD];
                for (i, li) in lines.iter_mut().enumerate() {
                    let d = (td * Self::MD + i).checked_sub(g.pad[0]).filter(|&d| d < dn);
                    for (j, l) in li.iter_mut().enumerate() {
                        let h = (th * 4 + j).checked_sub(g.pad[1]).filter(|&h| h < hn);
                        *l = d.zip(h).map(|(d, h)| &xc[(d * hn + h) * wn..][..wn]);
                    }
                }
                let dst = &mut v[ci * t_n + (row - rows.start) * tl.tw..];
                assert!(dst.len() > (Self::NP - 1) * vs + tl.tw - 1);
                // SAFETY: AVX-512 or AVX2 is available (`plan.rs`); point p's tw values go
                // to dst[p vs..], inside dst (asserted)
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
    unsafe fn output(g: &Geom, tl: &Tiling, y: *mut f32, rp: &RowPoints) {
        let out = Self::out_lines(g, tl, y, rp.row, rp.co);
        let (src, stride, bias, broken, stream, relu) = (rp.src, rp.ms, rp.bias, rp.broken, rp.stream, rp.relu);
        simd::run(OutputRow::<AD> { src, stride, tw_n: tl.tw, ow_n: g.out[2], bias, broken, stream, relu, out: &out })
    }
    unsafe fn grad_output(g: &Geom, tl: &Tiling, dy: *const f32, r: &RowGrad) {
        let lines = Self::out_lines(g, tl, dy.cast_mut(), r.row, r.co);
        let (tw, ow_n, broken, dst, stride) = (tl.tw, g.out[2], r.broken, r.dst, r.stride);
        simd::run(GradRow::<AD> { lines: &lines, tw, ow_n, broken, dst, stride })
    }
}

impl<const AD: usize> F43<AD> {
    /// Output line (depth a, row r) of tile row `row` of channel `co` in a `[B, cout, out]`
    /// buffer at `base`, or null where it falls outside the output.
    fn out_lines(g: &Geom, tl: &Tiling, base: *mut f32, row: usize, co: usize) -> [[*mut f32; 4]; 2] {
        let [od_n, oh_n, ow_n] = g.out;
        let (b, td, th) = tl.tile_row(row);
        let mut out = [[std::ptr::null_mut(); 4]; 2];
        for (a, oa) in out.iter_mut().enumerate().take(Self::MD) {
            for (r, o) in oa.iter_mut().enumerate() {
                let (od, oh) = (td * Self::MD + a, th * 4 + r);
                if od < od_n && oh < oh_n {
                    *o = base.wrapping_add((((b * g.cout + co) * od_n + od) * oh_n + oh) * ow_n);
                }
            }
        }
        out
    }
}

/// `B^T` of six vectors (the rows of the module doc, each a chain of fused multiply-adds).
#[inline(always)]
unsafe fn bt6<I: Isa>(d: [I::V; 6]) -> [I::V; 6] {
    let (two, three, four, five) = (I::splat(2.0), I::splat(3.0), I::splat(4.0), I::splat(5.0));
    // shared by rows 0, 1, 2 and 4: 2 d4
    let e = I::add(d[4], d[4]);
    [
        I::fmadd(two, d[0], I::fnmadd(three, d[1], I::fnmadd(four, d[2], I::fmadd(three, d[3], e)))),
        I::fmadd(two, d[1], I::fnmadd(five, d[2], I::add(d[3], e))),
        I::fnmadd(two, d[1], I::add(d[2], I::fmadd(five, d[3], e))),
        I::fnmadd(two, d[1], I::sub(I::fmadd(two, d[3], d[4]), d[2])),
        I::sub(I::fnmadd(two, d[2], I::add(d[1], e)), d[3]),
        I::fmadd(two, d[1], I::fnmadd(three, d[2], I::fnmadd(four, d[3], I::fmadd(three, d[4], I::add(d[5], d[5]))))),
    ]
}

/// `A^T` of six vectors: with `a, b = m2 +- m1`, `(m0 + a + m3 + m4, b + m3 / 2 - 2 m4,
/// a + m3 / 4 + 4 m4, b + m3 / 8 - 8 m4 + s5 m5)`; `s5` is 1 (-1 in the broken variant).
#[inline(always)]
unsafe fn at6<I: Isa>(m: [I::V; 6], s5: I::V) -> [I::V; 4] {
    let (a, b) = (I::add(m[2], m[1]), I::sub(m[2], m[1]));
    [
        I::add(I::add(m[0], a), I::add(m[3], m[4])),
        I::fnmadd(I::splat(2.0), m[4], I::fmadd(I::splat(0.5), m[3], b)),
        I::fmadd(I::splat(4.0), m[4], I::fmadd(I::splat(0.25), m[3], a)),
        I::fmadd(s5, m[5], I::fnmadd(I::splat(8.0), m[4], I::fmadd(I::splat(0.125), m[3], b))),
    ]
}

/// Columns `4 i + j` (`j < 6`) of 16 tiles `i` of a line: the 64 values from offset
/// `offs[0]` (`offs[1..4]` 16, 32 and 48 further) split into their four residues mod 4
/// give `j < 4`, and the 64 from `offs[4] = offs[0] + 4` (and 16, 32, 48 further) give
/// `j = 4, 5`; each load masked to the lanes inside the line.
///
/// # Safety
/// The vector kernels are available, and every masked lane lies inside the line.
#[inline(always)]
unsafe fn line_columns<I: Isa>(l: *const f32, offs: &[isize; 8], masks: &[I::M; 8]) -> [I::V; 6] {
    let ld = |i: usize| I::load_m(masks[i], l.wrapping_offset(offs[i]));
    let [d0, d1, d2, d3] = residues::<I>([ld(0), ld(1), ld(2), ld(3)]);
    let (e0, o0) = I::split_even_odd(ld(4), ld(5));
    let (e1, o1) = I::split_even_odd(ld(6), ld(7));
    let ((d4, _), (d5, _)) = (I::split_even_odd(e0, e1), I::split_even_odd(o0, o1));
    [d0, d1, d2, d3, d4, d5]
}

/// 64 consecutive values (four vectors) split by their index mod 4: value `4 i + j` to
/// lane i of vector j (two levels of even and odd splits).
#[inline(always)]
unsafe fn residues<I: Isa>(v: [I::V; 4]) -> [I::V; 4] {
    let (e0, o0) = I::split_even_odd(v[0], v[1]);
    let (e1, o1) = I::split_even_odd(v[2], v[3]);
    let ((d0, d2), (d1, d3)) = (I::split_even_odd(e0, e1), I::split_even_odd(o0, o1));
    [d0, d1, d2, d3]
}

/// The input transform of one row of `tw_n` tiles of one channel: point `(s 6 + r) 6 + q`
/// of tile t to `dst[((s 6 + r) 6 + q) stride + t]`. `lines[i][j]` is the input line under
/// patch depth i and row j (None in the padding); tile t's window starts at column
/// `4t - pad` of it, and columns outside the line are padding too. Per 16 tiles: each
/// line's six columns per tile ([`line_columns`]), `B^T` along columns, rows and depth in
/// registers, `36 AD` stores.
///
/// Safety ([`simd::run`]): `dst` is valid for writes at `p stride + t`, `p < 36 AD`,
/// `t < tw_n`.
struct InputRow<'a, const AD: usize> {
    lines: &'a [[Option<&'a [f32]>; 6]; AD],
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
        let width = lines.iter().flatten().flatten().next().map_or(0, |l| l.len()) as isize;
        let zero = I::zero();
        let mut t = 0;
        while t < tw_n {
            let c = 4 * t as isize - pad as isize;
            let offs = [c, c + 16, c + 32, c + 48, c + 4, c + 20, c + 36, c + 52];
            let masks = line_masks::<I, 8>(&offs, width);
            let m = I::mask(simd::first(tw_n - t));
            // h[36 i + 6 r + q]: B^T along columns (q) and rows (r) of patch depth i, each
            // written before it is read (a zeroed array would cost a memset per call)
            let mut h = [const { MaybeUninit::<I::V>::uninit() }; 144];
            for (i, li) in lines.iter().enumerate() {
                // col[j][q]: B^T along the columns of line j (zeros in the padding)
                let mut col = [const { MaybeUninit::<[I::V; 6]>::uninit() }; 6];
                for (col, line) in col.iter_mut().zip(li) {
                    col.write(match line {
                        Some(l) => bt6::<I>(line_columns::<I>(l.as_ptr(), &offs, &masks)),
                        None => [zero; 6],
                    });
                }
                // SAFETY: one line under each of the six (`li`), every one written above
                let col = simd::assume_init(col);
                for q in 0..6 {
                    let r = bt6::<I>([col[0][q], col[1][q], col[2][q], col[3][q], col[4][q], col[5][q]]);
                    for (rr, v) in r.into_iter().enumerate() {
                        if AD == 1 {
                            I::store_m(dst.add((6 * rr + q) * stride + t), m, v);
                        } else {
                            h[36 * i + 6 * rr + q].write(v);
                        }
                    }
                }
            }
            if AD == 4 {
                // depth: (i, r, q) -> (s, r, q)
                for rq in 0..36 {
                    let d = [
                        h[rq].assume_init(),
                        h[36 + rq].assume_init(),
                        h[72 + rq].assume_init(),
                        h[108 + rq].assume_init(),
                    ];
                    for (si, v) in bt::<I>(d).into_iter().enumerate() {
                        I::store_m(dst.add((36 * si + rq) * stride + t), m, v);
                    }
                }
            }
            t += 16;
        }
    }
}

/// The output transform of one row of `tw_n` tiles of one output channel: point
/// `(s 6 + r) 6 + q` of tile t at `src[((s 6 + r) 6 + q) stride + t]`; output line
/// (depth a, row r) of the row to `out[a][r]` (null where it falls outside the output),
/// `ow_n` values with `bias` added. Per 16 tiles: `A^T` along depth, rows and columns in
/// registers, each tile's four column outputs interleaved by two levels of zips.
///
/// Safety ([`simd::run`]): `src` is valid for reads at `p stride + t`, `p < 36 AD`,
/// `t < tw_n`; every non-null `out[a][r]` is valid for `ow_n` writes that no other thread
/// makes; `ow_n <= 4 tw_n`.
struct OutputRow<'a, const AD: usize> {
    src: *const f32,
    stride: usize,
    tw_n: usize,
    ow_n: usize,
    bias: f32,
    broken: bool,
    /// whether whole aligned vectors go past the caches (`simd::store_out`)
    stream: simd::Stream,
    /// whether the outputs go through `relu`
    relu: bool,
    out: &'a [[*mut f32; 4]; 2],
}

impl<const AD: usize> Kernel for OutputRow<'_, AD> {
    type Out = ();
    #[inline(always)]
    unsafe fn run<I: Isa>(self) {
        let OutputRow { src, stride, tw_n, ow_n, bias, broken, stream, relu, out } = self;
        let (b, s5) = (I::splat(bias), I::splat(if broken { -1.0 } else { 1.0 }));
        let zero = I::zero();
        let md = if AD == 4 { 2 } else { 1 };
        let mut t = 0;
        while t < tw_n {
            let m = I::mask(simd::first(tw_n - t));
            let load = |p: usize| I::load_m(m, src.add(p * stride + t));
            // e[36 a + 6 r + q]: A^T along depth (F(2, 3), its sign flipped with the rest in
            // the broken variant), each written before it is read
            let mut e = [const { MaybeUninit::<I::V>::uninit() }; 72];
            for rq in 0..36 {
                if AD == 1 {
                    e[rq].write(load(rq));
                } else {
                    let [a0, a1] = at::<I>([load(rq), load(36 + rq), load(72 + rq), load(108 + rq)], s5);
                    e[rq].write(a0);
                    e[36 + rq].write(a1);
                }
            }
            let left = ow_n - 4 * t;
            let mut masks = [I::mask(0); 4];
            for (i, m) in masks.iter_mut().enumerate() {
                *m = I::mask(simd::first(left.saturating_sub(16 * i)));
            }
            for (a, oa) in out.iter().enumerate().take(md) {
                // z[q][r]: A^T along rows (a plain array: see `InputRow`)
                let ea = |r: usize, q: usize| e[36 * a + 6 * r + q].assume_init();
                let mut z = [[zero; 4]; 6];
                for (q, z) in z.iter_mut().enumerate() {
                    *z = at6::<I>([ea(0, q), ea(1, q), ea(2, q), ea(3, q), ea(4, q), ea(5, q)], s5);
                }
                for (r, &o) in oa.iter().enumerate() {
                    if o.is_null() {
                        continue;
                    }
                    // A^T along columns: the four outputs of each tile, then (y0, y1, y2,
                    // y3) of tile 0, of tile 1, ... by zipping y0 with y2 and y1 with y3,
                    // then those
                    let mut y = at6::<I>([z[0][r], z[1][r], z[2][r], z[3][r], z[4][r], z[5][r]], s5);
                    for v in y.iter_mut() {
                        *v = if relu { I::relu(I::add(*v, b)) } else { I::add(*v, b) };
                    }
                    let ([p0, p1], [q0, q1]) = (I::zip(y[0], y[2]), I::zip(y[1], y[3]));
                    let (lo, hi) = (I::zip(p0, q0), I::zip(p1, q1));
                    for (i, v) in [lo[0], lo[1], hi[0], hi[1]].into_iter().enumerate() {
                        let full = left >= 16 * (i + 1);
                        simd::store_out::<I>(o.wrapping_add(4 * t + 16 * i), masks[i], full, v, stream);
                    }
                }
            }
            t += 16;
        }
    }
}

/// `A` of F(4, 3) on four vectors (the adjoint of [`at6`], the columns of the module doc's
/// `A^T`): with `a, b = y0 + y2, y1 + y3`, `(y0, a - b, a + b, y0 + y1 / 2 + y2 / 4 +
/// y3 / 8, y0 - 2 y1 + 4 y2 - 8 y3, s5 y3)`; `s5` is 1 (-1 in the broken variant).
#[inline(always)]
unsafe fn a6<I: Isa>(y: [I::V; 4], s5: I::V) -> [I::V; 6] {
    let (a, b) = (I::add(y[0], y[2]), I::add(y[1], y[3]));
    [
        y[0],
        I::sub(a, b),
        I::add(a, b),
        I::fmadd(I::splat(0.125), y[3], I::fmadd(I::splat(0.25), y[2], I::fmadd(I::splat(0.5), y[1], y[0]))),
        I::fnmadd(I::splat(8.0), y[3], I::fmadd(I::splat(4.0), y[2], I::fnmadd(I::splat(2.0), y[1], y[0]))),
        I::mul(s5, y[3]),
    ]
}

/// The output gradient's transform of one row of `tw` tiles of one channel, for the weight
/// gradient: `A` along columns, rows and depth (F(2, 3)'s) of each tile's 4x4 (2x4x4)
/// values; point `(s 6 + r) 6 + q` of tile t to `dst[((s 6 + r) 6 + q) stride + t]`.
/// `lines[a][r]` is the gradient's line (depth a, row r) of the row, `ow_n` values (null
/// outside the output: zeros). Per 16 tiles: each line's 64 values split by residue mod 4
/// (tile i's four columns in lane i), `A` in registers, `36 AD` stores.
///
/// Safety ([`simd::run`]): non-null lines are valid for `ow_n` reads; `dst` is valid for
/// writes at `p stride + t`, `p < 36 AD`, `t < tw`; `ow_n <= 4 tw`.
struct GradRow<'a, const AD: usize> {
    lines: &'a [[*mut f32; 4]; 2],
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
        let s = I::splat(if broken { -1.0 } else { 1.0 });
        let zero = I::zero();
        let md = if AD == 4 { 2 } else { 1 };
        let mut t = 0;
        while t < tw {
            let left = ow_n - 4 * t;
            let mut masks = [I::mask(0); 4];
            for (i, m) in masks.iter_mut().enumerate() {
                *m = I::mask(simd::first(left.saturating_sub(16 * i)));
            }
            // cols[4 a + r][q]: A along the columns of line (a, r) (zeros outside the
            // output, and for a = 1 with a kernel of depth 1)
            let mut cols = [const { MaybeUninit::<[I::V; 6]>::uninit() }; 8];
            for (ar, col) in cols.iter_mut().enumerate() {
                let l = lines[ar / 4][ar % 4] as *const f32;
                col.write(if ar / 4 < md && !l.is_null() {
                    let ld = |i: usize| I::load_m(masks[i], l.wrapping_add(4 * t + 16 * i));
                    a6::<I>(residues::<I>([ld(0), ld(1), ld(2), ld(3)]), s)
                } else {
                    [zero; 6]
                });
            }
            // SAFETY: all eight written above
            let cols = simd::assume_init(cols);
            let m = I::mask(simd::first(tw - t));
            for q in 0..6 {
                // rows: (a, r', q) -> (a, r, q)
                let r0 = a6::<I>([cols[0][q], cols[1][q], cols[2][q], cols[3][q]], s);
                let r1 = if AD == 4 { a6::<I>([cols[4][q], cols[5][q], cols[6][q], cols[7][q]], s) } else { [zero; 6] };
                for r in 0..6 {
                    let rq = 6 * r + q;
                    if AD == 1 {
                        I::store_m(dst.add(rq * stride + t), m, r0[r]);
                    } else {
                        // depth: (a, r, q) -> (s, r, q)
                        for (si, v) in a4::<I>(r0[r], r1[r], s).into_iter().enumerate() {
                            I::store_m(dst.add((36 * si + rq) * stride + t), m, v);
                        }
                    }
                }
            }
            t += 16;
        }
    }
}
