//! `L_ce`, the pixel-level cross-entropy baseline of the paper's ablation (AcfNet):
//! `L_ce = mean_{p in M} -sum_d P_gt(d, p) ln(P(d, p) + 1e-20)`.

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Float, Var};

/// The `ln` guard of every cross-entropy.
pub const EPS: f64 = 1e-20;

/// `prob, gt_prob [B, D, H, W]`, `mask [B, H, W]` -> scalar. 0 with a zero gradient where
/// no pixel is valid. Gradients: `-M P_gt / (P + eps) / |M|` to `prob`,
/// `-M ln(P + eps) / |M|` to `gt_prob`.
pub fn pixel_ce<T: Float>(prob: &Var<T>, gt_prob: &Var<T>, mask: &ArrayD<T>) -> Var<T> {
    let s = prob.shape().to_vec();
    assert!(
        s.len() == 4 && gt_prob.shape() == s.as_slice() && mask.shape() == [s[0], s[2], s[3]],
        "pixel_ce: prob {s:?}, gt_prob {:?} and mask {:?} must be [B, D, H, W] and [B, H, W]",
        gt_prob.shape(),
        mask.shape()
    );
    let (b, d, p) = (s[0], s[1], s[2] * s[3]);
    let n = crate::mask::count(mask);
    let inv = if n == 0 { T::zero() } else { T::from_f64(1.0 / n as f64) };
    let (pv, gv) = (prob.shared(), gt_prob.shared());
    let (pr, gt) = (pv.as_standard_layout(), gv.as_standard_layout());
    let (ps, gs) = (pr.as_slice().expect("contiguous"), gt.as_slice().expect("contiguous"));
    let ms: Vec<bool> = mask.iter().map(|&m| m > T::from_f64(0.5)).collect();
    let eps = T::from_f64(EPS);
    // The sum runs in f64 whatever T is: a serial f32 sum of millions of positive terms
    // rounds each small term against a large total, always the same way (3.6e-3 relative
    // low at 2 x 48 x 256 x 256 terms, where PyTorch's pairwise sum is within 2e-8).
    let mut total = 0.0f64;
    for bi in 0..b {
        for k in 0..d {
            for j in 0..p {
                if ms[bi * p + j] {
                    let i = ops::layout::plane_start(bi, k, d, p) + j;
                    total -= (gs[i] * (ps[i] + eps).ln_fast()).as_f64();
                }
            }
        }
    }
    let y = ArrayD::from_elem(IxDyn(&[]), T::from_f64(total * inv.as_f64()));
    drop((pr, gt));
    prob.graph().op("pixel_ce", y, &[prob, gt_prob], move |g, need| {
        let g = *g.iter().next().expect("scalar") * inv;
        let (pr, gt) = (pv.as_standard_layout(), gv.as_standard_layout());
        let (ps, gs) = (pr.as_slice().expect("contiguous"), gt.as_slice().expect("contiguous"));
        let grad = |f: &dyn Fn(usize) -> T| {
            let mut out = vec![T::zero(); b * d * p];
            for bi in 0..b {
                for k in 0..d {
                    for j in 0..p {
                        if ms[bi * p + j] {
                            let i = ops::layout::plane_start(bi, k, d, p) + j;
                            out[i] = f(i) * g;
                        }
                    }
                }
            }
            ArrayD::from_shape_vec(IxDyn(&s), out).expect("shape")
        };
        vec![need[0].then(|| grad(&|i| -gs[i] / (ps[i] + eps))), need[1].then(|| grad(&|i| -(ps[i] + eps).ln()))]
    })
}

/// Reference of [`pixel_ce`] from tape ops: `-sum_d P_gt ln(P + eps)`, masked mean.
pub fn pixel_ce_reference<T: Float>(prob: &Var<T>, gt_prob: &Var<T>, mask: &ArrayD<T>) -> Var<T> {
    let ce = -(gt_prob * &(prob + EPS).log()).sum_axes(&[1], false);
    crate::mask::masked_mean(&ce, mask)
}
