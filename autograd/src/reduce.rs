//! Reductions over given axes: sum, mean, max (keepdim or not).

use ndarray::{ArrayD, Axis, IxDyn, Zip};

use crate::layout::reshaped;
use crate::{Float, Var};

/// Checks the axes (in range, no repeats) and returns them sorted.
fn check_axes(op: &str, shape: &[usize], axes: &[usize]) -> Vec<usize> {
    let mut a = axes.to_vec();
    a.sort_unstable();
    a.dedup();
    assert_eq!(a.len(), axes.len(), "{op}: repeated axis in {axes:?}");
    if let Some(&bad) = a.iter().find(|&&x| x >= shape.len()) {
        panic!("{op}: axis {bad} out of range for shape {shape:?}");
    }
    a
}

/// The shape with the reduced axes kept as size 1.
fn keep_shape(shape: &[usize], axes: &[usize]) -> Vec<usize> {
    shape.iter().enumerate().map(|(i, &s)| if axes.contains(&i) { 1 } else { s }).collect()
}

/// The shape with the reduced axes removed.
fn drop_shape(shape: &[usize], axes: &[usize]) -> Vec<usize> {
    shape.iter().enumerate().filter(|(i, _)| !axes.contains(i)).map(|(_, &s)| s).collect()
}

fn sum_keep<T: Float>(x: &ArrayD<T>, axes: &[usize]) -> ArrayD<T> {
    // the first reduction reads the input in place; only its (smaller) result is owned
    let Some((&first, rest)) = axes.split_first() else { return x.to_owned() };
    let mut r = x.sum_axis(Axis(first)).insert_axis(Axis(first));
    for &a in rest {
        r = r.sum_axis(Axis(a)).insert_axis(Axis(a));
    }
    r
}

/// Spreads a reduced gradient (reduced shape) back over `shape` by broadcasting.
fn spread<T: Float>(g: ArrayD<T>, keep: &[usize], shape: &[usize]) -> ArrayD<T> {
    let g = reshaped("sum", g, keep);
    g.broadcast(IxDyn(shape)).expect("broadcast back").to_owned()
}

impl<T: Float> Var<T> {
    /// Sum over `axes`; `[.., n, ..] -> [.., 1, ..]` with keepdim, else the axes removed.
    pub fn sum_axes(&self, axes: &[usize], keepdim: bool) -> Var<T> {
        let shape = self.shape().to_vec();
        let axes = check_axes("sum", &shape, axes);
        let keep = keep_shape(&shape, &axes);
        let out_shape = if keepdim { keep.clone() } else { drop_shape(&shape, &axes) };
        let y = reshaped("sum", sum_keep(self.value(), &axes), &out_shape);
        self.graph().op("sum", y, &[self], move |g, _| vec![Some(spread(g, &keep, &shape))])
    }

    /// Sum of every element, shape `[]`.
    pub fn sum_all(&self) -> Var<T> {
        let axes: Vec<usize> = (0..self.ndim()).collect();
        self.sum_axes(&axes, false)
    }

    /// Mean over `axes` (keepdim or not).
    pub fn mean_axes(&self, axes: &[usize], keepdim: bool) -> Var<T> {
        let n: usize = axes.iter().map(|&a| self.shape().get(a).copied().unwrap_or(1)).product();
        self.sum_axes(axes, keepdim).mul_scalar(T::one() / T::from_f64(n.max(1) as f64))
    }

    /// Mean of every element, shape `[]`.
    pub fn mean_all(&self) -> Var<T> {
        let axes: Vec<usize> = (0..self.ndim()).collect();
        self.mean_axes(&axes, false)
    }

    /// Maximum over `axes` (keepdim or not). The gradient is shared equally among tied
    /// maxima (as `torch.amax`).
    pub fn max_axes(&self, axes: &[usize], keepdim: bool) -> Var<T> {
        let shape = self.shape().to_vec();
        let axes = check_axes("max", &shape, axes);
        assert!(axes.iter().all(|&a| shape[a] > 0), "max: empty axis in shape {shape:?}");
        let keep = keep_shape(&shape, &axes);
        let mut m = self.value().to_owned();
        for &a in &axes {
            m = m.fold_axis(Axis(a), T::neg_infinity(), |&acc, &v| acc.max(v)).insert_axis(Axis(a));
        }
        let out_shape = if keepdim { keep.clone() } else { drop_shape(&shape, &axes) };
        let y = reshaped("max", m.clone(), &out_shape);
        let x = self.shared();
        // the kink: which elements attain the maximum
        self.graph().note_kink("max", || {
            let mb = m.broadcast(IxDyn(&shape)).expect("broadcast");
            Zip::from(&*x).and(&mb).map_collect(|&v, &mx| u32::from(v == mx))
        });
        self.graph().op("max", y, &[self], move |g, _| {
            let mb = m.broadcast(IxDyn(&shape)).expect("broadcast");
            let hit = Zip::from(&*x).and(&mb).map_collect(|&v, &mx| if v == mx { T::one() } else { T::zero() });
            let count = sum_keep(&hit, &axes);
            let share = Zip::from(&reshaped("max", g, &keep)).and(&count).map_collect(|&g, &n| g / n);
            let sb = share.broadcast(IxDyn(&shape)).expect("broadcast");
            vec![Some(Zip::from(&hit).and(&sb).map_collect(|&h, &s| h * s))]
        })
    }
}

impl<T: Float> Var<T> {
    /// Euclidean norm over `axis`: `sqrt(sum x^2)` (keepdim or not). Its subgradient at a
    /// zero vector is taken as 0 (not NaN), as `torch.linalg.vector_norm`'s backward does.
    pub fn norm2_axis(&self, axis: usize, keepdim: bool) -> Var<T> {
        let shape = self.shape().to_vec();
        let axes = check_axes("norm2", &shape, &[axis]);
        let keep = keep_shape(&shape, &axes);
        let n = self.value().map_axis(Axis(axis), |lane| lane.iter().map(|&v| v * v).sum::<T>().sqrt());
        let nk = n.clone().insert_axis(Axis(axis));
        let out_shape = if keepdim { keep.clone() } else { drop_shape(&shape, &axes) };
        let y = reshaped("norm2", n, &out_shape);
        let x = self.shared();
        self.graph().note_kink("norm2", || nk.iter().map(|&n| u32::from(n > T::zero())));
        self.graph().op("norm2", y, &[self], move |g, _| {
            // d|x|/dx = x / |x|, and 0 where |x| = 0
            let gk = reshaped("norm2", g, &keep);
            let q = Zip::from(&gk).and(&nk).map_collect(|&g, &n| if n > T::zero() { g / n } else { T::zero() });
            let qb = q.broadcast(IxDyn(&shape)).expect("broadcast");
            vec![Some(Zip::from(&*x).and(&qb).map_collect(|&x, &q| x * q))]
        })
    }
}
