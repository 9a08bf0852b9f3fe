//! Winograd convolution for f32: F(2x2x2, 3x3x3) for a stride-1 3x3x3 kernel and
//! F(2x2, 3x3) for a 2-D 3x3 one (a 1x3x3 kernel, see `geometry.rs`). At
//! [`super::Accuracy::Fast`] (the default) the 2-D forward (and so the input gradient) takes
//! F(4x4, 3x3) instead (`winograd_f43.rs`, through the same chunked driver, [`Scheme`]),
//! and long 3-D lines F(2x4x4, 3x3x3); the weight gradients stay on F(2, 3).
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
//! The weight gradient is the same algorithm transposed ([`weight_grad`]): `V` as above,
//! the output gradient transformed by `A` (`D[p, co, t]`), one GEMM per point summing
//! `V[p] D[p]^T` over the tiles (`outer_kernel.rs` or `dot_kernel.rs`), and `G^T` back to
//! the taps. The input gradient is a stride-1 convolution of `dy` with the flipped kernel
//! (`engine.rs`), so the forward.
//!
//! Tiles are grouped by rows (image, tile depth, tile row) of whole tile lines. The
//! transforms take 16 tiles of a row at once, one vector lane each (`simd/`), with the whole
//! 4x4x4 patch in registers: the input is read where it lies (masked loads supply the
//! zero padding, one permute splits a line's even and odd columns), and the outputs are
//! written straight into `y`. Each row belongs to one chunk, so every output is written
//! once and sums in a fixed order whatever the threads. f64 keeps the direct convolution,
//! so its parity stays exact; f32 differs from it by rounding only (the transforms'
//! coefficients are 0, +-1/2 and +-1).

#[cfg(target_arch = "x86_64")]
use std::mem::MaybeUninit;

use super::geometry::Geom;
#[cfg(target_arch = "x86_64")]
use super::lane_kernel::store_transposed;
#[cfg(target_arch = "x86_64")]
use super::simd::{self, Isa, Kernel};
#[cfg(target_arch = "x86_64")]
use crate::parallel::{for_groups, Scratch, SharedMut};

/// Tiles per chunk of the weight gradient, about: its dot kernel sums each chunk across
/// its lanes at the end (the longer the chunk, the less that costs), and a chunk's `V`
/// and `D` (64 x channels x tiles each) should stay in L2 (64, 128 and 256 measured within
/// a few per cent of each other, 32 and 512 slower). The chunks fix the order of the
/// tiles' sums, so this sets the weight gradient's rounding.
#[cfg(target_arch = "x86_64")]
const GRAD_CHUNK_TILES: usize = 128;

/// Tiles per chunk of the 3-D forward (and so of the input gradient): no sum crosses
/// tiles, so any size gives the same bits, and smaller chunks keep `V` and `M` nearer the
/// core. Measured (min of 20, same process) on 3-D 3x3x3 maps against 128 tiles: 32
/// channels at 48x32x64 11.6 against 13.1 ms, 64 at 24x16x32 5.0 against 6.0 ms, 128 at
/// 12x8x16 3.75 against 4.4 ms (16 tiles: slower again, the tile kernel's blocks go
/// half empty).
#[cfg(target_arch = "x86_64")]
const F23_CHUNK_TILES: usize = 32;

/// Whether every 3x3x3 forward is to take F(2x4x4, 3x3x3) (a test switch, `knobs.rs`).
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(super) fn f244_forced() -> bool {
    super::knobs::get().f244_forced
}

/// The tiles of a geometry: rows (image, tile depth, tile row) of `tw` tiles, grouped in
/// chunks of `rows_per_chunk` rows.
#[cfg(target_arch = "x86_64")]
pub(super) struct Tiling {
    /// Tile depths and rows per image, tiles per row.
    td: usize,
    th: usize,
    pub(super) tw: usize,
    /// Output depths per tile (2, or 1 for a kernel of depth 1).
    md: usize,
    rows: usize,
    rows_per_chunk: usize,
}

