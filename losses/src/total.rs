//! The total training loss (Eq. 8) with the switches of the paper's ablations:
//!
//! `L = L_reg + lambda * sum_i w_i (CE_i + NLL_i) + mu * L_recon`,
//!
//! with, per stage `i`, `conf_i = sigmoid(conf head(P_i))`, `sigma_i = 3 (1 - conf_i) + 0.5`
//! and `P_gt,i = laplace_gt(d_gt M, sigma_i)`; `CE_i` is `L_sce` (Eq. 6, default), `L_ce`
//! (pixel) or absent (then no NLL either); `L_recon` (Eq. 7) on the disparity (default), on
//! the colour image, or absent. Defaults `lambda = 1`, `mu = 0.1`; the stage weights `w_i`
//! are the network's own (`StereoOutputs::weights`), so the head serves any network.

use std::fmt;
use std::str::FromStr;

use autograd::ndarray::{ArrayD, Axis};
use autograd::{Float, Var};
use ops::StereoOutputs;

use crate::mask::valid_mask;
use crate::recon::FeatureNorm;

/// Which cross-entropy term the head uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CeKind {
    /// `L_sce`, superpixel cross-entropy (Eq. 6).
    Sce,
    /// `L_ce`, pixel cross-entropy.
    Pixel,
    /// No cross-entropy and no confidence NLL.
    None,
}

/// Which reconstruction term the head uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReconKind {
    /// Eq. 7 on `d_gt M`, L1, position weight 0.005.
    Disp,
    /// Eq. 7 on the normalised left image, L2, every pixel valid, position weight 5.
    Color,
    /// No reconstruction term.
    None,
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
names!(CeKind, Sce = "sce", Pixel = "pixel", None = "none");
names!(ReconKind, Disp = "disp", Color = "color", None = "none");

/// Settings of the training head.
#[derive(Clone, Debug, PartialEq)]
pub struct HeadConfig {
    pub maxdisp: usize,
    /// Superpixel cell size (16 in the paper).
    pub cell: usize,
    pub lambda: f64,
    pub mu: f64,
    pub ce: CeKind,
    pub recon: ReconKind,
    /// Position weight of `L_recon`; `None`: 0.005 (disp) or 5 (colour).
    pub pos_weight: Option<f64>,
}

impl HeadConfig {
    /// The paper's defaults: `L_sce`, disparity reconstruction, lambda 1, mu 0.1, cell 16.
    pub fn scve(maxdisp: usize) -> Self {
        HeadConfig {
            maxdisp,
            cell: 16,
            lambda: 1.0,
            mu: 0.1,
            ce: CeKind::Sce,
            recon: ReconKind::Disp,
            pos_weight: None,
        }
    }

    /// Regression only (GwcNet-G/GC).
    pub fn regression_only(maxdisp: usize) -> Self {
        HeadConfig { ce: CeKind::None, recon: ReconKind::None, ..Self::scve(maxdisp) }
    }

    /// The position weight in use.
    pub fn pos_weight(&self) -> f64 {
        self.pos_weight.unwrap_or(if self.recon == ReconKind::Color { 5.0 } else { 0.005 })
    }
}

/// The total and its parts (`ce` and `nll` are the stage-weighted sums, `recon` is before
/// `mu`).
pub struct LossParts<T: Float> {
    pub total: Var<T>,
    pub regression: Var<T>,
    pub ce: Var<T>,
    pub nll: Var<T>,
    pub recon: Var<T>,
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

/// Eq. 8 from a network's outputs, the normalised left image `[B, 3, H, W]` and
/// `d_gt [B, H, W]` (0 marks an invalid pixel). `labels`: superpixel labels to use instead of
/// `spixel_labels(q)` (a whole-network gradcheck holds them fixed while it perturbs the
/// weights). Where the outputs carry confidence logits the NLL is `softplus(-logit)`, equal
/// to `-ln(sigmoid(logit))` but finite with a bounded gradient where the sigmoid underflows.
/// Panics naming the missing output when a switch needs one.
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
    let regression = crate::smooth_l1::regression_loss(&out.disp, &out.weights, &d, &mask);
    let zero = || g.scalar(T::zero());
    let s = dgt.shape();
    let q = || out.q.as_ref().unwrap_or_else(|| panic!("total_loss: ce {} / recon {} need q", cfg.ce, cfg.recon));
    let (ce, nll) = if cfg.ce == CeKind::None {
        (zero(), zero())
    } else {
        assert!(
            out.prob.len() == out.disp.len() && out.conf.len() == out.disp.len(),
            "total_loss: ce {} needs a probability volume and a confidence per stage",
            cfg.ce
        );
        let labels = (cfg.ce == CeKind::Sce)
            .then(|| labels.cloned().unwrap_or_else(|| ops::spixel_labels(q().value(), cfg.cell)));
        let segments = (s[1] / cfg.cell) * (s[2] / cfg.cell);
        let mut ces = Vec::new();
        let mut nlls = Vec::new();
        for (i, (p, c)) in out.prob.iter().zip(&out.conf).enumerate() {
            // sigma = 3 (1 - conf) + 0.5
            let sigma = c.mul_scalar(T::from_f64(-3.0)).add_scalar(T::from_f64(3.5));
            let gt_p = ops::laplace_gt(&d, &sigma, cfg.maxdisp);
            ces.push(match &labels {
                Some(l) => crate::superpixel_ce::superpixel_ce(p, &gt_p, &mask, l, segments),
                None => crate::pixel_ce::pixel_ce(p, &gt_p, &mask),
            });
            nlls.push(match out.conf_logit.get(i) {
                Some(logit) => crate::conf_nll::conf_nll_logits(logit, &mask),
                None => crate::conf_nll::conf_nll(c, &mask),
            });
        }
        (weighted_sum(ces, &out.weights), weighted_sum(nlls, &out.weights))
    };
    let recon = match cfg.recon {
        ReconKind::None => zero(),
        ReconKind::Disp => {
            let f = d.unsqueeze(1);
            crate::recon::recon_loss(&f, q(), &mask, cfg.cell, cfg.pos_weight(), FeatureNorm::L1)
        }
        ReconKind::Color => {
            let ones = ArrayD::from_elem(left.value().index_axis(Axis(1), 0).raw_dim(), T::one());
            crate::recon::recon_loss(left, q(), &ones, cfg.cell, cfg.pos_weight(), FeatureNorm::L2)
        }
    };
    let total =
        regression.add(&ce.add(&nll).mul_scalar(T::from_f64(cfg.lambda))).add(&recon.mul_scalar(T::from_f64(cfg.mu)));
    LossParts { total, regression, ce, nll, recon }
}
