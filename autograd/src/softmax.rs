//! Softmax, log-softmax and logsumexp along one axis, fused with closed-form backwards.
//!
//! The array is viewed as `[outer, n, inner]` around the axis. Work runs in blocks of up
//! to [`BLOCK`] contiguous `inner` positions, each block sweeping the `n` planes, so a
//! softmax over a far-strided axis (disparities of `[B, D, H, W]`) still streams memory.
//! Blocks are independent, so the parallel result does not depend on the thread count.

use ndarray::{ArrayD, Axis, IxDyn, Zip};
use rayon::prelude::*;

use crate::shape::standard_slice;
use crate::{Float, Var};

/// Inner positions per block.
const BLOCK: usize = 512;

fn check_axis(op: &str, shape: &[usize], axis: usize) -> (usize, usize, usize) {
    assert!(axis < shape.len(), "{op}: axis {axis} out of range for shape {shape:?}");
    (shape[..axis].iter().product(), shape[axis], shape[axis + 1..].iter().product())
}

/// Calls `f(offset, len)` for every block of `[outer, n, inner]` (offset of the block's
/// first element in plane 0), in parallel. `f` receives a pointer-free description and
/// must touch only that block's columns.
fn blocks(outer: usize, n: usize, inner: usize, f: impl Fn(usize, usize) + Sync) {
    let per = inner.div_ceil(BLOCK).max(1);
    (0..outer * per).into_par_iter().for_each(|i| {
        let (o, c) = (i / per, i % per);
        let j0 = c * BLOCK;
        crate::simd::vectorised(
            #[inline(always)]
            || f(o * n * inner + j0, BLOCK.min(inner - j0)),
        );
    });
}

/// A raw pointer shared by the blocks, which write disjoint columns.
#[derive(Clone, Copy)]
struct Ptr<T>(*mut T);
unsafe impl<T: Send> Send for Ptr<T> {}
unsafe impl<T: Send> Sync for Ptr<T> {}

impl<T> Ptr<T> {
    /// The pointer; a method so that closures capture the `Send` wrapper, not the field.
    #[inline(always)]
    fn get(self) -> *mut T {
        self.0
    }
}

/// Per column of a block: the maximum over the `n` planes (0 for an all -inf column, to
/// keep the shift finite).
#[inline(always)]
fn column_max<T: Float>(x: &[T], base: usize, len: usize, n: usize, inner: usize) -> Vec<T> {
    let mut m = vec![T::neg_infinity(); len];
    for k in 0..n {
        m.iter_mut().zip(&x[base + k * inner..][..len]).for_each(|(m, &v)| *m = m.max(v));
    }
    m.iter_mut().for_each(|m| *m = if m.is_finite() { *m } else { T::zero() });
    m
}

/// Per column of a block: `max` and `ln sum exp(x - max)` over the `n` planes.
#[inline(always)]
fn column_lse<T: Float>(x: &[T], base: usize, len: usize, n: usize, inner: usize) -> (Vec<T>, Vec<T>) {
    let m = column_max(x, base, len, n, inner);
    let mut s = vec![T::zero(); len];
    for k in 0..n {
        s.iter_mut().zip(&x[base + k * inner..][..len]).zip(&m).for_each(|((s, &v), &m)| *s += (v - m).exp_fast());
    }
    s.iter_mut().for_each(|s| *s = s.ln_fast());
    (m, s)
}

/// Softmax (`log = false`) or log-softmax of a contiguous `[outer, n, inner]` buffer.
fn forward<T: Float>(x: &[T], (outer, n, inner): (usize, usize, usize), log: bool) -> Vec<T> {
    // not zeroed: every element is written below before it is read
    let mut y: Vec<T> = Vec::with_capacity(x.len());
    let yp = Ptr(y.as_mut_ptr());
    blocks(
        outer,
        n,
        inner,
        #[inline(always)]
        |base, len| {
            // SAFETY: this block alone writes columns base..base+len of every plane; `fresh`
            // gives them unwritten, `plane` once written.
            let fresh = |k: usize| unsafe {
                std::slice::from_raw_parts_mut(yp.get().add(base + k * inner) as *mut std::mem::MaybeUninit<T>, len)
            };
            let plane = |k: usize| unsafe { std::slice::from_raw_parts_mut(yp.get().add(base + k * inner), len) };
            if log {
                let (m, lse) = column_lse(x, base, len, n, inner);
                for k in 0..n {
                    for (((o, &v), &m), &l) in fresh(k).iter_mut().zip(&x[base + k * inner..][..len]).zip(&m).zip(&lse)
                    {
                        o.write(v - m - l);
                    }
                }
            } else {
                // one exp per element: e = exp(x - max) kept, then divided by its sum
                let m = column_max(x, base, len, n, inner);
                let mut s = vec![T::zero(); len];
                for k in 0..n {
                    for (((o, &v), &m), s) in fresh(k).iter_mut().zip(&x[base + k * inner..][..len]).zip(&m).zip(&mut s)
                    {
                        let e = (v - m).exp_fast();
                        o.write(e);
                        *s += e;
                    }
                }
                for k in 0..n {
                    plane(k).iter_mut().zip(&s).for_each(|(o, &s)| *o /= s);
                }
            }
        },
    );
    // SAFETY: the blocks cover every column of every plane, and each wrote all of its own
    unsafe { y.set_len(x.len()) };
    y
}