#[cfg(target_arch = "x86_64")]
impl Tiling {
    /// The tiling of `g`'s output in chunks of about `chunk_tiles` tiles (whole rows, at
    /// least one).
    fn new(g: &Geom, batch: usize, chunk_tiles: usize) -> Tiling {
        Tiling::of(g.out, [if g.k[0] == 3 { 2 } else { 1 }, 2, 2], batch, chunk_tiles)
    }
    /// The tiling of `size` per image in tiles of `tile` (per axis) in chunks of about
    /// `chunk_tiles` tiles (whole rows, at least one).
    pub(super) fn of(size: [usize; 3], tile: [usize; 3], batch: usize, chunk_tiles: usize) -> Tiling {
        let [td, th, tw] = std::array::from_fn(|a| size[a].div_ceil(tile[a]));
        Tiling { td, th, tw, md: tile[0], rows: batch * td * th, rows_per_chunk: (chunk_tiles / tw).max(1) }
    }
    pub(super) fn chunks(&self) -> usize {
        self.rows.div_ceil(self.rows_per_chunk)
    }
    /// The rows of chunk `c`.
    pub(super) fn chunk(&self, c: usize) -> std::ops::Range<usize> {
        c * self.rows_per_chunk..((c + 1) * self.rows_per_chunk).min(self.rows)
    }
    /// (image, tile depth, tile row) of row `row`.
    pub(super) fn tile_row(&self, row: usize) -> (usize, usize, usize) {
        (row / (self.td * self.th), (row / self.th) % self.td, row % self.th)
    }
    /// Tiles per chunk at most.
    pub(super) fn chunk_tiles(&self) -> usize {
        self.rows_per_chunk * self.tw
    }
}

/// `y [B, cout, out] = conv(x [B, cin, inp], w [cout, cin, k]) + bias` for a geometry
/// that `plan.rs` sends here.
#[cfg(target_arch = "x86_64")]
pub fn forward(g: &Geom, batch: usize, x: &[f32], w: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    forward_relu(g, batch, x, w, bias, false)
}

/// [`forward`], then `relu` of every output where `relu` is set, in the output transform
/// (the value it would store, or `+0`: the tape's `relu` bit for bit).
#[cfg(target_arch = "x86_64")]
pub fn forward_relu(g: &Geom, batch: usize, x: &[f32], w: &[f32], bias: Option<&[f32]>, relu: bool) -> Vec<f32> {
    assert!(super::plan::winograd_shape(g) && super::kernel::enabled(), "winograd::forward on {g:?}");
    assert!(x.len() == batch * g.cin * g.pin() && w.len() == g.cout * g.ck() && bias.is_none_or(|b| b.len() == g.cout));
    if g.k[0] == 3 {
        if super::winograd_f43::f244_pays(g, batch) {
            run::<super::winograd_f43::F43<4>>(g, batch, x, w, bias, relu)
        } else {
            run::<F23<4>>(g, batch, x, w, bias, relu)
        }
    } else if super::accuracy() == super::Accuracy::Accurate {
        run::<F23<1>>(g, batch, x, w, bias, relu)
    } else {
        run::<super::winograd_f43::F43<1>>(g, batch, x, w, bias, relu)
    }
}

/// The weight gradient `dw [cout, cin, k] = sum_positions dy x` of a geometry that
/// `plan.rs`, by the transposed algorithm: per point `p`, `dU[p, ci, co] = sum_t
/// V[p, ci, t] D[p, co, t]` over all tiles t, with `V` the forward's input transform and
/// `D = A dy A^T` (on each axis) the output gradient's; then `dw = G^T dU G`. Each group of
/// chunks sums its own `dU`, and the groups are added in order. The per-point products run
/// on the outer-product kernel at 32 or more channels each way (a multiple of 16 out),
/// else on the dot kernel.
#[cfg(target_arch = "x86_64")]
pub fn weight_grad(g: &Geom, batch: usize, x: &[f32], dy: &[f32]) -> Vec<f32> {
    assert!(super::plan::winograd_shape(g) && super::kernel::enabled(), "winograd::weight_grad on {g:?}");
    assert!(x.len() == batch * g.cin * g.pin() && dy.len() == batch * g.cout * g.pout());
    if g.k[0] == 3 {
        grad_run::<4>(g, batch, x, dy)
    } else {
        grad_run::<1>(g, batch, x, dy)
    }
}

