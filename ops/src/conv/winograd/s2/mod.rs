//! Winograd for f32 3x3x3 convolutions of stride 2 and padding 1 (the hourglasses'
//! downsampling convolutions): their input gradient (`input_grad.rs`), which is also the
//! forward of the transposed convolutions that upsample, their forward (`forward.rs`),
//! which is also the transposed convolutions' input gradient, and their weight gradient
//! (`weight_grad.rs`, the forward's algorithm transposed), which a transposed
//! convolution's backward computes in one pass with its input gradient.
//!
//! **Along one axis** a stride-2 3-tap convolution splits by parity into a one-tap and a
//! two-tap part, and F(2, 2) computes two values of the two-tap part with three products
//! instead of four. The input gradient: a tile's four inputs take five products where the
//! direct sum takes six, with coefficients 0 and +-1 only (`input_grad.rs` gives the
//! points, products and outputs). **In 3-D** the transforms are these on every axis: per
//! tile and channel pair 125 products where the direct convolution takes 216 (1.73x
//! fewer), from four weight points per axis (64 in all, each the sum of one or two taps
//! per axis).
//!
//! The forward by the same products, tiles of two outputs reading five input points per
//! axis, gives each product its own GEMM over the input channels alone (32 to 128; 125 a
//! tile) and leaves 125 values a tile and output channel for the output transform; built
//! so, it took 1.4x the lane kernel's time (`lanes.rs`) at 32 -> 64 channels (48x32x64),
//! 1.42-1.81x at 64 and 128. `forward.rs` merges the products that its output transform
//! only ever adds into one GEMM over several points' channels: 27 GEMMs a tile, over 1
//! to 8 points' channels, and 27 values for the output transform. That runs in 0.71-0.89x
//! the lane kernel's time where a row has 16 tiles or more and the output 64 channels
//! (`plan.rs`); elsewhere the forward, and the weight gradient with it, keep
//! the lane kernel.
//! F(4x4x4, 2x2x2) on the input's eight parity phases (a stride-1 2x2x2 convolution over
//! `8 cin` phase channels, each per-point GEMM summing over all of them) lost to the lane
//! kernel too: 24-31 ms against 18-23 at 32 -> 64 channels, its 8 MB of transformed
//! weights read from beyond the cache for every chunk of tiles (see docs/perf-log.md's
//! rounds).
//!
//! Per chunk of tiles ([`run_with`]): the input transform `V[c_in, v, t]` of the source, one
//! GEMM per product `M[c_out, p, t] = sum_{v in p, c_in} U[.., c_in, c_out] V[c_in, v, t]` on
//! the tile kernel (`kernel.rs`, `V`'s rows its right operand as they lie), and the output
//! transform of `M` into the result. The input gradient's products run in the order of
//! their weight points, so that each block of `U` is read once a chunk; `V` and `M` are
//! laid out channel by channel, so that the transforms read and write one contiguous block per
//! channel and row of tiles. The results differ from the direct convolution's by rounding
//! only; every output value is written once, by the chunk that holds its tile, so the sums
//! run in a fixed order whatever the threads.

#[cfg(target_arch = "x86_64")]
mod forward;
#[cfg(target_arch = "x86_64")]
mod input_grad;
#[cfg(target_arch = "x86_64")]
mod weight_grad;

#[cfg(target_arch = "x86_64")]
use super::scheme::Tiling;
#[cfg(target_arch = "x86_64")]
use crate::parallel::{for_groups, Scratch, SharedMut};

#[cfg(target_arch = "x86_64")]
pub use forward::{forward, forward_and_weight_grad, weight_grad};
#[cfg(target_arch = "x86_64")]
pub use input_grad::input_grad;

/// Whether the broken variant is on (a test switch, `knobs.rs`).
#[cfg(target_arch = "x86_64")]
fn broken() -> bool {
    crate::conv::knobs::get().broken_winograd_s2
}