/// Backward of softmax (`log = false`: `dx = y (g - <g, y>)`) or log-softmax
/// (`dx = g - e^y sum g`), in place on `g`.
fn backward<T: Float>(g: &mut [T], y: &[T], (outer, n, inner): (usize, usize, usize), log: bool) {
    let gp = Ptr(g.as_mut_ptr());
    blocks(
        outer,
        n,
        inner,
        #[inline(always)]
        |base, len| {
            // SAFETY: as in `forward`, blocks own disjoint columns.
            let plane = |k: usize| unsafe { std::slice::from_raw_parts_mut(gp.get().add(base + k * inner), len) };
            let mut acc = vec![T::zero(); len];
            for k in 0..n {
                let (gk, yk) = (plane(k), &y[base + k * inner..][..len]);
                for ((a, &g), &y) in acc.iter_mut().zip(gk.iter()).zip(yk) {
                    *a += if log { g } else { g * y };
                }
            }
            for k in 0..n {
                let (gk, yk) = (plane(k), &y[base + k * inner..][..len]);
                for ((g, &y), &a) in gk.iter_mut().zip(yk).zip(&acc) {
                    *g = if log { *g - y.exp_fast() * a } else { y * (*g - a) };
                }
            }
        },
    );
}

fn softmax_op<T: Float>(x: &Var<T>, axis: usize, log: bool) -> Var<T> {
    let name = if log { "log_softmax" } else { "softmax" };
    let dims = check_axis(name, x.shape(), axis);
    let shape = x.shape().to_vec();
    let y = forward(&standard_slice(x.value()), dims, log);
    let y = std::rc::Rc::new(ArrayD::from_shape_vec(IxDyn(&shape), y).expect("shape"));
    let saved = y.clone();
    let out = x.graph().op_shared(name, y, &[x], move |g, _| {
        let mut g = if g.is_standard_layout() { g } else { g.as_standard_layout().into_owned() };
        backward(g.as_slice_mut().expect("standard layout"), saved.as_slice().expect("standard layout"), dims, log);
        vec![Some(g)]
    });
    out.graph().lower(&out, |l| {
        let xv = l.input(x);
        l.node(if log { "LogSoftmax" } else { "Softmax" }, &[xv], vec![("axis", crate::lower::Attr::Int(axis as i64))])
    });
    out
}

impl<T: Float> Var<T> {
    /// `softmax(x)` along `axis`: `y_i = e^{x_i} / sum_j e^{x_j}`, any shape.
    pub fn softmax(&self, axis: usize) -> Var<T> {
        softmax_op(self, axis, false)
    }

    /// `log_softmax(x)` along `axis`.
    pub fn log_softmax(&self, axis: usize) -> Var<T> {
        softmax_op(self, axis, true)
    }

    /// `log sum_i e^{x_i}` along `axis` (keepdim or not).
    pub fn logsumexp(&self, axis: usize, keepdim: bool) -> Var<T> {
        let (outer, n, inner) = check_axis("logsumexp", self.shape(), axis);
        let x = standard_slice(self.value());
        let mut lse = vec![T::zero(); outer * inner];
        for o in 0..outer {
            for c in (0..inner).step_by(BLOCK) {
                let len = BLOCK.min(inner - c);
                let (m, l) = column_lse(&x, o * n * inner + c, len, n, inner);
                for j in 0..len {
                    lse[o * inner + c + j] = m[j] + l[j];
                }
            }
        }
        let mut keep = self.shape().to_vec();
        keep[axis] = 1;
        let lse_keep = ArrayD::from_shape_vec(IxDyn(&keep), lse).expect("shape");
        let y = if keepdim { lse_keep.clone() } else { lse_keep.clone().remove_axis(Axis(axis)) };
        let xs = self.shared();
        self.graph().op("logsumexp", y, &[self], move |g, _| {
            let gk = if g.ndim() == xs.ndim() { g } else { g.insert_axis(Axis(axis)) };
            let shape = xs.raw_dim();
            let gb = gk.broadcast(shape.clone()).expect("broadcast");
            let lb = lse_keep.broadcast(shape).expect("broadcast");
            vec![Some(Zip::from(&*xs).and(&gb).and(&lb).map_collect(|&x, &g, &l| g * (x - l).exp()))]
        })
    }
}
