//! The one interface between a cost-volume network and everything after it.
//!
//! A [`CostNet`] turns a stereo pair into per-stage full-resolution cost logits, says how
//! much each stage weighs in a loss, and lets a caller excite (reweight) each aggregation
//! output before its classification head. The training head ([`crate::head`]) attaches to
//! any `CostNet` through this alone; so does plain soft-argmin regression ([`regress`]).

use crate::StereoOutputs;
use autograd::{Float, Var};

use crate::ctx::Ctx;

/// Weights of the four outputs (coarse to fine) in every multi-stage loss of the published
/// code; a network with fewer outputs takes the last ones (PSMNet's three: 0.5, 0.7, 1.0).
pub const STAGE_WEIGHTS: [f64; 4] = [0.5, 0.5, 0.7, 1.0];

/// The rule every network here shares: height and width positive multiples of 16.
pub fn check_multiple_of_16(h: usize, w: usize) -> Result<(), String> {
    if h == 0 || w == 0 || !h.is_multiple_of(16) || !w.is_multiple_of(16) {
        return Err(format!("input {h}x{w}: height and width must be positive multiples of 16"));
    }
    Ok(())
}

/// The last `n` of [`STAGE_WEIGHTS`].
pub fn last_stage_weights(n: usize) -> Vec<f64> {
    assert!((1..=4).contains(&n), "stage weights: {n} stages (1 to 4)");
    STAGE_WEIGHTS[4 - n..].to_vec()
}

/// Excitation of aggregation output `stage`: `(ctx, stage, cost [B, C, D', H', W']) -> cost'`
/// of the same shape (SCVE's SGCE, Eq. 1).
pub type Excite<'e, T> = dyn Fn(&mut Ctx<'_, T>, usize, &Var<T>) -> Var<T> + 'e;

/// Aggregation output `i` as its head sees it: through `excite` where one is given.
pub fn excited<T: Float>(excite: Option<&Excite<'_, T>>, c: &mut Ctx<'_, T>, i: usize, stage: &Var<T>) -> Var<T> {
    match excite {
        Some(e) => e(c, i, stage),
        None => stage.clone(),
    }
}

/// A network that produces cost logits over disparities.
pub trait CostNet {
    /// maxdisp must be a positive multiple of this (PCW-Net's volumes reach 1/32).
    const MAXDISP_MULTIPLE: usize = 16;

    /// Whether the activation is the user's choice ([`crate::Preset::act`]: PCW-Net's Mish
    /// or ReLU); the other networks have theirs fixed.
    const CHOOSES_ACT: bool = false;

    /// Disparities of the logits (`D` of `[B, D, H, W]`).
    fn maxdisp(&self) -> usize;

    /// Weight of each train-mode stage in a multi-stage loss, coarse to fine; its length is
    /// the number of stages.
    fn stage_weights(&self) -> Vec<f64>;

    /// Channels of the aggregation outputs an [`Excite`] receives.
    fn stage_channels(&self) -> usize;

    /// Whether a `batch x 3 x h x w` input is valid, with an error that names the size and
    /// the rule it breaks. Every network needs `h` and `w` to be multiples of 16.
    fn check_input(&self, batch: usize, h: usize, w: usize, train: bool) -> Result<(), String> {
        let _ = (batch, train);
        check_multiple_of_16(h, w)
    }

    /// The padding an arbitrary input takes before inference: sides to a multiple of this
    /// and the width to at least [`CostNet::min_width`].
    fn input_multiple(&self) -> usize {
        16
    }

    /// The smallest input width the network takes (MSNet2D: its volume's disparities x 4).
    fn min_width(&self) -> usize {
        0
    }

    /// Full-resolution cost logits `[B, maxdisp, H, W]` of `left, right [B, 3, H, W]`: every
    /// stage in train mode, the last in eval. `excite` (when given) is applied to each
    /// aggregation output before its classification head.
    fn logits<T: Float>(
        &self,
        c: &mut Ctx<'_, T>,
        left: &Var<T>,
        right: &Var<T>,
        excite: Option<&Excite<'_, T>>,
    ) -> Vec<Var<T>>;

