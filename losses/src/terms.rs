//! Loss terms as data. A term is one file holding its equation, its options and an
//! implementation of [`Term`]; [`crate::registry`] lists them, one line each. The total
//! (Eq. 8 and its extensions) is the weighted sum of the registered terms
//! ([`crate::total::total_loss`]); a term of weight 0 is not computed. Everything that lists
//! terms (step statistics, metrics.jsonl as `loss_<name>`, the progress bar, `scve train
//! --help`, config.toml, checkpoint metadata) iterates over the registry.

use autograd::ndarray::ArrayD;
use autograd::{Float, Var};
use models::StereoOutputs;

use crate::config::{HeadConfig, TermOption};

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
    /// Its options (`--term NAME:KEY=VALUE`), read back with [`HeadConfig::option`].
    fn options(&self) -> &'static [TermOption] {
        &[]
    }
    /// Its value (before its weight).
    fn value(&self, x: &TermInputs<'_, T>) -> Var<T>;
}
