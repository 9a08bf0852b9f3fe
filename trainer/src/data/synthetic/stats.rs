//! The character of a dataset as numbers (`scve synth --stats`).
//!
//! - Photometric error at the ground truth and off it: for each left pixel visible in
//!   the right view, `e(delta) = mean_c |L(x, y) - R(x - d - delta, y)|` (the right view
//!   linearly interpolated), over the pixels where every `delta` in `-2..=2` stays inside
//!   the image. The ratio `median e(0) / median e(+-2)` says how sharply the data pins
//!   a match: photographs give about 0.3-0.5, smooth textures more.
//! - The spectral slope: the slope of the radially averaged amplitude spectrum of a
//!   view's grey values (Hann-windowed) against frequency, log-log, fitted over 4 cycles
//!   per image to 0.35 cycles per pixel. Natural images have about -1 (`1/f`).

use autograd::ndarray::{Array2, Array3};
use rustfft::{num_complex::Complex, FftPlanner};

use super::StereoPair;

/// The offsets `delta` the photometric error is measured at.
pub const OFFSETS: [i32; 5] = [-2, -1, 0, 1, 2];

/// Linear interpolation of row `y` of channel `c` at column `x` (inside the image).
#[inline]
fn sample(img: &Array3<f32>, c: usize, y: usize, x: f32) -> f32 {
    let x0 = (x.floor() as usize).min(img.dim().2 - 1);
    let x1 = (x0 + 1).min(img.dim().2 - 1);
    let t = x - x0 as f32;
    img[[c, y, x0]] * (1.0 - t) + img[[c, y, x1]] * t
}

/// Per offset of [`OFFSETS`], the errors `e(delta)` of every measured pixel of `left`,
/// `right` with disparity `disp` and visibility `visible` (`None`: all pixels).
pub fn photometric_errors(
    left: &Array3<f32>,
    right: &Array3<f32>,
    disp: &Array2<f32>,
    visible: Option<&Array2<bool>>,
) -> [Vec<f32>; 5] {
    let (ch, h, w) = left.dim();
    let mut out: [Vec<f32>; 5] = Default::default();
    for y in 0..h {
        for x in 0..w {
            let d = disp[[y, x]];
            let xr = x as f32 - d;
            let seen = visible.is_none_or(|v| v[[y, x]]);
            if !seen || !(d > 0.0) || xr - 2.0 < 0.0 || xr + 2.0 > (w - 1) as f32 {
                continue;
            }
            for (o, &delta) in out.iter_mut().zip(&OFFSETS) {
                let at = xr - delta as f32;
                let e: f32 = (0..ch).map(|c| (left[[c, y, x]] - sample(right, c, y, at)).abs()).sum();
                o.push(e / ch as f32);
            }
        }
    }
    out
}

/// The median of `v` (0 for none), sorting it.
pub fn median(v: &mut [f32]) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

/// The slope of the radially averaged amplitude spectrum of `img`'s grey values (see the
/// module docs); `None` for images under 16 px a side or without any variation.
pub fn spectral_slope(img: &Array3<f32>) -> Option<f32> {
    let (ch, h, w) = img.dim();
    if h < 16 || w < 16 {
        return None;
    }
    let hann = |i: usize, n: usize| 0.5 - 0.5 * (std::f32::consts::TAU * i as f32 / n as f32).cos();
    let mean = img.iter().sum::<f32>() / img.len() as f32;
    let mut buf: Vec<Complex<f32>> = (0..h * w)
        .map(|i| {
            let (y, x) = (i / w, i % w);
            let g = (0..ch).map(|c| img[[c, y, x]]).sum::<f32>() / ch as f32;
            Complex::new((g - mean) * hann(y, h) * hann(x, w), 0.0)
        })
        .collect();
    let mut planner = FftPlanner::<f32>::new();
    planner.plan_fft_forward(w).process(&mut buf);
    let col = planner.plan_fft_forward(h);
    let mut line = vec![Complex::new(0.0, 0.0); h];
    for x in 0..w {
        (0..h).for_each(|y| line[y] = buf[y * w + x]);
        col.process(&mut line);
        (0..h).for_each(|y| buf[y * w + x] = line[y]);
    }
    // log-spaced frequency bins from 4 cycles per image to 0.35 cycles per pixel
    let (f_lo, f_hi) = (4.0 / h.min(w) as f32, 0.35f32);
    const BINS: usize = 12;
    let bin_of = |f: f32| ((f / f_lo).ln() / (f_hi / f_lo).ln() * BINS as f32).floor();
    let (mut power, mut count) = ([0.0f64; BINS], [0usize; BINS]);
    for y in 0..h {
        let fy = (if y <= h / 2 { y as f32 } else { y as f32 - h as f32 }) / h as f32;
        for x in 0..w {
            let fx = (if x <= w / 2 { x as f32 } else { x as f32 - w as f32 }) / w as f32;
            let f = (fx * fx + fy * fy).sqrt();
            let b = bin_of(f);
            if f >= f_lo && b >= 0.0 && (b as usize) < BINS {
                power[b as usize] += buf[y * w + x].norm_sqr() as f64;
                count[b as usize] += 1;
            }
        }
    }
    // least squares of ln amplitude against ln f over the bins' centres
    let pts: Vec<(f64, f64)> = (0..BINS)
        .filter(|&b| count[b] > 0 && power[b] > 0.0)
        .map(|b| {
            let f = f_lo as f64 * ((f_hi / f_lo) as f64).powf((b as f64 + 0.5) / BINS as f64);
            (f.ln(), 0.5 * (power[b] / count[b] as f64).ln())
        })
        .collect();
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let (sx, sy) = (pts.iter().map(|p| p.0).sum::<f64>() / n, pts.iter().map(|p| p.1).sum::<f64>() / n);
    let sxy: f64 = pts.iter().map(|p| (p.0 - sx) * (p.1 - sy)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - sx) * (p.0 - sx)).sum();
    Some((sxy / sxx) as f32)
}

/// Photometric errors and spectral slopes over a set of pairs.
#[derive(Clone, Debug, Default)]
pub struct Summary {
    /// Median `e(delta)` per offset of [`OFFSETS`].
    pub median: [f32; 5],
    /// Pixels measured.
    pub pixels: usize,
    /// Mean and standard deviation of the left views' spectral slopes.
    pub slope: (f32, f32),
}

impl Summary {
    /// `median e(0) / median e(delta)` averaged over `delta = -k` and `+k`.
    pub fn ratio(&self, k: usize) -> f32 {
        let e0 = self.median[2];
        0.5 * (e0 / self.median[2 - k] + e0 / self.median[2 + k])
    }
}

/// The summary of `pairs` (see the module docs).
pub fn summarise<'a>(pairs: impl IntoIterator<Item = &'a StereoPair>) -> Summary {
    let mut errs: [Vec<f32>; 5] = Default::default();
    let mut slopes = Vec::new();
    for p in pairs {
        let e = photometric_errors(&p.left, &p.right, &p.disp, Some(&p.visible));
        errs.iter_mut().zip(e).for_each(|(a, b)| a.extend(b));
        slopes.extend(spectral_slope(&p.left));
    }
    let pixels = errs[2].len();
    let median = errs.each_mut().map(|v| median(v));
    let n = slopes.len().max(1) as f32;
    let mean = slopes.iter().sum::<f32>() / n;
    let std = (slopes.iter().map(|s| (s - mean) * (s - mean)).sum::<f32>() / n).sqrt();
    Summary { median, pixels, slope: (mean, std) }
}