/// Bytes of a chunk's `V` and `M` together, about: they should stay in L2 beside the
/// weights streaming past. Tiles per chunk are this over a tile's bytes, between 16 and
/// 32 (the tile kernel's register block is 32 positions). Measured on the transposed
/// convolution's forward (64 -> 32 channels to 48x32x64, 32 KB a tile; same process,
/// alternating, median of 20 against 32 tiles): 16 tiles 1.07x the time, 48 1.08x, 64
/// 1.12x, 128 1.48x on two threads; 16 1.16x, 48 1.11x, 64 1.07x on one. With 32 tiles
/// at 64 KB a tile (64 -> 128 channels at 24x16x32), the strided convolution's backward
/// was 1.12x slower than on the phase kernels, with 16 0.91x the time.
#[cfg(target_arch = "x86_64")]
const CHUNK_BYTES: usize = 1 << 20;

/// One side of the transform: its channels and points per tile (input side) or products
/// per tile (output side).
#[cfg(target_arch = "x86_64")]
struct Side {
    channels: usize,
    per_tile: usize,
}

/// One GEMM of [`run_with`]: product `p` sums, over the source channels of each of its input
/// `points` in turn, `U` rows from offset `u` (`points.len() x from.channels` rows of
/// `to.channels` weights). The input gradient's products read one point each; the
/// forward's merge the points whose products its output transform only ever adds.
#[cfg(target_arch = "x86_64")]
struct Product {
    p: usize,
    points: Vec<usize>,
    u: usize,
}

/// A chunk's input transform as [`run_with`] hands it to its `chunk` hook: the chunk's
/// tile rows and tiles `t`, `V`, and the offsets in `V` of each product's rows (`offs[i]`
/// for `products[i]`: its points' rows, channel by channel within each point, `t` tiles
/// each).
#[cfg(target_arch = "x86_64")]
struct ChunkV<'a> {
    rows: std::ops::Range<usize>,
    t: usize,
    v: &'a [f32],
    offs: &'a [Vec<usize>],
}

/// The chunk loop of the transform. `tl` tiles the result in chunks; `input(c, row, dst,
/// pt)` writes the input transform of source channel `c` and tile row `row` (point `v` of
/// the row's tile `j` at `dst[v pt + j]`, `pt` a chunk's most tiles); `u` holds the
/// [`Product`]s' weights; `output(c, row, src, t)` writes result channel `c` of tile row
/// `row` from its products (product `p` of tile `j` at `src[p t + j]`, `t` the chunk's
/// tiles). A state per group of chunks (`state()`, made on the calling thread and returned
/// in group order) is updated
/// by `chunk(state, v)` after each chunk's input transform, before its products (no
/// products and no output at all when `u` is empty, for a caller that wants only the
/// hook).
///
/// # Safety
/// `input` writes every point of every tile of its row and nothing else of `dst`;
/// `output` writes only the result values of its channel and tile row (which no other
/// row's call writes).
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
unsafe fn run_with<R: Send>(
    tl: &Tiling,
    from: Side,
    to: Side,
    products: &[Product],
    u: &[f32],
    input: impl Fn(usize, usize, *mut f32, usize) + Sync,
    output: impl Fn(usize, usize, *const f32, usize) + Sync,
    state: impl Fn() -> R + Sync,
    chunk: impl Fn(&mut R, &ChunkV) + Sync,
) -> Vec<R> {
    // V: per channel, its points' rows of `pt` tiles (a chunk's most) one after the other,
    // a block a little longer than its rows, so that the channels' rows do not all start
    // in one L1 set; every chunk's rows at the same offsets
    let pt = tl.chunk_tiles();
    let (vs, ms) = (from.per_tile * pt + 16, to.per_tile * pt + 16);
    let offs: Vec<Vec<usize>> = products
        .iter()
        .map(|pr| pr.points.iter().flat_map(|&vp| (0..from.channels).map(move |ch| ch * vs + vp * pt)).collect())
        .collect();
    // the groups' states (the weight gradient's sums) made here, so that they are freed on
    // the thread that allocated them and reused at once (see `parallel::group_sums`)
    let mut states: Vec<R> = (0..crate::parallel::groups(tl.chunks())).map(|_| state()).collect();
    let sp = SharedMut(states.as_mut_ptr());
    for_groups(tl.chunks(), |gi, range| {
        // SAFETY: group gi's own state, one per group
        let st = unsafe { &mut *sp.get().add(gi) };
        // every value of V and M that is read is written first in its chunk (`input`
        // writes every point of its tiles, the tile kernel every product)
        let mut scratch = Scratch::take(from.channels * vs + to.channels * ms);
        let (v, m) = scratch.split_at_mut(from.channels * vs);
        for c in range {
            let rows = tl.chunk(c);
            let t = rows.len() * tl.tw;
            // channel by channel, so that consecutive rows read overlapping source lines
            for ch in 0..from.channels {
                for row in rows.clone() {
                    let dst = &mut v[ch * vs + (row - rows.start) * tl.tw..];
                    assert!(dst.len() > (from.per_tile - 1) * pt + tl.tw - 1);
                    input(ch, row, dst.as_mut_ptr(), pt);
                }
            }
            chunk(st, &ChunkV { rows: rows.clone(), t, v, offs: &offs });
            if u.is_empty() {
                continue;
            }
            for (pr, offs) in products.iter().zip(&offs) {
                let k = offs.len() * to.channels;
                // SAFETY: the kernel is available (`plan.rs`); V's rows at `offs` hold t
                // tiles each, the product's weights are its `offs.len() x to.channels`,
                // M's rows of product p (`to.channels`, ms apart) t each, all this group's
                // own
                crate::conv::kernel::tile_gemm(
                    t,
                    v.as_ptr(),
                    offs,
                    to.channels,
                    &u[pr.u..pr.u + k],
                    None,
                    m[pr.p * t..].as_mut_ptr(),
                    ms,
                );
            }
            for row in rows.clone() {
                for ch in 0..to.channels {
                    let src = &m[ch * ms + (row - rows.start) * tl.tw..];
                    assert!(src.len() > (to.per_tile - 1) * t + tl.tw - 1);
                    output(ch, row, src.as_ptr(), t);
                }
            }
        }
        // the output transforms may have streamed their stores
        crate::conv::simd::fence();
    });
    states
}

