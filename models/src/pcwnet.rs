//! PCW-Net (Shen, Dai, Song, Rao and Lin, ECCV 2022; the published `PWCNet_GC`), under the
//! published state_dict names, with its activation Mish (published default) or ReLU (the
//! published `relu/` copy):
//!
//! - features: GwcNet's trunk plus `layer5` (1/8), `layer7` (1/16), `layer9` (1/32); per scale
//!   a correlation feature (`layer11` on `cat(layer2, layer3, layer4)` at 1/4, `gw2..4`) and a
//!   concatenation feature (`lastconv`, `concat2..4`), and `layer_refine`'s refinement
//!   features at 1/4;
//! - four combination volumes (group-wise correlation plus concatenation) of
//!   `maxdisp / 4 .. / 32` disparities;
//! - `cost0 = dres1(dres0(v4)) + dres0(v4)`; the fusion hourglass `combine1` down from cost0
//!   by plain stride-2 convolutions, taking in v8, v16, v32, and back up by transposed
//!   convolutions with 1x1x1 skips; three GwcNet hourglasses (`dres2..4`);
//! - heads `classif0` (cost0), `classif4` (fused), `classif1..3` (out1..3), upsampled to
//!   `[maxdisp, H, W]` trilinearly with align_corners true (GwcNet: false);
//! - the refinement of out3's disparity `d` (not detached) at full resolution: the refinement
//!   features upsampled bilinearly (align_corners true), `w = warp_x(fR, d)`, the input
//!   `cat(fL - w, fL, dispupsample(d), d, corr_window(fL, w))`, four convbn + act (dilations
//!   1, 1, 2, 4), residual stages of dilation 8, 16, 1, a 3x3 convolution to one channel:
//!   `d + residual`.
//!
//! Six supervised outputs weigh 0.5, 0.5, 0.5, 0.7, 1.0, 1.3 (cost0, fused, out1, out2,
//! out3, refined); eval returns the refined disparity. Input: H and W multiples of 32
//! (the 1/4 map's sides multiples of 8), maxdisp/4 a multiple of 8; in train mode batch
//! norm needs two values per channel at 1/32.

use autograd::store::join;
use autograd::{concat, Float, ParamStore, Var};
use rand_chacha::ChaCha8Rng;

use crate::ctx::Ctx;
use crate::gwcnet::{res_layer, run_layer, BasicBlock, Classif, Dres, FeatureExtraction, Hourglass};
use crate::init::Init;
use crate::layers::{convbn_2d, convbn_3d, Act, Conv, ConvBn, ConvSpec};
use crate::preset::Preset;
use crate::stereo::{excited, CostNet, Excite};

/// Weights of the six supervised outputs (cost0, fused, out1, out2, out3, refined).
pub const PCW_WEIGHTS: [f64; 6] = [0.5, 0.5, 0.5, 0.7, 1.0, 1.3];

/// `convbn(cin, mid, 3)`, act, a 1x1 convolution `mid -> cout` without bias (keys `.0.*`,
/// `.2.weight`).
struct Head2d {
    hidden: ConvBn,
    out: Conv,
}

impl Head2d {
    fn new<T: Float>(
        store: &mut ParamStore<T>,
        rng: &mut ChaCha8Rng,
        name: &str,
        (cin, mid, cout): (usize, usize, usize),
    ) -> Self {
        Head2d {
            hidden: convbn_2d(store, rng, &join(name, "0"), (cin, mid, 3, 1, 1, 1), Init::Official),
            out: Conv::new(store, rng, &join(name, "2"), ConvSpec::new(2, mid, cout, 1, 1, 0, Init::Official)),
        }
    }

    fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>, act: Act) -> Var<T> {
        let h = self.hidden.forward_act(c, x, act);
        self.out.forward(c, &h)
    }
}

/// The fusion hourglass (published `hourglassup`, `combine1`).
struct Fusion {
    down: [Conv; 3],
    refine: [ConvBn; 3],
    combine: [ConvBn; 3],
    up: [ConvBn; 3],
    redir: [ConvBn; 3],
}

