//! Finite-difference gradchecks of batch norm (train and eval, 2-D and 3-D maps),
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
