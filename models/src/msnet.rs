//! MobileStereoNet-2D (Shamsafar, Woerz, Rahim and Zell, WACV 2022; "MSNet2D", the variant of
//! the paper's Table 3), under the published state_dict names. Every convolution is 2-D but
//! the matching network's:
//!
//! - features: a MobileNet trunk, three MobileNet-V2 blocks (expand 3, the first of stride
//!   2) each followed by a ReLU, then GwcNet's residual layout in MobileNet-V1 blocks
//!   (`layer1..4`, `layer2` of stride 2, `layer4` of dilation 2); `cat(layer2, layer3,
//!   layer4)` at 1/4, reduced by `preconv11`'s 1x1 convolutions to `F` channels (32);
//! - volume: the interlaced volume (`ops::interlaced_volume`) of `V` disparities at 1/4 (48,
//!   whatever maxdisp is), each disparity's interlaced pair of `2F` channels scored by the
//!   matching network, which takes the channels as depth (`conv3d`: three 3-D
//!   convolutions whose depth kernel equals their depth stride, 3x3 in the plane, each with
//!   bias, batch norm and ReLU; then `volume11`, a 1x1 convbn to one channel and ReLU);
//! - aggregation, 2-D with the `V` disparities as channels: `dres0`, `dres1` (MobileNet-V2
//!   blocks, expand 3, a residual around `dres1`) and three hourglasses;
//! - heads `classif0..3` on cost0, out1..3, each upsampled as a `[B, 1, V, H/4, W/4]` volume
//!   to `[maxdisp, H, W]` (trilinear, align_corners false): the logits.
//!
//! Loss weights 0.5, 0.5, 0.7, 1.0, zipped from the first as published, so that a lone
//! (eval) prediction weighs 0.5. Input: H and W multiples of 16, and the 1/4 width at
//! least `V` (W >= 192 official). Another maxdisp than `4 V` (192) stretches the `V`
//! disparities over it, as the published code does.

use autograd::store::join;
use autograd::{Float, ParamStore, Var};
use rand_chacha::ChaCha8Rng;

use crate::ctx::Ctx;
use crate::init::Init;
use crate::layers::{convbn_2d, Axes, BatchNorm, Conv, ConvBn, ConvSpec};
use crate::preset::{MobileSizes, Preset};
use crate::stereo::{check_multiple_of_16, excited, CostNet, Excite, STAGE_WEIGHTS};

/// A convbn without ReLU under `{name}.{i}` / `{name}.{i+1}` of a Sequential.
fn seq_convbn<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, name: &str, i: usize, s: ConvSpec) -> ConvBn {
    ConvBn::named(store, rng, &join(name, &i.to_string()), &join(name, &(i + 1).to_string()), s)
}

/// The published `MobileV2_Residual`: with `hidden = inp * expand`, a 1x1 expansion + BN +
/// ReLU6 (left out at expand 1), a 3x3 depthwise convolution (given stride, padding =
/// dilation) + BN + ReLU6, a 1x1 projection + BN; the input added when the stride is 1 and
/// the widths agree. Keys `conv.0..7` (`conv.0..4` at expand 1).
pub struct InvertedResidual {
    expand: Option<ConvBn>,
    depthwise: ConvBn,
    project: ConvBn,
    residual: bool,
}

impl InvertedResidual {
    pub fn new<T: Float>(
        store: &mut ParamStore<T>,
        rng: &mut ChaCha8Rng,
        name: &str,
        (inp, oup, stride, expand): (usize, usize, usize, usize),
        dilation: usize,
    ) -> Self {
        let n = join(name, "conv");
        let hidden = inp * expand;
        let spec = |cin, cout, k, s, p| ConvSpec::new(2, cin, cout, k, s, p, Init::Official);
        let (expand_layer, at) =
            if expand == 1 { (None, 0) } else { (Some(seq_convbn(store, rng, &n, 0, spec(inp, hidden, 1, 1, 0))), 3) };
        let dw = spec(hidden, hidden, 3, stride, dilation).dilation(dilation).grouped(hidden);
        let depthwise = seq_convbn(store, rng, &n, at, dw);
        let project = seq_convbn(store, rng, &n, at + 3, spec(hidden, oup, 1, 1, 0));
        InvertedResidual { expand: expand_layer, depthwise, project, residual: stride == 1 && inp == oup }
    }

    pub fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>) -> Var<T> {
        let h = match &self.expand {
            Some(e) => e.forward(c, x).into_relu6(),
            None => x.clone(),
        };
        let h = self.depthwise.forward(c, &h).into_relu6();
        let y = self.project.forward(c, &h);
        if self.residual {
            y.into_add(x)
        } else {
            y
        }
    }
}

