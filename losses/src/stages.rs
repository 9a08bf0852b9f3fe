//! The stage weights: a multi-stage term sums its stages with the network's own weights
//! (`StereoOutputs::weights`), so that the head serves any network.

use autograd::{Float, Var};

/// `sum_i weights[i] terms[i]`, summed in stage order.
pub(crate) fn weighted_sum<T: Float>(terms: Vec<Var<T>>, weights: &[f64]) -> Var<T> {
    assert!(
        !terms.is_empty() && terms.len() == weights.len(),
        "stage-weighted sum: {} stages but {} weights",
        terms.len(),
        weights.len()
    );
    let mut it = terms.into_iter().zip(weights).map(|(t, &w)| t.mul_scalar(T::from_f64(w)));
    let first = it.next().expect("at least one stage");
    it.fold(first, |a, t| a.add(&t))
}
