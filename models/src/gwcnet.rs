//! GwcNet-G and GwcNet-GC (Guo et al., CVPR 2019), exactly as published: feature
//! extraction (BasicBlocks, layers 3/16/3/3), 40-group correlation volume (plus a 12-channel
//! concatenation volume for GC), `dres0/dres1`, three hourglasses, four `classif` heads, and
//! trilinear upsampling of the logits to `[maxdisp, H, W]`.

use autograd::store::join;
use autograd::{concat, Float, ParamStore, Var};
use rand_chacha::ChaCha8Rng;

use crate::ctx::Ctx;
use crate::init::Init;
use crate::layers::{convbn_2d, convbn_3d, Act, Conv, ConvBn, ConvSpec};
use crate::preset::Preset;
use crate::stereo::{excited, last_stage_weights, upsample_logits, CostNet, Excite};

/// A residual block: `conv2(act(conv1(x))) + downsample(x)`.
pub struct BasicBlock {
    conv1: ConvBn,
    conv2: ConvBn,
    downsample: Option<ConvBn>,
}

/// `blocks` residual blocks under `{name}.{i}` from `inplanes` to `planes` channels, the
/// first with `stride` (and a 1x1 convbn downsample where the stride or width changes), all
/// with dilation `dil` (GwcNet's `_make_layer`).
pub fn res_layer<T: Float>(
    store: &mut ParamStore<T>,
    rng: &mut ChaCha8Rng,
    name: &str,
    (inplanes, planes, blocks, stride, dil): (usize, usize, usize, usize, usize),
) -> Vec<BasicBlock> {
    (0..blocks)
        .map(|bi| {
            let bname = join(name, &bi.to_string());
            let (cin, s) = if bi == 0 { (inplanes, stride) } else { (planes, 1) };
            let downsample = (bi == 0 && (stride != 1 || inplanes != planes)).then(|| {
                ConvBn::new(
                    store,
                    rng,
                    &join(&bname, "downsample"),
                    ConvSpec::new(2, cin, planes, 1, s, 0, Init::Official),
                )
            });
            let conv1 = convbn_2d(store, rng, &join(&bname, "conv1.0"), (cin, planes, 3, s, 1, dil), Init::Official);
            let conv2 = convbn_2d(store, rng, &join(&bname, "conv2"), (planes, planes, 3, 1, 1, dil), Init::Official);
            BasicBlock { conv1, conv2, downsample }
        })
        .collect()
}

/// Runs a [`res_layer`]'s blocks with activation `act`.
pub fn run_layer<T: Float>(c: &mut Ctx<'_, T>, layer: &[BasicBlock], x: &Var<T>, act: Act) -> Var<T> {
    layer.iter().fold(x.clone(), |h, b| b.forward(c, &h, act))
}

impl BasicBlock {
    fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>, act: Act) -> Var<T> {
        let h = self.conv1.forward_act(c, x, act);
        let out = self.conv2.forward(c, &h);
        let skip = match &self.downsample {
            Some(d) => d.forward(c, x),
            None => x.clone(),
        };
        out.into_add(&skip)
    }
}

/// GwcNet's feature extraction: 1/4-resolution features for the correlation volume and,
/// with `concat > 0`, a narrow projection for the concatenation volume.
pub struct FeatureExtraction {
    firstconv: [ConvBn; 3],
    layers: Vec<Vec<BasicBlock>>,
    lastconv: Option<(ConvBn, Conv)>,
    /// The activation after every convbn that has one (ReLU; PCW-Net's trunk: Mish).
    pub act: Act,
}

impl FeatureExtraction {
    pub fn new<T: Float>(
        store: &mut ParamStore<T>,
        rng: &mut ChaCha8Rng,
        name: &str,
        p: &Preset,
        concat: usize,
    ) -> Self {
        let n = |s: &str| join(name, s);
        let f = p.first;
        let firstconv = [
            convbn_2d(store, rng, &n("firstconv.0"), (3, f, 3, 2, 1, 1), Init::Official),
            convbn_2d(store, rng, &n("firstconv.2"), (f, f, 3, 1, 1, 1), Init::Official),
            convbn_2d(store, rng, &n("firstconv.4"), (f, f, 3, 1, 1, 1), Init::Official),
        ];
        let specs = [
            (f, p.blocks[0], 1, 1),
            (p.planes[0], p.blocks[1], 2, 1),
            (p.planes[1], p.blocks[2], 1, 1),
            (p.planes[2], p.blocks[3], 1, 2),
        ];
        let mut inplanes = f;
        let mut layers = Vec::new();
        for (li, &(planes, blocks, stride, dil)) in specs.iter().enumerate() {
            let lname = n(&format!("layer{}", li + 1));
            layers.push(res_layer(store, rng, &lname, (inplanes, planes, blocks, stride, dil)));
            inplanes = planes;
        }
        let lastconv = (concat > 0).then(|| {
            let a = convbn_2d(store, rng, &n("lastconv.0"), (p.gwc_channels(), p.lastconv, 3, 1, 1, 1), Init::Official);
            let b =
                Conv::new(store, rng, &n("lastconv.2"), ConvSpec::new(2, p.lastconv, concat, 1, 1, 0, Init::Official));
            (a, b)
        });
        FeatureExtraction { firstconv, layers, lastconv, act: Act::Relu }
    }

