//! The SCVE training head, attachable to any [`CostNet`]: the superpixel branch (SpixelNet
//! on the left image gives Q for the labels of Eq. 2/3 and the reconstruction loss of
//! Eq. 7), a confidence head per stage (feeding the adaptive Laplace ground truth), top-k
//! regression (Eq. 4) and, with SGCE, the excitation of each aggregation output (Eq. 1).
//!
//! - Guide (SGCE only): `g = smooth(up(conv1(up(conv0(f16)) + f8)) + f4)`, up = bilinear
//!   with align_corners.
//! - SGCE (Eq. 1): aggregation output `C_i` becomes `sigmoid(att_i(g)) (.) C_i`, broadcast
//!   over disparity, before its head (the excited volume does not feed the next stage).
//! - Confidence: `conf_i = sigmoid(conf_net_i(softmax(logits_i)))`.
//!
//! SCVE is GwcNet-GC with this head and SGCE; GwcNet-GC-TH and PSMNet-TH are GwcNet-GC and
//! PSMNet with the head alone. The head reads nothing of its network but the interface.

use crate::StereoOutputs;
use autograd::store::join;
use autograd::{Float, ParamStore, Var};
use rand_chacha::ChaCha8Rng;

use crate::ctx::Ctx;
use crate::init::Init;
use crate::layers::{convbn_2d, Conv, ConvBn, ConvSpec};
use crate::preset::Preset;
use crate::spixelnet::SpixelNet;
use crate::stereo::{with_refinement, CostNet, Excite, StereoModel};

/// The guide layers of the superpixel branch (`branch.conv0/conv1/smooth`).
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

/// Disparities the top-k regression keeps (Eq. 4), as the published SCVE code fixes it.
pub const TOP_K: usize = 6;

/// The training head; build it right after its network (the parameter order is part of the
/// seeded initialisation).
pub struct TrainingHead {
    pub top_k: usize,
    spixel: SpixelNet,
    sgce: Option<(Guide, Vec<FeatureAtt>)>,
    conf: Vec<Confidence>,
}

impl TrainingHead {
    /// A head for `net`: one confidence head per stage (`conf.{i}`), `branch.spixel`, and
    /// with `sgce` the attention layers (`attention.{i}`) and the guide (`branch.conv0`, ...).
    pub fn new<T: Float, N: CostNet>(
        store: &mut ParamStore<T>,
        rng: &mut ChaCha8Rng,
        p: &Preset,
        net: &N,
        sgce: bool,
    ) -> Self {
        let maxdisp = net.maxdisp();
        let stages = net.cost_stages();
        let mid = (maxdisp / 4).max(1);
        let conf = (0..stages)
            .map(|i| {
                let n = format!("conf.{i}.conf_net");
                Confidence {
                    conv: convbn_2d(store, rng, &join(&n, "0"), (maxdisp, mid, 3, 1, 1, 1), Init::Official),
                    out: Conv::new(store, rng, &join(&n, "2"), ConvSpec::new(2, mid, 1, 1, 1, 0, Init::Official)),
                }
            })
            .collect();
        let [_, _, w4, w8, w16] = p.spixel;
        let ch = net.stage_channels();
        let atts = sgce.then(|| {
            (0..stages)
                .map(|i| {
                    let n = format!("attention.{i}.feat_att");
                    let s = ConvSpec::new(2, w4, p.c3d, 1, 1, 0, Init::Official);
                    FeatureAtt {
                        basic: ConvBn::named(store, rng, &join(&n, "0.conv"), &join(&n, "0.bn"), s),
                        out: Conv::new(
                            store,
                            rng,
                            &join(&n, "1"),
                            ConvSpec::new(2, p.c3d, ch, 1, 1, 0, Init::Official).with_bias(),
                        ),
                    }
                })
                .collect::<Vec<_>>()
        });
        let spixel = SpixelNet::new(store, rng, "branch.spixel", p.spixel);
        let sgce = atts.map(|atts| {
            let d = Init::TorchDefault;
            let g = Guide {
                conv0: convbn_2d(store, rng, "branch.conv0.0", (w16, w8, 1, 1, 0, 1), d),
                conv1: convbn_2d(store, rng, "branch.conv1.0", (w8, w4, 1, 1, 0, 1), d),
                smooth: Conv::new(store, rng, "branch.smooth", ConvSpec::new(2, w4, w4, 3, 1, 1, d).with_bias()),
            };
            (g, atts)
        });
        TrainingHead { top_k: TOP_K, spixel, sgce, conf }
    }

