//! What a camera does to a rendered view, drawn independently per view so that the two
//! views of a pair differ as real stereo cameras do.
//!
//! Classic: a gain per channel, a bias, Gaussian-like noise. Natural, in the order of the
//! imaging chain: a slight blur (the optics: a separable `[a, 1 - 2a, a]` kernel; `a =
//! 0.15`, the default's largest, is a standard deviation of 0.55 px), vignetting (a radial
//! fall-off to `1 - v` in the corners), a gain per channel and a bias, a gamma-like tone
//! curve `v + k v (1 - v)` (a polynomial: `powf` per pixel would cost more than the
//! rendering), then noise of a per-view level up to `noise`. Each view draws its own
//! values up to the [`Photometric`] strengths.

use autograd::ndarray::Array3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::texture::hash;

/// Approximately standard normal noise from a hash (sum of four uniforms, Irwin-Hall).
#[inline(always)]
pub fn gauss(seed: u64, i: u64) -> f32 {
    let h = hash(seed, i);
    let s: u32 = (0..4).map(|k| ((h >> (16 * k)) & 0xffff) as u32).sum();
    (s as f32 / 65535.0 - 2.0) * 1.732_050_8
}

/// Triangular noise of variance 1 from a 32-bit hash of (seed, i): the sum of two
/// 16-bit uniforms, centred and scaled. 32-bit integer work, so that it vectorises.
#[inline(always)]
fn gauss32(seed: u32, i: u32) -> f32 {
    let mut z = i.wrapping_mul(0x9E37_79B1) ^ seed;
    z = (z ^ (z >> 16)).wrapping_mul(0x7FEB_352D);
    z = (z ^ (z >> 15)).wrapping_mul(0x846C_A68B);
    z ^= z >> 16;
    // (u1 + u2) on [0, 2) has variance 1/6
    let s = (z & 0xffff) as f32 + (z >> 16) as f32;
    (s / 65536.0 - 1.0) * 2.449_489_7
}

/// Strengths of the photometric changes, each the largest value a view may draw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Photometric {
    /// Standard deviation of the per-pixel noise.
    pub noise: f32,
    /// Largest relative gain difference.
    pub gain: f32,
    /// Largest strength `|k|` of the gamma-like tone curve `v + k v (1 - v)` (natural
    /// style; `k = 0.15` is close to `v^0.9`).
    pub tone: f32,
    /// Largest blur tap `a` of `[a, 1 - 2a, a]` (natural style).
    pub blur: f32,
    /// Largest corner fall-off (natural style).
    pub vignette: f32,
}

impl Photometric {
    pub const NONE: Photometric = Photometric { noise: 0.0, gain: 0.0, tone: 0.0, blur: 0.0, vignette: 0.0 };

    pub fn is_none(&self) -> bool {
        *self == Photometric::NONE
    }
}

/// The classic changes of one view: gain and bias per channel, then per-pixel noise.
pub fn classic(img: &mut Array3<f32>, p: &Photometric, rng: &mut ChaCha8Rng, seed: u64) {
    let gains: [f32; 3] = [0, 1, 2].map(|_| 1.0 + p.gain * rng.random_range(-1.0..1.0f32));
    let bias: f32 = 0.2 * p.gain * rng.random_range(-1.0..1.0f32);
    let (_, h, w) = img.dim();
    let plane = h * w;
    let data = img.as_slice_mut().expect("fresh array is contiguous");
    for (ch, px) in data.chunks_mut(plane).enumerate() {
        let g = gains[ch];
        for (j, v) in px.iter_mut().enumerate() {
            let n = if p.noise > 0.0 { p.noise * gauss(seed, (ch * plane + j) as u64) } else { 0.0 };
            *v = (*v * g + bias + n).clamp(0.0, 1.0);
        }
    }
}

/// The natural changes of one view (see the module docs).
pub fn natural(img: &mut Array3<f32>, p: &Photometric, rng: &mut ChaCha8Rng, seed: u64) {
    let (_, h, w) = img.dim();
    let blur_x = p.blur * rng.random::<f32>();
    let blur_y = p.blur * rng.random::<f32>();
    let vig = p.vignette * rng.random::<f32>();
    let gains: [f32; 3] = [0, 1, 2].map(|_| 1.0 + p.gain * rng.random_range(-1.0..1.0f32));
    let bias: f32 = 0.25 * p.gain * rng.random_range(-1.0..1.0f32);
    let tone = p.tone * rng.random_range(-1.0..1.0f32);
    let seed32 = (seed ^ (seed >> 32)) as u32;
    let noise = p.noise * rng.random_range(0.3..1.0f32);
    let plane = h * w;
    let data = img.as_slice_mut().expect("fresh array is contiguous");
    let mut tmp = vec![0.0f32; plane];
    let (cx, cy) = ((w as f32 - 1.0) / 2.0, (h as f32 - 1.0) / 2.0);
    let inv_r2 = 1.0 / (cx * cx + cy * cy).max(1.0);
    // compiled for the CPU's vector unit: the per-pixel hash of the noise is 64-bit
    // integer work that baseline x86-64 cannot vectorise
    autograd::simd::vectorised(
        #[inline(always)]
        || {
            for (ch, px) in data.chunks_mut(plane).enumerate() {
                if blur_x > 0.0 || blur_y > 0.0 {
                    blur3(px, &mut tmp, (h, w), blur_x, blur_y);
                }
                let g = gains[ch];
                // by rows: no division per pixel
                for (y, row) in px.chunks_mut(w).enumerate() {
                    let dy2 = (y as f32 - cy) * (y as f32 - cy);
                    let first = ch * plane + y * w;
                    for (x, v) in row.iter_mut().enumerate() {
                        let dx = x as f32 - cx;
                        let lit = *v * (1.0 - vig * (dx * dx + dy2) * inv_r2);
                        let t = (lit * g + bias).clamp(0.0, 1.0);
                        let curve = t + tone * t * (1.0 - t);
                        let n = if noise > 0.0 { noise * gauss32(seed32, (first + x) as u32) } else { 0.0 };
                        *v = (curve + n).clamp(0.0, 1.0);
                    }
                }
            }
        },
    );
}

/// In-place separable blur of one `h x w` plane by `[a, 1 - 2a, a]` along x then `[b, 1 -
/// 2b, b]` along y, edges replicated. Interior loops without edge cases, so that they
/// vectorise.
#[inline(always)]
fn blur3(px: &mut [f32], tmp: &mut [f32], (h, w): (usize, usize), a: f32, b: f32) {
    let (ca, cb) = (1.0 - 2.0 * a, 1.0 - 2.0 * b);
    for (row, out) in px.chunks(w).zip(tmp.chunks_mut(w)) {
        if w < 3 {
            out.copy_from_slice(row);
            continue;
        }
        out[0] = ca * row[0] + a * (row[0] + row[1]);
        out[w - 1] = ca * row[w - 1] + a * (row[w - 2] + row[w - 1]);
        for ((o, c), (l, r)) in out[1..w - 1].iter_mut().zip(&row[1..w - 1]).zip(row[..w - 2].iter().zip(&row[2..])) {
            *o = ca * c + a * (l + r);
        }
    }
    for y in 0..h {
        let (up, dn) = (y.saturating_sub(1), (y + 1).min(h - 1));
        let (tu, tc, td) = (&tmp[up * w..][..w], &tmp[y * w..][..w], &tmp[dn * w..][..w]);
        for (((o, c), u), d) in px[y * w..][..w].iter_mut().zip(tc).zip(tu).zip(td) {
            *o = cb * c + b * (u + d);
        }
    }
}
