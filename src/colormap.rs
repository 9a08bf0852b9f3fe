//! The KITTI devkit's colour maps: disparities (`disp_to_color`) and disparity errors
//! (`disp_error_image`), so images compare at a glance with published figures.

use autograd::ndarray::{Array2, Array3};

/// `disp_to_color`'s map: colour stops and the weight of the bin that starts at each.
const DISP_MAP: [([f32; 3], f32); 8] = [
    ([0.0, 0.0, 0.0], 114.0),
    ([0.0, 0.0, 1.0], 185.0),
    ([1.0, 0.0, 0.0], 114.0),
    ([1.0, 0.0, 1.0], 174.0),
    ([0.0, 1.0, 0.0], 114.0),
    ([0.0, 1.0, 1.0], 185.0),
    ([1.0, 1.0, 0.0], 114.0),
    ([1.0, 1.0, 1.0], 0.0),
];

/// The devkit's colour of `t = d / max` in [0, 1]: piecewise linear between the stops,
/// each bin as wide as its weight.
pub fn disparity_colour(t: f32) -> [f32; 3] {
    let t = t.clamp(0.0, 1.0);
    let total: f32 = DISP_MAP.iter().map(|b| b.1).sum();
    let mut start = 0.0;
    for i in 0..DISP_MAP.len() - 1 {
        let width = DISP_MAP[i].1 / total;
        if t <= start + width || i == DISP_MAP.len() - 2 {
            let f = ((t - start) / width).clamp(0.0, 1.0);
            let (a, b) = (DISP_MAP[i].0, DISP_MAP[i + 1].0);
            return [0, 1, 2].map(|c| a[c] * (1.0 - f) + b[c] * f);
        }
        start += width;
    }
    unreachable!("the last bin ends at 1")
}

/// `[3, H, W]` colours of `d / max` through the devkit's map; values <= 0 (invalid) black.
pub fn disparity_colours(d: &Array2<f32>, max: f32) -> Array3<f32> {
    let (h, w) = d.dim();
    let mut out = Array3::zeros((3, h, w));
    for ((y, x), &v) in d.indexed_iter() {
        if v > 0.0 {
            let c = disparity_colour(v / max);
            for ch in 0..3 {
                out[[ch, y, x]] = c[ch];
            }
        }
    }
    out
}

/// `disp_error_image`'s bins of the normalised error `min(e / 3, e / (0.05 |gt|))`: upper
/// bounds and colours (blue: small, red: large; 1.0 is the KITTI outlier threshold).
pub const ERROR_BINS: [(f32, [u8; 3]); 10] = [
    (0.0625, [49, 54, 149]),
    (0.125, [69, 117, 180]),
    (0.25, [116, 173, 209]),
    (0.5, [171, 217, 233]),
    (1.0, [224, 243, 248]),
    (2.0, [254, 224, 144]),
    (4.0, [253, 174, 97]),
    (8.0, [244, 109, 67]),
    (16.0, [215, 48, 39]),
    (f32::INFINITY, [165, 0, 38]),
];

/// The devkit's colour of an error `e` at ground truth `gt`.
pub fn error_colour(e: f32, gt: f32) -> [f32; 3] {
    let n = (e / 3.0).min(e / (0.05 * gt.abs()));
    let bin = ERROR_BINS.iter().find(|b| n <= b.0).unwrap_or(&ERROR_BINS[9]);
    bin.1.map(|v| v as f32 / 255.0)
}

/// `[3, H, W]` error colours of `pred` against `gt`; pixels without ground truth black.
pub fn error_colours(pred: &Array2<f32>, gt: &Array2<f32>) -> Array3<f32> {
    let (h, w) = gt.dim();
    let mut out = Array3::zeros((3, h, w));
    for ((y, x), &g) in gt.indexed_iter() {
        if g > 0.0 {
            let c = error_colour((pred[[y, x]] - g).abs(), g);
            for ch in 0..3 {
                out[[ch, y, x]] = c[ch];
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_disparity_map_runs_from_black_through_blue_and_green_to_white() {
        assert_eq!(disparity_colour(0.0), [0.0, 0.0, 0.0]);
        assert!(disparity_colour(1.0).iter().all(|&v| (v - 1.0).abs() < 1e-5), "white at the top");
        // the second stop (blue) sits at 114 / 1000 of the range
        let blue = disparity_colour(0.114);
        assert!((blue[2] - 1.0).abs() < 1e-5 && blue[0] < 1e-5 && blue[1] < 1e-5, "{blue:?}");
        let green = disparity_colour((114.0 + 185.0 + 114.0 + 174.0) / 1000.0);
        assert!((green[1] - 1.0).abs() < 1e-5 && green[0] < 1e-5 && green[2] < 1e-5, "{green:?}");
    }

    #[test]
    fn errors_take_the_devkit_bins() {
        assert_eq!(error_colour(0.1, 50.0), [49.0, 54.0, 149.0].map(|v| v / 255.0));
        // 3 px at a large disparity: exactly the outlier threshold, the last "good" bin
        assert_eq!(error_colour(3.0, 100.0), [224.0, 243.0, 248.0].map(|v| v / 255.0));
        assert_eq!(error_colour(100.0, 100.0), [165.0, 0.0, 38.0].map(|v| v / 255.0));
    }
}
