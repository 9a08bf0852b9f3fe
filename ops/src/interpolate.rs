//! Resampling to a given size over the trailing axes: bilinear (2-D) and trilinear (3-D)
//! with `align_corners` true or false, and nearest (2-D), as `F.interpolate`.
//!
//! Each is separable: one pass per axis, last axis first. That order reproduces PyTorch's
//! nested evaluation `w_d0 (w_h0 (w_w0 a + w_w1 b) + ..) + ..` operation for operation. Where
//! an axis's two source indices coincide (clamped at an edge) the tap is the sample itself
//! with weight 1, so such outputs are bit-equal to it (the top-k tie rule relies on it).
//! Backward runs the adjoint passes in reverse order.

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Float, Var};
use rayon::prelude::*;

use crate::parallel::SharedMut;

/// One output index's source taps: `(i0, w0)` and, when the second index differs from the
/// first, `(i1, w1)`.
type Tap<T> = (usize, T, Option<(usize, T)>);

/// Source taps of every output index along one axis.
#[derive(Clone, Debug)]
struct Taps<T> {
    taps: Vec<Tap<T>>,
}

impl<T: Float> Taps<T> {
    /// Linear interpolation taps (`area_pixel_compute_source_index` of PyTorch).
    fn linear(inp: usize, out: usize, align_corners: bool) -> Self {
        let scale = if align_corners {
            if out > 1 {
                T::from_f64((inp - 1) as f64) / T::from_f64((out - 1) as f64)
            } else {
                T::zero()
            }
        } else {
            T::from_f64(inp as f64) / T::from_f64(out as f64)
        };
        let half = T::from_f64(0.5);
        let taps = (0..out)
            .map(|o| {
                let o = T::from_f64(o as f64);
                let src = if align_corners { scale * o } else { (scale * (o + half) - half).max(T::zero()) };
                let i0 = (src.floor().as_f64() as usize).min(inp - 1);
                let l1 = (src - T::from_f64(i0 as f64)).max(T::zero()).min(T::one());
                let i1 = (i0 + 1).min(inp - 1);
                if i1 == i0 {
                    (i0, T::one(), None)
                } else {
                    (i0, T::one() - l1, Some((i1, l1)))
                }
            })
            .collect();
        Taps { taps }
    }

    /// Nearest taps: source `floor(o * inp / out)`, computed exactly in integers.
    fn nearest(inp: usize, out: usize) -> Self {
        Taps { taps: (0..out).map(|o| ((o * inp / out).min(inp - 1), T::one(), None)).collect() }
    }
}

/// Resamples axis `a` of a contiguous array of `shape` with `taps`; returns the new buffer.
fn pass<T: Float>(x: &[T], shape: &[usize], a: usize, taps: &Taps<T>) -> Vec<T> {
    let outer: usize = shape[..a].iter().product();
    let (n_in, n_out) = (shape[a], taps.taps.len());
    let inner: usize = shape[a + 1..].iter().product();
    let rows = outer * n_out;
    // several output rows per task, so that short rows do not drown in scheduling
    let rows_per_task = (4096 / inner).max(1);
    // SAFETY: the tasks write disjoint rows of y, each row whole, and read none of it
    unsafe {
        crate::parallel::written(rows * inner, |yp: SharedMut<T>| {
            (0..rows.div_ceil(rows_per_task)).into_par_iter().for_each(|task| {
                for row in task * rows_per_task..((task + 1) * rows_per_task).min(rows) {
                    let dst = yp.uninit(row * inner, inner);
                    let (o_outer, o) = (row / n_out, row % n_out);
                    let base = o_outer * n_in * inner;
                    let (i0, w0, second) = taps.taps[o];
                    let s0 = &x[base + i0 * inner..][..inner];
                    match second {
                        None => dst.iter_mut().zip(s0).for_each(|(d, &a)| {
                            d.write(a);
                        }),
                        Some((i1, w1)) => {
                            let s1 = &x[base + i1 * inner..][..inner];
                            for ((d, &a), &b) in dst.iter_mut().zip(s0).zip(s1) {
                                d.write(w0 * a + w1 * b);
                            }
                        }
                    }
                }
            });
        })
    }
}

