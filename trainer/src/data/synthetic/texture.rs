//! Surface textures, evaluated at a surface point in left-view coordinates so that both
//! views show exactly the same point.
//!
//! The classic families are smooth and band-limited (value noise of wavelengths >= 4 px,
//! sine stripes, gradients, near-flat). The natural families add what photographs have:
//! - dead leaves: occluding random discs and squares of random colours with sizes
//!   following `p(r) ~ r^-3`, the model whose statistics (scale invariance, a `1/f`
//!   amplitude spectrum, sharp occlusion edges) match natural images. One atlas of
//!   leaves is drawn once per process; every surface views it through its own rotation,
//!   scale, offset and palette;
//! - fine multi-scale detail (value noise down to 2 px) on top of every textured surface;
//! - sharp repetitive patterns (square-wave stripes, checkerboards) and text-like marks
//!   (random 3x5 glyphs in lines and words).

use std::sync::OnceLock;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `x.floor()` without a libm call (the lattice coordinates stay far inside i32).
#[inline(always)]
pub fn floor(x: f32) -> f32 {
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
pub struct Lattice {
    n: usize,
    v: Vec<f32>,
}

impl Lattice {
    pub fn new(rng: &mut ChaCha8Rng, n: usize) -> Self {
        assert!(n.is_power_of_two());
        Lattice { n, v: (0..n * n).map(|_| rng.random::<f32>()).collect() }
    }

    /// Value at lattice coordinates (u, v), smoothstep-bilinear, in [0, 1].
    #[inline]
    pub fn at(&self, u: f32, v: f32) -> f32 {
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

/// Side of the dead-leaves atlas (texels; a power of two, it wraps).
const ATLAS: usize = 1024;
/// Leaf radii in texels: `p(r) ~ r^-3` on `[R_MIN, R_MAX]`.
const R_MIN: f32 = 0.8;
const R_MAX: f32 = 96.0;
/// Colours per palette (leaf ids are bytes).
const PALETTE: usize = 256;

/// The dead-leaves atlas: a leaf id per texel, leaves drawn back to front until they
/// have covered the plane about 3.5 times over (so about 3% of it shows the first
/// layer's ids through gaps, which are leaves too). Fixed seed: the same in every run.
fn atlas() -> &'static [u8] {
    static A: OnceLock<Vec<u8>> = OnceLock::new();
    A.get_or_init(|| {
        let mut rng = ChaCha8Rng::seed_from_u64(0x1eaf);
        let mut ids: Vec<u8> = (0..ATLAS * ATLAS).map(|_| rng.random()).collect();
        let target = 3.5 * (ATLAS * ATLAS) as f64;
        let (a, b) = (R_MIN.powi(-2), R_MAX.powi(-2));
        let mut area = 0.0f64;
        while area < target {
            // inverse CDF of p(r) ~ r^-3 on [R_MIN, R_MAX]
            let r = (a - rng.random::<f32>() * (a - b)).powf(-0.5);
            let (cx, cy) = (rng.random_range(0.0..ATLAS as f32), rng.random_range(0.0..ATLAS as f32));
            let id: u8 = rng.random();
            let square = rng.random_bool(0.35);
            area += if square { 4.0 } else { std::f64::consts::PI } * (r * r) as f64;
            let reach = r.ceil() as i64;
            for dy in -reach..=reach {
                for dx in -reach..=reach {
                    // texel centres inside the leaf
                    let (px, py) = ((cx.floor() as i64 + dx) as f32 + 0.5, (cy.floor() as i64 + dy) as f32 + 0.5);
                    let (u, v) = (px - cx, py - cy);
                    let inside = if square { u.abs() <= r && v.abs() <= r } else { u * u + v * v <= r * r };
                    if inside {
                        let (x, y) =
                            ((cx.floor() as i64 + dx) as usize % ATLAS, (cy.floor() as i64 + dy) as usize % ATLAS);
                        ids[y * ATLAS + x] = id;
                    }
                }
            }
        }
        ids
    })
}

/// How a surface views the atlas: `(u, v) = s R(theta) (x, y) + offset`, and the colour
/// of each leaf id.
#[derive(Clone, Debug)]
pub struct Leaves {
    m: [f32; 4],
    off: [f32; 2],
    palette: Vec<[f32; 3]>,
}

impl Leaves {
    fn new(rng: &mut ChaCha8Rng, c0: [f32; 3], c1: [f32; 3]) -> Leaves {
        // texels per pixel: below 1 the leaves are magnified (smoother edges over the
        // bilinear footprint), never far above (minified leaves would alias)
        let s = rng.random_range(0.4..1.2f32);
        let th = rng.random_range(0.0..std::f32::consts::TAU);
        let (c, sn) = (th.cos() * s, th.sin() * s);
        // leaves between the surface's two colours, jittered, and some of any colour
        let palette = (0..PALETTE)
            .map(|_| {
                if rng.random_bool(0.25) {
                    [0, 1, 2].map(|_| rng.random_range(0.03..0.97))
                } else {
                    let t = rng.random::<f32>();
                    [0, 1, 2].map(|i| (c0[i] + t * (c1[i] - c0[i]) + rng.random_range(-0.12..0.12)).clamp(0.0, 1.0))
                }
            })
            .collect();
        let off = [rng.random_range(0.0..ATLAS as f32), rng.random_range(0.0..ATLAS as f32)];
        Leaves { m: [c, -sn, sn, c], off, palette }
    }

    /// Bilinear in the atlas (the leaves' edges are sharp to within a texel).
    #[inline]
    fn at(&self, x: f32, y: f32) -> [f32; 3] {
        let a = atlas();
        let u = self.m[0] * x + self.m[1] * y + self.off[0] - 0.5;
        let v = self.m[2] * x + self.m[3] * y + self.off[1] - 0.5;
        let (fu, fv) = (floor(u), floor(v));
        let (tu, tv) = (u - fu, v - fv);
        let mask = ATLAS as i64 - 1;
        let (i, j) = (((fu as i64) & mask) as usize, ((fv as i64) & mask) as usize);
        let (i1, j1) = ((i + 1) & mask as usize, (j + 1) & mask as usize);
        let p = |ii: usize, jj: usize| &self.palette[a[jj * ATLAS + ii] as usize];
        let (c00, c10, c01, c11) = (p(i, j), p(i1, j), p(i, j1), p(i1, j1));
        [0, 1, 2].map(|k| {
            let top = c00[k] + tu * (c10[k] - c00[k]);
            let bot = c01[k] + tu * (c11[k] - c01[k]);
            top + tv * (bot - top)
        })
    }
}

/// A 64-bit mix of (seed, index): per-cell randomness without state.
#[inline(always)]
pub fn hash(seed: u64, i: u64) -> u64 {
    let mut z = seed ^ i.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The texture families; `Classic` draws the first four only.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Family {
    /// Dead leaves: occluding shapes of random colours, power-law sizes.
    Leaves,
    /// Multi-scale value noise.
    Noise,
    /// Sharp stripes and checkerboards (repetitive).
    Repetitive,
    /// Text-like marks: glyphs in lines and words.
    Text,
    /// Smooth gradients and near-flat surfaces (textureless).
    Textureless,
}

impl Family {
    pub const ALL: [Family; 5] = [Family::Leaves, Family::Noise, Family::Repetitive, Family::Text, Family::Textureless];

    pub fn name(self) -> &'static str {
        match self {
            Family::Leaves => "leaves",
            Family::Noise => "noise",
            Family::Repetitive => "repetitive",
            Family::Text => "text",
            Family::Textureless => "textureless",
        }
    }
}

impl std::str::FromStr for Family {
    type Err = String;
    fn from_str(s: &str) -> Result<Family, String> {
        super::by_name(s, &Family::ALL, |f| f.name(), "texture family")
    }
}

#[derive(Clone, Debug)]
pub enum Texture {
    /// Octaves of value noise: (1 / wavelength, weight, lattice), and the contrast gain
    /// that spreads their sum (which averages towards 0.5) back over [0, 1].
    Noise(Vec<(f32, f32, Lattice)>, f32),
    Stripes {
        kx: f32,
        ky: f32,
        phase: f32,
        /// Square wave (sharp edges) rather than a sine.
        square: bool,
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
    Leaves(Leaves),
    /// Checkerboard along rotated axes: squares of half a period `pi / k`, the rows of
    /// `m` being `k` times the rotated axes.
    Checker {
        m: [f32; 4],
        phase: [f32; 2],
    },
    /// Glyphs of `cw x ch` px cells (3x5 strokes plus spacing), words and lines from a
    /// hash of the cell.
    Text {
        cw: f32,
        ch: f32,
        seed: u64,
    },
}

impl Texture {
    /// Multi-scale value noise: the base wavelength in `[16, 48)` px, then octaves halving
    /// it down to `finest` px with slowly falling weights.
    pub fn noise(rng: &mut ChaCha8Rng, finest: f32) -> Texture {
        let octaves = rng.random_range(3..=5);
        let mut wl = rng.random_range(16.0..48.0f32);
        let mut w = 1.0;
        let mut v = Vec::new();
        for _ in 0..octaves {
            v.push((1.0 / wl, w, Lattice::new(rng, 64)));
            wl = (wl * 0.5).max(finest);
            w *= rng.random_range(0.6..0.85);
        }
        let total: f32 = v.iter().map(|o| o.1).sum();
        v.iter_mut().for_each(|o| o.1 /= total);
        // one smoothed lattice has a standard deviation of about 0.2; the weighted sum of
        // independent ones sqrt(sum w^2) times that: bring it to about 0.3
        let spread = v.iter().map(|o| o.1 * o.1).sum::<f32>().sqrt() * 0.2;
        Texture::Noise(v, 0.3 / spread)
    }

    fn stripes(rng: &mut ChaCha8Rng, square: bool) -> Texture {
        let period = rng.random_range(6.0..40.0f32);
        let ang = rng.random_range(0.0..std::f32::consts::PI);
        let k = std::f32::consts::TAU / period;
        Texture::Stripes {
            kx: k * ang.cos(),
            ky: k * ang.sin(),
            phase: rng.random_range(0.0..std::f32::consts::TAU),
            square,
        }
    }

    fn gradient(rng: &mut ChaCha8Rng) -> Texture {
        Texture::Gradient {
            gx: rng.random_range(-1.0..1.0) / 200.0,
            gy: rng.random_range(-1.0..1.0) / 200.0,
            offset: rng.random_range(0.2..0.8),
        }
    }

    fn flat(rng: &mut ChaCha8Rng) -> Texture {
        Texture::Flat { level: rng.random_range(0.2..0.8), lattice: Lattice::new(rng, 16) }
    }

    /// The classic mix: mostly noise (wavelengths >= 4 px); stripes (repetitive),
    /// gradients and near-flat surfaces (ambiguous) the minority.
    pub fn classic(rng: &mut ChaCha8Rng) -> Texture {
        match rng.random_range(0..20) {
            0..=12 => Texture::noise(rng, 4.0),
            13..=15 => Texture::stripes(rng, false),
            16..=17 => Texture::gradient(rng),
            _ => Texture::flat(rng),
        }
    }

    /// A texture of `family` (natural style) between colours `c0` and `c1`.
    pub fn of(family: Family, rng: &mut ChaCha8Rng, c0: [f32; 3], c1: [f32; 3]) -> Texture {
        match family {
            Family::Leaves => Texture::Leaves(Leaves::new(rng, c0, c1)),
            Family::Noise => Texture::noise(rng, 2.0),
            Family::Repetitive => {
                if rng.random_bool(0.6) {
                    let square = rng.random_bool(0.7);
                    Texture::stripes(rng, square)
                } else {
                    let k = std::f32::consts::TAU / rng.random_range(6.0..32.0f32);
                    let th = rng.random_range(0.0..std::f32::consts::PI);
                    Texture::Checker {
                        m: [k * th.cos(), -k * th.sin(), k * th.sin(), k * th.cos()],
                        phase: [
                            rng.random_range(0.0..std::f32::consts::TAU),
                            rng.random_range(0.0..std::f32::consts::TAU),
                        ],
                    }
                }
            }
            Family::Text => {
                let cw = rng.random_range(3.0..9.0f32);
                Texture::Text { cw, ch: cw * rng.random_range(1.5..2.0), seed: rng.random() }
            }
            Family::Textureless => {
                if rng.random_bool(0.3) {
                    Texture::gradient(rng)
                } else {
                    Texture::flat(rng)
                }
            }
        }
    }

    /// Colour at a surface point (left-view coordinates): a mix of `c0` and `c1`, or the
    /// leaves' own colours.
    #[inline]
    pub fn colour(&self, x: f32, y: f32, c0: &[f32; 3], c1: &[f32; 3]) -> [f32; 3] {
        let t = match self {
            Texture::Leaves(l) => return l.at(x, y),
            Texture::Noise(oct, gain) => {
                let t: f32 = oct.iter().map(|(f, w, l)| w * l.at(x * f, y * f)).sum();
                (0.5 + gain * (t - 0.5)).clamp(0.0, 1.0)
            }
            Texture::Stripes { kx, ky, phase, square } => {
                let s = (kx * x + ky * y + phase).sin();
                if *square {
                    if s >= 0.0 {
                        1.0
                    } else {
                        0.0
                    }
                } else {
                    0.5 + 0.5 * s
                }
            }
            Texture::Gradient { gx, gy, offset } => (offset + gx * x + gy * y).clamp(0.0, 1.0),
            Texture::Flat { level, lattice } => level + 0.02 * (lattice.at(x / 48.0, y / 48.0) - 0.5),
            Texture::Checker { m, phase } => {
                let (u, v) = ((m[0] * x + m[1] * y + phase[0]).sin(), (m[2] * x + m[3] * y + phase[1]).sin());
                if (u >= 0.0) == (v >= 0.0) {
                    1.0
                } else {
                    0.0
                }
            }
            Texture::Text { cw, ch, seed } => glyph_ink(x, y, *cw, *ch, *seed),
        };
        [0, 1, 2].map(|i| c0[i] + t * (c1[i] - c0[i]))
    }

    /// Whether this texture is one to overlay fine detail on.
    pub fn takes_detail(&self) -> bool {
        !matches!(self, Texture::Flat { .. } | Texture::Gradient { .. })
    }
}

/// 1 where a glyph stroke covers (x, y), else 0. A cell is 4 x 7 strokes of a 3 x 5
/// glyph plus a spacing column and two spacing rows; a cell's glyph is 15 bits of its
/// hash, about one cell in six a space, one line in five empty.
#[inline]
fn glyph_ink(x: f32, y: f32, cw: f32, ch: f32, seed: u64) -> f32 {
    let (cx, cy) = (floor(x / cw), floor(y / ch));
    let (gx, gy) = (((x / cw - cx) * 4.0) as u32, ((y / ch - cy) * 7.0) as u32);
    if gx >= 3 || gy >= 5 {
        return 0.0;
    }
    let line = hash(seed, cy as i64 as u64);
    if line % 5 == 0 {
        return 0.0;
    }
    let h = hash(line, cx as i64 as u64);
    if (h >> 60) < 3 {
        return 0.0;
    }
    ((h >> (gy * 3 + gx)) & 1) as f32
}

/// Fine detail laid over a textured surface (natural style): value noise of a
/// wavelength of 2-3 px, `amp` in amplitude, added to every channel.
#[derive(Clone, Debug)]
pub struct Detail {
    amp: f32,
    fine: Lattice,
    f: f32,
}

impl Detail {
    pub fn new(rng: &mut ChaCha8Rng, amp: f32) -> Detail {
        let fine = Lattice::new(rng, 64);
        Detail { amp, fine, f: 1.0 / rng.random_range(2.0..3.0f32) }
    }

    /// In `[-amp, amp]` (a smoothed lattice rarely leaves [0.1, 0.9]).
    #[inline]
    pub fn at(&self, x: f32, y: f32) -> f32 {
        self.amp * 2.5 * (self.fine.at(x * self.f, y * self.f) - 0.5)
    }
}
