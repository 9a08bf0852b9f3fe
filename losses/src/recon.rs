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

use crate::mask::masked_mean;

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
    let rec_f = ops::spixel_upfeat(&ops::spixel_poolfeat(feat, &q.mul(&m), cell), q, cell);
    let df = rec_f.sub(feat);
    let fe = match norm {
        FeatureNorm::L1 => df.abs().sum_axes(&[1], false),
        FeatureNorm::L2 => df.norm2_axis(1, false),
    };
    let xy = g.constant(pixel_xy(b, h, w));
    let rec_xy = ops::spixel_upfeat(&ops::spixel_poolfeat(&xy, q, cell), q, cell);
    let pe = rec_xy.sub(&xy).norm2_axis(1, false).mean_all();
    masked_mean(&fe, mask).add(&pe.mul_scalar(T::from_f64(pos_weight / cell as f64)))
}