/// Tiles per chunk for `from` and `to` (see [`CHUNK_BYTES`]).
#[cfg(target_arch = "x86_64")]
fn chunk_tiles(from: &Side, to: &Side) -> usize {
    (CHUNK_BYTES / ((from.per_tile * from.channels + to.per_tile * to.channels) * 4)).clamp(16, 32)
}

/// Every product of the 3-D transform whose per-axis product `q` reads point `point[q]`
/// (of `points` per axis) and weight point `weight[q]` (of 4), one input point each;
/// indices `(d 5 + h) 5 + w` for the products, alike for the points and weight points
/// (whose blocks of `U` are `block` values); in the order of their weight points.
#[cfg(target_arch = "x86_64")]
fn products(point: &[usize; 5], points: usize, weight: &[usize; 5], block: usize) -> Vec<Product> {
    let mut ps: Vec<(usize, usize, usize)> = (0..125)
        .map(|p| {
            let (d, h, w) = (p / 25, (p / 5) % 5, p % 5);
            let at = |t: &[usize; 5], n: usize| (t[d] * n + t[h]) * n + t[w];
            (p, at(point, points), at(weight, 4))
        })
        .collect();
    ps.sort_by_key(|&(p, _, u)| (u, p));
    ps.into_iter().map(|(p, v, u)| Product { p, points: vec![v], u: u * block }).collect()
}

/// Per axis: the forward's weight point ([`weight_points`]: `w2, w0 + w2, w0, w1`) of each
/// input point `P0 .. P4` (its weight gradient's too: the same products).
const FORWARD_WEIGHT: [usize; 5] = [2, 3, 1, 0, 3];

/// The weight point (`(u_d 4 + u_h) 4 + u_w` of [`weight_transform`]) of the forward's input
/// point `v = (P_d 5 + P_h) 5 + P_w`.
fn weight_point(v: usize) -> usize {
    (FORWARD_WEIGHT[v / 25] * 4 + FORWARD_WEIGHT[(v / 5) % 5]) * 4 + FORWARD_WEIGHT[v % 5]
}

/// The weight points of one axis from its taps: `(w2, w0 + w2, w0, w1)`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn weight_points(w0: f32, w1: f32, w2: f32) -> [f32; 4] {
    [w2, w0 + w2, w0, w1]
}