/// The input transform of the rows `rows` of a chunk into `v` (point p, channel ci, tile t
/// at `v[p vs + ci t_n + t]`, `t_n` the chunk's tiles).
#[cfg(target_arch = "x86_64")]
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
#[cfg(target_arch = "x86_64")]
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

/// A forward's Winograd algorithm: its points and tiles, the weight transform, and the
/// transforms of a chunk's input and of one output channel's row of tiles. [`F23`] for
/// 3x3x3 kernels, `winograd_f43::F43` for 3x3 ones.
#[cfg(target_arch = "x86_64")]
pub(super) trait Scheme {
    /// Transformed points per tile.
    const NP: usize;
    /// Outputs per tile along depth, rows and columns.
    const TILE: [usize; 3];
    /// Tiles per chunk, about (whole rows of tiles, at least one).
    const CHUNK_TILES: usize;
    /// `U[p, ci, co]` of `w [cout, cin, k]`.
    fn weights(w: &[f32], cin: usize, cout: usize) -> Vec<f32>;
    /// The input transform of a chunk's rows into `v` (point p, channel ci, tile t at
    /// `v[p vs + ci t_n + t]`, `t_n` the chunk's tiles).
    fn input(g: &Geom, tl: &Tiling, x: &[f32], rows: std::ops::Range<usize>, v: &mut [f32], vs: usize);
    /// The output transform of one row of tiles of one output channel (`r`) into
    /// `y [B, cout, out]`.
    ///
    /// # Safety
    /// The vector kernels are available; `r.src` holds the row's points; `y` is valid for
    /// writes of the row's outputs, which no other thread makes.
    unsafe fn output(g: &Geom, tl: &Tiling, y: *mut f32, r: &RowPoints);
}

/// One output channel's row of tiles for [`Scheme::output`]: tile row `row` of channel
/// `co`, its point p of tile t at `src[p ms + t]`, with `bias` to add (`broken`: the test
/// variant with one sign flipped).
#[cfg(target_arch = "x86_64")]
pub(super) struct RowPoints {
    pub row: usize,
    pub co: usize,
    pub src: *const f32,
    pub ms: usize,
    pub bias: f32,
    pub broken: bool,
    /// whether whole aligned vectors go past the caches (`simd::store_out`)
    pub stream: simd::Stream,
    /// whether the outputs are stored through `relu` (`forward_relu`)
    pub relu: bool,
}

/// F(2, 3) on every axis with `AD` points along depth: F(2x2x2, 3x3x3) (`AD` 4, 64 points
/// per tile of 2x2x2 outputs) or, for a kernel of depth 1, F(2x2, 3x3) in the plane (`AD`
/// 1, 16 points per 2x2 tile).
#[cfg(target_arch = "x86_64")]
struct F23<const AD: usize>;

#[cfg(target_arch = "x86_64")]
impl<const AD: usize> Scheme for F23<AD> {
    const NP: usize = AD * 16;
    const TILE: [usize; 3] = [if AD == 4 { 2 } else { 1 }, 2, 2];
    const CHUNK_TILES: usize = F23_CHUNK_TILES;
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
}

