//! The regression loss: masked smooth L1 per stage, and its stage-weighted sum.
//!
//! `L_reg = sum_i w_i mean_{p in M} SmoothL1(d_hat_i(p) - d_gt(p))`, with
//! `SmoothL1(x) = x^2 / 2` for `|x| < 1`, `|x| - 1/2` otherwise (beta 1), `M` the valid
//! pixels of the whole batch and `w_i` the network's stage weights (GwcNet's four
//! `[0.5, 0.5, 0.7, 1.0]`, PSMNet's three `[0.5, 0.7, 1.0]`).

use autograd::ndarray::ArrayD;
use autograd::{Float, Var};

/// `mean_{p: mask(p) = 1} SmoothL1(pred(p) - target(p))`; `pred`, `target`, `mask` of one
/// shape (`[B, H, W]`). 0 with a zero gradient where no pixel is valid. Fused: one pass,
/// gradient `clamp(pred - target, -1, 1) / |M|` to `pred` (and its negation to `target`).
pub fn smooth_l1<T: Float>(pred: &Var<T>, target: &Var<T>, mask: &ArrayD<T>) -> Var<T> {
    assert!(
        pred.shape() == target.shape() && pred.shape() == mask.shape(),
        "smooth_l1: pred {:?}, target {:?} and mask {:?} must agree",
        pred.shape(),
        target.shape(),
        mask.shape()
    );
    let n = crate::mask::count(mask);
    let inv = if n == 0 { T::zero() } else { T::from_f64(1.0 / n as f64) };
    let half = T::from_f64(0.5);
    // summed in f64 whatever T is: a serial f32 sum over a batch's pixels drifts (see
    // `pixel_ce`)
    let mut total = 0.0f64;
    for ((&p, &t), &m) in pred.value().iter().zip(target.value().iter()).zip(mask.iter()) {
        if m > half {
            let x = (p - t).abs();
            total += (if x < T::one() { half * x * x } else { x - half }).as_f64();
        }
    }
    let y = ArrayD::from_elem(autograd::ndarray::IxDyn(&[]), T::from_f64(total * inv.as_f64()));
    let (pv, tv, mv) = (pred.shared(), target.shared(), mask.clone());
    // the kinks: |x| = 1 between the two pieces (0 is smooth)
    pred.graph()
        .note_kink("smooth_l1", || pv.iter().zip(tv.iter()).map(|(&p, &t)| u32::from((p - t).abs() < T::one())));
    pred.graph().op("smooth_l1", y, &[pred, target], move |g, need| {
        let g = *g.iter().next().expect("scalar") * inv;
        let d = autograd::ndarray::Zip::from(&*pv).and(&*tv).and(&mv).map_collect(|&p, &t, &m| {
            if m > half {
                (p - t).max(-T::one()).min(T::one()) * g
            } else {
                T::zero()
            }
        });
        let dt = need[1].then(|| d.mapv(|v| -v));
        vec![need[0].then_some(d), dt]
    })
}

/// Reference of [`smooth_l1`] from tape ops: with `a = |x|` and `m = min(a, 1)`,
/// `SmoothL1 = m (a - m / 2)` (`a^2 / 2` below 1, `a - 1/2` above), masked mean.
pub fn smooth_l1_reference<T: Float>(pred: &Var<T>, target: &Var<T>, mask: &ArrayD<T>) -> Var<T> {
    let a = (pred - target).abs();
    let m = a.clamp(T::zero(), T::one());
    let loss = &m * &(&a - &(&m * 0.5));
    crate::mask::masked_mean(&loss, mask)
}

/// `L_reg = sum_i w_i smooth_l1(pred_i, d_gt M, M)` over the stages given, `weights[i]`
/// the weight of `preds[i]`.
pub fn regression_loss<T: Float>(
    preds: &[Var<T>],
    weights: &[f64],
    dgt_masked: &Var<T>,
    mask: &ArrayD<T>,
    kernels: models::Kernels,
) -> Var<T> {
    let f: fn(&Var<T>, &Var<T>, &ArrayD<T>) -> Var<T> = kernels.pick(smooth_l1, smooth_l1_reference);
    let terms = preds.iter().map(|p| f(p, dgt_masked, mask)).collect();
    crate::stages::weighted_sum(terms, weights)
}

/// The `regression` term: `L_reg` over every stage the network returns, with its weights.
pub struct Regression;

impl<T: Float> crate::terms::Term<T> for Regression {
    fn name(&self) -> &'static str {
        "regression"
    }
    fn help(&self) -> &'static str {
        "L_reg = sum_i w_i mean_M SmoothL1(d_i - d_gt)"
    }
    fn needs_head(&self) -> bool {
        false
    }
    fn default_weight(&self) -> f64 {
        1.0
    }
    fn value(&self, x: &crate::terms::TermInputs<'_, T>) -> Var<T> {
        regression_loss(&x.out.disp, &x.out.weights, x.d, x.mask, x.cfg.kernels)
    }
}
