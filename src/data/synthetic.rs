//! Procedural stereo scenes with exact sub-pixel ground truth, the built-in dataset.
//!
//! A scene is a slanted background plane and several objects (rectangles, ellipses, thin
//! bars), each a plane in disparity space `d(x, y) = a + b x + c y` over a shape drawn in
//! left-view coordinates, with its own texture (multi-scale value noise, stripes, smooth
//! gradients, near-textureless; the background always noise) mixing two colours. Both views are ray-cast: a left pixel
//! `x` sees the surface of largest disparity covering it; a right pixel `x_r` sees, per
//! surface, the point `x_l = (x_r + a + c y) / (1 - b)` (the solution of
//! `x_r = x_l - d(x_l, y)`), again the largest disparity wins. Textures are evaluated at
//! the surface point in left-view coordinates, so both views show exactly the same point.
//! Textures are band-limited (wavelengths of 4 px and more) so that linear interpolation
//! of a view is accurate. Then photometric noise and small left/right gain and bias
//! differences. Deterministic from a seed; rows render in parallel.

use autograd::ndarray::{Array2, Array3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// What to generate.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthConfig {
    pub height: usize,
    pub width: usize,
    /// Disparities stay in `[0.5, maxdisp - 1]`.
    pub maxdisp: usize,
    /// Objects in front of the background, at least and at most.
    pub objects: (usize, usize),
    /// Standard deviation of the per-pixel photometric noise (0 disables it).
    pub noise: f32,
    /// Largest relative gain difference between the views (0 disables it).
    pub gain: f32,
}

impl SynthConfig {
    pub fn new(height: usize, width: usize, maxdisp: usize) -> Self {
        SynthConfig { height, width, maxdisp, objects: (3, 8), noise: 0.01, gain: 0.05 }
    }

    /// The same scene geometry and textures without photometric noise or gain changes.
    pub fn clean(mut self) -> Self {
        self.noise = 0.0;
        self.gain = 0.0;
        self
    }
}

/// A generated pair: views `[3, H, W]` in [0, 1], the left disparity `[H, W]`, and the
/// left pixels visible in the right view (both right pixels around `x - d` show the same
/// surface).
pub struct StereoPair {
    pub left: Array3<f32>,
    pub right: Array3<f32>,
    pub disp: Array2<f32>,
    pub visible: Array2<bool>,
}

#[derive(Clone, Debug)]
enum Shape {
    All,
    Rect {
        x0: f32,
        x1: f32,
        y0: f32,
        y1: f32,
    },
    /// Centre and inverse radii.
    Ellipse {
        cx: f32,
        cy: f32,
        irx: f32,
        iry: f32,
    },
    /// A thin bar: centre, direction (cos, sin), half length and half width.
    Bar {
        cx: f32,
        cy: f32,
        dx: f32,
        dy: f32,
        half_len: f32,
        half_w: f32,
    },
}

impl Shape {
    /// The rows `[y0, y1]` the shape can cover.
    fn rows(&self) -> (f32, f32) {
        match *self {
            Shape::All => (f32::NEG_INFINITY, f32::INFINITY),
            Shape::Rect { y0, y1, .. } => (y0, y1),
            Shape::Ellipse { cy, iry, .. } => (cy - 1.0 / iry, cy + 1.0 / iry),
            Shape::Bar { cy, dx, dy, half_len, half_w, .. } => {
                let r = half_len * dy.abs() + half_w * dx.abs();
                (cy - r, cy + r)
            }
        }
    }

    #[inline]
    fn contains(&self, x: f32, y: f32) -> bool {
        match *self {
            Shape::All => true,
            Shape::Rect { x0, x1, y0, y1 } => x >= x0 && x <= x1 && y >= y0 && y <= y1,
            Shape::Ellipse { cx, cy, irx, iry } => {
                let (u, v) = ((x - cx) * irx, (y - cy) * iry);
                u * u + v * v <= 1.0
            }
            Shape::Bar { cx, cy, dx, dy, half_len, half_w } => {
                let (u, v) = (x - cx, y - cy);
                (u * dx + v * dy).abs() <= half_len && (-u * dy + v * dx).abs() <= half_w
            }
        }
    }
}