impl Fusion {
    fn new<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, c: usize, vol: usize) -> Self {
        let n = |s: &str| join("combine1", s);
        let plain = |cin, cout| ConvSpec::new(3, cin, cout, 3, 2, 1, Init::Official);
        let up = |cin, cout| ConvSpec::new(3, cin, cout, 3, 2, 1, Init::TorchDefault).transposed(1);
        // in the published module's order: conv1..9, combine1..3, redir1..3
        let conv1 = Conv::new(store, rng, &n("conv1"), plain(c, 2 * c));
        let conv2 = convbn_3d(store, rng, &n("conv2.0"), (2 * c, 2 * c, 3, 1, 1));
        let conv3 = Conv::new(store, rng, &n("conv3"), plain(2 * c, 4 * c));
        let conv4 = convbn_3d(store, rng, &n("conv4.0"), (4 * c, 4 * c, 3, 1, 1));
        let conv5 = Conv::new(store, rng, &n("conv5"), plain(4 * c, 4 * c));
        let conv6 = convbn_3d(store, rng, &n("conv6.0"), (4 * c, 4 * c, 3, 1, 1));
        let conv7 = ConvBn::new(store, rng, &n("conv7"), up(4 * c, 4 * c));
        let conv8 = ConvBn::new(store, rng, &n("conv8"), up(4 * c, 2 * c));
        let conv9 = ConvBn::new(store, rng, &n("conv9"), up(2 * c, c));
        let combine = [
            convbn_3d(store, rng, &n("combine1.0"), (2 * c + vol, 2 * c, 3, 1, 1)),
            convbn_3d(store, rng, &n("combine2.0"), (4 * c + vol, 4 * c, 3, 1, 1)),
            convbn_3d(store, rng, &n("combine3.0"), (4 * c + vol, 4 * c, 3, 1, 1)),
        ];
        let redir = [
            convbn_3d(store, rng, &n("redir1"), (c, c, 1, 1, 0)),
            convbn_3d(store, rng, &n("redir2"), (2 * c, 2 * c, 1, 1, 0)),
            convbn_3d(store, rng, &n("redir3"), (4 * c, 4 * c, 1, 1, 0)),
        ];
        Fusion { down: [conv1, conv3, conv5], refine: [conv2, conv4, conv6], combine, up: [conv7, conv8, conv9], redir }
    }

    /// `x` the 1/4 cost, `vols` the combination volumes at 1/8, 1/16, 1/32.
    fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>, vols: [&Var<T>; 3], act: Act) -> Var<T> {
        let mut levels = Vec::with_capacity(3);
        let mut h = x.clone();
        for i in 0..3 {
            let down = self.down[i].forward(c, &h);
            let fused = self.combine[i].forward_act(c, &concat(&[&down, vols[i]], 1), act);
            h = self.refine[i].forward_act(c, &fused, act);
            levels.push(h.clone());
        }
        // u2 = act(conv7(a3) + redir3(a2)), u1 = act(conv8(u2) + redir2(a1)),
        // out = act(conv9(u1) + redir1(x))
        let skips = [&levels[1], &levels[0], x];
        for (i, skip) in skips.into_iter().enumerate() {
            let r = self.redir[2 - i].forward(c, skip);
            h = act.apply(&self.up[i].forward(c, &h).add(&r));
        }
        h
    }
}

/// The warping-volume refinement (published `refinenet_version3`, `refinenet3`).
struct RefineNet {
    convs: [ConvBn; 4],
    stages: [Vec<BasicBlock>; 3],
    out: Conv,
}

