//! The confidence regulariser of the published code:
//! `NLL = mean over all pixels of -ln(conf) M`, `conf [B, H, W]` in (0, 1).

use autograd::ndarray::ArrayD;
use autograd::{Float, Var};

use crate::terms::{Term, TermInputs};

/// `conf, mask [B, H, W]` -> scalar `mean(-ln(conf) * mask)` (the mean runs over every
/// pixel, valid or not, as published). Composed of tape ops, so its backward comes free.
pub fn conf_nll<T: Float>(conf: &Var<T>, mask: &ArrayD<T>) -> Var<T> {
    assert_eq!(conf.shape(), mask.shape(), "conf_nll: conf {:?} and mask {:?}", conf.shape(), mask.shape());
    conf.log().mul(&conf.graph().constant(mask.clone())).neg().mean_all()
}

/// [`conf_nll`] from the logits `x` of `conf = sigmoid(x)`: `mean(softplus(-x) * mask)`,
/// the same value (`-ln sigmoid(x) = softplus(-x)`) and gradient (`-(1 - conf)`), finite
/// where the sigmoid underflows in f32.
pub fn conf_nll_logits<T: Float>(logit: &Var<T>, mask: &ArrayD<T>) -> Var<T> {
    assert_eq!(logit.shape(), mask.shape(), "conf_nll: logits {:?} and mask {:?}", logit.shape(), mask.shape());
    logit.neg().softplus().mul(&logit.graph().constant(mask.clone())).mean_all()
}

/// The `nll` term: `sum_i w_i NLL_i` over the stages, from the confidences' logits where
/// the network gives them (`softplus(-logit)`, finite where the sigmoid underflows).
pub struct Nll;

impl<T: Float> Term<T> for Nll {
    fn name(&self) -> &'static str {
        "nll"
    }
    fn help(&self) -> &'static str {
        "sum_i w_i mean(-ln(conf_i) M), the confidence regulariser"
    }
    fn needs_head(&self) -> bool {
        true
    }
    fn default_weight(&self) -> f64 {
        1.0
    }
    fn value(&self, x: &TermInputs<'_, T>) -> Var<T> {
        let out = x.out;
        assert!(out.conf.len() <= out.disp.len(), "loss term nll needs a confidence per cost stage");
        let nlls = out
            .conf
            .iter()
            .enumerate()
            .map(|(i, c)| match out.conf_logit.get(i) {
                Some(logit) => conf_nll_logits(logit, x.mask),
                None => conf_nll(c, x.mask),
            })
            .collect();
        crate::stages::weighted_sum(nlls, &out.weights[..out.conf.len()])
    }
}