/// The published `convbn_dws`: a 3x3 depthwise convolution (padding = dilation when dilated,
/// else `pad`) + BN + ReLU6, a 1x1 pointwise one + BN, and ReLU6 after it where `relu_out`.
/// Keys `0` (depthwise weight), `1` (BN), `3` (pointwise weight), `4` (BN).
struct Separable {
    depthwise: ConvBn,
    pointwise: ConvBn,
    relu_out: bool,
}

impl Separable {
    fn new<T: Float>(
        store: &mut ParamStore<T>,
        rng: &mut ChaCha8Rng,
        name: &str,
        (cin, cout, stride, dilation): (usize, usize, usize, usize),
        relu_out: bool,
    ) -> Self {
        let pad = if dilation > 1 { dilation } else { 1 };
        let dw = ConvSpec::new(2, cin, cin, 3, stride, pad, Init::Official).dilation(dilation).grouped(cin);
        let pw = ConvSpec::new(2, cin, cout, 1, 1, 0, Init::Official);
        Separable {
            depthwise: seq_convbn(store, rng, name, 0, dw),
            pointwise: seq_convbn(store, rng, name, 3, pw),
            relu_out,
        }
    }

    fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>) -> Var<T> {
        let h = self.depthwise.forward(c, x).into_relu6();
        let y = self.pointwise.forward(c, &h);
        if self.relu_out {
            y.into_relu6()
        } else {
            y
        }
    }
}

/// The published `MobileV1_Residual`: `conv2(conv1(x)) + skip`, `conv1` a separable
/// convolution ending in ReLU6, `conv2` one without, `skip` the input or its `downsample`
/// (1x1 convolution of the block's stride + BN). Nothing after the sum.
struct SeparableResidual {
    conv1: Separable,
    conv2: Separable,
    downsample: Option<ConvBn>,
}

impl SeparableResidual {
    fn new<T: Float>(
        store: &mut ParamStore<T>,
        rng: &mut ChaCha8Rng,
        name: &str,
        (cin, cout, stride, dilation): (usize, usize, usize, usize),
    ) -> Self {
        // built first, as the published `_make_layer` builds it
        let downsample = (stride != 1 || cin != cout).then(|| {
            let s = ConvSpec::new(2, cin, cout, 1, stride, 0, Init::Official);
            seq_convbn(store, rng, &join(name, "downsample"), 0, s)
        });
        SeparableResidual {
            conv1: Separable::new(store, rng, &join(name, "conv1"), (cin, cout, stride, dilation), true),
            conv2: Separable::new(store, rng, &join(name, "conv2"), (cout, cout, 1, dilation), false),
            downsample,
        }
    }

    fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>) -> Var<T> {
        let skip = match &self.downsample {
            Some(d) => d.forward(c, x),
            None => x.clone(),
        };
        let h = self.conv1.forward(c, x);
        self.conv2.forward(c, &h).add(&skip)
    }
}

/// The published `hourglass2D(c)`: MobileNet-V2 blocks (expand 2) `conv1` c -> 2c stride 2,
/// `conv2`, `conv3` 2c -> 4c stride 2, `conv4`; `conv5`, `conv6` transposed 3x3
/// convolutions (stride 2, padding 1, output padding 1) + BN; skips `redir1`, `redir2`
/// (MobileNet-V2 blocks, expand 2, residual).
/// `out = relu(conv6(relu(conv5(c4) + redir2(c2))) + redir1(x))`.
struct Hourglass2D {
    conv: [InvertedResidual; 4],
    conv5: ConvBn,
    conv6: ConvBn,
    redir1: InvertedResidual,
    redir2: InvertedResidual,
}

impl Hourglass2D {
    fn new<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, name: &str, c: usize) -> Self {
        let n = |s: &str| join(name, s);
        let mut block = |s: &str, io: (usize, usize, usize, usize)| InvertedResidual::new(store, rng, &n(s), io, 1);
        let conv = [
            block("conv1", (c, 2 * c, 2, 2)),
            block("conv2", (2 * c, 2 * c, 1, 2)),
            block("conv3", (2 * c, 4 * c, 2, 2)),
            block("conv4", (4 * c, 4 * c, 1, 2)),
        ];
        let up = |cin, cout| ConvSpec::new(2, cin, cout, 3, 2, 1, Init::TorchDefault).transposed(1);
        let conv5 = ConvBn::new(store, rng, &n("conv5"), up(4 * c, 2 * c));
        let conv6 = ConvBn::new(store, rng, &n("conv6"), up(2 * c, c));
        let redir1 = InvertedResidual::new(store, rng, &n("redir1"), (c, c, 1, 2), 1);
        let redir2 = InvertedResidual::new(store, rng, &n("redir2"), (2 * c, 2 * c, 1, 2), 1);
        Hourglass2D { conv, conv5, conv6, redir1, redir2 }
    }

    fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>) -> Var<T> {
        let h = self.conv[0].forward(c, x);
        let c2 = self.conv[1].forward(c, &h);
        let h = self.conv[2].forward(c, &c2);
        let c4 = self.conv[3].forward(c, &h);
        let r2 = self.redir2.forward(c, &c2);
        let c5 = self.conv5.forward(c, &c4).add(&r2).relu();
        let r1 = self.redir1.forward(c, x);
        self.conv6.forward(c, &c5).add(&r1).relu()
    }
}

