//! Elementwise binary arithmetic with NumPy broadcasting. The backward of each operand is
//! the elementwise rule summed back over the axes broadcasting stretched.

use ndarray::{ArrayD, IxDyn, Zip};

use crate::broadcast::{broadcast_shape, sum_to_shape};
use crate::{Float, Var};

/// `f(a, b)` over the broadcast shape of `a` and `b`.
fn zip_broadcast<T: Float>(op: &str, a: &ArrayD<T>, b: &ArrayD<T>, f: impl Fn(T, T) -> T + Sync) -> ArrayD<T> {
    if a.shape() == b.shape() {
        return crate::par::zip_map(a, b, f);
    }
    let shape = broadcast_shape(op, a.shape(), b.shape());
    let av = a.broadcast(IxDyn(&shape)).expect("broadcastable");
    let bv = b.broadcast(IxDyn(&shape)).expect("broadcastable");
    Zip::from(&av).and(&bv).map_collect(|&x, &y| f(x, y))
}

impl<T: Float> Var<T> {
    /// `a + b`, broadcasting.
    pub fn add(&self, other: &Var<T>) -> Var<T> {
        let y = zip_broadcast("add", self.value(), other.value(), |x, y| x + y);
        let (sa, sb) = (self.shape().to_vec(), other.shape().to_vec());
        self.graph().op("add", y, &[self, other], move |g, need| {
            let ga = need[0].then(|| sum_to_shape(g.clone(), &sa));
            let gb = need[1].then(|| sum_to_shape(g, &sb));
            vec![ga, gb]
        })
    }

    /// [`Var::add`] taking `self`: on a graph that records nothing, with `other` of the
    /// same shape, `self`'s value is overwritten in place when nothing else holds it (an
    /// intermediate result only this sum consumes: no new array, one pass over memory
    /// fewer); the same values either way, and elsewhere it is [`Var::add`]. GwcNet's
    /// basic blocks sum their residuals so.
    pub fn into_add(mut self, other: &Var<T>) -> Var<T> {
        if self.shape() != other.shape() || self.graph().is_tracing() {
            return self.add(other);
        }
        match self.unique_value_mut() {
            Some(a) => crate::par::zip_in_place(a, other.value(), |x, y| x + y),
            None => return self.add(other),
        }
        crate::profile::forward_done("add");
        self.into_constant()
    }

    /// `a - b`, broadcasting.
    pub fn sub(&self, other: &Var<T>) -> Var<T> {
        let y = zip_broadcast("sub", self.value(), other.value(), |x, y| x - y);
        let (sa, sb) = (self.shape().to_vec(), other.shape().to_vec());
        self.graph().op("sub", y, &[self, other], move |g, need| {
            let ga = need[0].then(|| sum_to_shape(g.clone(), &sa));
            let gb = need[1].then(|| sum_to_shape(g.mapv_into(|v| -v), &sb));
            vec![ga, gb]
        })
    }

    /// `a * b` elementwise, broadcasting.
    pub fn mul(&self, other: &Var<T>) -> Var<T> {
        let y = zip_broadcast("mul", self.value(), other.value(), |x, y| x * y);
        let (a, b) = (self.shared(), other.shared());
        self.graph().op("mul", y, &[self, other], move |g, need| {
            let ga = need[0].then(|| sum_to_shape(zip_broadcast("mul", &g, &b, |g, b| g * b), a.shape()));
            let gb = need[1].then(|| sum_to_shape(zip_broadcast("mul", &g, &a, |g, a| g * a), b.shape()));
            vec![ga, gb]
        })
    }

    /// `a / b` elementwise, broadcasting.
    pub fn div(&self, other: &Var<T>) -> Var<T> {
        let y = zip_broadcast("div", self.value(), other.value(), |x, y| x / y);
        let (a, b) = (self.shared(), other.shared());
        self.graph().op("div", y, &[self, other], move |g, need| {
            let ga = need[0].then(|| sum_to_shape(zip_broadcast("div", &g, &b, |g, b| g / b), a.shape()));
            let gb = need[1].then(|| {
                // d(a/b)/db = -a / b^2
                let gab = zip_broadcast("div", &g, &a, |g, a| g * a);
                sum_to_shape(zip_broadcast("div", &gab, &b, |ga, b| -ga / (b * b)), b.shape())
            });
            vec![ga, gb]
        })
    }
}
