//! Convolutions with few output positions and many channels (PCW-Net's trunk at 1/16 and
//! 1/32: 256 channels at 8x16, 512 at 4x8), as whole-batch GEMMs split by rows.
//!
//! The other routes split their work by image and tile of positions: one image of 32
//! positions is a single work item, so one thread of the pool does it all, on a kernel
//! built for long rows of positions; and Winograd's transformed weights (4x the weight,
//! 38 MB at 512 channels) are written and read for a product over one or two tiles. Here
//! the column matrix of the whole batch, `col [ck, B P]` (small, since `P` is), is built
//! once, and each pass is one GEMM whose rows are split into fixed blocks, one per thread:
//! - forward:      `y[cout, BP]  = w[cout, ck] col[ck, BP]` (blocks of output channels);
//! - weight grad:  `dw[cout, ck] = dy[cout, BP] col^T[BP, ck]` (blocks of output channels);
//! - input grad:   `dcol[ck, BP] = w^T[ck, cout] dy[cout, BP]` (blocks of column rows), then
//!   col2im per image.
//!
//! `[cout, BP]` is `[B, cout, P]` with the batch moved inside; for one image the two are
//! the same buffer. Each value is one GEMM's dot product over the whole `K`, whatever the
//! blocks, so a thread count always gives the same bits.

use autograd::gemm_serial;
use autograd::ndarray::{ArrayView2, ArrayViewMut2, ShapeBuilder};

use super::geometry::Geom;
use super::im2col::{col2im, im2col};
use crate::parallel::{for_groups, SharedMut};

/// `a [n0, n1, p]` with its two outer axes swapped, `[n1, n0, p]`: `[B, c, P]` as
/// `[c, B P]` and back (a copy; the buffer itself where either axis is 1).
fn swap_outer(a: std::borrow::Cow<'_, [f32]>, n0: usize, n1: usize, p: usize) -> std::borrow::Cow<'_, [f32]> {
    if n0 == 1 || n1 == 1 {
        return a;
    }
    let mut out = vec![0f32; a.len()];
    for i in 0..n0 {
        for j in 0..n1 {
            out[(j * n0 + i) * p..][..p].copy_from_slice(&a[(i * n1 + j) * p..][..p]);
        }
    }
    std::borrow::Cow::Owned(out)
}

/// The column matrix of the whole batch, `[ck, B P]`.
fn columns(g: &Geom, batch: usize, x: &[f32]) -> Vec<f32> {
    let (ck, p, pin) = (g.ck(), g.pout(), g.pin());
    let n = batch * p;
    let mut col = vec![0f32; ck * n];
    let mut one = if batch == 1 { Vec::new() } else { vec![0f32; ck * p] };
    for b in 0..batch {
        let xb = &x[b * g.cin * pin..(b + 1) * g.cin * pin];
        if batch == 1 {
            im2col(g, xb, 0, p, &mut col);
        } else {
            im2col(g, xb, 0, p, &mut one);
            for r in 0..ck {
                col[r * n + b * p..][..p].copy_from_slice(&one[r * p..][..p]);
            }
        }
    }
    col
}

/// `c[rows, n] = a[rows, k] b[k, n]` with `a`'s rows split into one fixed block per thread;
/// `a` and `b` are addressed by their (row, column) strides (a transposed operand is a
/// view, not a copy), `c` is row-major.
fn gemm_by_rows(
    (rows, k, n): (usize, usize, usize),
    (a, a_strides): (&[f32], (usize, usize)),
    (b, b_strides): (&[f32], (usize, usize)),
) -> Vec<f32> {
    let mut c = vec![0f32; rows * n];
    let cp = SharedMut(c.as_mut_ptr());
    let bv = ArrayView2::from_shape((k, n).strides(b_strides), b).expect("b view");
    for_groups(rows, |_, range| {
        if range.is_empty() {
            return;
        }
        let (r0, m) = (range.start, range.len());
        let av = ArrayView2::from_shape((m, k).strides(a_strides), &a[r0 * a_strides.0..]).expect("a block");
        // SAFETY: the groups' row ranges are disjoint, so each writes its own rows of c
        let mut cv = unsafe { ArrayViewMut2::from_shape_ptr((m, n), cp.get().add(r0 * n)) };
        gemm_serial(1.0, &av, &bv, 0.0, &mut cv);
    });
    c
}

/// `y [B, cout, out] = conv(x [B, cin, inp], w [cout, cin, k]) + bias`.
pub fn forward(g: &Geom, batch: usize, x: &[f32], w: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    let (ck, p) = (g.ck(), g.pout());
    let n = batch * p;
    let col = columns(g, batch, x);
    let y = gemm_by_rows((g.cout, ck, n), (w, (ck, 1)), (&col, (n, 1)));
    let mut y = swap_outer(y.into(), g.cout, batch, p).into_owned();
    if let Some(bias) = bias {
        // rows of `[B, cout, P]` are (b, co) in order, so row r is channel r % cout
        for (r, row) in y.chunks_exact_mut(p).enumerate() {
            let bv = bias[r % g.cout];
            row.iter_mut().for_each(|v| *v += bv);
        }
    }
    y
}

/// `dw [cout, cin, k]` of `<y, dy>` from `x` and `dy [B, cout, out]`.
pub fn weight_grad(g: &Geom, batch: usize, x: &[f32], dy: &[f32]) -> Vec<f32> {
    let (ck, p) = (g.ck(), g.pout());
    let n = batch * p;
    let col = columns(g, batch, x);
    let dyi = swap_outer(dy.into(), batch, g.cout, p);
    // col^T [BP, ck]: col [ck, BP] read with its strides swapped
    gemm_by_rows((g.cout, n, ck), (&dyi, (n, 1)), (&col, (1, n)))
}

/// `dx [B, cin, inp]` of `<y, dy>` from `w` and `dy [B, cout, out]`.
pub fn input_grad(g: &Geom, batch: usize, w: &[f32], dy: &[f32]) -> Vec<f32> {
    let (ck, p, pin) = (g.ck(), g.pout(), g.pin());
    let n = batch * p;
    let dyi = swap_outer(dy.into(), batch, g.cout, p);
    // w^T [ck, cout]: w's column and row strides swapped
    let dcol = gemm_by_rows((ck, g.cout, n), (w, (1, ck)), (&dyi, (n, 1)));
    let mut dx = vec![0f32; batch * g.cin * pin];
    let dxp = SharedMut(dx.as_mut_ptr());
    for_groups(batch, |_, images| {
        let mut one = vec![0f32; if batch == 1 { 0 } else { ck * p }];
        for b in images {
            let cols = if batch == 1 {
                &dcol[..]
            } else {
                for r in 0..ck {
                    one[r * p..][..p].copy_from_slice(&dcol[r * n + b * p..][..p]);
                }
                &one[..]
            };
            // SAFETY: image b's block of dx, which no other group touches
            let dxb = unsafe { std::slice::from_raw_parts_mut(dxp.get().add(b * g.cin * pin), g.cin * pin) };
            col2im(g, cols, 0, p, dxb);
        }
    });
    dx
}
