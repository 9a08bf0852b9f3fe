//! What a stereo network hands to the training loss: one type for every network, so the
//! loss, the training step, the parity runner and the gradcheck read the same fields.

use autograd::{Float, Var};

/// A stereo network's outputs, one entry per stage it returns (all stages in train mode, the
/// last in eval). `prob`, `conf` and `conf_logit` are empty and `q` is `None` for networks
/// without the training head. A network with a refinement stage (PCW-Net) returns one
/// disparity (and weight) more than it has logits, probabilities and confidences: the
/// refined one, last.
pub struct StereoOutputs<T: Float> {
    /// Disparities `[B, H, W]`.
    pub disp: Vec<Var<T>>,
    /// Full-resolution cost logits `[B, D, H, W]` the disparities were regressed from.
    pub logits: Vec<Var<T>>,
    /// Weight of each returned stage in every multi-stage loss (the network's own).
    pub weights: Vec<f64>,
    /// Softmax volumes `[B, D, H, W]` (train mode, with the head).
    pub prob: Vec<Var<T>>,
    /// Confidences `[B, H, W]` (train mode, with the head).
    pub conf: Vec<Var<T>>,
    /// The confidences' logits before the sigmoid, for a stable `-ln(conf)`.
    pub conf_logit: Vec<Var<T>>,
    /// Superpixel association `[B, 9, H, W]` (with the head).
    pub q: Option<Var<T>>,
    /// For a network with a refinement stage (PCW-Net), the last cost stage's disparity the
    /// refinement started from; the refined one is the last of `disp`.
    pub init: Option<Var<T>>,
}

impl<T: Float> StereoOutputs<T> {
    /// Outputs of a network without the head: disparities, their logits and weights.
    pub fn plain(disp: Vec<Var<T>>, logits: Vec<Var<T>>, weights: Vec<f64>) -> Self {
        assert_eq!(disp.len(), weights.len(), "StereoOutputs: {} stages but {} weights", disp.len(), weights.len());
        StereoOutputs {
            disp,
            logits,
            weights,
            prob: Vec::new(),
            conf: Vec::new(),
            conf_logit: Vec::new(),
            q: None,
            init: None,
        }
    }

    /// The final stage's disparity `[B, H, W]`.
    pub fn last_disp(&self) -> &Var<T> {
        self.disp.last().expect("a stereo network returns at least one stage")
    }
}