    /// [`CostNet::logits`] and what the network's [`CostNet::refine`] needs of that pass
    /// (PCW-Net's refinement features); networks without a refinement keep the default.
    fn logits_and_saved<T: Float>(
        &self,
        c: &mut Ctx<'_, T>,
        left: &Var<T>,
        right: &Var<T>,
        excite: Option<&Excite<'_, T>>,
    ) -> (Vec<Var<T>>, Vec<Var<T>>) {
        (self.logits(c, left, right, excite), Vec::new())
    }

    /// A stage after the regression that refines the last cost stage's disparity `[B, H, W]`
    /// into a final one (PCW-Net's warping refinement, a disparity residual rather than a
    /// cost volume), from what [`CostNet::logits_and_saved`] saved. `None`: no such stage.
    fn refine<T: Float>(&self, c: &mut Ctx<'_, T>, saved: &[Var<T>], disp: &Var<T>) -> Option<Var<T>> {
        let _ = (c, saved, disp);
        None
    }

    /// Stages with cost logits (each gets a confidence head under the training head); the
    /// stage weights beyond them belong to the refinement.
    fn cost_stages(&self) -> usize {
        self.stage_weights().len()
    }

    /// The weights of the stages [`CostNet::logits`] returns in this mode.
    fn returned_weights(&self, train: bool) -> Vec<f64> {
        let w = self.stage_weights();
        if train {
            w
        } else {
            w[w.len() - 1..].to_vec()
        }
    }
}

/// Anything that maps a stereo pair to [`StereoOutputs`]: a plain network, a network with
/// the training head, or [`crate::Network`] over all of them.
pub trait StereoModel {
    fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, left: &Var<T>, right: &Var<T>) -> StereoOutputs<T>;
}

/// Regression as GwcNet and PSMNet publish it: softmax over disparities, then soft-argmin,
/// per stage.
pub fn regress<N: CostNet, T: Float>(net: &N, c: &mut Ctx<'_, T>, left: &Var<T>, right: &Var<T>) -> StereoOutputs<T> {
    let (logits, saved) = net.logits_and_saved(c, left, right, None);
    let regress: fn(&Var<T>) -> Var<T> =
        c.kernels.pick(ops::disparity_regression, ops::regression::disparity_regression_reference);
    let disp = logits.iter().map(|l| regress(&l.softmax(1))).collect();
    with_refinement(net, c, &saved, disp, logits)
}

/// The outputs of `disp` (regressed from `logits`), with the network's refinement of the
/// last disparity appended where it has one: in train mode after the cost stages, in eval
/// in place of the last, which is kept as [`StereoOutputs::init`].
pub fn with_refinement<N: CostNet, T: Float>(
    net: &N,
    c: &mut Ctx<'_, T>,
    saved: &[Var<T>],
    mut disp: Vec<Var<T>>,
    logits: Vec<Var<T>>,
) -> StereoOutputs<T> {
    let weights = net.returned_weights(c.train);
    let last = disp.last().expect("a stereo network returns at least one stage").clone();
    let Some(refined) = net.refine(c, saved, &last) else {
        return StereoOutputs::plain(disp, logits, weights);
    };
    if !c.train {
        disp.clear();
    }
    disp.push(refined);
    StereoOutputs { init: Some(last), ..StereoOutputs::plain(disp, logits, weights) }
}

/// Head logits `[B, 1, D/4, H/4, W/4]` upsampled to `[B, maxdisp, H, W]` (trilinear,
/// align_corners false), as both published networks do.
pub fn upsample_logits<T: Float>(x: &Var<T>, maxdisp: usize, h: usize, w: usize) -> Var<T> {
    // squeezed before: a copy of the coarse volume, where after it would copy the full one
    ops::interpolate_trilinear(&x.squeeze(1), [maxdisp, h, w], false)
}