    /// The residual trunk: `x [B, 3, H, W]` -> the outputs of `layer1..4` (`layer1` at 1/2
    /// resolution, the others at 1/4).
    pub fn trunk<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>) -> Vec<Var<T>> {
        let mut h = x.clone();
        for cb in &self.firstconv {
            h = cb.forward_act(c, &h, self.act);
        }
        let mut outs = Vec::new();
        for layer in &self.layers {
            h = run_layer(c, layer, &h, self.act);
            outs.push(h.clone());
        }
        outs
    }

    /// `x [B, 3, H, W]` -> (gwc features `[B, gwc_channels, H/4, W/4]`, concat features).
    pub fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>) -> (Var<T>, Option<Var<T>>) {
        let outs = self.trunk(c, x);
        let gwc = concat(&[&outs[1], &outs[2], &outs[3]], 1);
        let cat = self.lastconv.as_ref().map(|(a, b)| {
            let h = a.forward_relu(c, &gwc);
            b.forward(c, &h)
        });
        (gwc, cat)
    }
}

/// The stacked hourglass of GwcNet (`dres2..4`).
pub struct Hourglass {
    conv: [ConvBn; 4],
    conv5: ConvBn,
    conv6: ConvBn,
    redir1: ConvBn,
    redir2: ConvBn,
    /// ReLU (PCW-Net's: its network activation).
    pub act: Act,
}

impl Hourglass {
    pub fn new<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, name: &str, ch: usize) -> Self {
        let n = |s: &str| join(name, s);
        let conv = [
            convbn_3d(store, rng, &n("conv1.0"), (ch, 2 * ch, 3, 2, 1)),
            convbn_3d(store, rng, &n("conv2.0"), (2 * ch, 2 * ch, 3, 1, 1)),
            convbn_3d(store, rng, &n("conv3.0"), (2 * ch, 4 * ch, 3, 2, 1)),
            convbn_3d(store, rng, &n("conv4.0"), (4 * ch, 4 * ch, 3, 1, 1)),
        ];
        let up = |cin, cout| ConvSpec::new(3, cin, cout, 3, 2, 1, Init::TorchDefault).transposed(1);
        Hourglass {
            conv,
            conv5: ConvBn::new(store, rng, &n("conv5"), up(4 * ch, 2 * ch)),
            conv6: ConvBn::new(store, rng, &n("conv6"), up(2 * ch, ch)),
            redir1: convbn_3d(store, rng, &n("redir1"), (ch, ch, 1, 1, 0)),
            redir2: convbn_3d(store, rng, &n("redir2"), (2 * ch, 2 * ch, 1, 1, 0)),
            act: Act::Relu,
        }
    }

    pub fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>) -> Var<T> {
        let a = self.act;
        let c1 = self.conv[0].forward_act(c, x, a);
        let c2 = self.conv[1].forward_act(c, &c1, a);
        let c3 = self.conv[2].forward_act(c, &c2, a);
        let c4 = self.conv[3].forward_act(c, &c3, a);
        let c5 = a.apply(&self.conv5.forward(c, &c4).add(&self.redir2.forward(c, &c2)));
        a.apply(&self.conv6.forward(c, &c5).add(&self.redir1.forward(c, x)))
    }
}

/// `dres0` and `dres1` of GwcNet and PSMNet: the first 3-D convolutions over the volume,
/// `cost0 = dres1(dres0(vol)) + dres0(vol)`.
pub(crate) struct Dres {
    dres0: [ConvBn; 2],
    dres1: [ConvBn; 2],
    pub(crate) act: Act,
}

impl Dres {
    pub(crate) fn new<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, cin: usize, c: usize) -> Self {
        let cb =
            |store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, n: &str, cin| convbn_3d(store, rng, n, (cin, c, 3, 1, 1));
        let dres0 = [cb(store, rng, "dres0.0", cin), cb(store, rng, "dres0.2", c)];
        let dres1 = [cb(store, rng, "dres1.0", c), cb(store, rng, "dres1.2", c)];
        Dres { dres0, dres1, act: Act::Relu }
    }

    pub(crate) fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, vol: &Var<T>) -> Var<T> {
        let a = self.act;
        let h = self.dres0[0].forward_act(c, vol, a);
        let cost0 = self.dres0[1].forward_act(c, &h, a);
        let h = self.dres1[0].forward_act(c, &cost0, a);
        self.dres1[1].forward(c, &h).add(&cost0)
    }
}

/// A classification head (`classif*`): convbn_3d + ReLU + Conv3d to one channel,
/// `[B, c, D', H', W']` -> `[B, 1, D', H', W']` logits.
pub(crate) struct Classif {
    hidden: ConvBn,
    out: Conv,
    pub(crate) act: Act,
}

