//! PSMNet (Chang and Chen, CVPR 2018), stacked hourglass, under its published state_dict
//! names: GwcNet's residual trunk, spatial pyramid pooling, a concatenation volume, `dres0`
//! and `dres1`, three hourglasses whose outputs feed `classif1..3`, each stage's cost the sum
//! of its head and the previous stage's (`cost_i = classif_i(out_i) + cost_{i-1}`), and
//! trilinear upsampling to `[maxdisp, H, W]`. Three stages, weights 0.5, 0.7, 1.0.
//!
//! Spatial pyramid: average pools of 64, 32, 16 and 8 (official preset) on the 1/4 map, each
//! a 1x1 convbn + ReLU, upsampled bilinearly (align_corners false) and concatenated as
//! `(layer2, layer4, pool8, pool16, pool32, pool64)`, then `lastconv`. So the 1/4 map must
//! hold the largest pool (input at least 256x256), and in train mode batch norm behind it
//! needs two values per channel (256x512 at batch 1, or batch 2).

use autograd::store::join;
use autograd::{concat, Float, ParamStore, Var};
use rand_chacha::ChaCha8Rng;

use crate::ctx::Ctx;
use crate::gwcnet::{Classif, Dres, FeatureExtraction};
use crate::init::Init;
use crate::layers::{convbn_2d, convbn_3d, Conv, ConvBn, ConvSpec};
use crate::preset::Preset;
use crate::stereo::{check_multiple_of_16, excited, last_stage_weights, upsample_logits, CostNet, Excite};

/// PSMNet's hourglass: `forward(x, presqu, postsqu) -> (out, pre, post)`.
struct Hourglass {
    conv1: ConvBn,
    conv2: ConvBn,
    conv3: ConvBn,
    conv4: ConvBn,
    conv5: ConvBn,
    conv6: ConvBn,
}

impl Hourglass {
    fn new<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, name: &str, c: usize) -> Self {
        let n = |s: &str| join(name, s);
        let up = |cin, cout| ConvSpec::new(3, cin, cout, 3, 2, 1, Init::TorchDefault).transposed(1);
        Hourglass {
            conv1: convbn_3d(store, rng, &n("conv1.0"), (c, 2 * c, 3, 2, 1)),
            conv2: convbn_3d(store, rng, &n("conv2"), (2 * c, 2 * c, 3, 1, 1)),
            conv3: convbn_3d(store, rng, &n("conv3.0"), (2 * c, 2 * c, 3, 2, 1)),
            conv4: convbn_3d(store, rng, &n("conv4.0"), (2 * c, 2 * c, 3, 1, 1)),
            conv5: ConvBn::new(store, rng, &n("conv5"), up(2 * c, 2 * c)),
            conv6: ConvBn::new(store, rng, &n("conv6"), up(2 * c, c)),
        }
    }

    /// `pre = relu(conv2(conv1(x)) + postsqu)`, `out = conv4(conv3(pre))`,
    /// `post = relu(conv5(out) + (presqu or pre))`, returns `(conv6(post), pre, post)`.
    fn forward<T: Float>(
        &self,
        c: &mut Ctx<'_, T>,
        x: &Var<T>,
        presqu: Option<&Var<T>>,
        postsqu: Option<&Var<T>>,
    ) -> (Var<T>, Var<T>, Var<T>) {
        let h = self.conv1.forward_relu(c, x);
        let pre = self.conv2.forward(c, &h);
        let pre = match postsqu {
            Some(p) => pre.add(p),
            None => pre,
        }
        .relu();
        let h = self.conv3.forward_relu(c, &pre);
        let out = self.conv4.forward_relu(c, &h);
        let post = self.conv5.forward(c, &out).add(presqu.unwrap_or(&pre)).relu();
        (self.conv6.forward(c, &post), pre, post)
    }
}

/// One pyramid branch (`feature_extraction.branch{i}`): average pool, 1x1 convbn, ReLU.
struct Branch {
    pool: usize,
    conv: ConvBn,
}

/// The network.
pub struct PsmNet {
    pub maxdisp: usize,
    preset: &'static str,
    channels: usize,
    trunk: FeatureExtraction,
    /// `branch1..4`, pools largest first.
    branches: Vec<Branch>,
    lastconv: (ConvBn, Conv),
    dres: Dres,
    hourglass: [Hourglass; 3],
    classif: Vec<Classif>,
}

