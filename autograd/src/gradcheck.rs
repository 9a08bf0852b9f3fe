//! Finite-difference gradient checking, the project's proof that a backward is right.
//!
//! The function under test may return any shape: it is projected to a scalar
//! `L = sum(y * r)` with a fixed random `r`, so every output element is exercised. The
//! analytic gradient of `L` (backprop) is compared with the central difference
//! `(L(x + eps e_i) - L(x - eps e_i)) / 2 eps` for every element `i` of every input, or for
//! a seeded random subset of at most `max_elements` per input.

use std::fmt;

use ndarray::{ArrayD, IxDyn};
use rand::seq::index::sample;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{Graph, Var};

/// Settings of [`gradcheck`].
#[derive(Clone, Debug)]
pub struct GradcheckConfig {
    /// Central-difference step.
    pub eps: f64,
    /// An element passes when `|analytic - numeric| <= atol + rtol * |numeric|`.
    pub atol: f64,
    /// Relative part of the tolerance.
    pub rtol: f64,
    /// Check at most this many elements per input (a seeded random subset); `None`: all.
    pub max_elements: Option<usize>,
    /// Seed of the projection `r` and of the element subset.
    pub seed: u64,
}

impl Default for GradcheckConfig {
    fn default() -> Self {
        GradcheckConfig { eps: 1e-6, atol: 1e-7, rtol: 1e-5, max_elements: None, seed: 0 }
    }
}

/// The element with the largest excess over its tolerance.
#[derive(Clone, Debug)]
pub struct ElementError {
    /// Which input (position in the `inputs` slice).
    pub input: usize,
    /// Multi-index of the element in that input.
    pub index: Vec<usize>,
    /// Backprop value.
    pub analytic: f64,
    /// Central-difference value.
    pub numeric: f64,
    /// `|analytic - numeric|`.
    pub error: f64,
    /// The tolerance for this element.
    pub allowed: f64,
}

/// Outcome of [`gradcheck`].
#[derive(Clone, Debug)]
pub struct GradcheckReport {
    /// Elements compared.
    pub checked: usize,
    /// Elements outside their tolerance.
    pub failures: usize,
    /// The worst element (largest error / allowed), if any element was checked.
    pub worst: Option<ElementError>,
}

impl GradcheckReport {
    /// True when every checked element was within tolerance.
    pub fn passed(&self) -> bool {
        self.failures == 0
    }
}

impl fmt::Display for GradcheckReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} of {} elements outside tolerance", self.failures, self.checked)?;
        if let Some(w) = &self.worst {
            write!(
                f,
                "; worst: input {} at {:?}: analytic {:.10e}, numeric {:.10e}, |diff| {:.3e} (allowed {:.3e})",
                w.input, w.index, w.analytic, w.numeric, w.error, w.allowed
            )?;
        }
        Ok(())
    }
}

fn projected(f: &impl Fn(&Graph<f64>, &[Var<f64>]) -> Var<f64>, inputs: &[ArrayD<f64>], r: &ArrayD<f64>) -> f64 {
    let g = Graph::inference();
    let vars: Vec<_> = inputs.iter().map(|x| g.constant(x.clone())).collect();
    let y = f(&g, &vars);
    assert_eq!(y.shape(), r.shape(), "gradcheck: output shape changed under perturbation");
    y.value().iter().zip(r.iter()).map(|(a, b)| a * b).sum()
}

/// Checks the gradient of `f` with respect to every input by central differences in f64.
///
/// `f` builds its output from the input `Var`s on the given graph; anything that is not
/// differentiated (labels, masks, attributes) is captured by the closure.
pub fn gradcheck(
    f: impl Fn(&Graph<f64>, &[Var<f64>]) -> Var<f64>,
    inputs: &[ArrayD<f64>],
    cfg: &GradcheckConfig,
) -> GradcheckReport {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let g = Graph::new();
    let vars: Vec<_> = inputs.iter().map(|x| g.param(x.clone())).collect();
    let y = f(&g, &vars);
    let r = ArrayD::from_shape_fn(y.value().raw_dim(), |_| rng.random_range(-1.0..1.0));
    let analytic: Vec<ArrayD<f64>> = if y.requires_grad() {
        let grads = y.backward_with(r.clone());
        vars.iter().map(|v| grads.get_or_zeros(v)).collect()
    } else {
        inputs.iter().map(|x| ArrayD::zeros(x.raw_dim())).collect()
    };
    drop((y, vars, g));

    let mut report = GradcheckReport { checked: 0, failures: 0, worst: None };
    let mut worst_ratio = -1.0;
    let mut work: Vec<ArrayD<f64>> = inputs.to_vec();
    for (which, x) in inputs.iter().enumerate() {
        let n = x.len();
        let picks: Vec<usize> = match cfg.max_elements {
            Some(m) if m < n => {
                let mut p = sample(&mut rng, n, m).into_vec();
                p.sort_unstable();
                p
            }
            _ => (0..n).collect(),
        };
        let shape = x.shape().to_vec();
        for flat in picks {
            let index = unravel(flat, &shape);
            let orig = x[IxDyn(&index)];
            work[which][IxDyn(&index)] = orig + cfg.eps;
            let plus = projected(&f, &work, &r);
            work[which][IxDyn(&index)] = orig - cfg.eps;
            let minus = projected(&f, &work, &r);
            work[which][IxDyn(&index)] = orig;
            let numeric = (plus - minus) / (2.0 * cfg.eps);
            let a = analytic[which][IxDyn(&index)];
            let error = (a - numeric).abs();
            let allowed = cfg.atol + cfg.rtol * numeric.abs();
            report.checked += 1;
            // written negated so that a NaN error fails
            #[allow(clippy::neg_cmp_op_on_partial_ord)]
            if !(error <= allowed) {
                report.failures += 1;
            }
            let ratio = if error.is_nan() { f64::INFINITY } else { error / allowed };
            if ratio > worst_ratio {
                worst_ratio = ratio;
                report.worst = Some(ElementError { input: which, index, analytic: a, numeric, error, allowed });
            }
        }
    }
    report
}

/// Row-major multi-index of a flat position.
pub fn unravel(mut flat: usize, shape: &[usize]) -> Vec<usize> {
    let mut idx = vec![0; shape.len()];
    for (i, &s) in shape.iter().enumerate().rev() {
        idx[i] = flat % s;
        flat /= s;
    }
    idx
}