impl RefineNet {
    fn new<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, cin: usize, w: [usize; 4]) -> Self {
        let n = |s: &str| join("refinenet3", s);
        let mut convbn =
            |name: &str, cin, dil| convbn_2d(store, rng, &n(name), (cin, w[0], 3, 1, 1, dil), Init::Official);
        let convs = [
            convbn("conv1.0", cin, 1),
            convbn("conv2.0", w[0], 1),
            convbn("conv3.0", w[0], 2),
            convbn("conv4.0", w[0], 4),
        ];
        let stages = [
            res_layer(store, rng, &n("conv5"), (w[0], w[1], 1, 1, 8)),
            res_layer(store, rng, &n("conv6"), (w[1], w[2], 1, 1, 16)),
            res_layer(store, rng, &n("conv7"), (w[2], w[3], 1, 1, 1)),
        ];
        let out = Conv::new(store, rng, &n("conv8"), ConvSpec::new(2, w[3], 1, 3, 1, 1, Init::Official));
        RefineNet { convs, stages, out }
    }

    /// `x [B, cin, H, W]`, `disp [B, 1, H, W]` -> `disp + residual`.
    fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>, disp: &Var<T>, act: Act) -> Var<T> {
        let mut h = x.clone();
        for cb in &self.convs {
            h = cb.forward_act(c, &h, act);
        }
        for stage in &self.stages {
            h = run_layer(c, stage, &h, act);
        }
        disp.add(&self.out.forward(c, &h))
    }
}

/// PCW-Net.
pub struct PcwNet {
    pub maxdisp: usize,
    pub act: Act,
    groups: usize,
    channels: usize,
    radius: usize,
    trunk: FeatureExtraction,
    deep: [Vec<BasicBlock>; 3],
    gw: [Head2d; 4],
    cat: [Head2d; 4],
    layer_refine: [ConvBn; 2],
    dres: Dres,
    fusion: Fusion,
    hourglass: [Hourglass; 3],
    /// classif0 (cost0), classif4 (fused), classif1..3 (out1..3), in stage order.
    classif: Vec<Classif>,
    refinenet: RefineNet,
    dispupsample: ConvBn,
}

