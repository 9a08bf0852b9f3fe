//! Softmax, log-softmax and logsumexp along one axis, fused (one pass per lane) with
//! closed-form backwards.

use ndarray::{ArrayD, Axis, Zip};

use crate::{Float, Var};

fn check_axis(op: &str, shape: &[usize], axis: usize) {
    assert!(axis < shape.len(), "{op}: axis {axis} out of range for shape {shape:?}");
}

/// Per lane along `axis`: `y = x - logsumexp(x)`.
fn log_softmax_arr<T: Float>(x: &ArrayD<T>, axis: usize) -> ArrayD<T> {
    let mut y = x.to_owned();
    for mut lane in y.lanes_mut(Axis(axis)) {
        let m = lane.fold(T::neg_infinity(), |a, &v| a.max(v));
        let m = if m.is_finite() { m } else { T::zero() };
        let s: T = lane.iter().map(|&v| (v - m).exp()).sum();
        let lse = m + s.ln();
        lane.mapv_inplace(|v| v - lse);
    }
    y
}

impl<T: Float> Var<T> {
    /// `softmax(x)` along `axis`: `y_i = e^{x_i} / sum_j e^{x_j}`, any shape.
    pub fn softmax(&self, axis: usize) -> Var<T> {
        check_axis("softmax", self.shape(), axis);
        let y = log_softmax_arr(self.value(), axis).mapv_into(|v| v.exp());
        let saved = y.clone();
        self.graph().op("softmax", y, &[self], move |mut g, _| {
            // dx = y * (g - <g, y>) per lane
            Zip::from(g.lanes_mut(Axis(axis))).and(saved.lanes(Axis(axis))).for_each(|mut gl, yl| {
                let dot: T = gl.iter().zip(yl.iter()).map(|(&a, &b)| a * b).sum();
                Zip::from(&mut gl).and(&yl).for_each(|g, &y| *g = y * (*g - dot));
            });
            vec![Some(g)]
        })
    }

    /// `log_softmax(x)` along `axis`.
    pub fn log_softmax(&self, axis: usize) -> Var<T> {
        check_axis("log_softmax", self.shape(), axis);
        let y = log_softmax_arr(self.value(), axis);
        let saved = y.clone();
        self.graph().op("log_softmax", y, &[self], move |mut g, _| {
            // dx = g - softmax * sum(g) per lane
            Zip::from(g.lanes_mut(Axis(axis))).and(saved.lanes(Axis(axis))).for_each(|mut gl, yl| {
                let s: T = gl.sum();
                Zip::from(&mut gl).and(&yl).for_each(|g, &y| *g -= y.exp() * s);
            });
            vec![Some(g)]
        })
    }

    /// `log sum_i e^{x_i}` along `axis` (keepdim or not).
    pub fn logsumexp(&self, axis: usize, keepdim: bool) -> Var<T> {
        check_axis("logsumexp", self.shape(), axis);
        let x = self.value();
        let lse = x.map_axis(Axis(axis), |lane| {
            let m = lane.fold(T::neg_infinity(), |a, &v| a.max(v));
            let m = if m.is_finite() { m } else { T::zero() };
            m + lane.iter().map(|&v| (v - m).exp()).sum::<T>().ln()
        });
        let lse_keep = lse.clone().insert_axis(Axis(axis));
        let y = if keepdim { lse_keep.clone() } else { lse };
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
