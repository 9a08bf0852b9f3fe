//! Colour maps of disparities: the KITTI devkit's (`disp_to_color`, so images compare at
//! a glance with published figures), turbo and inferno (perceptually ordered, readable in
//! grey); and the devkit's map of disparity errors (`disp_error_image`).

use std::str::FromStr;

use autograd::ndarray::{Array2, Array3};

/// A colour map of disparities, low values first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Colormap {
    /// Dark blue through green and yellow to dark red (Google's turbo).
    #[default]
    Turbo,
    /// Black through purple and orange to pale yellow (matplotlib's inferno).
    Inferno,
    /// The KITTI devkit's `disp_to_color`: black, blue, red, magenta, green, cyan, yellow,
    /// white.
    Kitti,
}

impl FromStr for Colormap {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "turbo" => Ok(Colormap::Turbo),
            "inferno" => Ok(Colormap::Inferno),
            "kitti" => Ok(Colormap::Kitti),
            other => Err(format!("unknown colour map '{other}' (known: turbo, inferno, kitti)")),
        }
    }
}

impl Colormap {
    /// The colour of `t` in [0, 1] (clamped), as RGB in [0, 1].
    pub fn colour(self, t: f32) -> [f32; 3] {
        let t = t.clamp(0.0, 1.0);
        let gradient = match self {
            Colormap::Kitti => return disparity_colour(t),
            Colormap::Turbo => colorous::TURBO,
            Colormap::Inferno => colorous::INFERNO,
        };
        let c = gradient.eval_continuous(t as f64);
        [c.r, c.g, c.b].map(|v| v as f32 / 255.0)
    }

    /// `[3, H, W]` colours of `d` over `[lo, hi]` px; values <= 0 or not finite (no
    /// disparity) black.
    pub fn colours(self, d: &Array2<f32>, (lo, hi): (f32, f32)) -> Array3<f32> {
        let (h, w) = d.dim();
        let span = (hi - lo).max(f32::MIN_POSITIVE);
        let mut out = Array3::zeros((3, h, w));
        for ((y, x), &v) in d.indexed_iter() {
            if v > 0.0 && v.is_finite() {
                let c = self.colour((v - lo) / span);
                for ch in 0..3 {
                    out[[ch, y, x]] = c[ch];
                }
            }
        }
        out
    }
}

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
    Colormap::Kitti.colours(d, (0.0, max))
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
    fn the_maps_run_from_dark_to_light_and_name_their_choices() {
        let lum = |c: [f32; 3]| 0.3 * c[0] + 0.59 * c[1] + 0.11 * c[2];
        for map in [Colormap::Inferno, Colormap::Kitti] {
            assert!(lum(map.colour(0.0)) < 0.05 && lum(map.colour(1.0)) > 0.8, "{map:?}");
            // ordered by lightness: readable in grey
            assert!((0..10).all(|i| lum(map.colour(i as f32 / 10.0)) <= lum(map.colour((i + 1) as f32 / 10.0)) + 0.05));
        }
        // turbo is dark at both ends and bright (yellow-green) in the middle
        let t = Colormap::Turbo;
        assert!(lum(t.colour(0.5)) > lum(t.colour(0.0)) + 0.3 && lum(t.colour(0.5)) > lum(t.colour(1.0)) + 0.3);
        let (low, high) = (t.colour(0.15), t.colour(0.95));
        assert!(low[2] > low[0] && high[0] > high[2], "blue low, red high: {low:?}, {high:?}");
        assert_eq!(t.colour(-3.0), t.colour(0.0));
        let d = Array2::from_shape_vec((1, 4), vec![0.0, 10.0, 20.0, f32::NAN]).unwrap();
        let c = t.colours(&d, (10.0, 20.0));
        assert_eq!([c[[0, 0, 0]], c[[1, 0, 0]], c[[2, 0, 0]]], [0.0; 3], "no disparity: black");
        assert_eq!([c[[0, 0, 1]], c[[1, 0, 1]], c[[2, 0, 1]]], t.colour(0.0));
        assert_eq!([c[[0, 0, 2]], c[[1, 0, 2]], c[[2, 0, 2]]], t.colour(1.0));
        assert_eq!(c[[0, 0, 3]], 0.0);
        assert_eq!("inferno".parse::<Colormap>(), Ok(Colormap::Inferno));
        assert!("jet".parse::<Colormap>().unwrap_err().contains("turbo, inferno, kitti"));
    }

    #[test]
    fn errors_take_the_devkit_bins() {
        assert_eq!(error_colour(0.1, 50.0), [49.0, 54.0, 149.0].map(|v| v / 255.0));
        // 3 px at a large disparity: exactly the outlier threshold, the last "good" bin
        assert_eq!(error_colour(3.0, 100.0), [224.0, 243.0, 248.0].map(|v| v / 255.0));
        assert_eq!(error_colour(100.0, 100.0), [165.0, 0.0, 38.0].map(|v| v / 255.0));
    }
}
