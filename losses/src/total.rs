//! The total training loss: the weighted sum of the registered terms ([`crate::terms`]).
//! With the paper's weights it is Eq. 8,
//!
//! `L = L_reg + lambda * sum_i w_i (CE_i + NLL_i) + mu * L_recon`,
//!
//! summed as `L_reg + lambda CE + lambda NLL + mu L_recon`: terms `regression` (weight 1),
//! `ce` and `nll` (lambda = 1), `recon` (mu = 0.1), plus `smoothness` (0 unless asked for).
//! Per stage `i`, `conf_i = sigmoid(conf head(P_i))`, `sigma_i = 3 (1 - conf_i) + 0.5` and
//! `P_gt,i = laplace_gt(d_gt M, sigma_i)`; `CE_i` is `L_sce` (Eq. 6, default) or `L_ce`
//! (pixel); `L_recon` (Eq. 7) is on the disparity (default) or the colour image. The stage
//! weights `w_i` are the network's own (`crate::stages`), so the head serves any network.
//!
//! The crate's modules point one way: each term file reads `terms` (the trait), `config`
//! (the settings) and `stages`; `registry` lists the terms; `switches` turns flags into
//! settings through the registry; this file sums the registered terms.

use autograd::ndarray::ArrayD;
use autograd::{Float, Var};
use models::StereoOutputs;

use crate::config::HeadConfig;
use crate::mask::valid_mask;
use crate::registry::registry;
use crate::terms::TermInputs;

/// The total and the value of each computed term (before its weight; `ce` and `nll` are
/// the stage-weighted sums). Terms of weight 0 are absent.
pub struct LossParts<T: Float> {
    pub total: Var<T>,
    pub terms: Vec<(&'static str, Var<T>)>,
}

impl<T: Float> LossParts<T> {
    /// A term's value, `None` when it was not computed.
    pub fn get(&self, term: &str) -> Option<&Var<T>> {
        self.terms.iter().find(|(n, _)| *n == term).map(|(_, v)| v)
    }

    /// Every registered term's value as a number, 0 for those not computed.
    pub fn values(&self) -> Vec<(&'static str, f64)> {
        crate::registry::names().into_iter().map(|n| (n, self.get(n).map_or(0.0, |v| v.item().as_f64()))).collect()
    }
}

/// The total loss from a network's outputs, the normalised left image `[B, 3, H, W]` and
/// `d_gt [B, H, W]` (0 marks an invalid pixel): `sum_t weight_t term_t` over the registered
/// terms of nonzero weight. `labels`: superpixel labels to use instead of `spixel_labels(q)`
/// (a whole-network gradcheck holds them fixed while it perturbs the weights). Panics naming
/// the missing output when a term needs one.
pub fn total_loss<T: Float>(
    cfg: &HeadConfig,
    out: &StereoOutputs<T>,
    labels: Option<&ArrayD<i64>>,
    left: &Var<T>,
    dgt: &ArrayD<T>,
) -> LossParts<T> {
    let g = left.graph();
    let mask = valid_mask(dgt, cfg.maxdisp);
    let d = g.constant(dgt * &mask);
    let inputs = TermInputs { cfg, out, labels, left, dgt, mask: &mask, d: &d };
    let mut terms = Vec::new();
    let mut total: Option<Var<T>> = None;
    for term in registry::<T>() {
        // a term registered after `cfg` was built is not in it: nobody asked for it
        let w = cfg.weights.iter().find(|(n, _)| *n == term.name()).map_or(0.0, |t| t.1);
        if w == 0.0 {
            continue;
        }
        let v = term.value(&inputs);
        // a weight of 1 adds the term itself: no multiply on the tape
        let weighted = if w == 1.0 { v.clone() } else { v.mul_scalar(T::from_f64(w)) };
        total = Some(match total {
            Some(t) => t.add(&weighted),
            None => weighted,
        });
        terms.push((term.name(), v));
    }
    let total = total.unwrap_or_else(|| g.scalar(T::zero()));
    LossParts { total, terms }
}
