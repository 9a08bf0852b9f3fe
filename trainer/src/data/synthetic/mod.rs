//! Procedural stereo scenes with exact sub-pixel ground truth, the built-in dataset.
//!
//! A scene is a background and several objects (rectangles, ellipses, thin bars), each a
//! surface whose disparity is slanted and, in the natural style, possibly curved
//! (`geometry.rs`), drawn in left-view coordinates with its own texture (`texture.rs`).
//! Both views are ray-cast: a left pixel `x` sees the surface of largest disparity
//! covering it; a right pixel `x_r` sees, per surface, the point `x_l` that solves
//! `x_r = x_l - d(x_l, y)`, again the largest disparity wins. Textures are evaluated at
//! the surface point in left-view coordinates, so both views show exactly the same point
//! and the ground truth (disparity and occlusion) is exact. Then each view goes through
//! its own camera (`photometric.rs`). Deterministic from a seed; rows render in parallel.
//!
//! Two styles. `Natural` (the default) aims at the statistics of photographs: dead-leaves
//! textures on most surfaces with fine detail down to 2 px, sharp repetitive patterns and
//! text-like marks, large textureless regions, thin structures, curved surfaces, and
//! per-view blur, vignetting, gain, a gamma-like tone curve and noise. `Classic` is the earlier look:
//! smooth band-limited textures (wavelengths of 4 px and more), planes only, gain and
//! noise.

pub mod geometry;
pub mod photometric;
pub mod stats;
pub mod texture;

use autograd::ndarray::{Array2, Array3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use geometry::{disparity, Shape, Surface};
pub use photometric::Photometric;
pub use texture::Family;
use texture::{Detail, Texture};

/// The look of the generated scenes (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Style {
    /// Dead leaves, fine detail, sharp edges, curved surfaces, camera effects.
    #[default]
    Natural,
    /// Smooth band-limited textures on planes, gain and noise only.
    Classic,
}

impl Style {
    pub const ALL: [Style; 2] = [Style::Natural, Style::Classic];

    pub fn name(self) -> &'static str {
        match self {
            Style::Natural => "natural",
            Style::Classic => "classic",
        }
    }
}

impl std::str::FromStr for Style {
    type Err = String;
    fn from_str(s: &str) -> Result<Style, String> {
        by_name(s, &Style::ALL, |v| v.name(), "style")
    }
}

impl std::str::FromStr for Condition {
    type Err = String;
    fn from_str(s: &str) -> Result<Condition, String> {
        by_name(s, &Condition::ALL, |v| v.name(), "photometric condition")
    }
}

/// The value of `all` named `s`, or an error listing the names.
fn by_name<T: Copy>(s: &str, all: &[T], name: impl Fn(T) -> &'static str, what: &str) -> Result<T, String> {
    all.iter().copied().find(|v| name(*v) == s).ok_or_else(|| {
        let names: Vec<&str> = all.iter().map(|v| name(*v)).collect();
        format!("'{s}' is not a {what} ({})", names.join(", "))
    })
}

/// What to generate.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthConfig {
    pub height: usize,
    pub width: usize,
    /// Disparities stay in `[0.5, maxdisp - 1]`.
    pub maxdisp: usize,
    /// Objects in front of the background, at least and at most.
    pub objects: (usize, usize),
    pub style: Style,
    /// Every surface of this family only (natural style), for measuring where a model
    /// is weak; `None` mixes them.
    pub family: Option<Family>,
    /// How much the views' cameras may differ.
    pub photometric: Photometric,
}

impl SynthConfig {
    /// The natural style with its default camera differences.
    pub fn new(height: usize, width: usize, maxdisp: usize) -> Self {
        SynthConfig {
            height,
            width,
            maxdisp,
            objects: (4, 10),
            style: Style::Natural,
            family: None,
            photometric: Photometric { noise: 0.005, gain: 0.02, tone: 0.05, blur: 0.15, vignette: 0.08 },
        }
    }

    /// The classic style (the earlier generator's look).
    pub fn classic(height: usize, width: usize, maxdisp: usize) -> Self {
        SynthConfig {
            objects: (3, 8),
            style: Style::Classic,
            photometric: Photometric { noise: 0.01, gain: 0.05, ..Photometric::NONE },
            ..SynthConfig::new(height, width, maxdisp)
        }
    }

    /// `new` or `classic` by style.
    pub fn of_style(style: Style, height: usize, width: usize, maxdisp: usize) -> Self {
        match style {
            Style::Natural => SynthConfig::new(height, width, maxdisp),
            Style::Classic => SynthConfig::classic(height, width, maxdisp),
        }
    }

    /// The same scene geometry and textures without any photometric difference.
    pub fn clean(mut self) -> Self {
        self.photometric = Photometric::NONE;
        self
    }

    /// The style's camera differences scaled by `condition`.
    pub fn with_condition(mut self, condition: Condition) -> Self {
        let base = SynthConfig::of_style(self.style, self.height, self.width, self.maxdisp).photometric;
        let k = condition.scale();
        self.photometric = Photometric {
            noise: base.noise * k,
            gain: base.gain * k,
            tone: base.tone * k,
            blur: (base.blur * k).min(0.33),
            vignette: (base.vignette * k).min(0.6),
        };
        self
    }
}

/// How strongly the views' cameras differ, relative to the style's default.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Condition {
    /// Identical cameras, no noise.
    None,
    /// Half the default differences.
    Mild,
    /// The default.
    Default,
    /// Twice the default (the blur tap capped at 0.33, vignetting at 0.6).
    Strong,
}

impl Condition {
    pub const ALL: [Condition; 4] = [Condition::None, Condition::Mild, Condition::Default, Condition::Strong];

