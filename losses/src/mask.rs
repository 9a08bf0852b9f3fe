//! The valid mask and masked means shared by the losses.

use autograd::ndarray::ArrayD;
use autograd::{Float, Var};

/// `M = 1` where `0 < d_gt < maxdisp`, else 0 (readers give every invalid pixel 0).
pub fn valid_mask<T: Float>(dgt: &ArrayD<T>, maxdisp: usize) -> ArrayD<T> {
    let top = T::from_f64(maxdisp as f64);
    dgt.mapv(|d| if d > T::zero() && d < top { T::one() } else { T::zero() })
}

/// Number of valid pixels of a 0/1 mask.
pub fn count<T: Float>(mask: &ArrayD<T>) -> usize {
    mask.iter().filter(|&&m| m > T::from_f64(0.5)).count()
}

/// `sum(x * mask) / sum(mask)`; a mask with no valid pixel gives 0 with a zero gradient.
pub fn masked_mean<T: Float>(x: &Var<T>, mask: &ArrayD<T>) -> Var<T> {
    assert_eq!(x.shape(), mask.shape(), "masked_mean: values {:?} and mask {:?}", x.shape(), mask.shape());
    let n = count(mask);
    let m = x.graph().constant(mask.clone());
    if n == 0 {
        return x.mul(&m).sum_all();
    }
    x.mul(&m).sum_all().mul_scalar(T::from_f64(1.0 / n as f64))
}
