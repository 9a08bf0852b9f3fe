//! NumPy broadcasting: the common shape of two operands, and the reduction of a gradient
//! back to an operand's shape.

use ndarray::{ArrayD, Axis};

use crate::Float;

/// The broadcast shape of `a` and `b` (NumPy rules: align trailing axes; size 1 stretches).
/// Panics naming `op` and both shapes when they are incompatible.
pub fn broadcast_shape(op: &str, a: &[usize], b: &[usize]) -> Vec<usize> {
    let n = a.len().max(b.len());
    (0..n)
        .map(|i| {
            let da = if i + a.len() >= n { a[i + a.len() - n] } else { 1 };
            let db = if i + b.len() >= n { b[i + b.len() - n] } else { 1 };
            match (da, db) {
                (x, y) if x == y => x,
                (1, y) => y,
                (x, 1) => x,
                _ => panic!("{op}: shapes {a:?} and {b:?} do not broadcast"),
            }
        })
        .collect()
}

/// Sums `g` over the axes that broadcasting stretched, giving an array of `shape`.
pub fn sum_to_shape<T: Float>(g: ArrayD<T>, shape: &[usize]) -> ArrayD<T> {
    if g.shape() == shape {
        return g;
    }
    let lead = g.ndim() - shape.len();
    let mut r = g;
    for _ in 0..lead {
        r = r.sum_axis(Axis(0));
    }
    for (i, &s) in shape.iter().enumerate() {
        if s == 1 && r.shape()[i] != 1 {
            r = r.sum_axis(Axis(i)).insert_axis(Axis(i));
        }
    }
    debug_assert_eq!(r.shape(), shape);
    crate::layout::reshaped("broadcast", r, shape)
}
