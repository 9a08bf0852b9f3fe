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
//! weights `w_i` are the network's own (`StereoOutputs::weights`), so the head serves any
//! network.

use std::fmt;
use std::str::FromStr;

use autograd::ndarray::ArrayD;
use autograd::{Float, Var};
use ops::StereoOutputs;

use crate::mask::valid_mask;
use crate::terms::{registry, TermInputs};

/// Which cross-entropy term the head uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CeKind {
    /// `L_sce`, superpixel cross-entropy (Eq. 6).
    Sce,
    /// `L_ce`, pixel cross-entropy.
    Pixel,
}

/// Which reconstruction term the head uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReconKind {
    /// Eq. 7 on `d_gt M`, L1, position weight 0.005.
    Disp,
    /// Eq. 7 on the normalised left image, L2, every pixel valid, position weight 5.
    Color,
}

macro_rules! names {
    ($t:ty, $($v:ident = $s:literal),+) => {
        impl FromStr for $t {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s {
                    $($s => Ok(<$t>::$v),)+
                    other => Err(format!("'{other}' is not one of: {}", [$($s),+].join(", "))),
                }
            }
        }
        impl fmt::Display for $t {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(match self { $(<$t>::$v => $s,)+ })
            }
        }
    };
}
names!(CeKind, Sce = "sce", Pixel = "pixel");
names!(ReconKind, Disp = "disp", Color = "color");

/// Settings of the training head: the weight of every registered term, and the options of
/// the terms that have them.
#[derive(Clone, Debug, PartialEq)]
pub struct HeadConfig {
    pub maxdisp: usize,
    /// Superpixel cell size (16 in the paper).
    pub cell: usize,
    /// `(term, weight)` for every registered term, in registry order.
    pub weights: Vec<(&'static str, f64)>,
    /// The `ce` term's cross-entropy.
    pub ce: CeKind,
    /// The `recon` term's feature.
    pub recon: ReconKind,
    /// Position weight of `L_recon`; `None`: 0.005 (disp) or 5 (colour).
    pub pos_weight: Option<f64>,
    /// Fused kernels or their tape-op references.
    pub kernels: ops::Kernels,
}

impl HeadConfig {
    /// Every term at its default weight: with the head, the paper's (`L_sce`, disparity
    /// reconstruction, lambda 1, mu 0.1, cell 16); without it, the regression loss alone.
    pub fn defaults(maxdisp: usize, with_head: bool) -> Self {
        HeadConfig {
            maxdisp,
            cell: 16,
            weights: registry::<f64>()
                .iter()
                .map(|&t| (t.name(), crate::terms::default_weight(t, with_head)))
                .collect(),
            ce: CeKind::Sce,
            recon: ReconKind::Disp,
            pos_weight: None,
            kernels: ops::Kernels::Fused,
        }
    }

    /// The paper's head (SCVE, GwcNet-GC-TH, PSMNet-TH).
    pub fn scve(maxdisp: usize) -> Self {
        Self::defaults(maxdisp, true)
    }

    /// Regression only (GwcNet-G/GC, PSMNet).
    pub fn regression_only(maxdisp: usize) -> Self {
        Self::defaults(maxdisp, false)
    }

    /// The paper's switches: `ce` sce | pixel | none (none: no CE and no NLL), `recon`
    /// disp | color | none, `lambda` (CE and NLL), `mu` (recon).
    pub fn with_switches(mut self, ce: &str, recon: &str, lambda: f64, mu: f64) -> Result<Self, String> {
        let (ce_w, recon_w) = (if ce == "none" { 0.0 } else { lambda }, if recon == "none" { 0.0 } else { mu });
        if ce != "none" {
            self.ce = ce.parse().map_err(|e| format!("ce: {e} or none"))?;
        }
        if recon != "none" {
            self.recon = recon.parse().map_err(|e| format!("recon: {e} or none"))?;
        }
        self.set_weight("ce", ce_w)?;
        self.set_weight("nll", ce_w)?;
        self.set_weight("recon", recon_w)?;
        Ok(self)
    }

    /// The weight of a registered term.
    pub fn weight(&self, term: &str) -> f64 {
        self.weights.iter().find(|(n, _)| *n == term).unwrap_or_else(|| panic!("HeadConfig: no loss term '{term}'")).1
    }

    /// Sets a term's weight; an error names an unknown term.
    pub fn set_weight(&mut self, term: &str, w: f64) -> Result<(), String> {
        let known = crate::terms::find(term)?.name();
        let slot = self.weights.iter_mut().find(|(n, _)| *n == known).expect("every registered term has a weight");
        slot.1 = w;
        Ok(())
    }

    /// The position weight in use.
    pub fn pos_weight(&self) -> f64 {
        self.pos_weight.unwrap_or(if self.recon == ReconKind::Color { 5.0 } else { 0.005 })
    }
}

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
        crate::terms::names().into_iter().map(|n| (n, self.get(n).map_or(0.0, |v| v.item().as_f64()))).collect()
    }
}

/// `sum_i weights[i] terms[i]`, summed in stage order.
pub(crate) fn weighted_sum<T: Float>(terms: Vec<Var<T>>, weights: &[f64]) -> Var<T> {
    assert!(
        !terms.is_empty() && terms.len() == weights.len(),
        "stage-weighted sum: {} stages but {} weights",
        terms.len(),
        weights.len()
    );
    let mut it = terms.into_iter().zip(weights).map(|(t, &w)| t.mul_scalar(T::from_f64(w)));
    let first = it.next().expect("at least one stage");
    it.fold(first, |a, t| a.add(&t))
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
        let w = cfg.weight(term.name());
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