    fn scale(self) -> f32 {
        match self {
            Condition::None => 0.0,
            Condition::Mild => 0.5,
            Condition::Default => 1.0,
            Condition::Strong => 2.0,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Condition::None => "none",
            Condition::Mild => "mild",
            Condition::Default => "default",
            Condition::Strong => "strong",
        }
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

/// An object's shape around (cx, cy) of about `size` px: rectangles, ellipses, and thin
/// bars (`bar_share` of them) down to `min_half_w` px half width.
fn object_shape(rng: &mut ChaCha8Rng, (cx, cy): (f32, f32), size: f32, bar_share: f64, min_half_w: f32) -> Shape {
    if rng.random_bool(bar_share) {
        let ang = rng.random_range(0.0..std::f32::consts::PI);
        return Shape::Bar {
            cx,
            cy,
            dx: ang.cos(),
            dy: ang.sin(),
            half_len: size * 1.5,
            half_w: rng.random_range(min_half_w..3.0),
        };
    }
    if rng.random_bool(0.5) {
        Shape::Rect {
            x0: cx - size,
            x1: cx + size * rng.random_range(0.5..1.5),
            y0: cy - size * rng.random_range(0.3..1.0),
            y1: cy + size,
        }
    } else {
        Shape::Ellipse { cx, cy, irx: 1.0 / size, iry: 1.0 / (size * rng.random_range(0.4..1.2)) }
    }
}

/// The texture family of a surface in the natural style: the background mostly dead
/// leaves, objects more varied; large textureless regions come from both.
fn pick_family(rng: &mut ChaCha8Rng, background: bool) -> Family {
    let weights: [u32; 5] = if background { [55, 12, 10, 6, 17] } else { [40, 14, 14, 12, 20] };
    let mut r = rng.random_range(0..weights.iter().sum::<u32>());
    for (f, w) in Family::ALL.iter().zip(weights) {
        if r < w {
            return *f;
        }
        r -= w;
    }
    unreachable!("the weights cover the range")
}

/// A surface's texture, colours and detail for the configured style.
fn dress(cfg: &SynthConfig, rng: &mut ChaCha8Rng, background: bool) -> (Texture, [f32; 3], [f32; 3], Option<Detail>) {
    if cfg.style == Style::Classic {
        // the classic background is always noise: it covers most of a view
        let texture = if background { Texture::noise(rng, 4.0) } else { Texture::classic(rng) };
        let (c0, c1) = colours(rng);
        return (texture, c0, c1, None);
    }
    let family = cfg.family.unwrap_or_else(|| pick_family(rng, background));
    let (c0, c1) = colours(rng);
    let texture = Texture::of(family, rng, c0, c1);
    let detail = texture.takes_detail().then(|| {
        let amp = rng.random_range(0.02..0.07);
        Detail::new(rng, amp)
    });
    (texture, c0, c1, detail)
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
    let natural = cfg.style == Style::Natural;
    let lo = 0.5f32;
    let hi = d - 1.0;
    let bg_hi = lo + (hi - lo) * 0.35;
    // the background spans the right view's reach too: x in [0, W + maxdisp]; in the
    // natural style a third of them curve (walls, floors seen up close)
    let curved = natural && rng.random_bool(0.33);
    let disp = disparity(rng, (0.0, w + d, 0.0, h), lo, bg_hi, 0.15, curved);
    let (texture, c0, c1, detail) = dress(cfg, rng, true);
    let mut surfaces = vec![Surface { disp, shape: Shape::All, texture, c0, c1, detail }];
    let n = rng.random_range(cfg.objects.0..=cfg.objects.1.max(cfg.objects.0));
    for _ in 0..n {
        let (cx, cy) = (rng.random_range(0.0..w + 0.3 * d), rng.random_range(0.0..h));
        let size = rng.random_range(0.08..0.35) * w.min(h).max(8.0);
        let shape = if natural {
            // more and thinner bars: poles, wires, branches
            object_shape(rng, (cx, cy), size, 0.3, 0.6)
        } else {
            object_shape(rng, (cx, cy), size, 0.2, 1.0)
        };
        let bbox = (cx - 2.0 * size, cx + 2.0 * size, cy - 2.0 * size, cy + 2.0 * size);
        let curved = natural && !matches!(shape, Shape::Bar { .. }) && rng.random_bool(0.5);
        let disp = disparity(rng, bbox, bg_hi.min(hi - 1.0), hi, 0.08, curved);
        let (texture, c0, c1, detail) = dress(cfg, rng, false);
        surfaces.push(Surface { disp, shape, texture, c0, c1, detail });
    }
    surfaces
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
                    let xl = if right { surf.disp.solve_left(xf, yf) } else { Some(xf) };
                    let Some(xl) = xl else { continue };
                    if surf.shape.contains(xl, yf) {
                        let d = surf.disp.at(xl, yf);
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
            let d = surfaces[s as usize].disp.at(x as f32, y as f32);
            disp[[y, x]] = d;
            let xr = x as f32 - d;
            if xr >= 0.0 && xr <= (w - 1) as f32 {
                let r0 = xr.floor() as usize;
                let r1 = (r0 + 1).min(w - 1);
                visible[[y, x]] = rid[y * w + r0] == s && rid[y * w + r1] == s;
            }
        }
    }
    if !cfg.photometric.is_none() {
        let camera = match cfg.style {
            Style::Classic => photometric::classic,
            Style::Natural => photometric::natural,
        };
        camera(&mut left, &cfg.photometric, &mut rng, seed.wrapping_mul(3).wrapping_add(1));
        camera(&mut right, &cfg.photometric, &mut rng, seed.wrapping_mul(3).wrapping_add(2));
    }
    StereoPair { left, right, disp, visible }
}
