//! Finite-difference gradchecks of the elementwise ops: unary maps and broadcasting
//! arithmetic, on random shapes, with contiguous and strided inputs.

mod common;

use common::*;
use proptest::prelude::*;

/// Derives a shape that broadcasts against `s`: some axes set to 1, some leading axes dropped.
fn broadcast_partner(s: &[usize], ones: u8, drop: usize) -> Vec<usize> {
    let mut b: Vec<usize> = s.iter().enumerate().map(|(i, &d)| if ones >> i & 1 == 1 { 1 } else { d }).collect();
    let drop = drop.min(b.len() - 1);
    b.drain(..drop);
    b
}

macro_rules! unary_case {
    ($name:ident, $data:expr, $f:expr) => {
        proptest! {
            #![proptest_config(ProptestConfig::with_cases(16))]
            #[test]
            fn $name(s in shape(4, 4), seed in any::<u64>(), strided in any::<bool>()) {
                let data: autograd::ndarray::ArrayD<f64> = $data(seed, &s);
                assert_grad(|_, v| $f(&logical(&v[0], strided)), &[storage(&data, strided)]);
            }
        }
    };
}

unary_case!(neg, rand_arr, |x: &autograd::Var<f64>| x.neg());
unary_case!(exp, rand_arr, |x: &autograd::Var<f64>| x.exp());
unary_case!(log, |s, sh: &[usize]| rand_range(s, sh, 0.2, 3.0), |x: &autograd::Var<f64>| x.log());
unary_case!(sqrt, |s, sh: &[usize]| rand_range(s, sh, 0.2, 3.0), |x: &autograd::Var<f64>| x.sqrt());
unary_case!(abs, |s, sh: &[usize]| away_from(s, sh, &[0.0], 0.05, 2.0), |x: &autograd::Var<f64>| x.abs());
unary_case!(relu, |s, sh: &[usize]| away_from(s, sh, &[0.0], 0.05, 2.0), |x: &autograd::Var<f64>| x.relu());
unary_case!(sigmoid, |s, sh: &[usize]| rand_arr(s, sh).mapv(|v| v * 6.0), |x: &autograd::Var<f64>| x.sigmoid());
unary_case!(tanh, |s, sh: &[usize]| rand_arr(s, sh).mapv(|v| v * 3.0), |x: &autograd::Var<f64>| x.tanh());
unary_case!(softplus, |s, sh: &[usize]| rand_arr(s, sh).mapv(|v| v * 8.0), |x: &autograd::Var<f64>| x.softplus());
unary_case!(add_scalar, rand_arr, |x: &autograd::Var<f64>| x.add_scalar(0.3));
unary_case!(mul_scalar, rand_arr, |x: &autograd::Var<f64>| x.mul_scalar(-1.7));

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    #[test]
    fn leaky_relu(s in shape(4, 4), seed in any::<u64>(), slope in 0.0f64..0.5, strided in any::<bool>()) {
        let data = away_from(seed, &s, &[0.0], 0.05, 2.0);
        assert_grad(|_, v| logical(&v[0], strided).leaky_relu(slope), &[storage(&data, strided)]);
    }

    #[test]
    fn relu6(s in shape(4, 4), seed in any::<u64>(), strided in any::<bool>()) {
        // values in (-6, 10), over both kinks (0 and 6) and kept away from them
        let data = away_from(seed, &s, &[-2.0, 4.0], 0.05, 8.0).mapv(|v| v + 2.0);
        assert_grad(|_, v| logical(&v[0], strided).relu6(), &[storage(&data, strided)]);
    }

    #[test]
    fn mish(s in shape(4, 4), seed in any::<u64>(), scale in 1.0f64..30.0) {
        // out to past the softplus threshold (20), where the op switches branches; the
        // switch itself is a kink of the derivative's derivative only
        let data = away_from(seed, &s, &[20.0, -20.0], 0.05, scale);
        assert_grad(|_, v| v[0].mish(), &[data]);
    }

    #[test]
    fn powf(s in shape(4, 4), seed in any::<u64>(), p in -2.0f64..3.0) {
        let data = rand_range(seed, &s, 0.3, 2.0);
        assert_grad(|_, v| v[0].powf(p), &[data]);
    }

    #[test]
    fn clamp(s in shape(4, 4), seed in any::<u64>(), lo in -0.8f64..0.0, width in 0.2f64..1.0) {
        let hi = lo + width;
        let data = away_from(seed, &s, &[lo, hi], 0.03, 1.5);
        assert_grad(|_, v| v[0].clamp(lo, hi), &[data]);
    }

    #[test]
    fn add_sub_mul_broadcast(s in shape(4, 4), ones in any::<u8>(), drop in 0usize..3, seed in any::<u64>(),
                             swap in any::<bool>(), strided in any::<bool>()) {
        let t = broadcast_partner(&s, ones, drop);
        let (sa, sb) = if swap { (t.clone(), s.clone()) } else { (s.clone(), t.clone()) };
        let a = rand_arr(seed, &sa);
        let b = rand_arr(seed ^ 1, &sb);
        let inputs = [storage(&a, strided), b];
        assert_grad(|_, v| logical(&v[0], strided).add(&v[1]), &inputs);
        assert_grad(|_, v| logical(&v[0], strided).sub(&v[1]), &inputs);
        assert_grad(|_, v| logical(&v[0], strided).mul(&v[1]), &inputs);
    }

    #[test]
    fn div_broadcast(s in shape(4, 4), ones in any::<u8>(), drop in 0usize..3, seed in any::<u64>(), swap in any::<bool>()) {
        let t = broadcast_partner(&s, ones, drop);
        let (sa, sb) = if swap { (t.clone(), s.clone()) } else { (s.clone(), t.clone()) };
        let a = rand_arr(seed, &sa);
        // denominators in +-[0.5, 1.5]
        let b = rand_arr(seed ^ 1, &sb).mapv(|v| v.signum() * (0.5 + v.abs()));
        assert_grad(|_, v| v[0].div(&v[1]), &[a, b]);
    }

    /// `into_add` is `add` bit for bit: in place (the buffer reused) on a graph that records
    /// nothing when the value is its own; a new array, the holder's value untouched, when
    /// something else holds it or it is strided; the recorded sum, gradients and all, on a
    /// recording graph.
    /// Sizes on both sides of the parallel split, strided operands on either side.
    #[test]
    fn into_add_is_add(r in 1usize..4, c in 1usize..40_000, seed in any::<u64>(), sa in any::<bool>(), sb in any::<bool>()) {
        let s = [r, c];
        let (a, b) = (rand_arr(seed, &s), rand_arr(seed ^ 1, &s));
        let want = &a + &b;
        let g = autograd::Graph::<f64>::inference();
        let operand = |x: &autograd::ndarray::ArrayD<f64>, strided: bool| logical(&g.constant(storage(x, strided)), strided);
        // an intermediate only the sum consumes
        let x = operand(&a, sa).mul_scalar(1.0);
        let (at, standard, y) = (x.value().as_ptr(), x.value().is_standard_layout(), operand(&b, sb));
        let z = x.into_add(&y);
        prop_assert_eq!(z.value(), &want);
        // (a strided intermediate is summed into a new array of standard layout)
        prop_assert_eq!(z.value().as_ptr() == at, standard, "summed in place");
        // held elsewhere too
        let x = operand(&a, sa);
        let keep = x.clone();
        let z = x.into_add(&y);
        prop_assert_eq!(z.value(), &want);
        prop_assert_eq!(keep.value(), &a);
        // recorded
        let rec = autograd::Graph::<f64>::new();
        let (xp, yp) = (rec.param(a.clone()), rec.param(b.clone()));
        let z = xp.clone().into_add(&yp);
        prop_assert_eq!(z.value(), &want);
        let grads = z.sum_all().backward();
        prop_assert!(grads.get(&xp).is_some_and(|d| d.iter().all(|&v| v == 1.0)));
        prop_assert!(grads.get(&yp).is_some_and(|d| d.iter().all(|&v| v == 1.0)));
    }

    /// `into_relu6` is `relu6`: clamped in place when the value is its own (f32, both sides
    /// of the parallel split, values past 0 and 6 and at them), a new array when something
    /// else holds it, the recorded op with its gradient on a recording graph.
    #[test]
    fn into_relu6_is_relu6(c in 1usize..70_000, seed in any::<u64>()) {
        let a = rand_arr(seed, &[c]).mapv(|v| (v * 9.0 - 1.5) as f32);
        let mut a = a;
        a[0] = 0.0;
        a[c / 2] = 6.0;
        let g = autograd::Graph::<f32>::inference();
        let want = g.constant(a.clone()).relu6().value().clone();
        let x = g.constant(a.clone()).mul_scalar(1.0);
        let at = x.value().as_ptr();
        let y = x.into_relu6();
        prop_assert_eq!(y.value(), &want);
        prop_assert_eq!(y.value().as_ptr(), at, "clamped in place");
        let x = g.constant(a.clone());
        let keep = x.clone();
        let y = x.into_relu6();
        prop_assert_eq!(y.value(), &want);
        prop_assert_eq!(keep.value(), &a);
        let rec = autograd::Graph::<f32>::new();
        let xp = rec.param(a.clone());
        let y = xp.clone().into_relu6();
        prop_assert_eq!(y.value(), &want);
        let d = y.sum_all().backward().get(&xp).unwrap().clone();
        let inside = |v: f32| if v > 0.0 && v < 6.0 { 1.0 } else { 0.0 };
        prop_assert!(d.iter().zip(a.iter()).all(|(&d, &v)| d == inside(v)), "gradient 1 strictly inside (0, 6)");
    }

    /// A value used several times accumulates its gradient contributions.
    #[test]
    fn reuse_accumulates(s in shape(3, 4), seed in any::<u64>()) {
        let a = rand_arr(seed, &s);
        assert_grad(|_, v| v[0].mul(&v[0]).add(&v[0].exp()).mul(&v[0].sigmoid()), &[a]);
    }

    /// The operators are their methods: `3 (1 - x) + 0.5` equals `x * -3 + 3.5` bit for bit
    /// here (the same ops), and a mixed expression with scalars on both sides gradchecks.
    #[test]
    fn operators_read_like_the_equation(s in shape(3, 4), seed in any::<u64>()) {
        let g = autograd::Graph::<f64>::new();
        let x = g.param(rand_arr(seed, &s));
        let sigma = 3.0 * (1.0 - &x) + 0.5;
        let by_methods = x.neg().add_scalar(1.0).mul_scalar(3.0).add_scalar(0.5);
        prop_assert_eq!(sigma.value(), by_methods.value());
        let a = rand_arr(seed ^ 1, &s);
        let b = rand_arr(seed ^ 2, &s);
        assert_grad(|_, v| {
            let (x, y) = (&v[0], &v[1]);
            (2.0 / (x * x + 1.0) - y / 4.0 + (-x) * (y - 0.5) + (x.clone() - y.clone()) * 1.5).sum_all()
        }, &[a, b]);
    }
}

