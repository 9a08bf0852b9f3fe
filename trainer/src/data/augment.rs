//! Training-time augmentation for data that should transfer to real pairs: a random
//! scale of the whole pair (the disparity scaled with it) and colour jitter drawn per
//! view (real cameras differ in exposure, contrast, saturation and response).
//!
//! Scaling crops a `h / s x w / s` region of the source at the same origin in both views
//! and resamples it to `h x w`: views bilinearly, the disparity by its nearest sample
//! times `s` (blending disparities across a depth edge would invent surfaces). Output
//! pixel `x` samples source column `x0 + (x + 1/2) / s - 1/2`, so a left pixel at source
//! column `u` with disparity `d` lands at `x`, its match at `u - d` at `x - s d`.

use autograd::ndarray::{Array2, Array3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// What to augment; [`Augment::NONE`] leaves the plain random crop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Augment {
    /// Colour jitter strength in [0, 1): contrast and saturation in `1 +- j`, brightness
    /// in `+- j / 4`, gamma in `1 +- j / 2`, drawn for each view.
    pub jitter: f32,
    /// Scale range `(lo, hi)`, `0 < lo <= hi`; `None`: no scaling.
    pub scale: Option<(f32, f32)>,
}

impl Augment {
    pub const NONE: Augment = Augment { jitter: 0.0, scale: None };

    pub fn is_none(&self) -> bool {
        *self == Augment::NONE
    }

    /// How much larger than the crop a source must be for every scale drawn.
    pub fn margin(&self) -> f32 {
        self.scale.map_or(1.0, |(lo, _)| 1.0 / lo.min(1.0))
    }
}

/// Bilinear sample of channel `c` at (y, x), clamped to the image.
#[inline]
fn bilinear(img: &Array3<f32>, c: usize, y: f32, x: f32) -> f32 {
    let (_, h, w) = img.dim();
    let (y, x) = (y.clamp(0.0, (h - 1) as f32), x.clamp(0.0, (w - 1) as f32));
    let (y0, x0) = (y.floor() as usize, x.floor() as usize);
    let (y1, x1) = ((y0 + 1).min(h - 1), (x0 + 1).min(w - 1));
    let (ty, tx) = (y - y0 as f32, x - x0 as f32);
    let top = img[[c, y0, x0]] + tx * (img[[c, y0, x1]] - img[[c, y0, x0]]);
    let bot = img[[c, y1, x0]] + tx * (img[[c, y1, x1]] - img[[c, y1, x0]]);
    top + ty * (bot - top)
}

/// A random `h x w` crop of a pair (views `[3, H, W]` in [0, 1], disparity `[H, W]`, 0
/// invalid), scaled and jittered as `aug` says, all draws from `rng`. The scale is
/// clamped so that the source region fits the image.
pub fn crop(
    (left, right, disp): (&Array3<f32>, &Array3<f32>, &Array2<f32>),
    (h, w): (usize, usize),
    aug: &Augment,
    rng: &mut ChaCha8Rng,
) -> (Array3<f32>, Array3<f32>, Array2<f32>) {
    let (_, ih, iw) = left.dim();
    let s = match aug.scale {
        Some((lo, hi)) => rng.random_range(lo..=hi).max(h as f32 / ih as f32).max(w as f32 / iw as f32),
        None => 1.0,
    };
    let (sh, sw) = (h as f32 / s, w as f32 / s);
    let y0 = rng.random_range(0.0..=(ih as f32 - sh).max(0.0));
    let x0 = rng.random_range(0.0..=(iw as f32 - sw).max(0.0));
    let src = |o: usize, origin: f32| origin + (o as f32 + 0.5) / s - 0.5;
    let view =
        |img: &Array3<f32>| Array3::from_shape_fn((3, h, w), |(c, y, x)| bilinear(img, c, src(y, y0), src(x, x0)));
    let (mut l, mut r) = (view(left), view(right));
    let d = Array2::from_shape_fn((h, w), |(y, x)| {
        let (sy, sx) = (src(y, y0).round().clamp(0.0, (ih - 1) as f32), src(x, x0).round().clamp(0.0, (iw - 1) as f32));
        disp[[sy as usize, sx as usize]] * s
    });
    if aug.jitter > 0.0 {
        jitter(&mut l, aug.jitter, rng);
        jitter(&mut r, aug.jitter, rng);
    }
    (l, r, d)
}

/// Colour jitter of one view in place (see [`Augment::jitter`]).
fn jitter(img: &mut Array3<f32>, j: f32, rng: &mut ChaCha8Rng) {
    let contrast = 1.0 + rng.random_range(-j..=j);
    let saturation = 1.0 + rng.random_range(-j..=j);
    let brightness = rng.random_range(-j..=j) / 4.0;
    let gamma = 1.0 + rng.random_range(-j..=j) / 2.0;
    let (_, h, w) = img.dim();
    for y in 0..h {
        for x in 0..w {
            let grey = (img[[0, y, x]] + img[[1, y, x]] + img[[2, y, x]]) / 3.0;
            for c in 0..3 {
                let v = grey + saturation * (img[[c, y, x]] - grey);
                let v = ((v - 0.5) * contrast + 0.5 + brightness).clamp(0.0, 1.0);
                img[[c, y, x]] = v.powf(gamma);
            }
        }
    }
}