impl PcwNet {
    /// With the preset's activation: Mish (the published default) unless it names ReLU.
    pub fn build<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, p: &Preset, maxdisp: usize) -> Self {
        Self::new(store, rng, p, maxdisp, p.act.unwrap_or(Act::Mish))
    }

    pub fn new<T: Float>(
        store: &mut ParamStore<T>,
        rng: &mut ChaCha8Rng,
        p: &Preset,
        maxdisp: usize,
        act: Act,
    ) -> Self {
        assert!(
            maxdisp >= 32 && (maxdisp / 4).is_multiple_of(8),
            "PCW-Net: maxdisp {maxdisp}: maxdisp/4 must be a positive multiple of 8 (maxdisp a multiple of 32)"
        );
        let s = &p.pcw;
        let fe = |x: &str| join("feature_extraction", x);
        let mut trunk = FeatureExtraction::new(store, rng, "feature_extraction", p, 0);
        trunk.act = act;
        let ins = [p.planes[2], s.deep[0], s.deep[1]];
        let deep = std::array::from_fn(|i| {
            let name = fe(&format!("layer{}", 5 + 2 * i));
            res_layer(store, rng, &name, (ins[i], s.deep[i], s.deep_blocks, 2, 1))
        });
        let u = p.gwc_channels();
        let gw = [
            Head2d::new(store, rng, &fe("gw2"), (s.deep[0], s.gw, s.gw)),
            Head2d::new(store, rng, &fe("gw3"), (s.deep[1], s.gw, s.gw)),
            Head2d::new(store, rng, &fe("gw4"), (s.deep[2], s.gw, s.gw)),
            Head2d::new(store, rng, &fe("layer11"), (u, s.gw, s.gw)),
        ];
        let [fr0, fr1] = s.refine_feat;
        let layer_refine = [
            convbn_2d(store, rng, &fe("layer_refine.0"), (u, fr0, 3, 1, 1, 1), Init::Official),
            convbn_2d(store, rng, &fe("layer_refine.2"), (fr0, fr1, 1, 1, 0, 1), Init::Official),
        ];
        let cat = [
            Head2d::new(store, rng, &fe("lastconv"), (u, s.cat_mid, p.concat)),
            Head2d::new(store, rng, &fe("concat2"), (s.deep[0], s.cat_mid, p.concat)),
            Head2d::new(store, rng, &fe("concat3"), (s.deep[1], s.cat_mid, p.concat)),
            Head2d::new(store, rng, &fe("concat4"), (s.deep[2], s.cat_mid, p.concat)),
        ];
        let c = p.c3d;
        let vol = p.groups + 2 * p.concat;
        let mut dres = Dres::new(store, rng, vol, c);
        dres.act = act;
        let fusion = Fusion::new(store, rng, c, vol);
        let mut hourglass = [2, 3, 4].map(|i| Hourglass::new(store, rng, &format!("dres{i}"), c));
        for hg in &mut hourglass {
            hg.act = act;
        }
        let mut heads: Vec<Option<Classif>> = (0..5)
            .map(|i| {
                let mut h = Classif::new(store, rng, &format!("classif{i}"), c);
                h.act = act;
                Some(h)
            })
            .collect();
        // stage order: cost0, fused (classif4), out1..3
        let classif = [0, 4, 1, 2, 3].iter().map(|&i| heads[i].take().expect("each head once")).collect();
        let refine_in = 3 * fr1 + 1 + 2 * s.radius + 1;
        let refinenet = RefineNet::new(store, rng, refine_in, s.refine);
        let dispupsample = convbn_2d(store, rng, "dispupsample.0", (1, fr1, 1, 1, 0, 1), Init::Official);
        PcwNet {
            maxdisp,
            act,
            groups: p.groups,
            channels: c,
            radius: s.radius,
            trunk,
            deep,
            gw,
            cat,
            layer_refine,
            dres,
            fusion,
            hourglass,
            classif,
            refinenet,
            dispupsample,
        }
    }

    /// `x [B, 3, H, W]` -> (correlation features per scale 1/4 .. 1/32, concatenation
    /// features per scale, refinement features at 1/4).
    fn features<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>) -> ([Var<T>; 4], [Var<T>; 4], Var<T>) {
        let a = self.act;
        let outs = self.trunk.trunk(c, x);
        let l5 = run_layer(c, &self.deep[0], &outs[3], a);
        let l7 = run_layer(c, &self.deep[1], &l5, a);
        let l9 = run_layer(c, &self.deep[2], &l7, a);
        let u = concat(&[&outs[1], &outs[2], &outs[3]], 1);
        let scales = [&u, &l5, &l7, &l9];
        // `gw` holds gw2, gw3, gw4, layer11: scale 0 (1/4) takes layer11
        let gw_of = [3, 0, 1, 2];
        let gw = std::array::from_fn(|i| self.gw[gw_of[i]].forward(c, scales[i], a));
        let cat = std::array::from_fn(|i| self.cat[i].forward(c, scales[i], a));
        let h = self.layer_refine[0].forward_act(c, &u, a);
        let refine = self.layer_refine[1].forward_act(c, &h, a);
        (gw, cat, refine)
    }
}

impl CostNet for PcwNet {
    const MAXDISP_MULTIPLE: usize = 32;
    const CHOOSES_ACT: bool = true;

    fn maxdisp(&self) -> usize {
        self.maxdisp
    }

    /// cost0, fused, out1, out2, out3, refined.
    fn stage_weights(&self) -> Vec<f64> {
        PCW_WEIGHTS.to_vec()
    }

    /// Five cost stages; the sixth output is the refinement's.
    fn cost_stages(&self) -> usize {
        5
    }

    /// Eval returns the refined disparity alone.
    fn returned_weights(&self, train: bool) -> Vec<f64> {
        if train {
            self.stage_weights()
        } else {
            PCW_WEIGHTS[5..].to_vec()
        }
    }