/// The forward by scheme `S` (through `relu` where set).
#[cfg(target_arch = "x86_64")]
fn run<S: Scheme>(g: &Geom, batch: usize, x: &[f32], w: &[f32], bias: Option<&[f32]>, relu: bool) -> Vec<f32> {
    let np = S::NP;
    let (cin, cout) = (g.cin, g.cout);
    let tl = Tiling::of(g.out, S::TILE, batch, S::CHUNK_TILES);
    let u = S::weights(w, cin, cout);
    let n = batch * cout * g.pout();
    // uninitialised: the output transform writes every element
    let mut y: Vec<f32> = Vec::with_capacity(n);
    let yp = SharedMut(y.as_mut_ptr());
    let broken = super::knobs::get().broken_winograd;
    let stream = simd::streams(n * 4);
    for_groups(tl.chunks(), |_, range| {
        // a point's block of V or M a little longer than its rows: blocks of a power of
        // two bytes would put all the points' lines of a tile row in one L1 set
        let (vs, ms) = (cin * tl.chunk_tiles() + 16, cout * tl.chunk_tiles() + 16);
        // every value of V and M that is read is written first in its chunk
        let mut scratch = Scratch::take(np * (vs + ms));
        let (v, m) = scratch.split_at_mut(np * vs);
        let (mut offs, mut offs_t) = (Vec::new(), 0);
        for c in range {
            let rows = tl.chunk(c);
            let t = rows.len() * tl.tw;
            S::input(g, &tl, x, rows.clone(), v, vs);
            if offs_t != t {
                (offs, offs_t) = (super::kernel::strided_rows(cin, t), t);
            }
            for p in 0..np {
                // SAFETY: the kernel is available (`plan.rs`); V[p] holds cin rows of t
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
            for row in rows.clone() {
                for co in 0..cout {
                    let src = &m[co * t + (row - rows.start) * tl.tw..];
                    assert!(src.len() > (np - 1) * ms + tl.tw - 1);
                    let bv = bias.map_or(0.0, |b| b[co]);
                    // SAFETY: AVX-512 or AVX2 is available; the row's points lie inside src
                    // (asserted); its outputs lie inside y in tile row `row`, which only
                    // this chunk holds
                    let r = RowPoints { row, co, src: src.as_ptr(), ms, bias: bv, broken, stream, relu };
                    unsafe { S::output(g, &tl, yp.get(), &r) };
                }
            }
        }
        // the output transforms may have streamed their stores
        simd::fence();
    });
    // SAFETY: the tiles cover every (image, channel, position) of the output
    unsafe { y.set_len(n) };
    y
}

/// The weight gradient with `AD` input points along depth.
#[cfg(target_arch = "x86_64")]
fn grad_run<const AD: usize>(g: &Geom, batch: usize, x: &[f32], dy: &[f32]) -> Vec<f32> {
    let np = AD * 16;
    let (cin, cout) = (g.cin, g.cout);
    let tl = Tiling::new(g, batch, GRAD_CHUNK_TILES);
    let broken = super::knobs::get().broken_winograd;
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
                let k = super::outer_kernel::outer_gemm as super::GradKernel;
                ((k, cout), (&*d, ds), (&*v, vs, super::kernel::strided_rows(cin, t)))
            } else {
                let k = super::dot_kernel::dot_gemm as super::GradKernel;
                ((k, cin), (&*v, vs), (&*d, ds, super::kernel::strided_rows(cout, t)))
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

/// `U[p, ci, co]`: `w[co, ci]` (3x3x3, or 1x3x3 when `AD` is 1) transformed by `G` on
/// each axis of kernel 3, one axis at a time. In parallel over input channels; each
/// first gathers its taps as `[tap][co]` (a block of [`BLOCK_CHANNELS`] channels at a
/// time), so that every stage runs over contiguous output channels and the last writes
/// `U`'s rows directly. `gm` is the transform along rows and columns (`R` points from three
/// taps: [`G`] of F(2, 3), or F(4, 3)'s in `winograd_f43.rs`); depth takes [`G`]. `U` has
/// `AD R^2` points, `(s, r, q)` at `(s R + r) R + q`.
#[cfg(target_arch = "x86_64")]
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
#[cfg(target_arch = "x86_64")]
const BLOCK_CHANNELS: usize = 8;

/// The line stride of a block's `[channel, tap][co]` lines: a cache line longer than
/// `cout`, so that lines of a power-of-two length do not share L1 sets.
#[cfg(target_arch = "x86_64")]
const fn block_ld(cout: usize) -> usize {
    cout + 16
}

/// `G` of F(2, 3): four points from three taps.
#[cfg(target_arch = "x86_64")]
pub(super) const G: [[f32; 3]; 4] = [[1.0, 0.0, 0.0], [0.5, 0.5, 0.5], [0.5, -0.5, 0.5], [0.0, 0.0, 1.0]];

/// `gm` along one axis over lines of `n` output channels: input lines `k step` (k < 3) of
/// `src` to output lines `r dstep` (r < `gm.len()`) of `dst`.
#[cfg(target_arch = "x86_64")]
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

/// `dw [cout, cin, k]` from `dU[p, ci, co]`: `G^T` on each axis of kernel 3 (points to
/// taps), the adjoint of [`weight_transform`]; in parallel over input channels, each over
/// contiguous output channels, written to `dw` a block of [`BLOCK_CHANNELS`] at a time.
#[cfg(target_arch = "x86_64")]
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
#[cfg(target_arch = "x86_64")]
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
#[cfg(target_arch = "x86_64")]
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
#[cfg(target_arch = "x86_64")]
struct GradRow<'a, const AD: usize> {
    lines: &'a [[*mut f32; 2]; 2],
    tw: usize,
    ow_n: usize,
    broken: bool,
    dst: *mut f32,
    stride: usize,
}

#[cfg(target_arch = "x86_64")]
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

/// `B^T` of four vectors: `(d0 - d2, d1 + d2, d2 - d1, d1 - d3)`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(super) unsafe fn bt<I: Isa>(d: [I::V; 4]) -> [I::V; 4] {
    [I::sub(d[0], d[2]), I::add(d[1], d[2]), I::sub(d[2], d[1]), I::sub(d[1], d[3])]
}

