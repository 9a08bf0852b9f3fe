//! Finite-difference gradchecks of batch norm (train and eval, 2-D and 3-D maps), of
//! batch norm fused with its ReLU (and its bit-for-bit equality with the two ops),
//! average pooling and the resampling ops (both align_corners values, up and down).

mod common;

use autograd::ndarray::{ArrayD, IxDyn};
use common::*;
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn batch_norm(batch in 1usize..=3, c in 1usize..=3, spatial in shape(3, 4), training in any::<bool>(),
                  affine in any::<bool>(), seed in any::<u64>()) {
        let mut s = vec![batch, c];
        s.extend(&spatial);
        prop_assume!(!training || s.iter().product::<usize>() / c > 1);
        let mut inputs = vec![rand_arr(seed, &s).mapv(|v| 2.0 * v + 0.5)];
        if affine {
            inputs.push(rand_arr(seed ^ 1, &[c]));
            inputs.push(rand_arr(seed ^ 2, &[c]));
        }
        let rm = rand_arr(seed ^ 3, &[c]);
        let rv = rand_range(seed ^ 4, &[c], 0.5, 2.0);
        assert_grad(|_, v| {
            let (mut m, mut var) = (rm.clone(), rv.clone());
            ops::batch_norm(&v[0], v.get(1), v.get(2), &mut m, &mut var, training, 0.1, 1e-5)
        }, &inputs);
    }

    /// Inputs whose pre-activations stay away from the ReLU's kink: alternating signs of
    /// magnitude 0.5..1 along each channel's even-length blocks keep the batch mean within
    /// 0.25 of 0 and every value at least 0.25 from it (train mode), or from the running mean
    /// 0 (eval); `|beta| < 0.05` then leaves every `|z|` above about 0.05.
    #[test]
    fn batch_norm_relu(batch in 1usize..=3, c in 1usize..=3, lead in shape(2, 3), half_w in 1usize..=2,
                       training in any::<bool>(), affine in any::<bool>(), seed in any::<u64>()) {
        let mut s = vec![batch, c];
        s.extend(&lead);
        s.push(2 * half_w);
        let mag = rand_range(seed, &s, 0.5, 1.0);
        let x = ArrayD::from_shape_fn(IxDyn(&s), |i| if i[s.len() - 1] % 2 == 0 { mag[&i] } else { -mag[&i] });
        let mut inputs = vec![x];
        if affine {
            let gamma = rand_range(seed ^ 1, &[c], 0.5, 1.5).mapv(|v| if v > 1.0 { v } else { -v - 0.5 });
            inputs.push(gamma);
            inputs.push(rand_arr(seed ^ 2, &[c]).mapv(|v| 0.05 * v));
        }
        let rm = ArrayD::zeros(IxDyn(&[c]));
        let rv = rand_range(seed ^ 4, &[c], 0.5, 2.0);
        assert_grad(|_, v| {
            let (mut m, mut var) = (rm.clone(), rv.clone());
            ops::batch_norm_relu(&v[0], v.get(1), v.get(2), &mut m, &mut var, training, 0.1, 1e-5)
        }, &inputs);
    }

    /// The fused op against `batch_norm` then `relu`, in f32 and f64: the output, every
    /// gradient and the running statistics bit for bit, on inputs with values on both sides
    /// of the kink and exactly at it (z = 0 where x equals the mean and beta is 0).
    #[test]
    fn batch_norm_relu_is_batch_norm_then_relu(batch in 1usize..=2, c in 1usize..=3, spatial in shape(3, 5),
                                                training in any::<bool>(), seed in any::<u64>()) {
        let mut s = vec![batch, c];
        s.extend(&spatial);
        prop_assume!(!training || s.iter().product::<usize>() / c > 1);
        // every fourth value 0 (the mean of a symmetric channel sits on it often)
        let x = rand_arr(seed, &s).mapv(|v| if (v * 1e3) as i64 % 4 == 0 { 0.0 } else { v });
        let gamma = rand_range(seed ^ 1, &[c], 0.5, 1.5);
        let beta = rand_arr(seed ^ 2, &[c]).mapv(|v| if v < 0.0 { 0.0 } else { 0.3 * v });
        let up = rand_arr(seed ^ 3, &s);
        bn_relu_bits::<f64>(&x, &gamma, &beta, &up, training)?;
        bn_relu_bits::<f32>(&x, &gamma, &beta, &up, training)?;
    }

    #[test]
    fn avg_pool2d(lead in shape(2, 3), h in 1usize..=9, w in 1usize..=9, kh in 1usize..=4, kw in 1usize..=4,
                  sh in 1usize..=3, sw in 1usize..=3, seed in any::<u64>()) {
        prop_assume!(kh <= h && kw <= w);
        let mut s = lead.clone();
        s.extend([h, w]);
        assert_grad(|_, v| ops::avg_pool2d(&v[0], [kh, kw], [sh, sw]), &[rand_arr(seed, &s)]);
    }

    #[test]
    fn bilinear(b in 1usize..=2, c in 1usize..=2, h in 1usize..=6, w in 1usize..=6, oh in 1usize..=9, ow in 1usize..=9,
                ac in any::<bool>(), seed in any::<u64>()) {
        let x = rand_arr(seed, &[b, c, h, w]);
        assert_grad(|_, v| ops::interpolate_bilinear(&v[0], [oh, ow], ac), &[x]);
    }

    #[test]
    fn trilinear(d in 1usize..=4, h in 1usize..=4, w in 1usize..=4, od in 1usize..=7, oh in 1usize..=7, ow in 1usize..=7,
                 ac in any::<bool>(), seed in any::<u64>(), strided in any::<bool>()) {
        let x = storage(&rand_arr(seed, &[2, 1, d, h, w]), strided);
        assert_grad(|_, v| ops::interpolate_trilinear(&logical(&v[0], strided), [od, oh, ow], ac), &[x]);
    }

    #[test]
    fn nearest(b in 1usize..=2, h in 1usize..=5, w in 1usize..=5, oh in 1usize..=11, ow in 1usize..=11, seed in any::<u64>()) {
        assert_grad(|_, v| ops::interpolate_nearest(&v[0], [oh, ow]), &[rand_arr(seed, &[b, 2, h, w])]);
    }
}

