//! The f32-against-f64 comparison of the routes' tests: run a case's forward, input
//! gradient, transposed forward and weight gradient in both, with a route on and off.

use super::*;

/// [`run_n`] in f64, then in f32 with `set(true)` and `set(false)` (each followed by
/// `reset()`), each compared by [`outputs_close`] with its bound times `factor`.
pub(super) fn f32_in_both_settings(
    c: &Case,
    set: impl Fn(bool),
    reset: impl Fn(),
    factor: f64,
    label: &str,
) -> Result<(), TestCaseError> {
    use autograd::Graph;
    let inputs = conv_inputs(c, false);
    let want = {
        let g = Graph::<f64>::new();
        let v: Vec<_> = inputs.iter().map(|a| g.param(a.clone())).collect();
        run_n(&g, &v, c)
    };
    let ck = (c.cin.max(c.cout) * c.k.iter().product::<usize>()) as f64;
    for on in [true, false] {
        set(on);
        let g = Graph::<f32>::new();
        let v: Vec<_> = inputs.iter().map(|a| g.param(a.mapv(|x| x as f32))).collect();
        let got = run_n(&g, &v, c);
        reset();
        outputs_close(&got, &want, ck, factor, &format!("{label} {on}"))?;
    }
    Ok(())
}

/// The forward, the input gradient of `sum(y * y) / 2` (upstream gradient y), and the
/// transposed convolution of `y` with the same weight (stride 1, so any padding fits).
pub(super) fn run_n<T: autograd::Float>(
    g: &autograd::Graph<T>,
    v: &[autograd::Var<T>],
    c: &Case,
) -> Vec<autograd::ndarray::ArrayD<T>> {
    let y = if c.size.len() == 2 {
        crate::conv2d(&v[0], &v[1], v.get(2), a2(&c.stride), a2(&c.pad), a2(&c.dil))
    } else {
        crate::conv3d(&v[0], &v[1], v.get(2), a3(&c.stride), a3(&c.pad), a3(&c.dil))
    };
    let grads = y.backward_with(y.value().clone());
    let dx = grads.get(&v[0]).expect("x gradient").clone();
    let dw = grads.get(&v[1]).expect("w gradient").clone();
    // [cout, cin, k..] is a transposed convolution's [in, out, k..] from cout to cin channels
    let yc = g.constant(y.value().clone());
    let one = vec![1; c.size.len()];
    let zero = vec![0; c.size.len()];
    let t = if c.size.len() == 2 {
        crate::conv_transpose2d(&yc, &v[1], None, a2(&one), a2(&zero), a2(&zero), a2(&c.dil))
    } else {
        crate::conv_transpose3d(&yc, &v[1], None, a3(&one), a3(&zero), a3(&zero), a3(&c.dil))
    };
    vec![y.value().clone(), dx, t.value().clone(), dw]
}

/// The outputs of [`run_n`] in f32 against f64. A forward value sums at most `ck`
/// products of values below 1 in magnitude, hence the bound; the input gradient and the
/// transposed forward sum products of weights (below 1) and values of `y`, so their bound
/// scales with the largest `|y|` (where above 1); a weight-gradient value sums over every
/// position, so its bound is relative to the largest.
pub(super) fn outputs_close(
    got: &[autograd::ndarray::ArrayD<f32>],
    want: &[autograd::ndarray::ArrayD<f64>],
    ck: f64,
    factor: f64,
    label: &str,
) -> Result<(), TestCaseError> {
    let names = ["forward", "input gradient", "transposed forward", "weight gradient"];
    let largest = |a: &autograd::ndarray::ArrayD<f64>| a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let y_scale = largest(&want[0]).max(1.0);
    for (what, (a, b)) in names.iter().zip(got.iter().zip(want)) {
        prop_assert_eq!(a.shape(), b.shape());
        let eps = match *what {
            "weight gradient" => factor * 1e-6 * (1.0 + largest(b)),
            "forward" => factor * 1e-6 * (ck + 1.0),
            _ => factor * 1e-6 * (ck + 1.0) * y_scale,
        };
        for (x, y) in a.iter().zip(b.iter()) {
            prop_assert!(approx::abs_diff_eq!(*x as f64, *y, epsilon = eps), "{}: {} {} vs {}", label, what, x, y);
        }
    }
    Ok(())
}

/// Wider cases than the gradchecks: up to 29 output channels and 70 positions a row.
pub(super) fn wide_case(n: usize) -> impl Strategy<Value = Case> {
    (case(n), 1usize..=29, 1usize..=8, prop::collection::vec(3usize..=12, n), 20usize..=70).prop_map(
        |(mut c, cout, cin, mut size, last)| {
            c.cout = cout;
            c.cin = cin;
            *size.last_mut().expect("n > 0") = last;
            c.size = size;
            c
        },
    )
}
