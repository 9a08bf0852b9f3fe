//! The `ce` term: the cross-entropy of each stage's probabilities against the adaptive
//! Laplace ground truth, summed with the stage weights,
//!
//! `CE = sum_i w_i CE(P_i, P_gt,i)`, `P_gt,i = laplace_gt(d_gt M, sigma_i)`,
//! `sigma_i = 3 (1 - conf_i) + 0.5`,
//!
//! where `CE` is `L_sce` (Eq. 6, `--ce sce`) or `L_ce` (`--ce pixel`). `sigma` depends on the
//! confidence heads, so the ground truth carries gradient into them.

use autograd::ndarray::ArrayD;
use autograd::{Float, Var};

use crate::config::{HeadConfig, TermOption};
use crate::terms::{Term, TermInputs};

/// Which cross-entropy the term takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CeKind {
    /// `L_sce`, superpixel cross-entropy (Eq. 6).
    Sce,
    /// `L_ce`, pixel cross-entropy.
    Pixel,
}

/// `--term ce:kind=sce|pixel` (the shorthand `--ce`).
static OPTIONS: [TermOption; 1] = [TermOption {
    key: "kind",
    default: "sce",
    words: &["sce", "pixel"],
    number: false,
    help: "sce: L_sce, the superpixel cross-entropy (Eq. 6); pixel: L_ce, per pixel",
}];

/// The cross-entropy `cfg` asks for.
pub fn kind(cfg: &HeadConfig) -> CeKind {
    match cfg.option("ce", "kind") {
        "sce" => CeKind::Sce,
        "pixel" => CeKind::Pixel,
        other => unreachable!("ce:kind={other} passed its check"),
    }
}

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
    fn options(&self) -> &'static [TermOption] {
        &OPTIONS
    }
    fn value(&self, x: &TermInputs<'_, T>) -> Var<T> {
        let (cfg, out) = (x.cfg, x.out);
        assert!(
            out.prob.len() == out.conf.len() && out.prob.len() <= out.disp.len(),
            "loss term ce needs a probability volume and a confidence per stage"
        );
        let s = x.dgt.shape();
        let labels = (kind(cfg) == CeKind::Sce).then(|| match x.labels {
            Some(l) => l.clone(),
            None => ops::spixel_labels(x.q("ce").value(), cfg.cell),
        });
        let segments = (s[1] / cfg.cell) * (s[2] / cfg.cell);
        let k = cfg.kernels;
        let laplace: fn(&Var<T>, &Var<T>, usize) -> Var<T> =
            k.pick(ops::laplace_gt, ops::laplace::laplace_gt_reference);
        let sce: fn(&Var<T>, &Var<T>, &ArrayD<T>, &ArrayD<i64>, usize) -> Var<T> =
            k.pick(crate::superpixel_ce::superpixel_ce, crate::superpixel_ce::superpixel_ce_reference);
        let pce: fn(&Var<T>, &Var<T>, &ArrayD<T>) -> Var<T> =
            k.pick(crate::pixel_ce::pixel_ce, crate::pixel_ce::pixel_ce_reference);
        let ces = out
            .prob
            .iter()
            .zip(&out.conf)
            .map(|(p, conf)| {
                let sigma = 3.0 * (1.0 - conf) + 0.5;
                let gt_p = laplace(x.d, &sigma, cfg.maxdisp);
                match &labels {
                    Some(l) => sce(p, &gt_p, x.mask, l, segments),
                    None => pce(p, &gt_p, x.mask),
                }
            })
            .collect();
        crate::stages::weighted_sum(ces, &out.weights[..out.prob.len()])
    }
}
