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
use ops::parallel::{map_indices, written, SharedMut};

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
    // the segment of each pixel, `ns` for an invalid one
    let seg_idx: Vec<u32> = seg.iter().map(|s| s.unwrap_or(ns) as u32).collect();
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
    let pooled: Vec<(Vec<T>, Vec<T>)> = map_indices(
        b * d,
        #[inline(always)]
        |bd| {
            let bi = bd / d;
            let (pp, gp) = (
                &pr.as_slice().expect("contiguous")[bd * p..][..p],
                &gt.as_slice().expect("contiguous")[bd * p..][..p],
            );
            // logs of the whole plane first (a vectorised pass), then the scatter by segment
            // (loops into buffers, not `collect`: a collect is its own function, compiled
            // outside the vectorised frame of `map_indices`)
            let (mut lnp, mut lng) = (vec![T::zero(); p], vec![T::zero(); p]);
            lnp.iter_mut().zip(pp).for_each(|(o, &v)| *o = (v + eps).ln_fast());
            lng.iter_mut().zip(gp).for_each(|(o, &v)| *o = (v + eps).ln_fast());
            let (mut lp, mut lg) = (vec![T::zero(); ns], vec![T::zero(); ns]);
            for j in 0..p {
                if let Some(sg) = seg[bi * p + j] {
                    lp[sg] += lnp[j];
                    lg[sg] += lng[j];
                }
            }
            for sg in 0..ns {
                let c = count[bi * ns + sg].max(1);
                lp[sg] /= T::from_f64(c as f64);
                lg[sg] /= T::from_f64(c as f64);
            }
            (lp, lg)
        },
    );
    // summed in f64 whatever T is (see `pixel_ce`)
    let mut total = 0.0f64;
    for (bd, (lp, lg)) in pooled.iter().enumerate() {
        let bi = bd / d;
        for sg in 0..ns {
            if count[bi * ns + sg] > 0 {
                total -= (lg[sg].exp() * lp[sg]).as_f64();
            }
        }
    }
    let y = ArrayD::from_elem(IxDyn(&[]), T::from_f64(total * inv_n.as_f64()));
    drop((pr, gt));
    prob.graph().op("superpixel_ce", y, &[prob, gt_prob], move |g, need| {
        let g = *g.iter().next().expect("scalar") * inv_n;
        let (pr, gt) = (pv.as_standard_layout(), gv.as_standard_layout());
        let (ps, gs) = (pr.as_slice().expect("contiguous"), gt.as_slice().expect("contiguous"));
        // d/d ln P_s(d) = -P_gt,s(d),  d/d ln P_gt,s(d) = -P_gt,s(d) ln P_s(d); each spread
        // over the segment's valid pixels as (1 / n_s) / (x + eps)
        let spread = |dpp: SharedMut<T>, dgp: SharedMut<T>| {
            map_indices(
                b * d,
                #[inline(always)]
                |bd| {
                    let bi = bd / d;
                    let (lp, lg) = &pooled[bd];
                    // per segment (plus a last, zero entry for invalid pixels) the factor that
                    // multiplies 1 / (x + eps): d/d ln P_s = -P_gt,s, d/d ln P_gt,s = -P_gt,s ln P_s,
                    // each spread over the segment's n_s valid pixels
                    let mut tp = vec![T::zero(); ns + 1];
                    let mut tg = vec![T::zero(); ns + 1];
                    for sg in 0..ns {
                        let c = count[bi * ns + sg];
                        if c > 0 {
                            let w = -lg[sg].exp() * g / T::from_f64(c as f64);
                            tp[sg] = w;
                            tg[sg] = w * lp[sg];
                        }
                    }
                    let idx = &seg_idx[bi * p..(bi + 1) * p];
                    let base = bd * p;
                    // SAFETY: each (image, disparity) plane is written by one task.
                    if need[0] {
                        let out = unsafe { dpp.uninit(base, p) };
                        for ((o, &k), &x) in out.iter_mut().zip(idx).zip(&ps[base..base + p]) {
                            o.write(tp[k as usize] / (x + eps));
                        }
                    }
                    if need[1] {
                        let out = unsafe { dgp.uninit(base, p) };
                        for ((o, &k), &x) in out.iter_mut().zip(idx).zip(&gs[base..base + p]) {
                            o.write(tg[k as usize] / (x + eps));
                        }
                    }
                },
            );
        };
        let (n0, n1) = (if need[0] { b * d * p } else { 0 }, if need[1] { b * d * p } else { 0 });
        let mut dgt = Vec::new();
        // SAFETY: `spread` writes every element of each requested gradient.
        let dprob = unsafe { written(n0, |dpp| dgt = written(n1, |dgp| spread(dpp, dgp))) };
        let arr = |v: Vec<T>| ArrayD::from_shape_vec(IxDyn(&s), v).expect("shape");
        vec![need[0].then(|| arr(dprob)), need[1].then(|| arr(dgt))]
    })
}

/// Reference of [`superpixel_ce`] from tape ops: the geometric-mean pooling of Eq. 2/3 as a
/// matrix product, `ln P_s = ln(P + eps) @ w` with `w [B, HW, S]` the averaging matrix of
/// each image's valid pixels by superpixel, then Eq. 6 over the non-empty superpixels.
pub fn superpixel_ce_reference<T: Float>(
    prob: &Var<T>,
    gt_prob: &Var<T>,
    mask: &ArrayD<T>,
    labels: &ArrayD<i64>,
    num_segments: usize,
) -> Var<T> {
    let s = prob.shape().to_vec();
    assert!(
        s.len() == 4 && gt_prob.shape() == s.as_slice(),
        "superpixel_ce_reference: prob {s:?}, gt {:?}",
        gt_prob.shape()
    );
    let (b, d, p) = (s[0], s[1], s[2] * s[3]);
    let valid: Vec<bool> = mask.iter().map(|&m| m > T::from_f64(0.5)).collect();
    let flat = labels.to_shape((b, p)).expect("labels [B, H, W]").to_owned().into_dyn();
    let (w, count) = ops::superpixel::segment_mean_matrix::<T>(&flat, Some(&valid), num_segments);
    let g = prob.graph();
    let w = g.constant(w);
    let pool = |x: &Var<T>| (x + EPS).log().reshape(&[b, d, p]).matmul(&w);
    let (lp, lg) = (pool(prob), pool(gt_prob));
    let present = ArrayD::from_shape_fn(IxDyn(&[b, 1, num_segments]), |i| {
        T::from_f64(if count[i[0] * num_segments + i[2]] > 0 { 1.0 } else { 0.0 })
    });
    let n = count.iter().filter(|&&c| c > 0).count();
    let inv_n = if n == 0 { 0.0 } else { 1.0 / n as f64 };
    -((lg.exp() * lp) * g.constant(present)).sum_all() * inv_n
}
