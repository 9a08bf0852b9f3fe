//! Resizing for `--size`: views are resampled to the size the network runs at, and its
//! disparities back to the views' own size, scaled by the ratio of the widths (a
//! disparity is a horizontal distance in pixels, so it shrinks with the width).

use autograd::ndarray::{Array2, Array3, ArrayView2};

/// Bilinear resampling of one `[H, W]` plane to `(h, w)` with pixel centres aligned
/// (`align_corners=False`, PyTorch's and OpenCV's default): output pixel `i` samples the
/// input at `(i + 0.5) * H / h - 0.5`, clamped to the border.
pub fn bilinear(src: ArrayView2<f32>, (h, w): (usize, usize)) -> Array2<f32> {
    let (sh, sw) = src.dim();
    let taps = |n: usize, sn: usize| -> Vec<(usize, usize, f32)> {
        let scale = sn as f32 / n as f32;
        (0..n)
            .map(|i| {
                let p = ((i as f32 + 0.5) * scale - 0.5).clamp(0.0, (sn - 1) as f32);
                let i0 = p.floor() as usize;
                (i0, (i0 + 1).min(sn - 1), p - i0 as f32)
            })
            .collect()
    };
    let (ys, xs) = (taps(h, sh), taps(w, sw));
    Array2::from_shape_fn((h, w), |(y, x)| {
        let ((y0, y1, fy), (x0, x1, fx)) = (ys[y], xs[x]);
        let top = src[[y0, x0]] * (1.0 - fx) + src[[y0, x1]] * fx;
        let bottom = src[[y1, x0]] * (1.0 - fx) + src[[y1, x1]] * fx;
        top * (1.0 - fy) + bottom * fy
    })
}

/// A `[C, H, W]` image resampled to `(h, w)`, each channel by [`bilinear`].
pub fn image(img: &Array3<f32>, size: (usize, usize)) -> Array3<f32> {
    let c = img.dim().0;
    let mut out = Array3::zeros((c, size.0, size.1));
    for ch in 0..c {
        out.index_axis_mut(autograd::ndarray::Axis(0), ch)
            .assign(&bilinear(img.index_axis(autograd::ndarray::Axis(0), ch), size));
    }
    out
}

/// A disparity map `[h, w]` computed on views resized from `size` brought back to `size`:
/// resampled, then multiplied by `size.1 / w`.
pub fn disparity_back(d: &Array2<f32>, size: (usize, usize)) -> Array2<f32> {
    let ratio = size.1 as f32 / d.dim().1 as f32;
    bilinear(d.view(), size).mapv(|v| v * ratio)
}

/// Superpixel labels `[h, w]` brought to `size` by nearest neighbour (labels do not
/// blend).
pub fn labels_back(l: &Array2<i64>, (h, w): (usize, usize)) -> Array2<i64> {
    let (sh, sw) = l.dim();
    Array2::from_shape_fn((h, w), |(y, x)| l[[(y * sh / h).min(sh - 1), (x * sw / w).min(sw - 1)]])
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn halving_averages_pairs_and_doubling_interpolates() {
        let a = Array2::from_shape_vec((2, 4), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0]).unwrap();
        // 2x4 -> 1x2: each output centre lies between two input centres in both axes
        assert_eq!(bilinear(a.view(), (1, 2)), Array2::from_shape_vec((1, 2), vec![5.0, 9.0]).unwrap());
        let b = Array2::from_shape_vec((1, 2), vec![0.0, 4.0]).unwrap();
        // 1x2 -> 1x4: centres at -0.25 (clamped), 0.25, 0.75, 1.25 (clamped)
        assert_eq!(bilinear(b.view(), (1, 4)), Array2::from_shape_vec((1, 4), vec![0.0, 1.0, 3.0, 4.0]).unwrap());
        // a disparity of 3 px at half the width is 6 px at the full width
        let d = Array2::from_elem((2, 3), 3.0);
        assert_eq!(disparity_back(&d, (4, 6)), Array2::from_elem((4, 6), 6.0));
        let l = Array2::from_shape_vec((1, 2), vec![7, 9]).unwrap();
        assert_eq!(labels_back(&l, (2, 4)), Array2::from_shape_vec((2, 4), vec![7, 7, 9, 9, 7, 7, 9, 9]).unwrap());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        /// Values stay within the input's range, a constant stays constant, and the same
        /// size is the identity.
        #[test]
        fn resampling_is_a_convex_blend(
            sh in 1usize..9, sw in 1usize..9, h in 1usize..12, w in 1usize..12, seed in 0u64..1000
        ) {
            let src = Array2::from_shape_fn((sh, sw), |(y, x)| ((y * 31 + x * 17 + seed as usize) % 23) as f32);
            let out = bilinear(src.view(), (h, w));
            let (lo, hi) = src.iter().fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
            prop_assert!(out.iter().all(|&v| v >= lo - 1e-4 && v <= hi + 1e-4));
            prop_assert_eq!(bilinear(src.view(), (sh, sw)), src.clone());
            let c = bilinear(Array2::from_elem((sh, sw), 2.5f32).view(), (h, w));
            prop_assert!(c.iter().all(|&v| (v - 2.5).abs() < 1e-5));
        }
    }
}
