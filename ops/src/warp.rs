//! PCW-Net's backward warp of the right features by the left disparity, the published
//! `warp` (grid_sample, bilinear, zero padding, `align_corners=True`, as torch 1.1 ran it),
//! in closed form. The grid's row is the pixel's own, so the sampling is 1-D along x:
//!
//! `right [B, C, H, W]`, `disp [B, 1, H, W]` -> `[B, C, H, W]`:
//! - `xs = x - disp`, `x0 = floor(xs)`, `t = xs - x0`;
//! - `s = (1 - t) R~[x0] + t R~[x0 + 1]`, `R~[i] = R[b, c, y, i]` inside `[0, W)`, else 0;
//! - `m = (1 - t) [0 <= x0 < W] + t [0 <= x0 + 1 < W]` (the warp of an all-ones image),
//!   `M = [m >= 0.999]`;
//! - `out = s M`.
//!
//! `M` carries no gradient; `s` is differentiated in `R` and, through `t`, in `disp`
//! (`x0` is held: at an integer `xs` the derivative is the one-sided
//! `-(R~[x0 + 1] - R~[x0])`).

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::shape::standard_slice;
use autograd::{Float, Var};

use crate::parallel::{map_indices, SharedMut};

/// One sampling point: the two columns (`None` outside the row), the weight `t` of the
/// second, and whether the mask keeps it.
#[derive(Clone, Copy)]
struct Tap<T> {
    i0: Option<usize>,
    i1: Option<usize>,
    t: T,
    keep: bool,
}

/// The sampling point of column `x` at disparity `d` in rows of `w`.
#[inline]
fn tap<T: Float>(x: usize, d: T, w: usize) -> Tap<T> {
    let xs = T::from_f64(x as f64) - d;
    let x0 = xs.floor();
    let t = xs - x0;
    let inside = |i: T| i >= T::zero() && i < T::from_f64(w as f64);
    let x1 = x0 + T::one();
    let (in0, in1) = (inside(x0), inside(x1));
    let one = T::one();
    let flag = |b: bool| if b { one } else { T::zero() };
    // the same expression the reference evaluates, so that the mask's edge falls alike
    let m = (one - t) * flag(in0) + t * flag(in1);
    let col = |i: T, ok: bool| ok.then(|| i.as_f64() as usize);
    Tap { i0: col(x0, in0), i1: col(x1, in1), t, keep: m >= T::from_f64(0.999) }
}

