//! SCVE (GwcNet-GC + superpixel branch + superpixel-guided channel excitation + training
//! head) and GwcNet-GC-TH (the training head alone, Table 3).
//!
//! - Superpixel branch: SpixelNet on the left image gives Q (labels, Eq. 2/3, and the
//!   reconstruction loss, Eq. 7) and, for SGCE, the guide
//!   `g = smooth(up(conv1(up(conv0(f16)) + f8)) + f4)` (up: bilinear, align_corners).
//! - SGCE (Eq. 1): each aggregation output `C_i` becomes `sigmoid(att_i(g)) (.) C_i`,
//!   broadcast over disparity, before its head (the excited volume does not feed the next
//!   hourglass).
//! - Regression: top-k (k = 6) of the upsampled logits (Eq. 4); confidence heads on each
//!   probability volume feed the Laplace ground truth of the training head.

use autograd::store::join;
use autograd::{Float, ParamStore, Var};
use rand_chacha::ChaCha8Rng;

use crate::ctx::Ctx;
use crate::gwcnet::GwcNet;
use crate::init::Init;
use crate::layers::{convbn_2d, Conv, ConvBn, ConvSpec};
use crate::preset::Preset;
use crate::spixelnet::SpixelNet;

/// The guide layers of the superpixel branch.
struct Guide {
    conv0: ConvBn,
    conv1: ConvBn,
    smooth: Conv,
}

/// `attention.{i}.feat_att`: 1x1 conv + BN + LeakyReLU(0.01), then 1x1 conv with bias.
struct FeatureAtt {
    basic: ConvBn,
    out: Conv,
}

/// `conf.{i}.conf_net`: convbn(D, D/4, 3x3) + ReLU + 1x1 conv, then sigmoid.
struct Confidence {
    conv: ConvBn,
    out: Conv,
}

/// Everything the training head needs from one forward pass.
pub struct ScveOut<T: Float> {
    /// Top-k disparities `[B, H, W]`: 4 stages in train mode, the last in eval.
    pub disp: Vec<Var<T>>,
    /// Softmax volumes `[B, D, H, W]` (train mode).
    pub prob: Vec<Var<T>>,
    /// Confidences `[B, H, W]` (train mode).
    pub conf: Vec<Var<T>>,
    /// Their logits (before the sigmoid), for a stable `-ln(conf)`.
    pub conf_logit: Vec<Var<T>>,
    /// Association `[B, 9, H, W]`.
    pub q: Var<T>,
    /// The upsampled logits `[B, D, H, W]` the disparities were regressed from.
    pub logits: Vec<Var<T>>,
}

/// The network; `sgce = false` is GwcNet-GC-TH.
pub struct Scve {
    pub gwc: GwcNet,
    pub top_k: usize,
    pub cell: usize,
    spixel: SpixelNet,
    guide: Option<(Guide, Vec<FeatureAtt>)>,
    conf: Vec<Confidence>,
}

impl Scve {
    pub fn new<T: Float>(
        store: &mut ParamStore<T>,
        rng: &mut ChaCha8Rng,
        p: &Preset,
        maxdisp: usize,
        sgce: bool,
    ) -> Self {
        let gwc = GwcNet::new(store, rng, p, maxdisp, true);
        let mid = (maxdisp / 4).max(1);
        let conf = (0..4)
            .map(|i| {
                let n = format!("conf.{i}.conf_net");
                Confidence {
                    conv: convbn_2d(store, rng, &join(&n, "0"), (maxdisp, mid, 3, 1, 1, 1), Init::Official),
                    out: Conv::new(store, rng, &join(&n, "2"), ConvSpec::new(2, mid, 1, 1, 1, 0, Init::Official)),
                }
            })
            .collect();
        let [_, _, w4, w8, w16] = p.spixel;
        let atts = sgce.then(|| {
            (0..4)
                .map(|i| {
                    let n = format!("attention.{i}.feat_att");
                    let s = ConvSpec::new(2, w4, p.c3d, 1, 1, 0, Init::Official);
                    FeatureAtt {
                        basic: ConvBn::named(store, rng, &join(&n, "0.conv"), &join(&n, "0.bn"), s),
                        out: Conv::new(
                            store,
                            rng,
                            &join(&n, "1"),
                            ConvSpec::new(2, p.c3d, p.c3d, 1, 1, 0, Init::Official).with_bias(),
                        ),
                    }
                })
                .collect::<Vec<_>>()
        });
        let spixel = SpixelNet::new(store, rng, "branch.spixel", p.spixel);
        let guide = atts.map(|atts| {
            let d = Init::TorchDefault;
            let g = Guide {
                conv0: convbn_2d(store, rng, "branch.conv0.0", (w16, w8, 1, 1, 0, 1), d),
                conv1: convbn_2d(store, rng, "branch.conv1.0", (w8, w4, 1, 1, 0, 1), d),
                smooth: Conv::new(store, rng, "branch.smooth", ConvSpec::new(2, w4, w4, 3, 1, 1, d).with_bias()),
            };
            (g, atts)
        });
        Scve { gwc, top_k: 6, cell: 16, spixel, guide, conf }
    }

    /// `left, right [B, 3, H, W]` (normalised; H, W multiples of 16).
    pub fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, left: &Var<T>, right: &Var<T>) -> ScveOut<T> {
        let (h, w) = (left.shape()[2], left.shape()[3]);
        let sp = self.spixel.forward(c, left);
        let guide = self.guide.as_ref().map(|(g, _)| {
            let up_add =
                |x: &Var<T>, y: &Var<T>| ops::interpolate_bilinear(x, [y.shape()[2], y.shape()[3]], true).add(y);
            let a = g.conv0.forward(c, &sp.f16).relu();
            let b = g.conv1.forward(c, &up_add(&a, &sp.f8)).relu();
            g.smooth.forward(c, &up_add(&b, &sp.f4))
        });
        let vol = self.gwc.volume(c, left, right);
        let stages = self.gwc.aggregate(c, &vol);
        let which: Vec<usize> = if c.train { (0..4).collect() } else { vec![3] };
        let mut out = ScveOut {
            disp: Vec::new(),
            prob: Vec::new(),
            conf: Vec::new(),
            conf_logit: Vec::new(),
            q: sp.q,
            logits: Vec::new(),
        };
        for i in which {
            let stage = match (&self.guide, &guide) {
                (Some((_, atts)), Some(g)) => {
                    let a = &atts[i];
                    let h = a.basic.forward(c, g).leaky_relu(T::from_f64(0.01));
                    let e = a.out.forward(c, &h);
                    stage_excite(&stages[i], &e.sigmoid())
                }
                _ => stages[i].clone(),
            };
            let logits = self.gwc.logits(c, i, &stage, h, w);
            out.disp.push(ops::topk_regression(&logits, self.top_k));
            out.logits.push(logits.clone());
            if c.train {
                let prob = logits.softmax(1);
                let head = &self.conf[i];
                let h = head.conv.forward(c, &prob).relu();
                let logit = head.out.forward(c, &h).squeeze(1);
                out.prob.push(prob);
                out.conf.push(logit.sigmoid());
                out.conf_logit.push(logit);
            }
        }
        out
    }
}

/// Eq. 1: `C' = a (.) C` with `a [B, ch, H, W]` broadcast over the disparities of
/// `C [B, ch, D, H, W]`.
fn stage_excite<T: Float>(cost: &Var<T>, att: &Var<T>) -> Var<T> {
    cost.mul(&att.unsqueeze(2))
}
