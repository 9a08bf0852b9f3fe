//! `L_recon`, the reconstruction loss of the superpixel branch (Eq. 7, SpixelFCN).
//!
//! Features and pixel positions are reconstructed through the superpixels,
//! `f' = upfeat(poolfeat(f, Q M), Q)` and `xy' = upfeat(poolfeat(xy, Q), Q)` (X = column,
//! Y = row), and
//!
//! `L_recon = mean_{p in M} ||f(p) - f'(p)||_p + (w / cell) mean_p ||xy(p) - xy'(p)||_2`.
//!
//! Disparity variant: `f = d_gt M` (1 channel), `p = 1`, `w = 0.005`; invalid pixels add
//! nothing to a superpixel's mean. Colour variant (`L_reconC`): `f` the normalised left
//! image, every pixel valid, `p = 2` (L2 over the channels), `w = 5`. The subgradient of
//! `|.|` and `||.||_2` at 0 is 0, so constant regions (exact reconstructions) stay finite.

use autograd::ndarray::{ArrayD, Axis, IxDyn};
use autograd::{Float, Var};

use crate::config::{HeadConfig, TermOption};
use crate::mask::masked_mean;
use crate::terms::{Term, TermInputs};

/// Which feature the term reconstructs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReconKind {
    /// Eq. 7 on `d_gt M`, L1, position weight 0.005.
    Disp,
    /// Eq. 7 on the normalised left image, L2, every pixel valid, position weight 5.
    Color,
}

/// `--term recon:feature=disp|color:pos=W` (the shorthands `--recon`, `--pos-weight`).
static OPTIONS: [TermOption; 2] = [
    TermOption {
        key: "feature",
        default: "disp",
        words: &["disp", "color"],
        number: false,
        help: "disp: d_gt M, L1 (Eq. 7); color: the normalised left view, L2",
    },
    TermOption {
        key: "pos",
        default: "auto",
        words: &["auto"],
        number: true,
        help: "the position weight w (auto: 0.005 for disp, 5 for color)",
    },
];

/// The feature `cfg` asks for.
pub fn feature(cfg: &HeadConfig) -> ReconKind {
    match cfg.option("recon", "feature") {
        "disp" => ReconKind::Disp,
        "color" => ReconKind::Color,
        other => unreachable!("recon:feature={other} passed its check"),
    }
}

/// The position weight in use.
pub fn pos_weight(cfg: &HeadConfig) -> f64 {
    match cfg.option("recon", "pos") {
        "auto" if feature(cfg) == ReconKind::Color => 5.0,
        "auto" => 0.005,
        w => w.parse().expect("recon:pos passed its check"),
    }
}

/// Which norm measures the feature error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FeatureNorm {
    /// `sum_c |f_c - f'_c|` (the disparity variant).
    L1,
    /// `sqrt(sum_c (f_c - f'_c)^2)` (the colour variant).
    L2,
}

/// Pixel coordinates `[B, 2, H, W]`: channel 0 is X (column), channel 1 is Y (row).
pub fn pixel_xy<T: Float>(b: usize, h: usize, w: usize) -> ArrayD<T> {
    ArrayD::from_shape_fn(IxDyn(&[b, 2, h, w]), |i| T::from_f64(if i[1] == 0 { i[3] } else { i[2] } as f64))
}

/// `feat [B, C, H, W]`, `q [B, 9, H, W]`, `mask [B, H, W]` -> scalar `L_recon` (Eq. 7) with
/// cell size `cell` and position weight `pos_weight`.
pub fn recon_loss<T: Float>(
    feat: &Var<T>,
    q: &Var<T>,
    mask: &ArrayD<T>,
    cell: usize,
    pos_weight: f64,
    norm: FeatureNorm,
    kernels: models::Kernels,
) -> Var<T> {
    let s = feat.shape().to_vec();
    assert!(
        s.len() == 4 && mask.shape() == [s[0], s[2], s[3]],
        "recon_loss: feat {s:?} must be [B, C, H, W] and mask {:?} [B, H, W]",
        mask.shape()
    );
    let g = feat.graph();
    let (b, h, w) = (s[0], s[2], s[3]);
    let m = g.constant(mask.clone().insert_axis(Axis(1)));
    // f' = upfeat(poolfeat(f, Q M), Q), through the fused ops or their references
    type Spixel<T> = fn(&Var<T>, &Var<T>, usize) -> Var<T>;
    let pool: Spixel<T> = kernels.pick(ops::spixel_poolfeat, ops::superpixel::spixel_poolfeat_reference);
    let up: Spixel<T> = kernels.pick(ops::spixel_upfeat, ops::superpixel::spixel_upfeat_reference);
    let through = |f: &Var<T>, q_pool: &Var<T>| up(&pool(f, q_pool, cell), q, cell);
    let rec_f = through(feat, &q.mul(&m));
    let df = rec_f.sub(feat);
    let fe = match norm {
        FeatureNorm::L1 => df.abs().sum_axes(&[1], false),
        FeatureNorm::L2 => df.norm2_axis(1, false),
    };
    let xy = g.constant(pixel_xy(b, h, w));
    let rec_xy = through(&xy, q);
    let pe = rec_xy.sub(&xy).norm2_axis(1, false).mean_all();
    masked_mean(&fe, mask).add(&pe.mul_scalar(T::from_f64(pos_weight / cell as f64)))
}

/// The `recon` term: `L_recon` (Eq. 7) on the disparity (`--recon disp`) or the colour image
/// (`--recon color`), with the configured position weight.
pub struct Recon;

impl<T: Float> Term<T> for Recon {
    fn name(&self) -> &'static str {
        "recon"
    }
    fn help(&self) -> &'static str {
        "L_recon, Eq. 7: mean_M |f - f'| + (w / cell) mean |xy - xy'| through the superpixels"
    }
    fn needs_head(&self) -> bool {
        true
    }
    fn default_weight(&self) -> f64 {
        0.1
    }
    fn options(&self) -> &'static [TermOption] {
        &OPTIONS
    }
    fn value(&self, x: &TermInputs<'_, T>) -> Var<T> {
        let (cfg, q) = (x.cfg, x.q("recon"));
        let w = pos_weight(cfg);
        match feature(cfg) {
            ReconKind::Disp => recon_loss(&x.d.unsqueeze(1), q, x.mask, cfg.cell, w, FeatureNorm::L1, cfg.kernels),
            ReconKind::Color => {
                let ones = ArrayD::from_elem(x.left.value().index_axis(Axis(1), 0).raw_dim(), T::one());
                recon_loss(x.left, q, &ones, cfg.cell, w, FeatureNorm::L2, cfg.kernels)
            }
        }
    }
}
