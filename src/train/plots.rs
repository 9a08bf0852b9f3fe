//! The PNG plots of a run (`plots/` in its folder): the training loss and the EPE curves,
//! and for the first validation image its left view, the predicted and true disparity, the
//! error map, and the superpixel boundaries over the left view. Drawn directly into
//! images, with a small built-in digit font for the axis values.

use std::path::Path;

use autograd::ndarray::{Array2, Array3};

use crate::data::dataset::{MEAN, STD};
use crate::data::image_io::write_rgb;

/// 3x5 glyphs of `0-9 . - e`, one row of three bits per line.
fn glyph(c: char) -> Option<[u8; 5]> {
    Some(match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        'e' => [0, 7, 7, 4, 7],
        _ => return None,
    })
}

struct Canvas {
    img: Array3<f32>,
}

impl Canvas {
    fn new(h: usize, w: usize) -> Canvas {
        Canvas { img: Array3::from_elem((3, h, w), 1.0) }
    }
    fn set(&mut self, y: isize, x: isize, c: [f32; 3]) {
        let (_, h, w) = self.img.dim();
        if y >= 0 && x >= 0 && (y as usize) < h && (x as usize) < w {
            for (ch, v) in c.iter().enumerate() {
                self.img[[ch, y as usize, x as usize]] = *v;
            }
        }
    }
    fn line(&mut self, (y0, x0): (f64, f64), (y1, x1): (f64, f64), c: [f32; 3]) {
        let n = ((y1 - y0).abs().max((x1 - x0).abs()).ceil() as usize).max(1);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            self.set((y0 + t * (y1 - y0)).round() as isize, (x0 + t * (x1 - x0)).round() as isize, c);
        }
    }
    /// Text at (y, x), 2x scaled glyphs.
    fn text(&mut self, y: isize, x: isize, s: &str) {
        for (i, ch) in s.chars().enumerate() {
            let Some(g) = glyph(ch) else { continue };
            for (r, bits) in g.iter().enumerate() {
                for b in 0..3 {
                    if bits >> (2 - b) & 1 == 1 {
                        for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                            self.set(y + 2 * r as isize + dy, x + (8 * i + 2 * b) as isize + dx, [0.1; 3]);
                        }
                    }
                }
            }
        }
    }
}

fn label(v: f64) -> String {
    if v != 0.0 && (v.abs() >= 1e4 || v.abs() < 1e-2) {
        format!("{v:.1e}")
    } else {
        format!("{v:.3}")
    }
}

/// A line plot of `series` (x, y points) with their colours; y on a linear axis.
pub fn line_plot(series: &[(Vec<(f64, f64)>, [f32; 3])]) -> Array3<f32> {
    let (h, w, left, bottom, top, right) = (320usize, 560usize, 70.0, 30.0, 16.0, 16.0);
    let mut c = Canvas::new(h, w);
    let pts: Vec<(f64, f64)> = series.iter().flat_map(|s| s.0.iter().copied()).filter(|p| p.1.is_finite()).collect();
    if pts.is_empty() {
        return c.img;
    }
    let (mut x0, mut x1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| (a.0.min(p.0), a.1.max(p.0)));
    let (mut y0, mut y1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| (a.0.min(p.1), a.1.max(p.1)));
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if y1 <= y0 {
        y1 = y0 + 1.0;
    }
    let pad = 0.05 * (y1 - y0);
    (y0, y1) = (y0 - pad, y1 + pad);
    x0 = x0.min(x1);
    let (pw, ph) = (w as f64 - left - right, h as f64 - top - bottom);
    let map = |(x, y): (f64, f64)| (top + ph * (1.0 - (y - y0) / (y1 - y0)), left + pw * (x - x0) / (x1 - x0));
    let axis = [0.3f32; 3];
    c.line((top, left), (top + ph, left), axis);
    c.line((top + ph, left), (top + ph, left + pw), axis);
    c.text(top as isize, 4, &label(y1));
    c.text((top + ph) as isize - 10, 4, &label(y0));
    c.text((top + ph) as isize + 8, left as isize, &label(x0));
    c.text((top + ph) as isize + 8, (left + pw) as isize - 60, &label(x1));
    for (s, col) in series {
        let v: Vec<_> = s.iter().copied().filter(|p| p.1.is_finite()).collect();
        for pair in v.windows(2) {
            c.line(map(pair[0]), map(pair[1]), *col);
        }
        if v.len() == 1 {
            let (y, x) = map(v[0]);
            c.line((y - 2.0, x), (y + 2.0, x), *col);
        }
    }
    c.img
}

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