impl Classif {
    pub(crate) fn new<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, name: &str, c: usize) -> Self {
        let hidden = convbn_3d(store, rng, &join(name, "0"), (c, c, 3, 1, 1));
        let out = Conv::new(store, rng, &join(name, "2"), ConvSpec::new(3, c, 1, 3, 1, 1, Init::Official));
        Classif { hidden, out, act: Act::Relu }
    }

    pub(crate) fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>) -> Var<T> {
        let h = self.hidden.forward_act(c, x, self.act);
        self.out.forward(c, &h)
    }
}

/// GwcNet's cost volume, 3-D aggregation and heads (GwcNet-G/GC, and under the training
/// head GwcNet-GC-TH and SCVE).
pub struct GwcNet {
    pub maxdisp: usize,
    pub groups: usize,
    /// Channels of the 3-D aggregation.
    pub channels: usize,
    pub feature_extraction: FeatureExtraction,
    dres: Dres,
    hourglass: [Hourglass; 3],
    classif: Vec<Classif>,
}

impl GwcNet {
    /// GwcNet-G: the correlation volume alone.
    pub fn g<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, p: &Preset, maxdisp: usize) -> Self {
        Self::new(store, rng, p, maxdisp, false)
    }

    /// GwcNet-GC: correlation plus concatenation volume.
    pub fn gc<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, p: &Preset, maxdisp: usize) -> Self {
        Self::new(store, rng, p, maxdisp, true)
    }

    /// `concat`: with the concatenation volume (GC).
    pub fn new<T: Float>(
        store: &mut ParamStore<T>,
        rng: &mut ChaCha8Rng,
        p: &Preset,
        maxdisp: usize,
        concat: bool,
    ) -> Self {
        assert!(
            maxdisp.is_multiple_of(16) && maxdisp > 0,
            "GwcNet: maxdisp {maxdisp} must be a positive multiple of 16"
        );
        let cc = if concat { p.concat } else { 0 };
        let feature_extraction = FeatureExtraction::new(store, rng, "feature_extraction", p, cc);
        let c = p.c3d;
        let dres = Dres::new(store, rng, p.groups + 2 * cc, c);
        let hourglass = [
            Hourglass::new(store, rng, "dres2", c),
            Hourglass::new(store, rng, "dres3", c),
            Hourglass::new(store, rng, "dres4", c),
        ];
        let classif = (0..4).map(|i| Classif::new(store, rng, &format!("classif{i}"), c)).collect();
        GwcNet { maxdisp, groups: p.groups, channels: c, feature_extraction, dres, hourglass, classif }
    }

    /// The combined cost volume `[B, groups (+ 2 concat), maxdisp/4, H/4, W/4]`. The two
    /// views pass through the feature extraction separately, left first.
    pub fn volume<T: Float>(&self, c: &mut Ctx<'_, T>, left: &Var<T>, right: &Var<T>) -> Var<T> {
        let (gl, cl) = self.feature_extraction.forward(c, left);
        let (gr, cr) = self.feature_extraction.forward(c, right);
        let d = self.maxdisp / 4;
        let vol = ops::gwc_volume(&gl, &gr, d, self.groups);
        match (cl, cr) {
            (Some(cl), Some(cr)) => concat(&[&vol, &ops::concat_volume(&cl, &cr, d)], 1),
            _ => vol,
        }
    }

    /// The four aggregation outputs `cost0, out1, out2, out3`.
    pub fn aggregate<T: Float>(&self, c: &mut Ctx<'_, T>, vol: &Var<T>) -> [Var<T>; 4] {
        let cost0 = self.dres.forward(c, vol);
        let out1 = self.hourglass[0].forward(c, &cost0);
        let out2 = self.hourglass[1].forward(c, &out1);
        let out3 = self.hourglass[2].forward(c, &out2);
        [cost0, out1, out2, out3]
    }

    /// Head `i` on an aggregation output, upsampled: `[B, maxdisp, H, W]` logits.
    pub fn head_logits<T: Float>(&self, c: &mut Ctx<'_, T>, i: usize, stage: &Var<T>, h: usize, w: usize) -> Var<T> {
        upsample_logits(&self.classif[i].forward(c, stage), self.maxdisp, h, w)
    }
}

impl CostNet for GwcNet {
    fn maxdisp(&self) -> usize {
        self.maxdisp
    }

    /// cost0, out1, out2, out3: 0.5, 0.5, 0.7, 1.0.
    fn stage_weights(&self) -> Vec<f64> {
        last_stage_weights(4)
    }

    fn stage_channels(&self) -> usize {
        self.channels
    }

    /// In train mode, the heads of all four aggregation outputs; in eval, the last.
    fn logits<T: Float>(
        &self,
        c: &mut Ctx<'_, T>,
        left: &Var<T>,
        right: &Var<T>,
        excite: Option<&Excite<'_, T>>,
    ) -> Vec<Var<T>> {
        let (h, w) = (left.shape()[2], left.shape()[3]);
        let vol = self.volume(c, left, right);
        let stages = self.aggregate(c, &vol);
        let which = if c.train { 0..4 } else { 3..4 };
        which
            .map(|i| {
                let stage = excited(excite, c, i, &stages[i]);
                self.head_logits(c, i, &stage, h, w)
            })
            .collect()
    }
}