/// `x.floor()` without a libm call (the lattice coordinates stay far inside i32).
#[inline(always)]
fn floor(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// Smooth value noise on a wrapping lattice of `n x n` (a power of two, so wrapping is a
/// mask).
#[derive(Clone, Debug)]
struct Lattice {
    n: usize,
    v: Vec<f32>,
}

impl Lattice {
    fn new(rng: &mut ChaCha8Rng, n: usize) -> Self {
        assert!(n.is_power_of_two());
        Lattice { n, v: (0..n * n).map(|_| rng.random::<f32>()).collect() }
    }

    /// Value at lattice coordinates (u, v), smoothstep-bilinear, in [0, 1].
    #[inline]
    fn at(&self, u: f32, v: f32) -> f32 {
        let (fu, fv) = (floor(u), floor(v));
        let (tu, tv) = (u - fu, v - fv);
        let (su, sv) = (tu * tu * (3.0 - 2.0 * tu), tv * tv * (3.0 - 2.0 * tv));
        let mask = self.n as i64 - 1;
        let (i, j) = (((fu as i64) & mask) as usize, ((fv as i64) & mask) as usize);
        let (i1, j1) = ((i + 1) & mask as usize, (j + 1) & mask as usize);
        let g = |a: usize, b: usize| self.v[b * self.n + a];
        let top = g(i, j) + su * (g(i1, j) - g(i, j));
        let bot = g(i, j1) + su * (g(i1, j1) - g(i, j1));
        top + sv * (bot - top)
    }
}

#[derive(Clone, Debug)]
enum Texture {
    /// Octaves of value noise: (1 / wavelength, weight, lattice), and the contrast gain
    /// that spreads their sum (which averages towards 0.5) back over [0, 1].
    Noise(Vec<(f32, f32, Lattice)>, f32),
    Stripes {
        kx: f32,
        ky: f32,
        phase: f32,
    },
    Gradient {
        gx: f32,
        gy: f32,
        offset: f32,
    },
    /// Nearly textureless: a level with a faint, very smooth variation.
    Flat {
        level: f32,
        lattice: Lattice,
    },
}

impl Texture {
    /// Multi-scale value noise: the base wavelength in `[16, 48)` px, then octaves halving
    /// it down to 4 px with slowly falling weights, so that there is fine structure to
    /// match at the networks' quarter-resolution features.
    fn noise(rng: &mut ChaCha8Rng) -> Texture {
        let octaves = rng.random_range(3..=5);
        let mut wl = rng.random_range(16.0..48.0f32);
        let mut w = 1.0;
        let mut v = Vec::new();
        for _ in 0..octaves {
            v.push((1.0 / wl, w, Lattice::new(rng, 64)));
            wl = (wl * 0.5).max(4.0);
            w *= rng.random_range(0.6..0.85);
        }
        let total: f32 = v.iter().map(|o| o.1).sum();
        v.iter_mut().for_each(|o| o.1 /= total);
        // one smoothed lattice has a standard deviation of about 0.2; the weighted sum of
        // independent ones sqrt(sum w^2) times that: bring it to about 0.3
        let spread = v.iter().map(|o| o.1 * o.1).sum::<f32>().sqrt() * 0.2;
        Texture::Noise(v, 0.3 / spread)
    }

    /// Mostly noise; stripes (repetitive), gradients and near-flat surfaces (ambiguous)
    /// are the minority, as in real scenes.
    fn random(rng: &mut ChaCha8Rng) -> Texture {
        match rng.random_range(0..20) {
            0..=12 => Texture::noise(rng),
            13..=15 => {
                let period = rng.random_range(6.0..40.0f32);
                let ang = rng.random_range(0.0..std::f32::consts::PI);
                let k = std::f32::consts::TAU / period;
                Texture::Stripes {
                    kx: k * ang.cos(),
                    ky: k * ang.sin(),
                    phase: rng.random_range(0.0..std::f32::consts::TAU),
                }
            }
            16..=17 => Texture::Gradient {
                gx: rng.random_range(-1.0..1.0) / 200.0,
                gy: rng.random_range(-1.0..1.0) / 200.0,
                offset: rng.random_range(0.2..0.8),
            },
            _ => Texture::Flat { level: rng.random_range(0.2..0.8), lattice: Lattice::new(rng, 16) },
        }
    }

    /// Mix factor in [0, 1] at a surface point (left-view coordinates).
    #[inline]
    fn at(&self, x: f32, y: f32) -> f32 {
        match self {
            Texture::Noise(oct, gain) => {
                let t: f32 = oct.iter().map(|(f, w, l)| w * l.at(x * f, y * f)).sum();
                (0.5 + gain * (t - 0.5)).clamp(0.0, 1.0)
            }
            Texture::Stripes { kx, ky, phase } => 0.5 + 0.5 * (kx * x + ky * y + phase).sin(),
            Texture::Gradient { gx, gy, offset } => (offset + gx * x + gy * y).clamp(0.0, 1.0),
            Texture::Flat { level, lattice } => level + 0.02 * (lattice.at(x / 48.0, y / 48.0) - 0.5),
        }
    }
}

#[derive(Clone, Debug)]
struct Surface {
    /// d(x, y) = a + b x + c y
    a: f32,
    b: f32,
    c: f32,
    /// 1 / (1 - b), for the right view's ray cast
    inv: f32,
    shape: Shape,
    texture: Texture,
    c0: [f32; 3],
    c1: [f32; 3],
}

impl Surface {
    #[inline]
    fn disp(&self, x: f32, y: f32) -> f32 {
        self.a + self.b * x + self.c * y
    }

    #[inline]
    fn colour(&self, x: f32, y: f32) -> [f32; 3] {
        let t = self.texture.at(x, y);
        [0, 1, 2].map(|i| self.c0[i] + t * (self.c1[i] - self.c0[i]))
    }
}

/// A plane whose disparity over the box `[x0, x1] x [y0, y1]` stays in `[lo, hi]`.
fn plane(
    rng: &mut ChaCha8Rng,
    (x0, x1, y0, y1): (f32, f32, f32, f32),
    lo: f32,
    hi: f32,
    max_slope: f32,
) -> (f32, f32, f32) {
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mid = rng.random_range(lo..hi);
    let room = (mid - lo).min(hi - mid);
    // the slopes may move the value by at most `room` at the box's corners
    let (hx, hy) = (((x1 - x0) / 2.0).max(1.0), ((y1 - y0) / 2.0).max(1.0));
    let b = rng.random_range(-1.0..1.0f32) * max_slope.min(0.5 * room / hx);
    let c = rng.random_range(-1.0..1.0f32) * max_slope.min(0.5 * room / hy);
    (mid - b * cx - c * cy, b, c)
}

fn colour(rng: &mut ChaCha8Rng) -> [f32; 3] {
    [0, 1, 2].map(|_| rng.random_range(0.05..0.95))
}

/// The two colours a texture mixes, at least 0.25 apart on average over the channels, so
/// that a texture is visible (redrawn until they are; the seed still fixes the result).
fn colours(rng: &mut ChaCha8Rng) -> ([f32; 3], [f32; 3]) {
    let c0 = colour(rng);
    loop {
        let c1 = colour(rng);
        if (0..3).map(|i| (c1[i] - c0[i]).abs()).sum::<f32>() >= 0.75 {
            return (c0, c1);
        }
    }
}

fn scene(cfg: &SynthConfig, rng: &mut ChaCha8Rng) -> Vec<Surface> {
    let (w, h, d) = (cfg.width as f32, cfg.height as f32, cfg.maxdisp as f32);
    assert!(
        cfg.maxdisp >= 4 && cfg.width > 0 && cfg.height > 0,
        "synthetic: size {}x{} with maxdisp {}",
        cfg.height,
        cfg.width,
        cfg.maxdisp
    );
    let lo = 0.5f32;
    let hi = d - 1.0;
    let bg_hi = lo + (hi - lo) * 0.35;
    // the background spans the right view's reach too: x in [0, W + maxdisp]
    let (a, b, c) = plane(rng, (0.0, w + d, 0.0, h), lo, bg_hi, 0.15);
    // the background covers most of a view: always textured
    let texture = Texture::noise(rng);
    let (c0, c1) = colours(rng);
    let mut surfaces = vec![Surface { a, b, c, inv: 1.0 / (1.0 - b), shape: Shape::All, texture, c0, c1 }];
    let n = rng.random_range(cfg.objects.0..=cfg.objects.1.max(cfg.objects.0));
    for _ in 0..n {
        let (cx, cy) = (rng.random_range(0.0..w + 0.3 * d), rng.random_range(0.0..h));
        let size = rng.random_range(0.08..0.35) * w.min(h).max(8.0);
        let shape = match rng.random_range(0..5) {
            0 | 1 => Shape::Rect {
                x0: cx - size,
                x1: cx + size * rng.random_range(0.5..1.5),
                y0: cy - size * rng.random_range(0.3..1.0),
                y1: cy + size,
            },
            2 | 3 => Shape::Ellipse { cx, cy, irx: 1.0 / size, iry: 1.0 / (size * rng.random_range(0.4..1.2)) },
            _ => {
                let ang = rng.random_range(0.0..std::f32::consts::PI);
                Shape::Bar {
                    cx,
                    cy,
                    dx: ang.cos(),
                    dy: ang.sin(),
                    half_len: size * 1.5,
                    half_w: rng.random_range(1.0..3.0),
                }
            }
        };
        let bbox = (cx - 2.0 * size, cx + 2.0 * size, cy - 2.0 * size, cy + 2.0 * size);
        let (a, b, c) = plane(rng, bbox, bg_hi.min(hi - 1.0), hi, 0.08);
        let texture = Texture::random(rng);
        let (c0, c1) = colours(rng);
        surfaces.push(Surface { a, b, c, inv: 1.0 / (1.0 - b), shape, texture, c0, c1 });
    }
    surfaces
}

/// A 64-bit mix of (seed, index): per-pixel randomness that rows can draw independently.
#[inline]
fn hash(seed: u64, i: u64) -> u64 {
    let mut z = seed ^ i.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Approximately standard normal noise from a hash (sum of four uniforms, Irwin-Hall).
#[inline]
fn gauss(seed: u64, i: u64) -> f32 {
    let h = hash(seed, i);
    let s: u32 = (0..4).map(|k| ((h >> (16 * k)) & 0xffff) as u32).sum();
    (s as f32 / 65535.0 - 2.0) * 1.732_050_8
}

/// Renders a view; returns its colours `[3, H, W]` and the visible surface per pixel.
fn render(cfg: &SynthConfig, surfaces: &[Surface], right: bool) -> (Array3<f32>, Vec<u8>) {
    let (h, w) = (cfg.height, cfg.width);
    let mut rows: Vec<(Vec<[f32; 3]>, Vec<u8>)> = (0..h)
        .into_par_iter()
        .map(|y| {
            let yf = y as f32;
            // only the surfaces whose shape reaches this row
            let here: Vec<(usize, &Surface)> = surfaces
                .iter()
                .enumerate()
                .filter(|(_, s)| {
                    let (y0, y1) = s.shape.rows();
                    yf >= y0 && yf <= y1
                })
                .collect();
            let mut col = Vec::with_capacity(w);
            let mut ids = Vec::with_capacity(w);
            for x in 0..w {
                let xf = x as f32;
                let (mut best, mut id, mut pt) = (f32::NEG_INFINITY, 0u8, xf);
                for &(s, surf) in &here {
                    // the surface point this pixel would see, in left-view coordinates
                    let xl = if right { (xf + surf.a + surf.c * yf) * surf.inv } else { xf };
                    if surf.shape.contains(xl, yf) {
                        let d = surf.disp(xl, yf);
                        if d > best {
                            (best, id, pt) = (d, s as u8, xl);
                        }
                    }
                }
                col.push(surfaces[id as usize].colour(pt, yf));
                ids.push(id);
            }
            (col, ids)
        })
        .collect();
    let mut img = Array3::<f32>::zeros((3, h, w));
    let mut ids = Vec::with_capacity(h * w);
    for (y, (col, id)) in rows.drain(..).enumerate() {
        for (x, c) in col.iter().enumerate() {
            for ch in 0..3 {
                img[[ch, y, x]] = c[ch];
            }
        }
        ids.extend(id);
    }
    (img, ids)
}

/// Photometric changes of one view: gain and bias per channel, then per-pixel noise.
fn photometric(img: &mut Array3<f32>, cfg: &SynthConfig, rng: &mut ChaCha8Rng, seed: u64) {
    let gains: [f32; 3] = [0, 1, 2].map(|_| 1.0 + cfg.gain * rng.random_range(-1.0..1.0f32));
    let bias: f32 = 0.2 * cfg.gain * rng.random_range(-1.0..1.0f32);
    let (_, h, w) = img.dim();
    let plane = h * w;
    let data = img.as_slice_mut().expect("fresh array is contiguous");
    for (ch, px) in data.chunks_mut(plane).enumerate() {
        let g = gains[ch];
        for (j, v) in px.iter_mut().enumerate() {
            let n = if cfg.noise > 0.0 { cfg.noise * gauss(seed, (ch * plane + j) as u64) } else { 0.0 };
            *v = (*v * g + bias + n).clamp(0.0, 1.0);
        }
    }
}

/// Generates the pair of `seed`.
pub fn generate(cfg: &SynthConfig, seed: u64) -> StereoPair {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let surfaces = scene(cfg, &mut rng);
    let (mut left, lid) = render(cfg, &surfaces, false);
    let (mut right, rid) = render(cfg, &surfaces, true);
    let (h, w) = (cfg.height, cfg.width);
    let mut disp = Array2::<f32>::zeros((h, w));
    let mut visible = Array2::from_elem((h, w), false);
    for y in 0..h {
        for x in 0..w {
            let s = lid[y * w + x];
            let d = surfaces[s as usize].disp(x as f32, y as f32);
            disp[[y, x]] = d;
            let xr = x as f32 - d;
            if xr >= 0.0 && xr <= (w - 1) as f32 {
                let r0 = xr.floor() as usize;
                let r1 = (r0 + 1).min(w - 1);
                visible[[y, x]] = rid[y * w + r0] == s && rid[y * w + r1] == s;
            }
        }
    }
    if cfg.noise > 0.0 || cfg.gain > 0.0 {
        photometric(&mut left, cfg, &mut rng, seed.wrapping_mul(3).wrapping_add(1));
        photometric(&mut right, cfg, &mut rng, seed.wrapping_mul(3).wrapping_add(2));
    }
    StereoPair { left, right, disp, visible }
}