impl PsmNet {
    pub fn new<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, p: &Preset, maxdisp: usize) -> Self {
        assert!(
            maxdisp.is_multiple_of(16) && maxdisp > 0,
            "PSMNet: maxdisp {maxdisp} must be a positive multiple of 16"
        );
        let fe = |s: &str| join("feature_extraction", s);
        let trunk = FeatureExtraction::new(store, rng, "feature_extraction", p, 0);
        let branches = p
            .pools
            .iter()
            .enumerate()
            .map(|(i, &pool)| {
                let name = fe(&format!("branch{}.1", i + 1));
                Branch { pool, conv: convbn_2d(store, rng, &name, (p.planes[2], p.spp, 1, 1, 0, 1), Init::Official) }
            })
            .collect();
        let cat = p.planes[0] + p.planes[2] + 4 * p.spp;
        let lastconv = (
            convbn_2d(store, rng, &fe("lastconv.0"), (cat, p.lastconv, 3, 1, 1, 1), Init::Official),
            Conv::new(
                store,
                rng,
                &fe("lastconv.2"),
                ConvSpec::new(2, p.lastconv, p.psm_features, 1, 1, 0, Init::Official),
            ),
        );
        let c = p.c3d;
        let dres = Dres::new(store, rng, 2 * p.psm_features, c);
        let hourglass = [
            Hourglass::new(store, rng, "dres2", c),
            Hourglass::new(store, rng, "dres3", c),
            Hourglass::new(store, rng, "dres4", c),
        ];
        let classif = (1..=3).map(|i| Classif::new(store, rng, &format!("classif{i}"), c)).collect();
        PsmNet { maxdisp, preset: p.name, channels: c, trunk, branches, lastconv, dres, hourglass, classif }
    }

    /// `x [B, 3, H, W]` -> features `[B, psm_features, H/4, W/4]`.
    pub fn features<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>) -> Var<T> {
        let layers = self.trunk.trunk(c, x);
        let (raw, skip) = (&layers[1], &layers[3]);
        let size = [skip.shape()[2], skip.shape()[3]];
        let mut parts = vec![raw.clone(), skip.clone()];
        // smallest pool first, as published: (pool8, pool16, pool32, pool64)
        for b in self.branches.iter().rev() {
            let pooled = ops::avg_pool2d(skip, [b.pool; 2], [b.pool; 2]);
            let h = b.conv.forward_relu(c, &pooled);
            parts.push(ops::interpolate_bilinear(&h, size, false));
        }
        let h = self.lastconv.0.forward_relu(c, &concat(&parts.iter().collect::<Vec<_>>(), 1));
        self.lastconv.1.forward(c, &h)
    }
}

impl CostNet for PsmNet {
    fn maxdisp(&self) -> usize {
        self.maxdisp
    }

    /// out1, out2, out3: 0.5, 0.7, 1.0.
    fn stage_weights(&self) -> Vec<f64> {
        last_stage_weights(3)
    }

    fn stage_channels(&self) -> usize {
        self.channels
    }

    fn check_input(&self, batch: usize, h: usize, w: usize, train: bool) -> Result<(), String> {
        check_multiple_of_16(h, w)?;
        let k = self.branches[0].pool;
        let (mh, mw) = (h / 4, w / 4);
        if mh < k || mw < k {
            return Err(format!(
                "input {h}x{w}: PSMNet's 1/4 feature map is {mh}x{mw}, but its largest pyramid pool ({k}x{k}, {} \
                 preset) needs a map of at least {k}x{k}, so an input of at least {}x{}",
                self.preset,
                4 * k,
                4 * k
            ));
        }
        let values = batch * (mh / k) * (mw / k);
        if train && values < 2 {
            return Err(format!(
                "batch {batch} of {h}x{w}: in train mode batch norm behind PSMNet's {k}x{k} pool needs at least 2 \
                 values per channel but gets {values}; use an input of at least {}x{} or a batch of at least 2",
                4 * k,
                8 * k
            ));
        }
        Ok(())
    }

    /// In train mode the three stages, in eval the last (all three heads run either way:
    /// each stage's cost adds the previous one's).
    fn logits<T: Float>(
        &self,
        c: &mut Ctx<'_, T>,
        left: &Var<T>,
        right: &Var<T>,
        excite: Option<&Excite<'_, T>>,
    ) -> Vec<Var<T>> {
        let s = left.shape();
        if let Err(e) = self.check_input(s[0], s[2], s[3], c.train) {
            panic!("psmnet: {e}");
        }
        let fl = self.features(c, left);
        let fr = self.features(c, right);
        let cost0 = self.dres.forward(c, &ops::concat_volume(&fl, &fr, self.maxdisp / 4));
        let [hg1, hg2, hg3] = &self.hourglass;
        let (out1, pre1, post1) = hg1.forward(c, &cost0, None, None);
        let out1 = out1.add(&cost0);
        let (out2, _, post2) = hg2.forward(c, &out1, Some(&pre1), Some(&post1));
        let out2 = out2.add(&cost0);
        let (out3, _, _) = hg3.forward(c, &out2, Some(&pre1), Some(&post2));
        let out3 = out3.add(&cost0);
        let mut costs: Vec<Var<T>> = Vec::with_capacity(3);
        for (i, out) in [out1, out2, out3].iter().enumerate() {
            let stage = excited(excite, c, i, out);
            let cost = self.classif[i].forward(c, &stage);
            let cost = match costs.last() {
                Some(prev) => cost.add(prev),
                None => cost,
            };
            costs.push(cost);
        }
        let keep = if c.train { 0 } else { 2 };
        costs[keep..].iter().map(|x| upsample_logits(x, self.maxdisp, s[2], s[3])).collect()
    }
}
