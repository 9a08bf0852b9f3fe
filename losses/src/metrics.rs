//! Stereo metrics over the valid pixels `0 < gt < maxdisp`: EPE, bad-1/2/3, D1 and SEE.
//!
//! [`metrics`] pools every valid pixel it is given (a batch, as the parity cases do);
//! evaluation calls [`per_image`] and averages with [`mean_over_images`], as GwcNet does.

use autograd::ndarray::ArrayD;
use autograd::Float;
use serde::{Deserialize, Serialize};

/// One set of metrics. `bad*` and `d1` are percentages; `see` is `None` when no valid
/// pixel lies on a ground-truth edge.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub epe: f64,
    pub bad1: f64,
    pub bad2: f64,
    pub bad3: f64,
    pub d1: f64,
    pub see: Option<f64>,
}

fn as_f64<T: Float>(a: &ArrayD<T>) -> Vec<f64> {
    a.iter().map(|v| v.as_f64()).collect()
}

/// Metrics pooled over all valid pixels of `pred, gt [B, H, W]` (or `[H, W]`); `None` when
/// no pixel is valid.
///
/// - EPE: mean `|pred - gt|`; bad-t: % with error > t; D1 (KITTI): % with error > 3 and
///   > 5% of `|gt|`.
/// - SEE (SMD-Nets soft edge error): on pixels where `|gt - 4-neighbour| > 1`, the minimum
///   over the 3x3 window of `|shift(gt) - pred|` (shifts filled with 0), averaged over the
///   valid such pixels. Edges and windows use `gt` as given, invalid neighbours included.
pub fn metrics<T: Float>(pred: &ArrayD<T>, gt: &ArrayD<T>, maxdisp: usize) -> Option<Metrics> {
    assert_eq!(pred.shape(), gt.shape(), "metrics: prediction {:?} and ground truth {:?}", pred.shape(), gt.shape());
    assert!(gt.ndim() >= 2, "metrics: ground truth {:?} needs [.., H, W]", gt.shape());
    let n = gt.ndim();
    let (h, w) = (gt.shape()[n - 2], gt.shape()[n - 1]);
    let (p, g) = (as_f64(pred), as_f64(gt));
    let top = maxdisp as f64;
    let valid = |v: f64| v > 0.0 && v < top;
    let (mut count, mut sum, mut b1, mut b2, mut b3, mut d1) = (0usize, 0.0, 0usize, 0usize, 0usize, 0usize);
    let (mut see_sum, mut see_n) = (0.0, 0usize);
    for img in 0..g.len() / (h * w).max(1) {
        let (gi, pi) = (&g[img * h * w..][..h * w], &p[img * h * w..][..h * w]);
        let at = |y: isize, x: isize| -> f64 {
            if y < 0 || x < 0 || y >= h as isize || x >= w as isize {
                0.0
            } else {
                gi[y as usize * w + x as usize]
            }
        };
        for y in 0..h {
            for x in 0..w {
                let (gv, pv) = (gi[y * w + x], pi[y * w + x]);
                if !valid(gv) {
                    continue;
                }
                let e = (pv - gv).abs();
                count += 1;
                sum += e;
                b1 += usize::from(e > 1.0);
                b2 += usize::from(e > 2.0);
                b3 += usize::from(e > 3.0);
                d1 += usize::from(e > 3.0 && e / gv.abs() > 0.05);
                let (yi, xi) = (y as isize, x as isize);
                if on_discontinuity(gi, h, w, y, x) {
                    let mut best = f64::INFINITY;
                    for dy in -1..=1 {
                        for dx in -1..=1 {
                            best = best.min((at(yi + dy, xi + dx) - pv).abs());
                        }
                    }
                    see_sum += best;
                    see_n += 1;
                }
            }
        }
    }
    if count == 0 {
        return None;
    }
    let pct = |k: usize| 100.0 * k as f64 / count as f64;
    Some(Metrics {
        epe: sum / count as f64,
        bad1: pct(b1),
        bad2: pct(b2),
        bad3: pct(b3),
        d1: pct(d1),
        see: (see_n > 0).then(|| see_sum / see_n as f64),
    })
}

/// Whether pixel `(y, x)` of a ground truth `gt` (`h x w`, row-major) lies on a
/// discontinuity as SEE counts them: a 4-neighbour inside the image differs by more than
/// 1 px (an invalid neighbour counts as 0).
pub fn on_discontinuity(gt: &[f64], h: usize, w: usize, y: usize, x: usize) -> bool {
    let (yi, xi, gv) = (y as isize, x as isize, gt[y * w + x]);
    [(-1, 0), (1, 0), (0, -1), (0, 1)].iter().any(|&(dy, dx)| {
        let (ny, nx) = (yi + dy, xi + dx);
        ny >= 0 && nx >= 0 && ny < h as isize && nx < w as isize && (gv - gt[ny as usize * w + nx as usize]).abs() > 1.0
    })
}

/// Metrics of each image of `pred, gt [B, H, W]` (`None` for an image without a valid pixel).
pub fn per_image<T: Float>(pred: &ArrayD<T>, gt: &ArrayD<T>, maxdisp: usize) -> Vec<Option<Metrics>> {
    assert!(
        gt.ndim() == 3 && pred.shape() == gt.shape(),
        "per_image: pred {:?} and gt {:?} must be [B, H, W]",
        pred.shape(),
        gt.shape()
    );
    (0..gt.shape()[0])
        .map(|b| {
            let ax = autograd::ndarray::Axis(0);
            metrics(&pred.index_axis(ax, b).to_owned(), &gt.index_axis(ax, b).to_owned(), maxdisp)
        })
        .collect()
}

/// Mean over the images that have metrics; SEE over those with a valid edge pixel.
/// `None` when no image has a valid pixel.
pub fn mean_over_images(ms: &[Option<Metrics>]) -> Option<Metrics> {
    let v: Vec<&Metrics> = ms.iter().flatten().collect();
    if v.is_empty() {
        return None;
    }
    let mean = |f: &dyn Fn(&Metrics) -> f64| v.iter().map(|m| f(m)).sum::<f64>() / v.len() as f64;
    let sees: Vec<f64> = v.iter().filter_map(|m| m.see).collect();
    Some(Metrics {
        epe: mean(&|m| m.epe),
        bad1: mean(&|m| m.bad1),
        bad2: mean(&|m| m.bad2),
        bad3: mean(&|m| m.bad3),
        d1: mean(&|m| m.d1),
        see: (!sees.is_empty()).then(|| sees.iter().sum::<f64>() / sees.len() as f64),
    })
}