/// The matching network of one disparity: `conv3d` (three 3-D convolutions over the
/// interlaced channels as depth, each + BN + ReLU) and `volume11` (1x1 convbn + ReLU).
struct Matcher {
    convs: Vec<(Conv, BatchNorm)>,
    volume11: ConvBn,
}

impl Matcher {
    fn new<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, m: &MobileSizes) -> Self {
        let mut cin = 1;
        let convs = (0..3)
            .map(|i| {
                let (cout, kd) = (m.match_ch[i], m.match_depth[i]);
                let axes = Axes { k: [kd, 3, 3], stride: [kd, 1, 1], pad: [0, 1, 1] };
                // nn.Conv3d's default: with a bias, PyTorch's default initialisation of it
                let spec = ConvSpec::new(3, cin, cout, 3, 1, 0, Init::Official).with_bias().anisotropic(axes);
                cin = cout;
                let conv = Conv::new(store, rng, &format!("conv3d.{}", 3 * i), spec);
                (conv, BatchNorm::new(store, &format!("conv3d.{}", 3 * i + 1), cout))
            })
            .collect();
        Matcher { convs, volume11: convbn_2d(store, rng, "volume11.0", (cin, 1, 1, 1, 0, 1), Init::Official) }
    }

    /// `pair [B, 2F, h, w]` -> `[B, 1, h, w]`.
    fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, pair: &Var<T>) -> Var<T> {
        let mut h = pair.unsqueeze(1);
        for (conv, bn) in &self.convs {
            let y = conv.forward(c, &h);
            h = bn.forward_relu(c, &y);
        }
        self.volume11.forward_relu(c, &h.squeeze(2))
    }
}

/// MobileStereoNet-2D.
pub struct MsNet2D {
    pub maxdisp: usize,
    volume: usize,
    firstconv: [InvertedResidual; 3],
    layers: [Vec<SeparableResidual>; 4],
    preconv: (Vec<ConvBn>, Conv),
    matcher: Matcher,
    dres0: [InvertedResidual; 2],
    dres1: [InvertedResidual; 2],
    hourglass: [Hourglass2D; 3],
    classif: Vec<(ConvBn, Conv)>,
}

impl MsNet2D {
    pub fn new<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, p: &Preset, maxdisp: usize) -> Self {
        assert!(maxdisp > 0, "MSNet2D: maxdisp must be positive");
        let fe = |s: &str| join("feature_extraction", s);
        let f = p.first;
        let firstconv = [
            InvertedResidual::new(store, rng, &fe("firstconv.0"), (3, f, 2, 3), 1),
            InvertedResidual::new(store, rng, &fe("firstconv.2"), (f, f, 1, 3), 1),
            InvertedResidual::new(store, rng, &fe("firstconv.4"), (f, f, 1, 3), 1),
        ];
        let planes = [f, p.planes[0], p.planes[1], p.planes[2]];
        let (strides, dils) = ([1, 2, 1, 1], [1, 1, 1, 2]);
        let mut inplanes = f;
        let layers = std::array::from_fn(|l| {
            (0..p.blocks[l])
                .map(|b| {
                    let name = fe(&format!("layer{}.{b}", l + 1));
                    let (cin, s) = if b == 0 { (inplanes, strides[l]) } else { (planes[l], 1) };
                    let block = SeparableResidual::new(store, rng, &name, (cin, planes[l], s, dils[l]));
                    inplanes = planes[l];
                    block
                })
                .collect()
        });
        let m = &p.msnet;
        let mut cin = p.gwc_channels();
        let convs = (0..3)
            .map(|i| {
                let cb = convbn_2d(
                    store,
                    rng,
                    &format!("preconv11.{}", 2 * i),
                    (cin, m.preconv[i], 1, 1, 0, 1),
                    Init::Official,
                );
                cin = m.preconv[i];
                cb
            })
            .collect();
        let last = ConvSpec::new(2, cin, m.preconv[3], 1, 1, 0, Init::Official).with_bias();
        let preconv = (convs, Conv::new(store, rng, "preconv11.6", last));
        assert_eq!(
            m.match_depth.iter().product::<usize>(),
            2 * m.preconv[3],
            "MSNet2D preset {}: the matching depths must reduce the {} interlaced channels to 1",
            p.name,
            2 * m.preconv[3]
        );
        let matcher = Matcher::new(store, rng, m);
        let v = m.volume;
        let mut ir = |name: &str| InvertedResidual::new(store, rng, name, (v, v, 1, 3), 1);
        let dres0 = [ir("dres0.0"), ir("dres0.2")];
        let dres1 = [ir("dres1.0"), ir("dres1.2")];
        let hourglass = [1, 2, 3].map(|i| Hourglass2D::new(store, rng, &format!("encoder_decoder{i}"), v));
        let classif = (0..4)
            .map(|i| {
                let n = format!("classif{i}");
                let cb = convbn_2d(store, rng, &join(&n, "0"), (v, v, 3, 1, 1, 1), Init::Official);
                (cb, Conv::new(store, rng, &join(&n, "2"), ConvSpec::new(2, v, v, 3, 1, 1, Init::Official)))
            })
            .collect();
        MsNet2D { maxdisp, volume: v, firstconv, layers, preconv, matcher, dres0, dres1, hourglass, classif }
    }

    /// `x [B, 3, H, W]` -> features `[B, F, H/4, W/4]`.
    fn features<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>) -> Var<T> {
        let mut h = x.clone();
        for block in &self.firstconv {
            h = block.forward(c, &h).relu();
        }
        let mut outs = Vec::with_capacity(4);
        for layer in &self.layers {
            for block in layer {
                h = block.forward(c, &h);
            }
            outs.push(h.clone());
        }
        let mut h = autograd::concat(&[&outs[1], &outs[2], &outs[3]], 1);
        for cb in &self.preconv.0 {
            h = cb.forward_relu(c, &h);
        }
        self.preconv.1.forward(c, &h)
    }
}

