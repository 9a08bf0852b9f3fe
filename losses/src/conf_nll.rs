//! The confidence regulariser of the published code:
//! `NLL = mean over all pixels of -ln(conf) M`, `conf [B, H, W]` in (0, 1).

use autograd::ndarray::ArrayD;
use autograd::{Float, Var};

/// `conf, mask [B, H, W]` -> scalar `mean(-ln(conf) * mask)` (the mean runs over every
/// pixel, valid or not, as published). Composed of tape ops, so its backward comes free.
pub fn conf_nll<T: Float>(conf: &Var<T>, mask: &ArrayD<T>) -> Var<T> {
    assert_eq!(conf.shape(), mask.shape(), "conf_nll: conf {:?} and mask {:?}", conf.shape(), mask.shape());
    conf.log().mul(&conf.graph().constant(mask.clone())).neg().mean_all()
}