/// The adjoint of [`pass`]: scatters `dy` (axis `a` of size `taps.len()`) back onto an axis
/// of size `n_in`. Parallel over (outer, inner chunk) blocks, each summing its outputs in
/// index order, so the result does not depend on the thread count.
fn pass_adjoint<T: Float>(dy: &[T], shape_out: &[usize], a: usize, n_in: usize, taps: &Taps<T>) -> Vec<T> {
    let outer: usize = shape_out[..a].iter().product();
    let n_out = taps.taps.len();
    let inner: usize = shape_out[a + 1..].iter().product();
    let mut dx = vec![T::zero(); outer * n_in * inner];
    let chunk = inner.clamp(1, 1024);
    let per_outer = inner.div_ceil(chunk);
    let dp = SharedMut(dx.as_mut_ptr());
    (0..outer * per_outer).into_par_iter().for_each(|blk| {
        let (oo, c) = (blk / per_outer, blk % per_outer);
        let (j0, j1) = (c * chunk, ((c + 1) * chunk).min(inner));
        let len = j1 - j0;
        for (o, &(i0, w0, second)) in taps.taps.iter().enumerate() {
            let g = &dy[(oo * n_out + o) * inner + j0..][..len];
            // SAFETY: blocks own disjoint (outer, inner-range) slabs of dx.
            let d0 = unsafe { std::slice::from_raw_parts_mut(dp.get().add((oo * n_in + i0) * inner + j0), len) };
            match second {
                None => d0.iter_mut().zip(g).for_each(|(d, &v)| *d += v),
                Some((i1, w1)) => {
                    d0.iter_mut().zip(g).for_each(|(d, &v)| *d += w0 * v);
                    let d1 =
                        unsafe { std::slice::from_raw_parts_mut(dp.get().add((oo * n_in + i1) * inner + j0), len) };
                    d1.iter_mut().zip(g).for_each(|(d, &v)| *d += w1 * v);
                }
            }
        }
    });
    dx
}

/// `step(src, k)` for every `k` of `ks` in turn, the first reading `x` where it lies and
/// each later one the result before it (a copy of the input, the full-resolution gradient
/// in the backward, would be one more pass over the largest buffer); `x` copied only when
/// `ks` is empty.
fn chain<T: Copy>(x: &[T], ks: impl Iterator<Item = usize>, mut step: impl FnMut(&[T], usize) -> Vec<T>) -> Vec<T> {
    let mut cur: Option<Vec<T>> = None;
    for k in ks {
        cur = Some(step(cur.as_deref().unwrap_or(x), k));
    }
    cur.unwrap_or_else(|| x.to_vec())
}

/// Resamples the trailing `taps.len()` axes of `x`, one pass per axis, last axis first.
fn resample<T: Float>(op: &'static str, x: &Var<T>, taps: Vec<Taps<T>>) -> Var<T> {
    let shape = x.shape().to_vec();
    let first = shape.len() - taps.len();
    let xs = x.value().as_standard_layout();
    let mut cur_shape = shape.clone();
    let y = chain(xs.as_slice().expect("standard layout"), (0..taps.len()).rev(), |src, k| {
        let y = pass(src, &cur_shape, first + k, &taps[k]);
        cur_shape[first + k] = taps[k].taps.len();
        y
    });
    let y = ArrayD::from_shape_vec(IxDyn(&cur_shape), y).expect("shape");
    x.graph().op(op, y, &[x], move |dy, _| {
        let dys = dy.as_standard_layout();
        let mut s = cur_shape.clone();
        let g = chain(dys.as_slice().expect("standard layout"), 0..taps.len(), |src, k| {
            let g = pass_adjoint(src, &s, first + k, shape[first + k], &taps[k]);
            s[first + k] = shape[first + k];
            g
        });
        vec![Some(ArrayD::from_shape_vec(IxDyn(&shape), g).expect("shape"))]
    })
}

