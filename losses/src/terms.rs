//! Loss terms as data. A term is one file holding its equation and an implementation of
//! [`Term`]; [`registry`] lists them, one line each. The total (Eq. 8 and its extensions) is
//! the weighted sum of the registered terms ([`crate::total::total_loss`]); a term of weight
//! 0 is not computed. Everything that lists terms (step statistics, metrics.jsonl as
//! `loss_<name>`, the progress bar, `scve train --help`, config.toml, checkpoint metadata)
//! iterates over the registry.

use autograd::ndarray::ArrayD;
use autograd::{Float, Var};
use ops::StereoOutputs;

use crate::total::HeadConfig;

/// What a term may read: the head's settings, the network's outputs, the left view and the
/// ground truth.
pub struct TermInputs<'a, T: Float> {
    pub cfg: &'a HeadConfig,
    pub out: &'a StereoOutputs<T>,
    /// Superpixel labels to hold fixed (else each term derives them from `q`).
    pub labels: Option<&'a ArrayD<i64>>,
    /// The normalised left view `[B, 3, H, W]`.
    pub left: &'a Var<T>,
    /// `d_gt [B, H, W]` as read (0 marks an invalid pixel).
    pub dgt: &'a ArrayD<T>,
    /// `M [B, H, W]`: 1 where `0 < d_gt < maxdisp`.
    pub mask: &'a ArrayD<T>,
    /// `d_gt M` on the graph (a constant).
    pub d: &'a Var<T>,
}

impl<T: Float> TermInputs<'_, T> {
    /// The association `q`, for terms that need the superpixel branch.
    pub fn q(&self, term: &str) -> &Var<T> {
        self.out.q.as_ref().unwrap_or_else(|| panic!("loss term {term} needs the superpixel association q"))
    }
}

/// One term of the training loss.
pub trait Term<T: Float>: Sync {
    /// Its name: `--term NAME=WEIGHT`, `loss_NAME` in metrics.jsonl.
    fn name(&self) -> &'static str;
    /// One line for `--help`: what it is, with its equation.
    fn help(&self) -> &'static str;
    /// Whether it needs the training head's outputs (probabilities, confidences, Q); such a
    /// term defaults to 0 for networks without the head.
    fn needs_head(&self) -> bool;
    /// Its weight unless set (for a network that can compute it).
    fn default_weight(&self) -> f64;
    /// Its value (before its weight).
    fn value(&self, x: &TermInputs<'_, T>) -> Var<T>;
}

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
