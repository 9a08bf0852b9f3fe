//! The `ce` term: the cross-entropy of each stage's probabilities against the adaptive
//! Laplace ground truth, summed with the stage weights,
//!
//! `CE = sum_i w_i CE(P_i, P_gt,i)`, `P_gt,i = laplace_gt(d_gt M, sigma_i)`,
//! `sigma_i = 3 (1 - conf_i) + 0.5`,
//!
//! where `CE` is `L_sce` (Eq. 6, `--ce sce`) or `L_ce` (`--ce pixel`). `sigma` depends on the
//! confidence heads, so the ground truth carries gradient into them.

use autograd::{Float, Var};

use crate::terms::{Term, TermInputs};
use crate::total::CeKind;

pub struct Ce;

impl<T: Float> Term<T> for Ce {
    fn name(&self) -> &'static str {
        "ce"
    }
    fn help(&self) -> &'static str {
        "sum_i w_i CE(P_i, laplace_gt(d_gt, 3 (1 - conf_i) + 0.5)), L_sce (Eq. 6) or pixel L_ce"
    }
    fn needs_head(&self) -> bool {
        true
    }
    fn default_weight(&self) -> f64 {
        1.0
    }
    fn value(&self, x: &TermInputs<'_, T>) -> Var<T> {
        let (cfg, out) = (x.cfg, x.out);
        assert!(
            out.prob.len() == out.disp.len() && out.conf.len() == out.disp.len(),
            "loss term ce needs a probability volume and a confidence per stage"
        );
        let reference = cfg.kernels.is_reference();
        let s = x.dgt.shape();
        let labels = (cfg.ce == CeKind::Sce).then(|| match x.labels {
            Some(l) => l.clone(),
            None => ops::spixel_labels(x.q("ce").value(), cfg.cell),
        });
        let segments = (s[1] / cfg.cell) * (s[2] / cfg.cell);
        let ces = out
            .prob
            .iter()
            .zip(&out.conf)
            .map(|(p, conf)| {
                let sigma = 3.0 * (1.0 - conf) + 0.5;
                let gt_p = if reference {
                    ops::laplace::laplace_gt_reference(x.d, &sigma, cfg.maxdisp)
                } else {
                    ops::laplace_gt(x.d, &sigma, cfg.maxdisp)
                };
                match (&labels, reference) {
                    (Some(l), false) => crate::superpixel_ce::superpixel_ce(p, &gt_p, x.mask, l, segments),
                    (Some(l), true) => crate::superpixel_ce::superpixel_ce_reference(p, &gt_p, x.mask, l, segments),
                    (None, false) => crate::pixel_ce::pixel_ce(p, &gt_p, x.mask),
                    (None, true) => crate::pixel_ce::pixel_ce_reference(p, &gt_p, x.mask),
                }
            })
            .collect();
        crate::total::weighted_sum(ces, &out.weights)
    }
}
