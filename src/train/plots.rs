//! The images of a run's `plots/` folder for its first validation image: the left view,
//! the error map and the superpixel boundaries over the left view (the curves and colour
//! bars are drawn by [`crate::plot`]).

use std::path::Path;

use autograd::ndarray::{Array2, Array3};

use crate::data::dataset::{MEAN, STD};
use crate::data::image_io::write_rgb;

/// The left view as displayed: undo the ImageNet normalisation.
pub fn denormalise(img: &Array3<f32>) -> Array3<f32> {
    let mut out = img.clone();
    for c in 0..3 {
        out.index_axis_mut(autograd::ndarray::Axis(0), c).mapv_inplace(|v| (v * STD[c] + MEAN[c]).clamp(0.0, 1.0));
    }
    out
}

/// The error map in the KITTI devkit's error colours (blue below 1/16 of the outlier
/// threshold, the larger of 3 px and 5%; red from 16 times it); pixels without ground
/// truth (or beyond `maxdisp`) black.
pub fn error_map(pred: &Array2<f32>, gt: &Array2<f32>, maxdisp: usize) -> Array3<f32> {
    let gt = gt.mapv(|g| if g < maxdisp as f32 { g } else { 0.0 });
    crate::data::colormap::error_colours(pred, &gt)
}

/// The left view with superpixel boundaries (label changes to the right or below) in red.
pub fn boundaries(left: &Array3<f32>, labels: &Array2<i64>) -> Array3<f32> {
    let mut out = left.clone();
    let (h, w) = labels.dim();
    for y in 0..h {
        for x in 0..w {
            let l = labels[[y, x]];
            if (x + 1 < w && labels[[y, x + 1]] != l) || (y + 1 < h && labels[[y + 1, x]] != l) {
                for (c, v) in [1.0, 0.1, 0.1].iter().enumerate() {
                    out[[c, y, x]] = *v;
                }
            }
        }
    }
    out
}

/// Writes an image into `dir`, naming the file in the error.
pub fn save(dir: &Path, name: &str, img: &Array3<f32>) -> Result<(), String> {
    write_rgb(&dir.join(name), img).map_err(|e| e.to_string())
}
