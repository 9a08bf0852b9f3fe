//! The stride-1 Winograd entry points: which algorithm a geometry takes (by kernel depth,
//! [`crate::conv::Accuracy`] and shape), and the chunked forward that runs any [`Scheme`].

use super::f23::F23;
use super::f43::{f244_pays, F43};
use super::scheme::{RowPoints, Scheme, Tiling};
use super::weight_grad::grad_run;
use crate::conv::geometry::Geom;
use crate::conv::simd;
use crate::parallel::{for_groups, Scratch, SharedMut};

/// `y [B, cout, out] = conv(x [B, cin, inp], w [cout, cin, k]) + bias` for a geometry
/// that `plan.rs` sends here.
pub fn forward(g: &Geom, batch: usize, x: &[f32], w: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    forward_relu(g, batch, x, w, bias, false)
}

/// [`forward`], then `relu` of every output where `relu` is set, in the output transform
/// (the value it would store, or `+0`: the tape's `relu` bit for bit).
pub fn forward_relu(g: &Geom, batch: usize, x: &[f32], w: &[f32], bias: Option<&[f32]>, relu: bool) -> Vec<f32> {
    assert!(crate::conv::plan::winograd_shape(g) && crate::conv::kernel::enabled(), "winograd::forward on {g:?}");
    assert!(x.len() == batch * g.cin * g.pin() && w.len() == g.cout * g.ck() && bias.is_none_or(|b| b.len() == g.cout));
    if g.k[0] == 3 {
        if f244_pays(g, batch) {
            run::<F43<4>>(g, batch, x, w, bias, relu)
        } else {
            run::<F23<4>>(g, batch, x, w, bias, relu)
        }
    } else if crate::conv::accuracy() == crate::conv::Accuracy::Accurate {
        run::<F23<1>>(g, batch, x, w, bias, relu)
    } else {
        run::<F43<1>>(g, batch, x, w, bias, relu)
    }
}

/// The weight gradient `dw [cout, cin, k] = sum_positions dy x` of a geometry that
/// `plan.rs`, by the transposed algorithm: per point `p`, `dU[p, ci, co] = sum_t
/// V[p, ci, t] D[p, co, t]` over all tiles t, with `V` the forward's input transform and
/// `D = A dy A^T` (on each axis) the output gradient's; then `dw = G^T dU G`. Each group of
/// chunks sums its own `dU`, and the groups are added in order. The per-point products run
/// on the outer-product kernel at 32 or more channels each way (a multiple of 16 out),
/// else on the dot kernel.
pub fn weight_grad(g: &Geom, batch: usize, x: &[f32], dy: &[f32]) -> Vec<f32> {
    assert!(crate::conv::plan::winograd_shape(g) && crate::conv::kernel::enabled(), "winograd::weight_grad on {g:?}");
    assert!(x.len() == batch * g.cin * g.pin() && dy.len() == batch * g.cout * g.pout());
    if g.k[0] == 3 {
        if f244_pays(g, batch) {
            grad_run::<F43<4>>(g, batch, x, dy)
        } else {
            grad_run::<F23<4>>(g, batch, x, dy)
        }
    } else if crate::conv::accuracy() == crate::conv::Accuracy::Accurate {
        grad_run::<F23<1>>(g, batch, x, dy)
    } else {
        grad_run::<F43<1>>(g, batch, x, dy)
    }
}

/// The forward by scheme `S` (through `relu` where set).
fn run<S: Scheme>(g: &Geom, batch: usize, x: &[f32], w: &[f32], bias: Option<&[f32]>, relu: bool) -> Vec<f32> {
    let np = S::NP;
    let (cin, cout) = (g.cin, g.cout);
    let tl = Tiling::of(g.out, S::TILE, batch, S::CHUNK_TILES);
    let u = S::weights(w, cin, cout);
    let n = batch * cout * g.pout();
    // uninitialised: the output transform writes every element
    let mut y: Vec<f32> = Vec::with_capacity(n);
    let yp = SharedMut(y.as_mut_ptr());
    let broken = crate::conv::knobs::get().broken_winograd;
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
                (offs, offs_t) = (crate::conv::kernel::strided_rows(cin, t), t);
            }
            for p in 0..np {
                // SAFETY: the kernel is available (`plan.rs`); V[p] holds cin rows of t
                // tiles, U[p] cin x cout weights, M[p] cout rows of t, all this group's own
                unsafe {
                    let up = &u[p * cin * cout..(p + 1) * cin * cout];
                    crate::conv::kernel::tile_gemm(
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
