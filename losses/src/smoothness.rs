//! The `smoothness` term: an edge-aware smoothness of the final stage's disparity (the
//! worked example of docs/losses.md),
//!
//! `L_smooth = mean_p |dx d*| e^{-|dx I|} + mean_p |dy d*| e^{-|dy I|}`,
//!
//! with `d* = d / (mean(d) + 1e-7)` per image (scale-free; the guard keeps an all-zero
//! prediction finite), `dx` the difference of horizontal
//! neighbours (`x + 1` minus `x`, over the `W - 1` pairs of a row; `dy` likewise over the
//! `H - 1` pairs of a column), and `|dx I|` the mean over channels of the absolute difference
//! of the normalised left view. Each mean runs over all its pixel pairs, valid or not: it
//! needs no ground truth. Built from tape ops alone, so its gradient comes from the
//! autograd; it is off (weight 0) unless `--term smoothness=W`.

use autograd::{Float, Var};

use crate::terms::{Term, TermInputs};

/// `disp [B, H, W]`, `image [B, C, H, W]` -> scalar `L_smooth` (an axis of a single pixel
/// has no pairs and adds nothing).
pub fn edge_aware_smoothness<T: Float>(disp: &Var<T>, image: &Var<T>) -> Var<T> {
    let (s, si) = (disp.shape().to_vec(), image.shape());
    assert!(
        s.len() == 3 && si.len() == 4 && si[0] == s[0] && si[2..] == s[1..],
        "smoothness: disp {s:?} must be [B, H, W] and image {si:?} [B, C, H, W]"
    );
    // d* = d / mean(d), the mean per image
    let scaled = disp / (disp.mean_axes(&[1, 2], true) + 1e-7);
    // difference along `axis` of x: x[.., i + 1, ..] - x[.., i, ..]
    let diff = |x: &Var<T>, axis: usize| {
        let n = x.shape()[axis] - 1;
        x.narrow(axis, 1, n) - x.narrow(axis, 0, n)
    };
    let edge = |axis_d: usize| {
        let dd = diff(&scaled, axis_d).abs();
        // the image's difference along the same spatial axis, mean over its channels
        let di = diff(image, axis_d + 1).abs().mean_axes(&[1], false);
        (dd * (-di).exp()).mean_all()
    };
    match (s[2] >= 2, s[1] >= 2) {
        (true, true) => edge(2) + edge(1),
        (true, false) => edge(2),
        (false, true) => edge(1),
        (false, false) => disp.sum_all() * 0.0,
    }
}

pub struct Smoothness;

impl<T: Float> Term<T> for Smoothness {
    fn name(&self) -> &'static str {
        "smoothness"
    }
    fn help(&self) -> &'static str {
        "mean |dx d*| e^-|dx I| + mean |dy d*| e^-|dy I|, d* = d / mean(d) of the final stage"
    }
    fn needs_head(&self) -> bool {
        false
    }
    fn default_weight(&self) -> f64 {
        0.0
    }
    fn value(&self, x: &TermInputs<'_, T>) -> Var<T> {
        edge_aware_smoothness(x.out.last_disp(), x.left)
    }
}