    fn stage_channels(&self) -> usize {
        self.channels
    }

    fn input_multiple(&self) -> usize {
        32
    }

    fn check_input(&self, batch: usize, h: usize, w: usize, train: bool) -> Result<(), String> {
        if h == 0 || w == 0 || !h.is_multiple_of(32) || !w.is_multiple_of(32) {
            return Err(format!(
                "input {h}x{w}: PCW-Net needs height and width multiples of 32 (its 1/4 map's sides multiples of 8)"
            ));
        }
        let values = batch * (h / 32) * (w / 32);
        if train && values < 2 {
            return Err(format!(
                "batch {batch} of {h}x{w}: in train mode batch norm at PCW-Net's 1/32 scale needs at least 2 values per \
                 channel but gets {values}; use an input of at least 32x64 or a batch of at least 2"
            ));
        }
        Ok(())
    }

    fn logits<T: Float>(
        &self,
        c: &mut Ctx<'_, T>,
        left: &Var<T>,
        right: &Var<T>,
        excite: Option<&Excite<'_, T>>,
    ) -> Vec<Var<T>> {
        self.logits_and_saved(c, left, right, excite).0
    }

    /// The logits of cost0, fused, out1..3 (train; out3 in eval), and the two views'
    /// refinement features.
    fn logits_and_saved<T: Float>(
        &self,
        c: &mut Ctx<'_, T>,
        left: &Var<T>,
        right: &Var<T>,
        excite: Option<&Excite<'_, T>>,
    ) -> (Vec<Var<T>>, Vec<Var<T>>) {
        let s = left.shape().to_vec();
        if let Err(e) = self.check_input(s[0], s[2], s[3], c.train) {
            panic!("pcwnet: {e}");
        }
        // left first, then right (in train mode each view's batch norms use its statistics)
        let (gl, cl, fl) = self.features(c, left);
        let (gr, cr, fr) = self.features(c, right);
        let vols: Vec<Var<T>> = (0..4)
            .map(|i| {
                let d = self.maxdisp / (4 << i);
                let gwc = ops::gwc_volume(&gl[i], &gr[i], d, self.groups);
                concat(&[&gwc, &ops::concat_volume(&cl[i], &cr[i], d)], 1)
            })
            .collect();
        let cost0 = self.dres.forward(c, &vols[0]);
        let fused = self.fusion.forward(c, &cost0, [&vols[1], &vols[2], &vols[3]], self.act);
        let out1 = self.hourglass[0].forward(c, &fused);
        let out2 = self.hourglass[1].forward(c, &out1);
        let out3 = self.hourglass[2].forward(c, &out2);
        let stages = [cost0, fused, out1, out2, out3];
        let first = if c.train { 0 } else { 4 };
        let logits = (first..5)
            .map(|i| {
                let stage = excited(excite, c, i, &stages[i]);
                let cost = self.classif[i].forward(c, &stage);
                ops::interpolate_trilinear(&cost.squeeze(1), [self.maxdisp, s[2], s[3]], true)
            })
            .collect();
        (logits, vec![fl, fr])
    }

    /// The warping refinement of `disp [B, H, W]`.
    fn refine<T: Float>(&self, c: &mut Ctx<'_, T>, saved: &[Var<T>], disp: &Var<T>) -> Option<Var<T>> {
        let (h, w) = (disp.shape()[1], disp.shape()[2]);
        let up = |f: &Var<T>| ops::interpolate_bilinear(f, [h, w], true);
        let (gl, gr) = (up(&saved[0]), up(&saved[1]));
        let d = disp.unsqueeze(1);
        let warped = ops::warp_x(&gr, &d);
        let dup = self.dispupsample.forward_act(c, &d, self.act);
        let corr = ops::corr_window(&gl, &warped, self.radius);
        let x = concat(&[&gl.sub(&warped), &gl, &dup, &d, &corr], 1);
        Some(self.refinenet.forward(c, &x, &d, self.act).squeeze(1))
    }
}
