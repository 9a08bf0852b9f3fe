//! Scene geometry: shapes drawn in left-view coordinates, each carrying a surface whose
//! disparity is a slanted, possibly curved, function of the left-view position
//!
//! `d(x, y) = a + b x + c y + e (x - cx)^2 + f (y - cy)^2`,
//!
//! and the ray cast of the right view: a right pixel `x_r` on row `y` sees the surface
//! point `x_l` with `x_r = x_l - d(x_l, y)`, a quadratic in `x_l` solved in closed form.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::texture::{Detail, Texture};

#[derive(Clone, Debug)]
pub enum Shape {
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
    pub fn rows(&self) -> (f32, f32) {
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
    pub fn contains(&self, x: f32, y: f32) -> bool {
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

/// The disparity of a surface: a plane plus an optional quadratic bulge around a centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Disparity {
    pub a: f32,
    pub b: f32,
    pub c: f32,
    /// Curvature along x and y, about (cx, cy); 0 for a plane.
    pub e: f32,
    pub f: f32,
    pub cx: f32,
    pub cy: f32,
}

impl Disparity {
    #[inline]
    pub fn at(&self, x: f32, y: f32) -> f32 {
        let (u, v) = (x - self.cx, y - self.cy);
        self.a + self.b * x + self.c * y + self.e * u * u + self.f * v * v
    }

    /// The left-view column seen by right pixel `xr` on row `y`, if any. For `e = 0`,
    /// `x_l = (xr + a + c y + f v^2) / (1 - b)`; else the root of
    /// `e u^2 - beta u + K = 0` (`u = x_l - cx`, `beta = 1 - b`,
    /// `K = xr + a + c y + f v^2 - beta cx`) on the branch where `x_r` grows with `x_l`,
    /// written `u = 2K / (beta + sqrt(beta^2 - 4 e K))` (no cancellation for small `e`).
    /// `None` where the ray misses the surface.
    #[inline]
    pub fn solve_left(&self, xr: f32, y: f32) -> Option<f32> {
        let beta = 1.0 - self.b;
        let v = y - self.cy;
        // the part of d that does not depend on x
        let rest = self.a + self.c * y + self.f * v * v;
        if self.e == 0.0 {
            return Some((xr + rest) / beta);
        }
        let k = xr + rest + self.b * self.cx - self.cx;
        let disc = beta * beta - 4.0 * self.e * k;
        (disc >= 0.0).then(|| self.cx + 2.0 * k / (beta + disc.sqrt()))
    }
}

/// One surface of a scene: where it is, how far, and what it looks like.
#[derive(Clone, Debug)]
pub struct Surface {
    pub disp: Disparity,
    pub shape: Shape,
    pub texture: Texture,
    pub c0: [f32; 3],
    pub c1: [f32; 3],
    /// Fine detail over the texture (natural style).
    pub detail: Option<Detail>,
}

impl Surface {
    /// The colour at a surface point (left-view coordinates).
    #[inline]
    pub fn colour(&self, x: f32, y: f32) -> [f32; 3] {
        let c = self.texture.colour(x, y, &self.c0, &self.c1);
        match &self.detail {
            None => c,
            Some(d) => {
                let v = d.at(x, y);
                c.map(|c| (c + v).clamp(0.0, 1.0))
            }
        }
    }
}

/// A disparity function whose value over the box `[x0, x1] x [y0, y1]` stays in
/// `[lo, hi]`. `max_slope` bounds the plane's slopes; `curved` adds a bulge (of either
/// sign) centred in the box. The budget: the value at the box's centre lies in `[lo, hi]`
/// with `room` to the nearer end; the slopes spend at most `0.3 room` each at the box's
/// corners, the curvatures `0.2 room` each, so the total stays within `room`. Curvature
/// is also kept small enough that `x_r` grows with `x_l` across the box (no surface folds
/// over itself in the right view).
pub fn disparity(
    rng: &mut ChaCha8Rng,
    (x0, x1, y0, y1): (f32, f32, f32, f32),
    lo: f32,
    hi: f32,
    max_slope: f32,
    curved: bool,
) -> Disparity {
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mid = rng.random_range(lo..hi);
    let room = (mid - lo).min(hi - mid);
    let (hx, hy) = (((x1 - x0) / 2.0).max(1.0), ((y1 - y0) / 2.0).max(1.0));
    let (sb, sc) = if curved { (0.3, 0.3) } else { (0.5, 0.5) };
    let b = rng.random_range(-1.0..1.0f32) * max_slope.min(sb * room / hx);
    let c = rng.random_range(-1.0..1.0f32) * max_slope.min(sc * room / hy);
    let (e, f) = if curved {
        // |2 e u| <= 0.25 (1 - |b|) over the box keeps the right view's ray cast monotone
        let e_max = (0.2 * room / (hx * hx)).min(0.125 * (1.0 - b.abs()) / hx);
        (rng.random_range(-1.0..1.0f32) * e_max, rng.random_range(-1.0..1.0f32) * 0.2 * room / (hy * hy))
    } else {
        (0.0, 0.0)
    };
    // d(cx, cy) = mid
    Disparity { a: mid - b * cx - c * cy, b, c, e, f, cx, cy }
}