impl CostNet for MsNet2D {
    fn maxdisp(&self) -> usize {
        self.maxdisp
    }

    /// cost0, out1, out2, out3: 0.5, 0.5, 0.7, 1.0.
    fn stage_weights(&self) -> Vec<f64> {
        STAGE_WEIGHTS.to_vec()
    }

    /// The published loss zips its weights with the predictions from the first, so a lone
    /// (eval) prediction weighs 0.5, not 1.0.
    fn returned_weights(&self, train: bool) -> Vec<f64> {
        if train {
            self.stage_weights()
        } else {
            STAGE_WEIGHTS[..1].to_vec()
        }
    }

    fn stage_channels(&self) -> usize {
        self.volume
    }

    /// The volume's disparities at 1/4 need this width.
    fn min_width(&self) -> usize {
        4 * self.volume
    }

    fn check_input(&self, batch: usize, h: usize, w: usize, train: bool) -> Result<(), String> {
        check_multiple_of_16(h, w)?;
        let values = batch * (h / 16) * (w / 16);
        if train && values < 2 {
            return Err(format!(
                "batch {batch} of {h}x{w}: in train mode batch norm at MSNet2D's 1/16 scale needs at least 2 values per \
                 channel but gets {values}; use a larger input or a batch of at least 2"
            ));
        }
        if w / 4 < self.volume {
            return Err(format!(
                "input {h}x{w}: MSNet2D's interlaced volume of {} disparities at 1/4 needs a 1/4 width of at least {}, \
                 so an input width of at least {}",
                self.volume,
                self.volume,
                4 * self.volume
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
        let s = left.shape().to_vec();
        if let Err(e) = self.check_input(s[0], s[2], s[3], c.train) {
            panic!("msnet2d: {e}");
        }
        // left, then right, each through the trunk and preconv11 in its own call: in train
        // mode each view's batch norms use its own statistics
        let fl = self.features(c, left);
        let fr = self.features(c, right);
        let vol = ops::interlaced_volume(&fl, &fr, self.volume, |pair| self.matcher.forward(c, pair))
            .unwrap_or_else(|e| panic!("msnet2d: {e}"));
        let h = self.dres0[0].forward(c, &vol).relu();
        let cost0 = self.dres0[1].forward(c, &h).relu();
        let h = self.dres1[0].forward(c, &cost0).relu();
        let cost0 = self.dres1[1].forward(c, &h).add(&cost0);
        let out1 = self.hourglass[0].forward(c, &cost0);
        let out2 = self.hourglass[1].forward(c, &out1);
        let out3 = self.hourglass[2].forward(c, &out2);
        let stages = [cost0, out1, out2, out3];
        let first = if c.train { 0 } else { 3 };
        (first..4)
            .map(|i| {
                let stage = excited(excite, c, i, &stages[i]);
                let (cb, conv) = &self.classif[i];
                let h = cb.forward_relu(c, &stage);
                let cost = conv.forward(c, &h);
                ops::interpolate_trilinear(&cost, [self.maxdisp, s[2], s[3]], false)
            })
            .collect()
    }
}
