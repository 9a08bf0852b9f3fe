//! Colour maps for disparity and error images.

use autograd::ndarray::{Array2, Array3};

/// Stops of the disparity map: far (dark blue) to near (dark red).
const STOPS: [[f32; 3]; 6] =
    [[0.0, 0.0, 0.5], [0.0, 0.3, 1.0], [0.0, 0.9, 0.9], [0.9, 0.9, 0.0], [1.0, 0.3, 0.0], [0.5, 0.0, 0.0]];

/// `d / max` through the colour stops; values <= 0 (invalid) are black.
pub fn disparity_colours(d: &Array2<f32>, max: f32) -> Array3<f32> {
    let (h, w) = d.dim();
    let mut out = Array3::zeros((3, h, w));
    for ((y, x), &v) in d.indexed_iter() {
        if !(v > 0.0) {
            continue;
        }
        let t = (v / max).clamp(0.0, 1.0) * (STOPS.len() - 1) as f32;
        let i = (t as usize).min(STOPS.len() - 2);
        let f = t - i as f32;
        for c in 0..3 {
            out[[c, y, x]] = STOPS[i][c] + f * (STOPS[i + 1][c] - STOPS[i][c]);
        }
    }
    out
}