#[test]
fn batch_norm_running_statistics_follow_pytorch() {
    let g = autograd::Graph::<f64>::new();
    // one channel, values 1..=4: mean 2.5, biased var 1.25, unbiased 5/3
    let x = g.constant(ArrayD::from_shape_vec(IxDyn(&[2, 1, 2]), vec![1.0, 2.0, 3.0, 4.0]).unwrap());
    let mut rm = ArrayD::from_elem(IxDyn(&[1]), 0.0);
    let mut rv = ArrayD::from_elem(IxDyn(&[1]), 1.0);
    let y = ops::batch_norm(&x, None, None, &mut rm, &mut rv, true, 0.1, 0.0);
    approx::assert_abs_diff_eq!(rm[[0]], 0.25, epsilon = 1e-15);
    approx::assert_abs_diff_eq!(rv[[0]], 0.9 + 0.1 * 5.0 / 3.0, epsilon = 1e-15);
    let want = (1.0 - 2.5) / 1.25f64.sqrt();
    approx::assert_abs_diff_eq!(y.value()[[0, 0, 0]], want, epsilon = 1e-12);
}

#[test]
fn trilinear_edge_outputs_equal_their_sample_bit_for_bit() {
    // upsampling D by 4 with align_corners=False: bins 0/1 and D-2/D-1 read one sample
    let g = autograd::Graph::<f32>::new();
    let x = ArrayD::from_shape_fn(IxDyn(&[1, 1, 12, 3, 5]), |i| ((i[2] * 31 + i[3] * 7 + i[4]) as f32 * 0.37).sin());
    let y = ops::interpolate_trilinear(&g.constant(x), [48, 3, 5], false);
    let y = y.value();
    for h in 0..3 {
        for w in 0..5 {
            assert_eq!(y[[0, 0, 0, h, w]].to_bits(), y[[0, 0, 1, h, w]].to_bits());
            assert_eq!(y[[0, 0, 46, h, w]].to_bits(), y[[0, 0, 47, h, w]].to_bits());
        }
    }
}

/// [`batch_norm_relu_is_batch_norm_then_relu`] in `T`.
fn bn_relu_bits<T: autograd::Float>(
    x: &ArrayD<f64>,
    gamma: &ArrayD<f64>,
    beta: &ArrayD<f64>,
    up: &ArrayD<f64>,
    training: bool,
) -> Result<(), TestCaseError> {
    let t = |a: &ArrayD<f64>| a.mapv(T::from_f64);
    let c = gamma.len();
    let run = |fused: bool| {
        let g = autograd::Graph::<T>::new();
        let (xv, wv, bv) = (g.param(t(x)), g.param(t(gamma)), g.param(t(beta)));
        let mut rm = ArrayD::from_elem(IxDyn(&[c]), T::from_f64(0.1));
        let mut rv = ArrayD::from_elem(IxDyn(&[c]), T::from_f64(0.9));
        let y = if fused {
            ops::batch_norm_relu(&xv, Some(&wv), Some(&bv), &mut rm, &mut rv, training, 0.1, 1e-5)
        } else {
            ops::batch_norm(&xv, Some(&wv), Some(&bv), &mut rm, &mut rv, training, 0.1, 1e-5).relu()
        };
        let grads = (&y * &g.constant(t(up))).sum_all().backward();
        let mut out = vec![y.value().clone(), rm, rv];
        out.extend([&xv, &wv, &bv].map(|v| grads.get_or_zeros(v)));
        out
    };
    let (fused, twice) = (run(true), run(false));
    for (i, (a, b)) in fused.iter().zip(&twice).enumerate() {
        let bits = |v: &ArrayD<T>| v.iter().map(|e| e.as_f64().to_bits()).collect::<Vec<_>>();
        prop_assert_eq!(bits(a), bits(b), "{} of [y, running mean, running var, dx, dweight, dbias] differs", i);
    }
    Ok(())
}
