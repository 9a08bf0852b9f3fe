//! Shape ops: reshape, permute, expand, narrow, concat, stack, pad, squeeze/unsqueeze,
//! index_select, gather. Their backwards move gradients, never compute.

use ndarray::{ArrayD, Axis, Dimension, IxDyn, Slice};

use crate::broadcast::sum_to_shape;
use crate::{Float, Var};

use crate::layout::reshaped;
pub use crate::layout::standard_slice;

impl<T: Float> Var<T> {
    /// Same elements in row-major order, new shape (element counts must agree).
    pub fn reshape(&self, shape: &[usize]) -> Var<T> {
        let y = reshaped("reshape", self.value().to_owned(), shape);
        let old = self.shape().to_vec();
        let out = self.graph().op("reshape", y, &[self], move |g, _| vec![Some(reshaped("reshape", g, &old))]);
        out.graph().lower(&out, |l| {
            let x = l.input(self);
            let s = l.ints(&crate::lower::ints(shape));
            l.node("Reshape", &[x, s], vec![])
        });
        out
    }

    /// Reorders axes: output axis i is input axis `axes[i]`. The result is a strided
    /// (non-contiguous) array; later ops handle any layout.
    pub fn permute(&self, axes: &[usize]) -> Var<T> {
        let n = self.ndim();
        let mut seen = vec![false; n];
        assert!(
            axes.len() == n && axes.iter().all(|&a| a < n && !std::mem::replace(&mut seen[a], true)),
            "permute: {axes:?} is not a permutation of the {n} axes of {:?}",
            self.shape()
        );
        let y = self.value().to_owned().permuted_axes(IxDyn(axes));
        let mut inverse = vec![0; n];
        for (i, &a) in axes.iter().enumerate() {
            inverse[a] = i;
        }
        self.graph().op("permute", y, &[self], move |g, _| vec![Some(g.permuted_axes(IxDyn(&inverse)))])
    }

    /// Swaps two axes.
    pub fn transpose(&self, a: usize, b: usize) -> Var<T> {
        let mut axes: Vec<usize> = (0..self.ndim()).collect();
        axes.swap(a, b);
        self.permute(&axes)
    }

    /// Broadcasts to `shape` (NumPy rules), materialised.
    pub fn expand(&self, shape: &[usize]) -> Var<T> {
        let y = match self.value().broadcast(IxDyn(shape)) {
            Some(v) => v.to_owned(),
            None => panic!("expand: shape {:?} does not broadcast to {shape:?}", self.shape()),
        };
        let old = self.shape().to_vec();
        self.graph().op("expand", y, &[self], move |g, _| vec![Some(sum_to_shape(g, &old))])
    }

    /// Elements `start..start+len` along `axis`.
    pub fn narrow(&self, axis: usize, start: usize, len: usize) -> Var<T> {
        let shape = self.shape().to_vec();
        assert!(axis < shape.len(), "narrow: axis {axis} out of range for {shape:?}");
        assert!(start + len <= shape[axis], "narrow: {start}..{} exceeds axis {axis} of {shape:?}", start + len);
        let s = Slice::from(start..start + len);
        let y = self.value().slice_axis(Axis(axis), s).to_owned();
        let out = self.graph().op("narrow", y, &[self], move |g, _| {
            let mut full = ArrayD::zeros(IxDyn(&shape));
            full.slice_axis_mut(Axis(axis), s).assign(&g);
            vec![Some(full)]
        });
        out.graph().lower(&out, |l| {
            let x = l.input(self);
            let (a, b, ax) = (l.ints(&[start as i64]), l.ints(&[(start + len) as i64]), l.ints(&[axis as i64]));
            l.node("Slice", &[x, a, b, ax], vec![])
        });
        out
    }

    /// Inserts a size-1 axis at `axis`.
    pub fn unsqueeze(&self, axis: usize) -> Var<T> {
        let mut s = self.shape().to_vec();
        assert!(axis <= s.len(), "unsqueeze: axis {axis} out of range for {s:?}");
        s.insert(axis, 1);
        self.reshape(&s)
    }

    /// Removes the size-1 axis `axis`.
    pub fn squeeze(&self, axis: usize) -> Var<T> {
        let mut s = self.shape().to_vec();
        assert!(axis < s.len() && s[axis] == 1, "squeeze: axis {axis} of {s:?} is not of size 1");
        s.remove(axis);
        self.reshape(&s)
    }

    /// Constant padding: `pads[i] = (before, after)` for axis i (missing trailing entries
    /// mean no padding).
    pub fn pad(&self, pads: &[(usize, usize)], value: T) -> Var<T> {
        let shape = self.shape().to_vec();
        assert!(pads.len() <= shape.len(), "pad: {} pad pairs for shape {shape:?}", pads.len());
        let pad_of = |i: usize| pads.get(i).copied().unwrap_or((0, 0));
        let out: Vec<usize> = shape.iter().enumerate().map(|(i, &s)| s + pad_of(i).0 + pad_of(i).1).collect();
        let mut y = ArrayD::from_elem(IxDyn(&out), value);
        {
            let mut v = y.view_mut();
            for (i, &s) in shape.iter().enumerate() {
                v.slice_axis_inplace(Axis(i), Slice::from(pad_of(i).0..pad_of(i).0 + s));
            }
            v.assign(self.value());
        }
        let starts: Vec<usize> = (0..shape.len()).map(|i| pad_of(i).0).collect();
        let n = shape.len();
        let out = self.graph().op("pad", y, &[self], move |g, _| {
            let mut v = g.view();
            for (i, &s) in shape.iter().enumerate() {
                v.slice_axis_inplace(Axis(i), Slice::from(starts[i]..starts[i] + s));
            }
            vec![Some(v.to_owned())]
        });
        out.graph().lower(&out, |l| {
            let x = l.input(self);
            let p: Vec<i64> = (0..n).map(|i| pad_of(i).0 as i64).chain((0..n).map(|i| pad_of(i).1 as i64)).collect();
            let p = l.ints(&p);
            let v = l.floats(ndarray::arr0(value.as_f64() as f32).into_dyn());
            l.node("Pad", &[x, p, v], vec![])
        });
        out
    }

