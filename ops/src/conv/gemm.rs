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

/// `[B, c, P]` as `[c, B P]` (a copy; for one image, the buffer itself).
fn batch_inside(a: &[f32], batch: usize, c: usize, p: usize) -> std::borrow::Cow<'_, [f32]> {
    if batch == 1 {
        return std::borrow::Cow::Borrowed(a);
    }
    let mut out = vec![0f32; a.len()];
    for b in 0..batch {
        for ch in 0..c {
            out[ch * batch * p + b * p..][..p].copy_from_slice(&a[(b * c + ch) * p..][..p]);
        }
    }
    std::borrow::Cow::Owned(out)
}

/// `[c, B P]` back to `[B, c, P]`, plus `bias[c]` where given.
fn batch_outside(a: Vec<f32>, batch: usize, c: usize, p: usize, bias: Option<&[f32]>) -> Vec<f32> {
    let mut out = if batch == 1 {
        a
    } else {
        let mut out = vec![0f32; a.len()];
        for b in 0..batch {
            for ch in 0..c {
                out[(b * c + ch) * p..][..p].copy_from_slice(&a[ch * batch * p + b * p..][..p]);
            }
        }
        out
    };
    if let Some(bias) = bias {
        // rows are (b, ch) in order, so row k is channel k % c
        for (k, row) in out.chunks_exact_mut(p).enumerate() {
            let bv = bias[k % c];
            row.iter_mut().for_each(|v| *v += bv);
        }
    }
    out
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
/// `a` is addressed by its row and column strides, `b` is row-major, `c` row-major.
fn gemm_by_rows(rows: usize, k: usize, n: usize, a: &[f32], a_strides: (usize, usize), b: &[f32]) -> Vec<f32> {
    let mut c = vec![0f32; rows * n];
    let cp = SharedMut(c.as_mut_ptr());
    let bv = ArrayView2::from_shape((k, n), b).expect("b view");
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
    let col = columns(g, batch, x);
    let y = gemm_by_rows(g.cout, ck, batch * p, w, (ck, 1), &col);
    batch_outside(y, batch, g.cout, p, bias)
}

/// `dw [cout, cin, k]` of `<y, dy>` from `x` and `dy [B, cout, out]`.
pub fn weight_grad(g: &Geom, batch: usize, x: &[f32], dy: &[f32]) -> Vec<f32> {
    let (ck, p) = (g.ck(), g.pout());
    let n = batch * p;
    let col = columns(g, batch, x);
    // col^T [BP, ck] as the row-major right operand: transposed once (it is small)
    let colt = super::geometry::transposed(&col, ck, n);
    let dyi = batch_inside(dy, batch, g.cout, p);
    gemm_by_rows(g.cout, n, ck, &dyi, (n, 1), &colt)
}

/// `dx [B, cin, inp]` of `<y, dy>` from `w` and `dy [B, cout, out]`.
pub fn input_grad(g: &Geom, batch: usize, w: &[f32], dy: &[f32]) -> Vec<f32> {
    let (ck, p, pin) = (g.ck(), g.pout(), g.pin());
    let n = batch * p;
    let dyi = batch_inside(dy, batch, g.cout, p);
    // w^T [ck, cout]: w's column and row strides swapped
    let dcol = gemm_by_rows(ck, g.cout, n, w, (1, ck), &dyi);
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
