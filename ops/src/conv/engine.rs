//! The convolution kernels: forward, input gradient and weight gradient of a 3-D
//! convolution on contiguous NC(D)HW buffers, by im2col in tiles and GEMM.
//!
//! Work items are (image, tile of [`tile_len`] output positions). They are split into fixed
//! groups, one per thread; each group reuses one column buffer (memory stays bounded by
//! `threads * cin * kvol * tile`, never a full im2col). The GEMM shapes put the long
//! axis (tile positions) or the 27x longer `cin * kvol` first, where the kernel is fastest:
//! - forward:      `y^T[len, cout]     = col^T[len, ck] * w^T[ck, cout]`  (written into y)
//! - weight grad:  `dw[cout, ck]      += dy[cout, len] * col^T[len, ck]`
//! - input grad:   `dcol^T[len, ck]    = dy^T[len, cout] * w[cout, ck]`, then col2im.
//!
//! A transposed convolution is the adjoint of a convolution: its forward is this input
//! gradient and its input gradient is this forward (see `conv/mod.rs`).

use autograd::ndarray::{ArrayView2, ArrayViewMut2, ShapeBuilder};
use autograd::{gemm_serial, Float};

use super::geometry::Geom;
use super::im2col::{col2im, im2col};
use crate::parallel::{for_groups, SharedMut};

/// Elements of one column buffer: large enough for efficient GEMMs, small enough to stay
/// in cache (1 MB in f32). Measured on the `conv` bench suite: 2^18 beat 2^16..2^21.
const TILE_ELEMS: usize = 1 << 18;

/// Output positions per tile for `ck` column rows: about [`TILE_ELEMS`] / ck, a multiple
/// of 64, between 128 and 512 (256 for a 3x3x3 conv of 32 channels, 512 in 2-D).
pub fn tile_len(ck: usize) -> usize {
    ((TILE_ELEMS / ck.max(1)) / 64 * 64).clamp(128, 512)
}

/// (image, first position, length) of every tile.
fn tiles(g: &Geom, batch: usize, tile: usize) -> Vec<(usize, usize, usize)> {
    let p = g.pout();
    (0..batch).flat_map(|b| (0..p).step_by(tile).map(move |p0| (b, p0, tile.min(p - p0)))).collect()
}

/// `y [B, cout, out] = conv(x [B, cin, inp], w [cout, cin, k]) + bias`.
pub fn forward<T: Float>(g: &Geom, batch: usize, x: &[T], w: &[T], bias: Option<&[T]>) -> Vec<T> {
    let (ck, pout, pin) = (g.ck(), g.pout(), g.pin());
    let mut y = vec![T::zero(); batch * g.cout * pout];
    let tile = tile_len(ck);
    let items = tiles(g, batch, tile);
    let yp = SharedMut(y.as_mut_ptr());
    let wt = ArrayView2::from_shape((ck, g.cout).strides((1, ck)), w).expect("w^T view");
    for_groups(items.len(), |_, range| {
        let mut col = vec![T::zero(); ck * tile];
        for &(b, p0, len) in &items[range] {
            im2col(g, &x[b * g.cin * pin..(b + 1) * g.cin * pin], p0, len, &mut col);
            let a = ArrayView2::from_shape((len, ck).strides((1, len)), &col[..ck * len]).expect("col^T view");
            // SAFETY: tiles cover disjoint output positions, so no two threads write the
            // same element of y; the view stays within image b's [cout, pout] block.
            let mut c = unsafe {
                ArrayViewMut2::from_shape_ptr((len, g.cout).strides((1, pout)), yp.get().add(b * g.cout * pout + p0))
            };
            gemm_serial(T::one(), &a, &wt, T::zero(), &mut c);
            if let Some(bias) = bias {
                for (co, &bv) in bias.iter().enumerate() {
                    c.column_mut(co).mapv_inplace(|v| v + bv);
                }
            }
        }
    });
    y
}

/// Gradients of a convolution from `dy [B, cout, out]`: the input gradient (needs `w`) and
/// the weight gradient (needs `x`), each only when asked for.
pub fn backward<T: Float>(
    g: &Geom,
    batch: usize,
    x: Option<&[T]>,
    w: &[T],
    dy: &[T],
    need_dx: bool,
    need_dw: bool,
) -> (Option<Vec<T>>, Option<Vec<T>>) {
    let (ck, pout, pin) = (g.ck(), g.pout(), g.pin());
    assert!(!need_dw || x.is_some(), "conv backward: the weight gradient needs the input");
    let tile = tile_len(ck);
    let items = tiles(g, batch, tile);
    let wm = ArrayView2::from_shape((g.cout, ck), w).expect("w view");
    let parts = for_groups(items.len(), |_, range| {
        let mut col = vec![T::zero(); if need_dw { ck * tile } else { 0 }];
        let mut dcol = vec![T::zero(); if need_dx { ck * tile } else { 0 }];
        let mut dx = if need_dx { vec![T::zero(); batch * g.cin * pin] } else { Vec::new() };
        let mut dw = if need_dw { vec![T::zero(); g.cout * ck] } else { Vec::new() };
        for &(b, p0, len) in &items[range] {
            let dyb = &dy[b * g.cout * pout..(b + 1) * g.cout * pout];
            if need_dw {
                let xb = &x.expect("checked")[b * g.cin * pin..(b + 1) * g.cin * pin];
                im2col(g, xb, p0, len, &mut col);
                let a = ArrayView2::from_shape((g.cout, len).strides((pout, 1)), &dyb[p0..]).expect("dy tile");
                let bt = ArrayView2::from_shape((len, ck).strides((1, len)), &col[..ck * len]).expect("col^T");
                let mut c = ArrayViewMut2::from_shape((g.cout, ck), &mut dw[..]).expect("dw");
                gemm_serial(T::one(), &a, &bt, T::one(), &mut c);
            }
            if need_dx {
                let a = ArrayView2::from_shape((len, g.cout).strides((1, pout)), &dyb[p0..]).expect("dy^T tile");
                let mut c =
                    ArrayViewMut2::from_shape((len, ck).strides((1, len)), &mut dcol[..ck * len]).expect("dcol^T");
                gemm_serial(T::one(), &a, &wm, T::zero(), &mut c);
                col2im(g, &dcol[..ck * len], p0, len, &mut dx[b * g.cin * pin..(b + 1) * g.cin * pin]);
            }
        }
        (dx, dw)
    });
    // Sum the groups' partial results in group order (deterministic for a thread count).
    let mut parts = parts.into_iter();
    let (mut dx, mut dw) = parts.next().expect("at least one group");
    for (px, pw) in parts {
        dx.iter_mut().zip(&px).for_each(|(a, &b)| *a += b);
        dw.iter_mut().zip(&pw).for_each(|(a, &b)| *a += b);
    }
    (need_dx.then_some(dx), need_dw.then_some(dw))
}

/// Per-channel sum of `dy [B, c, p]`: the bias gradient.
pub fn bias_grad<T: Float>(dy: &[T], batch: usize, c: usize, p: usize) -> Vec<T> {
    let mut out = vec![T::zero(); c];
    for b in 0..batch {
        for (ch, o) in out.iter_mut().enumerate() {
            *o += dy[(b * c + ch) * p..(b * c + ch + 1) * p].iter().copied().sum::<T>();
        }
    }
    out
}
