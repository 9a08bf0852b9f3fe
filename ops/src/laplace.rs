//! The adaptive Laplace ground-truth distribution (section 3.2; AcfNet's adaptive unimodal
//! ground truth): `P_gt(d) = softmax_d(-|d - d_gt| / sigma)`, `d = 0..D-1`.

use std::rc::Rc;

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Float, Var};

use crate::layout::{pixel_blocks, plane_start};
use crate::parallel::{for_groups, written, SharedMut};
use autograd::shape::standard_slice;

/// Pixels per block: each block sweeps the `D` planes over contiguous pixel runs.
const BLOCK: usize = 512;

/// `dgt, sigma [B, H, W]` -> `[B, D, H, W]`. The gradient flows to `sigma` (the confidence
/// heads learn through it); `dgt` is ground truth and receives none.
pub fn laplace_gt<T: Float>(dgt: &Var<T>, sigma: &Var<T>, maxdisp: usize) -> Var<T> {
    let s = dgt.shape().to_vec();
    assert!(
        s.len() == 3 && sigma.shape() == s.as_slice(),
        "laplace_gt: dgt {s:?} and sigma {:?} must be equal [B, H, W]",
        sigma.shape()
    );
    assert!(maxdisp > 0, "laplace_gt: maxdisp must be positive");
    let (b, p, d) = (s[0], s[1] * s[2], maxdisp);
    // owned: the backward keeps them
    let (gt, sg) = (standard_slice(dgt.value()).into_owned(), standard_slice(sigma.value()).into_owned());
    let work = pixel_blocks(b, p, BLOCK);
    // SAFETY: the blocks cover every pixel of every plane, each plane's columns written
    // (the exponentials) before they are read (the normalisation).
    let y = unsafe { written(b * d * p, |yp| fill(yp, &work, (&gt, &sg), (d, p))) };
    let y = Rc::new(ArrayD::from_shape_vec(IxDyn(&[b, d, s[1], s[2]]), y).expect("shape"));
    let prob = y.clone();
    dgt.graph().op_shared("laplace_gt", y, &[dgt, sigma], move |g, need| {
        if !need[1] {
            return vec![None, None];
        }
        let gs = g.as_standard_layout();
        let (gv, pr) = (gs.as_slice().expect("standard layout"), prob.as_slice().expect("standard layout"));
        // dz_d = P_d (g_d - <g, P>),  d sigma = sum_d dz_d |d - dgt| / sigma^2
        let mut ds = vec![T::zero(); b * p];
        let dp = SharedMut(ds.as_mut_ptr());
        for_groups(
            work.len(),
            #[inline(always)]
            |_, range| {
                let mut dot = [T::zero(); BLOCK];
                for &(bi, j0, len) in &work[range] {
                    let at = |k: usize| plane_start(bi, k, d, p) + j0;
                    dot[..len].fill(T::zero());
                    for k in 0..d {
                        for ((o, &gg), &pp) in dot[..len].iter_mut().zip(&gv[at(k)..][..len]).zip(&pr[at(k)..][..len]) {
                            *o += gg * pp;
                        }
                    }
                    // SAFETY: blocks own disjoint pixels.
                    let out = unsafe { std::slice::from_raw_parts_mut(dp.get().add(bi * p + j0), len) };
                    let g0 = &gt[bi * p + j0..][..len];
                    for k in 0..d {
                        let dk = T::from_f64(k as f64);
                        let (gk, pk) = (&gv[at(k)..][..len], &pr[at(k)..][..len]);
                        for j in 0..len {
                            out[j] += pk[j] * (gk[j] - dot[j]) * (dk - g0[j]).abs();
                        }
                    }
                    for (o, &sv) in out.iter_mut().zip(&sg[bi * p + j0..][..len]) {
                        *o /= sv * sv;
                    }
                }
            },
        );
        vec![None, Some(ArrayD::from_shape_vec(IxDyn(&s), ds).expect("shape"))]
    })
}

/// Reference of [`laplace_gt`] from tape ops: `softmax_d(-|d - d_gt| / sigma)`, no gradient
/// to `dgt`.
pub fn laplace_gt_reference<T: Float>(dgt: &Var<T>, sigma: &Var<T>, maxdisp: usize) -> Var<T> {
    assert!(
        dgt.ndim() == 3 && sigma.shape() == dgt.shape(),
        "laplace_gt_reference: dgt {:?}, sigma {:?}",
        dgt.shape(),
        sigma.shape()
    );
    let ds = ArrayD::from_shape_fn(IxDyn(&[1, maxdisp, 1, 1]), |i| T::from_f64(i[1] as f64));
    let dist = (&dgt.graph().constant(ds) - &dgt.detach().unsqueeze(1)).abs();
    (-(dist / sigma.unsqueeze(1))).softmax(1)
}

/// The forward's blocks: `y [B, D, P]` from `(dgt, sigma) [B, P]`, every element written.
fn fill<T: Float>(yp: SharedMut<T>, work: &[(usize, usize, usize)], (gt, sg): (&[T], &[T]), (d, p): (usize, usize)) {
    for_groups(
        work.len(),
        #[inline(always)]
        |_, range| {
            let (mut m, mut sum) = (vec![T::zero(); BLOCK], vec![T::zero(); BLOCK]);
            for &(bi, j0, len) in &work[range] {
                let (g, sgm) = (&gt[bi * p + j0..][..len], &sg[bi * p + j0..][..len]);
                // The largest logit sits at the disparity nearest d_gt; computing it there with
                // the same operations gives exactly the maximum over d (rounding is monotone),
                // so one pass suffices for the exponentials.
                let top = T::from_f64((d - 1) as f64);
                for ((m, &gv), &sv) in m[..len].iter_mut().zip(g).zip(sgm) {
                    let nearest = gv.round().max(T::zero()).min(top);
                    *m = -(nearest - gv).abs() / sv;
                }
                sum[..len].fill(T::zero());
                for k in 0..d {
                    let dk = T::from_f64(k as f64);
                    // SAFETY: blocks own disjoint pixel columns of every plane.
                    let out = unsafe { yp.uninit(plane_start(bi, k, d, p) + j0, len) };
                    for ((((o, &gv), &sv), &m), s) in out.iter_mut().zip(g).zip(sgm).zip(&m[..len]).zip(&mut sum[..len])
                    {
                        let e = (-(dk - gv).abs() / sv - m).exp_fast();
                        o.write(e);
                        *s += e;
                    }
                }
                for k in 0..d {
                    // SAFETY: as above; the loop before wrote these columns.
                    let out =
                        unsafe { std::slice::from_raw_parts_mut(yp.get().add(plane_start(bi, k, d, p) + j0), len) };
                    out.iter_mut().zip(&sum[..len]).for_each(|(o, &z)| *o /= z);
                }
            }
        },
    );
}
