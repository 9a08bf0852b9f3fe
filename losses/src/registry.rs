//! The registered loss terms, one line each, and the head's settings built from them.
//! Adding a term is one file (its equation, options and [`Term`] implementation) plus one
//! line in [`registry`]; every list of terms (help texts, statistics, metrics.jsonl,
//! config.toml) iterates over it.

use autograd::Float;

use crate::config::{HeadConfig, OptionValue};
use crate::terms::Term;

/// Every term, in the order the total sums them.
pub fn registry<T: Float>() -> Vec<&'static dyn Term<T>> {
    vec![
        &crate::smooth_l1::Regression,
        &crate::ce::Ce,
        &crate::conf_nll::Nll,
        &crate::recon::Recon,
        &crate::smoothness::Smoothness,
    ]
}

/// A term's weight unless set, for a network with (`with_head`) or without the head.
pub fn default_weight<T: Float>(t: &dyn Term<T>, with_head: bool) -> f64 {
    if t.needs_head() && !with_head {
        0.0
    } else {
        t.default_weight()
    }
}

/// The registered terms' names, in order.
pub fn names() -> Vec<&'static str> {
    registry::<f64>().iter().map(|t| t.name()).collect()
}

/// A term of the registry by name, or an error listing the known ones.
pub fn find(name: &str) -> Result<&'static dyn Term<f64>, String> {
    registry::<f64>()
        .into_iter()
        .find(|t| t.name() == name)
        .ok_or_else(|| format!("unknown loss term '{name}' (known: {})", names().join(", ")))
}

// The constructors of `HeadConfig` read the registry, so they live here rather than in
// `config.rs`, which every term file reads and which therefore names no term.
impl HeadConfig {
    /// Every term at its default weight and every option at its default: with the head, the
    /// paper's (`L_sce`, disparity reconstruction, lambda 1, mu 0.1, cell 16); without it,
    /// the regression loss alone.
    pub fn defaults(maxdisp: usize, with_head: bool) -> Self {
        let terms = registry::<f64>();
        HeadConfig {
            maxdisp,
            cell: 16,
            weights: terms.iter().map(|&t| (t.name(), default_weight(t, with_head))).collect(),
            options: terms
                .iter()
                .flat_map(|t| {
                    t.options().iter().map(|spec| OptionValue { term: t.name(), spec, value: spec.default.to_string() })
                })
                .collect(),
            kernels: models::Kernels::Fused,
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
}
