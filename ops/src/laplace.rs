//! The adaptive Laplace ground-truth distribution (section 3.2; AcfNet's adaptive unimodal
//! ground truth): `P_gt(d) = softmax_d(-|d - d_gt| / sigma)`, `d = 0..D-1`.

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Float, Var};

use crate::parallel::{map_indices, SharedMut};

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
    let gt: Vec<T> = dgt.value().iter().copied().collect();
    let sg: Vec<T> = sigma.value().iter().copied().collect();
    let mut y = vec![T::zero(); b * d * p];
    let yp = SharedMut(y.as_mut_ptr());
    map_indices(b, |bi| {
        let yp = yp;
        // SAFETY: each image writes its own [D, H, W] block.
        let out = unsafe { std::slice::from_raw_parts_mut(yp.0.add(bi * d * p), d * p) };
        let (g, sgm) = (&gt[bi * p..(bi + 1) * p], &sg[bi * p..(bi + 1) * p]);
        let mut m = vec![T::neg_infinity(); p];
        for k in 0..d {
            let dk = T::from_f64(k as f64);
            let plane = &mut out[k * p..(k + 1) * p];
            for j in 0..p {
                let z = -(dk - g[j]).abs() / sgm[j];
                plane[j] = z;
                m[j] = m[j].max(z);
            }
        }
        let mut sum = vec![T::zero(); p];
        for k in 0..d {
            for (j, v) in out[k * p..(k + 1) * p].iter_mut().enumerate() {
                *v = (*v - m[j]).exp();
                sum[j] += *v;
            }
        }
        for k in 0..d {
            out[k * p..(k + 1) * p].iter_mut().zip(&sum).for_each(|(v, &z)| *v /= z);
        }
    });
    let y = ArrayD::from_shape_vec(IxDyn(&[b, d, s[1], s[2]]), y).expect("shape");
    let prob: Vec<T> = y.iter().copied().collect();
    dgt.graph().op("laplace_gt", y, &[dgt, sigma], move |g, need| {
        if !need[1] {
            return vec![None, None];
        }
        let gs = g.as_standard_layout();
        let gv = gs.as_slice().expect("standard layout");
        // dz_d = P_d (g_d - <g, P>),  d sigma = sum_d dz_d |d - dgt| / sigma^2
        let parts: Vec<Vec<T>> = map_indices(b, |bi| {
            let (pr, gg) = (&prob[bi * d * p..(bi + 1) * d * p], &gv[bi * d * p..(bi + 1) * d * p]);
            let mut dot = vec![T::zero(); p];
            for k in 0..d {
                for j in 0..p {
                    dot[j] += gg[k * p + j] * pr[k * p + j];
                }
            }
            let mut ds = vec![T::zero(); p];
            for k in 0..d {
                let dk = T::from_f64(k as f64);
                for j in 0..p {
                    let dz = pr[k * p + j] * (gg[k * p + j] - dot[j]);
                    ds[j] += dz * (dk - gt[bi * p + j]).abs();
                }
            }
            ds.iter().enumerate().map(|(j, &v)| v / (sg[bi * p + j] * sg[bi * p + j])).collect()
        });
        vec![None, Some(ArrayD::from_shape_vec(IxDyn(&s), parts.concat()).expect("shape"))]
    })
}
