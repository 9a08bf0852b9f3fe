//! Array layout helpers shared by the shape ops and broadcasting (one module below both,
//! so that neither imports the other's).

use ndarray::{ArrayD, IxDyn};

use crate::Float;

/// Reshape an array (any layout) to `shape`, copying only when it is not contiguous.
pub(crate) fn reshaped<T: Float>(op: &str, a: ArrayD<T>, shape: &[usize]) -> ArrayD<T> {
    let n: usize = shape.iter().product();
    assert_eq!(n, a.len(), "{op}: cannot reshape {:?} into {shape:?}", a.shape());
    let a = if a.is_standard_layout() { a } else { a.as_standard_layout().into_owned() };
    a.into_shape_with_order(IxDyn(shape)).expect("standard layout")
}

/// The elements of `a` in row-major order: borrowed when `a` is already contiguous in that
/// order, else one copy. The copy goes through ndarray's folding iterator, which walks the
/// innermost axis as a plain loop; `iter().collect()` would step (and clone the index of)
/// every element, which costs several times as much on the strided gradients that
/// permutes and broadcasts hand back.
pub fn standard_slice<T: Copy>(a: &ArrayD<T>) -> std::borrow::Cow<'_, [T]> {
    match a.as_slice() {
        Some(s) => std::borrow::Cow::Borrowed(s),
        None => {
            let mut v = Vec::with_capacity(a.len());
            a.iter().for_each(|&x| v.push(x));
            std::borrow::Cow::Owned(v)
        }
    }
}