/// The warp of `right` by `disp` (see the module doc).
pub fn warp_x<T: Float>(right: &Var<T>, disp: &Var<T>) -> Var<T> {
    let (rs_, ds_) = (right.shape(), disp.shape());
    assert!(
        rs_.len() == 4 && ds_.len() == 4 && ds_[1] == 1 && ds_[0] == rs_[0] && ds_[2..] == rs_[2..],
        "warp_x: right {rs_:?} must be [B,C,H,W] and disp {ds_:?} [B,1,H,W]"
    );
    let [b, c, h, w] = [rs_[0], rs_[1], rs_[2], rs_[3]];
    let plane = h * w;
    let (rs, ds) = (standard_slice(right.value()), standard_slice(disp.value()));
    let mut y = vec![T::zero(); b * c * plane];
    let yp = SharedMut(y.as_mut_ptr());
    // by rows (image, y): every channel of a row shares its sampling points
    map_indices(b * h, |by| {
        let (bi, row) = (by / h, by % h);
        let taps: Vec<Tap<T>> = (0..w).map(|x| tap(x, ds[(bi * h + row) * w + x], w)).collect();
        for ch in 0..c {
            let at = ((bi * c + ch) * h + row) * w;
            let rrow = &rs[at..][..w];
            // SAFETY: each (image, row) writes its own row of every channel
            let out = unsafe { std::slice::from_raw_parts_mut(yp.get().add(at), w) };
            for (o, tp) in out.iter_mut().zip(&taps) {
                if tp.keep {
                    let g = |i: Option<usize>| i.map_or(T::zero(), |i| rrow[i]);
                    *o = (T::one() - tp.t) * g(tp.i0) + tp.t * g(tp.i1);
                }
            }
        }
    });
    let y = ArrayD::from_shape_vec(IxDyn(&[b, c, h, w]), y).expect("shape");
    let (rv, dv) = (right.shared(), disp.shared());
    let out = right.graph().op("warp_x", y, &[right, disp], move |dy, need| {
        let g = standard_slice(&dy);
        let (rs, ds) = (standard_slice(&rv), standard_slice(&dv));
        let mut dr = vec![T::zero(); if need[0] { b * c * plane } else { 0 }];
        let mut dd = vec![T::zero(); if need[1] { b * plane } else { 0 }];
        let (drp, ddp) = (SharedMut(dr.as_mut_ptr()), SharedMut(dd.as_mut_ptr()));
        map_indices(b * h, |by| {
            let (bi, row) = (by / h, by % h);
            let taps: Vec<Tap<T>> = (0..w).map(|x| tap(x, ds[(bi * h + row) * w + x], w)).collect();
            // SAFETY: each (image, row) writes its own row of dd and of every channel of dr
            let ddrow = need[1].then(|| unsafe { std::slice::from_raw_parts_mut(ddp.get().add(by * w), w) });
            let mut ddrow = ddrow;
            for ch in 0..c {
                let at = ((bi * c + ch) * h + row) * w;
                let (rrow, grow) = (&rs[at..][..w], &g[at..][..w]);
                let drrow = need[0].then(|| unsafe { std::slice::from_raw_parts_mut(drp.get().add(at), w) });
                let mut drrow = drrow;
                for (x, tp) in taps.iter().enumerate() {
                    if !tp.keep {
                        continue;
                    }
                    let gv = grow[x];
                    if let Some(dr) = drrow.as_deref_mut() {
                        if let Some(i) = tp.i0 {
                            dr[i] += (T::one() - tp.t) * gv;
                        }
                        if let Some(i) = tp.i1 {
                            dr[i] += tp.t * gv;
                        }
                    }
                    if let Some(dd) = ddrow.as_deref_mut() {
                        let val = |i: Option<usize>| i.map_or(T::zero(), |i| rrow[i]);
                        // ds/dt = R~[x0 + 1] - R~[x0], dt/ddisp = -1
                        dd[x] -= gv * (val(tp.i1) - val(tp.i0));
                    }
                }
            }
        });
        vec![
            need[0].then(|| ArrayD::from_shape_vec(IxDyn(&[b, c, h, w]), dr).expect("shape")),
            need[1].then(|| ArrayD::from_shape_vec(IxDyn(&[b, 1, h, w]), dd).expect("shape")),
        ]
    });
    // GridSample (bilinear, zero padding, align_corners) on the grid (x - disp, y), the
    // published warp itself, and its mask from the warp of ones
    out.graph().lower(&out, |l| {
        use autograd::lower::Attr;
        let (rv, dv) = (l.input(right), l.input(disp));
        let xs = l.floats(ArrayD::from_shape_fn(IxDyn(&[1, 1, h, w]), |i| i[3] as f32));
        let sx = l.floats(autograd::ndarray::arr0(2.0 / (w.max(2) - 1) as f32).into_dyn());
        let one = l.floats(autograd::ndarray::arr0(1.0f32).into_dyn());
        let shifted = l.node("Sub", &[xs, dv], vec![]);
        let gx = l.node("Mul", &[shifted, sx], vec![]);
        let gx = l.node("Sub", &[gx, one], vec![]);
        let gy =
            l.floats(ArrayD::from_shape_fn(IxDyn(&[b, 1, h, w]), |i| 2.0 * i[2] as f32 / (h.max(2) - 1) as f32 - 1.0));
        let grid = l.node("Concat", &[gx, gy], vec![("axis", Attr::Int(1))]);
        let grid = l.node("Transpose", &[grid], vec![("perm", Attr::Ints(vec![0, 2, 3, 1]))]);
        let attrs = || {
            vec![("mode", Attr::Str("bilinear")), ("padding_mode", Attr::Str("zeros")), ("align_corners", Attr::Int(1))]
        };
        let s = l.node("GridSample", &[rv, grid], attrs());
        let ones = l.floats(ArrayD::from_elem(IxDyn(&[b, 1, h, w]), 1.0f32));
        let m = l.node("GridSample", &[ones, grid], attrs());
        let bound = l.floats(autograd::ndarray::arr0(0.999f32).into_dyn());
        let keep = l.node("GreaterOrEqual", &[m, bound], vec![]);
        let keep = l.node("Cast", &[keep], vec![("to", Attr::Int(1))]);
        l.node("Mul", &[s, keep], vec![])
    });
    out
}