    /// The entries `idx` along `axis` (repeats allowed; their gradients add up).
    pub fn index_select(&self, axis: usize, idx: &[usize]) -> Var<T> {
        let shape = self.shape().to_vec();
        assert!(axis < shape.len(), "index_select: axis {axis} out of range for {shape:?}");
        if let Some(&bad) = idx.iter().find(|&&i| i >= shape[axis]) {
            panic!("index_select: index {bad} out of range for axis {axis} of {shape:?}");
        }
        let y = self.value().select(Axis(axis), idx);
        let idx = idx.to_vec();
        self.graph().op("index_select", y, &[self], move |g, _| {
            let mut gx = ArrayD::zeros(IxDyn(&shape));
            for (j, &i) in idx.iter().enumerate() {
                let mut dst = gx.index_axis_mut(Axis(axis), i);
                dst += &g.index_axis(Axis(axis), j);
            }
            vec![Some(gx)]
        })
    }

    /// `torch.gather`: `out[.., j, ..] = x[.., index[.., j, ..], ..]` along `axis`; `index`
    /// has the input's rank and at most its size on the other axes; the output has its shape.
    pub fn gather(&self, axis: usize, index: &ArrayD<usize>) -> Var<T> {
        let shape = self.shape().to_vec();
        assert!(
            index.ndim() == shape.len() && axis < shape.len(),
            "gather: index of shape {:?} for input {shape:?} along axis {axis}",
            index.shape()
        );
        for (d, (&i, &s)) in index.shape().iter().zip(&shape).enumerate() {
            assert!(d == axis || i <= s, "gather: index shape {:?} exceeds input {shape:?} on axis {d}", index.shape());
        }
        if let Some(&bad) = index.iter().find(|&&i| i >= shape[axis]) {
            panic!("gather: index {bad} out of range for axis {axis} of {shape:?}");
        }
        let x = self.value();
        let mut src = vec![0usize; shape.len()];
        let y = ArrayD::from_shape_fn(index.raw_dim(), |pos| {
            src.copy_from_slice(pos.slice());
            src[axis] = index[&pos];
            x[IxDyn(&src)]
        });
        let index = index.clone();
        self.graph().op("gather", y, &[self], move |g, _| {
            let mut gx = ArrayD::zeros(IxDyn(&shape));
            let mut dst = vec![0usize; shape.len()];
            for (pos, &gv) in g.indexed_iter() {
                dst.copy_from_slice(pos.slice());
                dst[axis] = index[&pos];
                gx[IxDyn(&dst)] += gv;
            }
            vec![Some(gx)]
        })
    }
}

/// Joins tensors along an existing axis (all other axes equal).
pub fn concat<T: Float>(vars: &[&Var<T>], axis: usize) -> Var<T> {
    assert!(!vars.is_empty(), "concat: no tensors");
    let views: Vec<_> = vars.iter().map(|v| v.value().view()).collect();
    let y = ndarray::concatenate(Axis(axis), &views).unwrap_or_else(|e| {
        let shapes: Vec<_> = vars.iter().map(|v| v.shape().to_vec()).collect();
        panic!("concat: shapes {shapes:?} along axis {axis}: {e}")
    });
    let sizes: Vec<usize> = vars.iter().map(|v| v.shape()[axis]).collect();
    let out = vars[0].graph().op("concat", y, vars, move |g, need| {
        let mut start = 0;
        sizes
            .iter()
            .zip(need)
            .map(|(&n, &nd)| {
                let part = nd.then(|| g.slice_axis(Axis(axis), Slice::from(start..start + n)).to_owned());
                start += n;
                part
            })
            .collect()
    });
    out.graph().lower(&out, |l| {
        let ins: Vec<crate::lower::Val> = vars.iter().map(|v| l.input(v)).collect();
        l.node("Concat", &ins, vec![("axis", crate::lower::Attr::Int(axis as i64))])
    });
    out
}

/// Stacks equal-shaped tensors along a new axis `axis`.
pub fn stack<T: Float>(vars: &[&Var<T>], axis: usize) -> Var<T> {
    assert!(!vars.is_empty(), "stack: no tensors");
    let views: Vec<_> = vars.iter().map(|v| v.value().view()).collect();
    let y = ndarray::stack(Axis(axis), &views).unwrap_or_else(|e| {
        let shapes: Vec<_> = vars.iter().map(|v| v.shape().to_vec()).collect();
        panic!("stack: shapes {shapes:?} along new axis {axis}: {e}")
    });
    let out = vars[0].graph().op("stack", y, vars, move |g, need| {
        need.iter().enumerate().map(|(i, &nd)| nd.then(|| g.index_axis(Axis(axis), i).to_owned())).collect()
    });
    out.graph().lower(&out, |l| {
        let at = l.ints(&[axis as i64]);
        let ins: Vec<crate::lower::Val> = vars
            .iter()
            .map(|v| {
                let x = l.input(v);
                l.node("Unsqueeze", &[x, at], vec![])
            })
            .collect();
        l.node("Concat", &ins, vec![("axis", crate::lower::Attr::Int(axis as i64))])
    });
    out
}