/// Mish's one-exponential form (`x n / (n + 2)`, `n = e^x (e^x + 2)`) against its
/// definition `x tanh(softplus20(x))` and the derivative PyTorch's autograd takes through
/// it: f64 to 1e-14 relative, f32 to a few ulps, from deep underflow to past the
/// softplus threshold and at the special values (f32 flushes below e^-87.3, values
/// under 1e-34).
#[test]
fn mish_equals_its_definition_in_f32_and_f64() {
    use autograd::ndarray::{Array1, IxDyn};
    let sp = |x: f64| if x > 20.0 { x } else { x.exp().ln_1p() };
    let value = |x: f64| x * sp(x).tanh();
    let grad = |x: f64| {
        let (t, dsp) = (sp(x).tanh(), if x > 20.0 { 1.0 } else { 1.0 / (1.0 + (-x).exp()) });
        t + x * (1.0 - t * t) * dsp
    };
    let mut xs: Vec<f64> = (-12_000..=12_000).map(|i| i as f64 / 100.0).collect();
    xs.extend([0.0, -0.0, 1e-30, -1e-30, 20.0, 20.000_001, 19.999_999, 1e30, -1e30]);
    let run = |xs: &[f64], f32_path: bool| -> (Vec<f64>, Vec<f64>) {
        if f32_path {
            let g = autograd::Graph::<f32>::new();
            let x = g.param(Array1::from_iter(xs.iter().map(|&v| v as f32)).into_dyn());
            let y = x.mish();
            let d = y.sum_all().backward().get(&x).unwrap().clone();
            (y.value().iter().map(|&v| v as f64).collect(), d.iter().map(|&v| v as f64).collect())
        } else {
            let g = autograd::Graph::<f64>::new();
            let x = g.param(Array1::from(xs.to_vec()).into_shape_with_order(IxDyn(&[xs.len()])).unwrap());
            let y = x.mish();
            let d = y.sum_all().backward().get(&x).unwrap().clone();
            (y.value().iter().copied().collect(), d.iter().copied().collect())
        }
    };
    for (f32_path, rel, abs) in [(false, 1e-14, 1e-300), (true, 6e-7, 1e-34)] {
        let (ys, ds) = run(&xs, f32_path);
        for ((&x, &y), &d) in xs.iter().zip(&ys).zip(&ds) {
            // the f32 path sees x rounded to f32
            let x = if f32_path { x as f32 as f64 } else { x };
            let (want, want_d) = (value(x), grad(x));
            assert!((y - want).abs() <= rel * want.abs() + abs, "mish({x}) = {y}, want {want} (f32: {f32_path})");
            // the derivative is a sum of two terms of order 1 with a zero near -1.19:
            // its error is relative to the terms, not to the sum
            assert!(
                (d - want_d).abs() <= rel * 4.0 * want_d.abs().max(1.0) + abs,
                "mish'({x}) = {d}, want {want_d} (f32: {f32_path})"
            );
        }
    }
    let (y, _) = run(&[f64::NAN], false);
    assert!(y[0].is_nan(), "NaN in, NaN out");
    let (y, _) = run(&[f64::NAN], true);
    assert!(y[0].is_nan(), "NaN in, NaN out (f32)");
}
