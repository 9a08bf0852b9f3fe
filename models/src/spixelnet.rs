//! SpixelNet, the superpixel network of SpixelFCN (Yang et al., CVPR 2020), batch-norm
//! variant, LeakyReLU 0.1: returns the association `Q = softmax(pred_mask0)` at full
//! resolution and the features f16 (`conv4b`), f8 (`conv3_1`) and f4 (`conv2_1`).
//! `pred_mask1..3` exist as parameters (checkpoints carry them) but are unused.

use autograd::store::join;
use autograd::{concat, Float, ParamStore, Var};
use rand_chacha::ChaCha8Rng;

use crate::ctx::Ctx;
use crate::init::Init;
use crate::layers::{Conv, ConvBn, ConvSpec};

const SLOPE: f64 = 0.1;
const INIT: Init = Init::KaimingNormal(0.1);

/// SpixelNet's outputs: `q [B, 9, H, W]` and three feature maps.
pub struct SpixelOut<T: Float> {
    pub q: Var<T>,
    pub f16: Var<T>,
    pub f8: Var<T>,
    pub f4: Var<T>,
}

/// The network.
pub struct SpixelNet {
    enc: Vec<ConvBn>,
    dec: Vec<(Conv, ConvBn)>,
    pred_mask0: Conv,
}

impl SpixelNet {
    /// Registers every parameter under `name` (`""` standalone, `branch.spixel` in SCVE).
    /// `w`: widths of the five levels (16, 32, 64, 128, 256 in the paper).
    pub fn new<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, name: &str, w: [usize; 5]) -> Self {
        let n = |s: &str| join(name, s);
        let sconv = |store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, s: &str, cin, cout, stride| {
            ConvBn::new(store, rng, &n(s), ConvSpec::new(2, cin, cout, 3, stride, 1, INIT))
        };
        let mut enc = Vec::new();
        let mut cin = 3;
        for (lvl, &c) in w.iter().enumerate() {
            enc.push(sconv(store, rng, &format!("conv{lvl}a"), cin, c, if lvl == 0 { 1 } else { 2 }));
            enc.push(sconv(store, rng, &format!("conv{lvl}b"), c, c, 1));
            cin = c;
        }
        let mut dec = Vec::new();
        for lvl in (0..4).rev() {
            let (hi, lo) = (w[lvl + 1], w[lvl]);
            let deconv = Conv::new(
                store,
                rng,
                &n(&format!("deconv{lvl}.0")),
                ConvSpec::new(2, hi, lo, 4, 2, 1, INIT).with_bias().transposed(0),
            );
            let conv = sconv(store, rng, &format!("conv{lvl}_1"), 2 * lo, lo, 1);
            let pm = ConvSpec::new(2, lo, 9, 3, 1, 1, INIT).with_bias();
            let mask = Conv::new(store, rng, &n(&format!("pred_mask{lvl}")), pm);
            dec.push((deconv, conv));
            if lvl == 0 {
                return SpixelNet { enc, dec, pred_mask0: mask };
            }
        }
        unreachable!("the decoder ends at level 0")
    }

    /// `image [B, 3, H, W]` (H, W multiples of 16) -> Q and features.
    pub fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, image: &Var<T>) -> SpixelOut<T> {
        let s = image.shape();
        assert!(
            s.len() == 4 && s[2] % 16 == 0 && s[3] % 16 == 0,
            "SpixelNet: image {s:?} must be [B, 3, H, W] with H, W multiples of 16"
        );
        let slope = T::from_f64(SLOPE);
        let mut skips = Vec::new();
        let mut h = image.clone();
        for pair in self.enc.chunks(2) {
            h = pair[0].forward(c, &h).leaky_relu(slope);
            h = pair[1].forward(c, &h).leaky_relu(slope);
            skips.push(h.clone());
        }
        let f16 = h.clone();
        let mut feats = Vec::new();
        for (i, (deconv, conv)) in self.dec.iter().enumerate() {
            let up = deconv.forward(c, &h).leaky_relu(slope);
            h = conv.forward(c, &concat(&[&skips[3 - i], &up], 1)).leaky_relu(slope);
            feats.push(h.clone());
        }
        let q = self.pred_mask0.forward(c, &h).softmax(1);
        SpixelOut { q, f16, f8: feats[0].clone(), f4: feats[1].clone() }
    }
}
