//! `L_sce`, the superpixel cross-entropy (Eq. 2, 3 and 6).
//!
//! For each superpixel `s` of an image, with `n_s` valid pixels (`p in s, p in M`), the
//! predicted and ground-truth distributions are pooled by their geometric mean (Eq. 2/3):
//!
//! `ln P_s(d) = (1 / n_s) sum_{p in s, p in M} ln(P(d, p) + 1e-20)`, likewise `P_gt,s`,
//!
//! without renormalisation, and (Eq. 6)
//!
//! `L_sce = (1 / N_s) sum_s -sum_d P_gt,s(d) ln P_s(d)`,
//!
//! over the `N_s` superpixels holding at least one valid pixel, all images of the batch
//! together. Each image has its own superpixels. Fused: per-segment sums over disparity
//! planes (parallel over planes), never a one-hot matrix.

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Float, Var};
use ops::parallel::{map_indices, SharedMut};

use crate::pixel_ce::EPS;

/// `prob, gt_prob [B, D, H, W]`, `mask [B, H, W]`, `labels [B, H, W]` in
/// `0..num_segments` -> scalar. 0 with a zero gradient where no pixel is valid.
pub fn superpixel_ce<T: Float>(
    prob: &Var<T>,
    gt_prob: &Var<T>,
    mask: &ArrayD<T>,
    labels: &ArrayD<i64>,
    num_segments: usize,
) -> Var<T> {
    let s = prob.shape().to_vec();
    assert!(
        s.len() == 4
            && gt_prob.shape() == s.as_slice()
            && mask.shape() == [s[0], s[2], s[3]]
            && labels.shape() == mask.shape(),
        "superpixel_ce: prob {s:?}, gt_prob {:?}, mask {:?}, labels {:?} must be [B, D, H, W] and [B, H, W]",
        gt_prob.shape(),
        mask.shape(),
        labels.shape()
    );
    let (b, d, p, ns) = (s[0], s[1], s[2] * s[3], num_segments);
    // per pixel: its segment if valid
    let seg: Vec<Option<usize>> = mask
        .iter()
        .zip(labels.iter())
        .map(|(&m, &l)| {
            assert!(l >= 0 && (l as usize) < ns, "superpixel_ce: label {l} outside 0..{ns}");
            (m > T::from_f64(0.5)).then_some(l as usize)
        })
        .collect();
    let mut count = vec![0usize; b * ns];
    for (i, sg) in seg.iter().enumerate() {
        if let Some(sg) = sg {
            count[(i / p) * ns + sg] += 1;
        }
    }
    let present = count.iter().filter(|&&c| c > 0).count();
    let inv_n = if present == 0 { T::zero() } else { T::from_f64(1.0 / present as f64) };
    let (pv, gv) = (prob.shared(), gt_prob.shared());
    let (pr, gt) = (pv.as_standard_layout(), gv.as_standard_layout());
    let eps = T::from_f64(EPS);
    // mean log-probabilities per (image, disparity, segment)
    let pooled: Vec<(Vec<T>, Vec<T>)> = map_indices(b * d, |bd| {
        let bi = bd / d;
        let (pp, gp) =
            (&pr.as_slice().expect("contiguous")[bd * p..][..p], &gt.as_slice().expect("contiguous")[bd * p..][..p]);
        let (mut lp, mut lg) = (vec![T::zero(); ns], vec![T::zero(); ns]);
        for j in 0..p {
            if let Some(sg) = seg[bi * p + j] {
                lp[sg] += (pp[j] + eps).ln();
                lg[sg] += (gp[j] + eps).ln();
            }
        }
        for sg in 0..ns {
            let c = count[bi * ns + sg].max(1);
            lp[sg] /= T::from_f64(c as f64);
            lg[sg] /= T::from_f64(c as f64);
        }
        (lp, lg)
    });
    let mut total = T::zero();
    for (bd, (lp, lg)) in pooled.iter().enumerate() {
        let bi = bd / d;
        for sg in 0..ns {
            if count[bi * ns + sg] > 0 {
                total -= lg[sg].exp() * lp[sg];
            }
        }
    }
    let y = ArrayD::from_elem(IxDyn(&[]), total * inv_n);
    drop((pr, gt));
    prob.graph().op("superpixel_ce", y, &[prob, gt_prob], move |g, need| {
        let g = *g.iter().next().expect("scalar") * inv_n;
        let (pr, gt) = (pv.as_standard_layout(), gv.as_standard_layout());
        let (ps, gs) = (pr.as_slice().expect("contiguous"), gt.as_slice().expect("contiguous"));
        // d/d ln P_s(d) = -P_gt,s(d),  d/d ln P_gt,s(d) = -P_gt,s(d) ln P_s(d); each spread
        // over the segment's valid pixels as (1 / n_s) / (x + eps)
        let mut dprob = vec![T::zero(); if need[0] { b * d * p } else { 0 }];
        let mut dgt = vec![T::zero(); if need[1] { b * d * p } else { 0 }];
        let (dpp, dgp) = (SharedMut(dprob.as_mut_ptr()), SharedMut(dgt.as_mut_ptr()));
        map_indices(b * d, |bd| {
            let (dpp, dgp) = (dpp, dgp);
            let bi = bd / d;
            let (lp, lg) = &pooled[bd];
            for j in 0..p {
                if let Some(sg) = seg[bi * p + j] {
                    let inv_c = T::from_f64(1.0 / count[bi * ns + sg] as f64);
                    let pg = lg[sg].exp();
                    let i = bd * p + j;
                    // SAFETY: each (image, disparity) plane is written by one task.
                    unsafe {
                        if need[0] {
                            *dpp.0.add(i) = -pg * inv_c / (ps[i] + eps) * g;
                        }
                        if need[1] {
                            *dgp.0.add(i) = -pg * lp[sg] * inv_c / (gs[i] + eps) * g;
                        }
                    }
                }
            }
        });
        let arr = |v: Vec<T>| ArrayD::from_shape_vec(IxDyn(&s), v).expect("shape");
        vec![need[0].then(|| arr(dprob)), need[1].then(|| arr(dgt))]
    })
}
