//! PCW-Net's refinement correlation over a window of shifts (the published
//! `build_corrleation_volume` with one group): `left, right [B, C, H, W]` ->
//! `[B, 2r + 1, H, W]`, channel `k = s + r` for the shift `s` in `[-r, r]`:
//! - `s >= 0`: `V[x] = mean_c L[c, x] R[c, x - s]` for `x >= s`, 0 elsewhere (GwcNet's
//!   correlation of one group);
//! - `s < 0`: `V[x] = mean_c L[c, x] R[c, W - n + x]` for `x < n`, 0 elsewhere, with
//!   `n = min(-s, W)`. This is the published slicing, kept because the published weights
//!   were trained with it: it pairs the first `n` columns of `L` with the last `n` of `R`
//!   (the evident intent was `R[c, x - s]` for `x < W + s`).
//!
//! Fused: one pass per (image, shift) forward, one per (image, channel) backward.

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::shape::standard_slice;
use autograd::{Float, Var};

use crate::parallel::{map_indices, SharedMut};

/// For shift `s` on rows of `w`: the left columns `x0..x1` that pair with right columns
/// from `r0` on, one to one.
fn pairing(s: isize, w: usize) -> (usize, usize, usize) {
    if s >= 0 {
        ((s as usize).min(w), w, 0)
    } else {
        let n = (s.unsigned_abs()).min(w);
        (0, n, w - n)
    }
}

/// The correlation window of radius `radius` (see the module doc).
pub fn corr_window<T: Float>(left: &Var<T>, right: &Var<T>, radius: usize) -> Var<T> {
    assert!(
        left.ndim() == 4 && left.shape() == right.shape(),
        "corr_window: left {:?} and right {:?} must be equal [B,C,H,W]",
        left.shape(),
        right.shape()
    );
    let [b, c, h, w] = [left.shape()[0], left.shape()[1], left.shape()[2], left.shape()[3]];
    let k_n = 2 * radius + 1;
    let inv = T::from_f64(1.0 / c as f64);
    let plane = h * w;
    let shift = move |k: usize| k as isize - radius as isize;
    let (ls, rs) = (standard_slice(left.value()), standard_slice(right.value()));
    let mut y = vec![T::zero(); b * k_n * plane];
    let yp = SharedMut(y.as_mut_ptr());
    map_indices(b * k_n, |bk| {
        let (bi, k) = (bk / k_n, bk % k_n);
        let (x0, x1, r0) = pairing(shift(k), w);
        // SAFETY: each (image, shift) writes its own [H, W] plane
        let out = unsafe { std::slice::from_raw_parts_mut(yp.get().add(bk * plane), plane) };
        for ch in 0..c {
            let base = (bi * c + ch) * plane;
            for row in 0..h {
                let (lrow, rrow) = (&ls[base + row * w..][..w], &rs[base + row * w..][..w]);
                let orow = &mut out[row * w..(row + 1) * w];
                for ((o, &lv), &rv) in orow[x0..x1].iter_mut().zip(&lrow[x0..x1]).zip(&rrow[r0..]) {
                    *o += lv * rv;
                }
            }
        }
        out.iter_mut().for_each(|v| *v *= inv);
    });
    let y = ArrayD::from_shape_vec(IxDyn(&[b, k_n, h, w]), y).expect("shape");
    let (lv, rv) = (left.shared(), right.shared());
    let out = left.graph().op("corr_window", y, &[left, right], move |dy, need| {
        let dys = standard_slice(&dy);
        let (ls, rs) = (standard_slice(&lv), standard_slice(&rv));
        let mut dl = vec![T::zero(); if need[0] { b * c * plane } else { 0 }];
        let mut dr = vec![T::zero(); if need[1] { b * c * plane } else { 0 }];
        let (dlp, drp) = (SharedMut(dl.as_mut_ptr()), SharedMut(dr.as_mut_ptr()));
        map_indices(b * c, |bc| {
            let bi = bc / c;
            let base = bc * plane;
            for k in 0..k_n {
                let (x0, x1, r0) = pairing(shift(k), w);
                let len = x1 - x0;
                let gv = &dys[(bi * k_n + k) * plane..][..plane];
                for row in 0..h {
                    let grow = &gv[row * w + x0..][..len];
                    let (lrow, rrow) = (&ls[base + row * w..][..w], &rs[base + row * w..][..w]);
                    if need[0] {
                        // SAFETY: each (image, channel) writes its own planes of dl and dr
                        let o = unsafe { std::slice::from_raw_parts_mut(dlp.get().add(base + row * w), w) };
                        for ((o, &g), &r) in o[x0..x1].iter_mut().zip(grow).zip(&rrow[r0..]) {
                            *o += g * r * inv;
                        }
                    }
                    if need[1] {
                        let o = unsafe { std::slice::from_raw_parts_mut(drp.get().add(base + row * w), w) };
                        for ((o, &g), &l) in o[r0..r0 + len].iter_mut().zip(grow).zip(&lrow[x0..x1]) {
                            *o += g * l * inv;
                        }
                    }
                }
            }
        });
        let arr = |v: Vec<T>| ArrayD::from_shape_vec(IxDyn(&[b, c, h, w]), v).expect("shape");
        vec![need[0].then(|| arr(dl)), need[1].then(|| arr(dr))]
    });
    // per shift: the paired columns' product, its channel mean, padded back to W
    out.graph().lower(&out, |l| {
        use autograd::lower::Attr;
        let (lv, rv) = (l.input(left), l.input(right));
        let axis3 = l.ints(&[3]);
        let planes: Vec<_> = (0..k_n)
            .map(|k| {
                let (x0, x1, r0) = pairing(shift(k), w);
                if x1 == x0 {
                    return l.floats(ArrayD::zeros(IxDyn(&[b, 1, h, w])));
                }
                let (a0, a1, b0, b1) = (
                    l.ints(&[x0 as i64]),
                    l.ints(&[x1 as i64]),
                    l.ints(&[r0 as i64]),
                    l.ints(&[(r0 + x1 - x0) as i64]),
                );
                let ls = l.node("Slice", &[lv, a0, a1, axis3], vec![]);
                let rs = l.node("Slice", &[rv, b0, b1, axis3], vec![]);
                let m = l.node("Mul", &[ls, rs], vec![]);
                let m = l.node("ReduceMean", &[m], vec![("axes", Attr::Ints(vec![1])), ("keepdims", Attr::Int(1))]);
                let pads = l.ints(&[0, 0, 0, x0 as i64, 0, 0, 0, (w - x1) as i64]);
                l.node("Pad", &[m, pads], vec![])
            })
            .collect();
        l.node("Concat", &planes, vec![("axis", Attr::Int(1))])
    });
    out
}