    /// `net` with the head on `left, right [B, 3, H, W]` (normalised): top-k disparities,
    /// and in train mode the probability volumes, confidences and Q the loss needs.
    pub fn forward<N: CostNet, T: Float>(
        &self,
        net: &N,
        c: &mut Ctx<'_, T>,
        left: &Var<T>,
        right: &Var<T>,
    ) -> StereoOutputs<T> {
        let sp = self.spixel.forward(c, left);
        let logits = match &self.sgce {
            Some((g, atts)) => {
                let up_add =
                    |x: &Var<T>, y: &Var<T>| ops::interpolate_bilinear(x, [y.shape()[2], y.shape()[3]], true).add(y);
                let a = g.conv0.forward_relu(c, &sp.f16);
                let b = g.conv1.forward_relu(c, &up_add(&a, &sp.f8));
                let guide = g.smooth.forward(c, &up_add(&b, &sp.f4));
                let excite = |c: &mut Ctx<'_, T>, i: usize, cost: &Var<T>| {
                    let h = atts[i].basic.forward(c, &guide).leaky_relu(T::from_f64(0.01));
                    let att = atts[i].out.forward(c, &h).sigmoid();
                    // Eq. 1: broadcast over the disparities of C [B, ch, D, H, W]
                    cost.mul(&att.unsqueeze(2))
                };
                net.logits_and_saved(c, left, right, Some(&excite as &Excite<'_, T>))
            }
            None => net.logits_and_saved(c, left, right, None),
        };
        let (logits, saved) = logits;
        let topk: fn(&Var<T>, usize) -> Var<T> =
            c.kernels.pick(ops::topk_regression, ops::regression::topk_regression_reference);
        let disp = logits.iter().map(|l| topk(l, self.top_k)).collect();
        let mut out = StereoOutputs { q: Some(sp.q), ..with_refinement(net, c, &saved, disp, logits) };
        if c.train {
            for (i, l) in out.logits.iter().enumerate() {
                let (prob, logit) = self.confidence_logit(c, i, l);
                out.prob.push(prob);
                out.conf.push(logit.sigmoid());
                out.conf_logit.push(logit);
            }
        }
        out
    }

    /// Stage `stage`'s confidence head on its logits `[B, D, H, W]`: the softmax volume and
    /// the confidence logit `[B, H, W]` (the confidence is its sigmoid). Train mode computes
    /// it for every stage; evaluation asks for it (`scve inspect`).
    pub fn confidence_logit<T: Float>(&self, c: &mut Ctx<'_, T>, stage: usize, logits: &Var<T>) -> (Var<T>, Var<T>) {
        let head = &self.conf[stage];
        let prob = logits.softmax(1);
        let h = head.conv.forward_relu(c, &prob);
        let logit = head.out.forward(c, &h).squeeze(1);
        (prob, logit)
    }

    /// The number of confidence heads (one per stage).
    pub fn stages(&self) -> usize {
        self.conf.len()
    }
}

/// A network with the training head.
pub struct WithHead<N> {
    pub net: N,
    pub head: TrainingHead,
}

impl<N: CostNet> StereoModel for WithHead<N> {
    fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, left: &Var<T>, right: &Var<T>) -> StereoOutputs<T> {
        self.head.forward(&self.net, c, left, right)
    }
}