/// `A^T` of four vectors: `(m0 + m1 + m2, m1 - m2 - s3 m3)`; `s3` is 1 (-1 in the broken
/// variant).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(super) unsafe fn at<I: Isa>(m: [I::V; 4], s3: I::V) -> [I::V; 2] {
    [I::add(I::add(m[0], m[1]), m[2]), I::fnmadd(s3, m[3], I::sub(m[1], m[2]))]
}

/// A line's values split by column parity, `(e0, o0, e1, o1)`: the even and odd columns of
/// the 32 values from offset `offs[0]` (`offs[1] = offs[0] + 16`) and of the 32 from
/// `offs[2]` (`offs[3] = offs[2] + 16`), each load masked to the lanes inside the line.
/// Both Winograd input transforms read their lines so.
///
/// # Safety
/// The vector kernels are available, and every masked lane lies inside the line.
#[cfg(target_arch = "x86_64")]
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
#[cfg(target_arch = "x86_64")]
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

/// The input transform of one row of `tw_n` tiles of one channel: point `p` of tile t to
/// `dst[p stride + t]`. `lines[i][j]` is the input line under patch depth i and row j
/// (None in the padding); tile t's window starts at column `2t - pad` of it, and columns
/// outside the line are padding too. Per 16 tiles: each line's 34 values split into even
/// and odd columns `e`, `o` (tile t's window is `e[t], o[t], e[t+1], o[t+1]`), `B^T` along
/// columns, rows and depth in registers, 64 (16) stores.
///
/// Safety ([`simd::run`]): `dst` is valid for writes at `p stride + t`, `p < 16 AD`,
/// `t < tw_n`.
#[cfg(target_arch = "x86_64")]
struct InputRow<'a, const AD: usize> {
    lines: &'a [[Option<&'a [f32]>; 4]; 4],
    pad: usize,
    tw_n: usize,
    dst: *mut f32,
    stride: usize,
}

#[cfg(target_arch = "x86_64")]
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
#[cfg(target_arch = "x86_64")]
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

#[cfg(target_arch = "x86_64")]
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