fn check<T: Float>(op: &str, x: &Var<T>, size: &[usize]) {
    assert!(x.ndim() > size.len(), "{op}: input {:?} for output size {size:?}", x.shape());
    let n = x.ndim() - size.len();
    assert!(
        size.iter().all(|&s| s > 0) && x.shape()[n..].iter().all(|&s| s > 0),
        "{op}: empty input {:?} or size {size:?}",
        x.shape()
    );
}

/// `out`, a resampling of `x`, with its lowering to ONNX's `Resize` to `out`'s shape:
/// linear under `half_pixel` (PyTorch's `align_corners=False`, source indices clamped at 0
/// as both do) or `align_corners`, nearest under `asymmetric` with `floor`; the last
/// `axes` axes are resampled.
fn lower_resize<T: Float>(out: Var<T>, x: &Var<T>, coordinates: &'static str, axes: usize) -> Var<T> {
    use autograd::lower::{ints, Attr};
    out.graph().lower(&out, |l| {
        let xv = l.input(x);
        let mut attrs = vec![("coordinate_transformation_mode", Attr::Str(coordinates))];
        if coordinates == "asymmetric" {
            attrs.extend([("mode", Attr::Str("nearest")), ("nearest_mode", Attr::Str("floor"))]);
        } else {
            attrs.push(("mode", Attr::Str("linear")));
        }
        // the runtimes resample the axes after a batch and a channel axis: other leading
        // axes are folded into those two ([N, 1, spatial]) and unfolded after
        let resized = x.ndim() - axes;
        let spatial = &out.shape()[resized..];
        if resized == 2 {
            let sizes = l.ints(&ints(out.shape()));
            return l.node_n("Resize", vec![Some(xv), None, None, Some(sizes)], attrs, 1)[0];
        }
        let lead: usize = x.shape()[..resized].iter().product();
        let folded: Vec<usize> = [lead, 1].iter().chain(&x.shape()[resized..]).copied().collect();
        let to5 = l.ints(&ints(&folded));
        let xf = l.node("Reshape", &[xv, to5], vec![]);
        let sizes: Vec<usize> = [lead, 1].iter().chain(spatial).copied().collect();
        let sizes = l.ints(&ints(&sizes));
        let y = l.node_n("Resize", vec![Some(xf), None, None, Some(sizes)], attrs, 1)[0];
        let back = l.ints(&ints(out.shape()));
        l.node("Reshape", &[y, back], vec![])
    });
    out
}

/// Bilinear resampling of `x [.., H, W]` to `[.., size[0], size[1]]`.
pub fn interpolate_bilinear<T: Float>(x: &Var<T>, size: [usize; 2], align_corners: bool) -> Var<T> {
    check("interpolate_bilinear", x, &size);
    let n = x.ndim();
    let taps = (0..2).map(|k| Taps::linear(x.shape()[n - 2 + k], size[k], align_corners)).collect();
    lower_resize(
        resample("interpolate_bilinear", x, taps),
        x,
        if align_corners { "align_corners" } else { "half_pixel" },
        2,
    )
}

/// Trilinear resampling of `x [.., D, H, W]` to `[.., size[0], size[1], size[2]]`.
pub fn interpolate_trilinear<T: Float>(x: &Var<T>, size: [usize; 3], align_corners: bool) -> Var<T> {
    check("interpolate_trilinear", x, &size);
    let n = x.ndim();
    let taps = (0..3).map(|k| Taps::linear(x.shape()[n - 3 + k], size[k], align_corners)).collect();
    lower_resize(
        resample("interpolate_trilinear", x, taps),
        x,
        if align_corners { "align_corners" } else { "half_pixel" },
        3,
    )
}

/// Nearest resampling of `x [.., H, W]` to `[.., size[0], size[1]]`; output index `o` reads
/// source `floor(o * in / out)` on each axis.
pub fn interpolate_nearest<T: Float>(x: &Var<T>, size: [usize; 2]) -> Var<T> {
    check("interpolate_nearest", x, &size);
    let n = x.ndim();
    let taps = (0..2).map(|k| Taps::nearest(x.shape()[n - 2 + k], size[k])).collect();
    lower_resize(resample("interpolate_nearest", x, taps), x, "asymmetric", 2)
}