/// `U[u, co, ci]` for the GEMMs of [`run`] (which sum over the convolution's output
/// channels `co`): the taps of `w [cout, cin, 3, 3, 3]` transformed by [`weight_points`]
/// on each axis, for the 64 weight points `u = (d 4 + h) 4 + w`. In parallel over `co`;
/// each first gathers its taps as `[tap][ci]`, so that every stage runs over contiguous
/// channels and the last writes `U`'s rows directly.
#[cfg(target_arch = "x86_64")]
fn weight_transform(w: &[f32], cout: usize, cin: usize) -> Vec<f32> {
    // uninitialised: every (weight point, co, ci) value is written below, by co's group
    // (zeroing the 0.5 MB of 64 -> 32 channels first took 1.5% of that transposed
    // convolution's forward)
    let mut u: Vec<f32> = Vec::with_capacity(64 * cout * cin);
    let up = SharedMut(u.as_mut_ptr());
    for_groups(cout, |_, cs| {
        let mut taps = vec![0f32; 27 * cin];
        let mut cols = vec![0f32; 36 * cin];
        let mut rows = vec![0f32; 48 * cin];
        for c in cs {
            for o in 0..cin {
                for (t, &v) in w[(c * cin + o) * 27..][..27].iter().enumerate() {
                    taps[t * cin + o] = v;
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
                // SAFETY: the rows (s, rq, c) of U, inside it; channel c is this group's
                let mut dst: [&mut [std::mem::MaybeUninit<f32>]; 4] = std::array::from_fn(|s| unsafe {
                    std::slice::from_raw_parts_mut(up.get().add(((s * 16 + rq) * cout + c) * cin).cast(), cin)
                });
                let l = |kd: usize| &rows[(kd * 16 + rq) * cin..][..cin];
                for o in 0..cin {
                    for (d, v) in dst.iter_mut().zip(weight_points(l(0)[o], l(1)[o], l(2)[o])) {
                        d[o].write(v);
                    }
                }
            }
        }
    });
    // SAFETY: the groups wrote rows (s, rq, c) for every s, rq and c, cin values each
    unsafe { u.set_len(64 * cout * cin) };
    u
}

/// [`weight_points`] along one axis over lines of `n` values: taps at lines `k step`
/// (k < 3) of `src` to points at lines `q dstep` (q < 4) of `dst`.
#[cfg(target_arch = "x86_64")]
fn axis(src: &[f32], step: usize, dst: &mut [f32], dstep: usize, n: usize) {
    let l = |k: usize| &src[k * step * n..][..n];
    let (a, b, c) = (l(0), l(1), l(2));
    for i in 0..n {
        for (q, v) in weight_points(a[i], b[i], c[i]).into_iter().enumerate() {
            dst[q * dstep * n + i] = v;
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    #[test]
    fn products_cover_every_index_once_by_weight_point() {
        let ps = products(&input_grad::POINT, 4, &input_grad::WEIGHT, 1);
        let mut seen: Vec<usize> = ps.iter().map(|p| p.p).collect();
        seen.sort_unstable();
        assert_eq!(seen, (0..125).collect::<Vec<_>>());
        assert!(ps.windows(2).all(|w| w[0].u <= w[1].u));
        assert!(ps.iter().all(|p| p.points.len() == 1 && p.points[0] < 64 && p.u < 64));
    }

    /// The weight transform against the per-axis formula written out, for a few weight
    /// points and channel pairs.
    #[test]
    fn weight_points_of_3d_taps() {
        let (cout, cin) = (3, 2);
        let w: Vec<f32> = (0..cout * cin * 27).map(|i| ((i * 37) % 29) as f32 - 14.0).collect();
        let u = weight_transform(&w, cout, cin);
        for (co, ci, ud, uh, uw) in [(0, 0, 0, 0, 0), (2, 1, 1, 3, 2), (1, 0, 3, 1, 1)] {
            let taps = &w[(co * cin + ci) * 27..][..27];
            // per axis, the taps a weight point sums: (w2), (w0 + w2), (w0), (w1)
            let sums: [&[usize]; 4] = [&[2], &[0, 2], &[0], &[1]];
            let mut want = 0.0;
            for &kd in sums[ud] {
                for &kh in sums[uh] {
                    for &kw in sums[uw] {
                        want += taps[(kd * 3 + kh) * 3 + kw];
                    }
                }
            }
            let got = u[((((ud * 4 + uh) * 4 + uw) * cout) + co) * cin + ci];
            assert_eq!(got, want, "({co}, {ci}) at ({ud}, {uh}, {uw})");
        }
    }
}
