//! Finite-difference gradchecks of the shape ops, reductions, matmul and the softmax
//! family, on random shapes and attributes.

mod common;

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{concat, stack};
use common::*;
use proptest::prelude::*;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A random non-empty subset of `0..n`.
fn axes_subset(seed: u64, n: usize) -> Vec<usize> {
    let mut r = rng(seed);
    let mut a: Vec<usize> = (0..n).filter(|_| r.random_bool(0.5)).collect();
    if a.is_empty() {
        a.push(r.random_range(0..n));
    }
    a
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    #[test]
    fn sum_mean_max(s in shape(4, 4), seed in any::<u64>(), keep in any::<bool>(), strided in any::<bool>()) {
        let axes = axes_subset(seed, s.len());
        let x = storage(&rand_arr(seed, &s), strided);
        assert_grad(|_, v| logical(&v[0], strided).sum_axes(&axes, keep), std::slice::from_ref(&x));
        assert_grad(|_, v| logical(&v[0], strided).mean_axes(&axes, keep), std::slice::from_ref(&x));
        assert_grad(|_, v| logical(&v[0], strided).max_axes(&axes, keep), std::slice::from_ref(&x));
        assert_grad(|_, v| logical(&v[0], strided).sum_all().add(&v[0].mean_all()), std::slice::from_ref(&x));
    }

    #[test]
    fn reshape_permute_transpose(s in shape(4, 4), seed in any::<u64>()) {
        let x = rand_arr(seed, &s);
        let n: usize = s.iter().product();
        let mut perm: Vec<usize> = (0..s.len()).collect();
        perm.shuffle(&mut rng(seed));
        assert_grad(|_, v| v[0].reshape(&[n]).mul(&v[0].reshape(&[n])), std::slice::from_ref(&x));
        assert_grad(|_, v| v[0].permute(&perm).exp(), std::slice::from_ref(&x));
        // reshape of a non-contiguous value must reorder correctly
        assert_grad(|_, v| v[0].permute(&perm).reshape(&[n, 1]).sigmoid(), std::slice::from_ref(&x));
        if s.len() >= 2 {
            assert_grad(|_, v| v[0].transpose(0, s.len() - 1).tanh(), std::slice::from_ref(&x));
        }
    }

    #[test]
    fn expand_squeeze_unsqueeze(s in shape(3, 4), seed in any::<u64>(), ones in any::<u8>(), lead in 0usize..3) {
        let small: Vec<usize> = s.iter().enumerate().map(|(i, &d)| if ones >> i & 1 == 1 { 1 } else { d }).collect();
        let mut big = vec![2; lead];
        big.extend(&s);
        let x = rand_arr(seed, &small);
        assert_grad(|_, v| v[0].expand(&big).sigmoid(), std::slice::from_ref(&x));
        let ax = (seed as usize) % (small.len() + 1);
        assert_grad(|_, v| v[0].unsqueeze(ax).exp().squeeze(ax), std::slice::from_ref(&x));
    }

    #[test]
    fn narrow_pad(s in shape(4, 5), seed in any::<u64>(), strided in any::<bool>()) {
        let mut r = rng(seed);
        let axis = r.random_range(0..s.len());
        let start = r.random_range(0..s[axis]);
        let len = r.random_range(1..=s[axis] - start);
        let pads: Vec<(usize, usize)> = s.iter().map(|_| (r.random_range(0..3), r.random_range(0..3))).collect();
        let value = r.random_range(-1.0..1.0);
        let x = storage(&rand_arr(seed, &s), strided);
        assert_grad(|_, v| logical(&v[0], strided).narrow(axis, start, len).exp(), std::slice::from_ref(&x));
        assert_grad(|_, v| logical(&v[0], strided).pad(&pads, value).sigmoid(), std::slice::from_ref(&x));
    }

    #[test]
    fn concat_stack(s in shape(3, 4), seed in any::<u64>(), extra in 1usize..4) {
        let axis = (seed as usize) % s.len();
        let mut s2 = s.clone();
        s2[axis] = extra;
        let a = rand_arr(seed, &s);
        let b = rand_arr(seed ^ 3, &s2);
        let c = rand_arr(seed ^ 5, &s);
        assert_grad(|_, v| concat(&[&v[0], &v[1], &v[0]], axis).sigmoid(), &[a.clone(), b]);
        let new_axis = (seed as usize / 7) % (s.len() + 1);
        assert_grad(|_, v| stack(&[&v[0], &v[1]], new_axis).exp(), &[a, c]);
    }

    #[test]
    fn index_select_gather(s in shape(3, 4), seed in any::<u64>(), count in 1usize..6) {
        let mut r = rng(seed);
        let axis = r.random_range(0..s.len());
        let idx: Vec<usize> = (0..count).map(|_| r.random_range(0..s[axis])).collect();
        let x = rand_arr(seed, &s);
        assert_grad(|_, v| v[0].index_select(axis, &idx).sigmoid(), std::slice::from_ref(&x));
        let mut ishape: Vec<usize> = s.iter().map(|&d| r.random_range(1..=d)).collect();
        ishape[axis] = count;
        let index = ArrayD::from_shape_fn(IxDyn(&ishape), |_| r.random_range(0..s[axis]));
        assert_grad(|_, v| v[0].gather(axis, &index).exp(), &[x]);
    }

    #[test]
    fn matmul_batched(m in 1usize..5, k in 1usize..5, n in 1usize..5, batch in shape(2, 3), seed in any::<u64>(),
                      bcast in 0u8..3, ta in any::<bool>()) {
        let mut sa = batch.clone();
        sa.extend([m, k]);
        let mut sb = match bcast { 0 => batch.clone(), 1 => vec![], _ => vec![1; batch.len()] };
        sb.extend([k, n]);
        let a = rand_arr(seed, &sa);
        let b = rand_arr(seed ^ 9, &sb);
        if ta {
            // the left operand arrives transposed (a strided view)
            let r = sa.len();
            let at = a.view().swapped_axes_owned(r);
            assert_grad(|_, v| v[0].transpose(r - 2, r - 1).matmul(&v[1]), &[at, b]);
        } else {
            assert_grad(|_, v| v[0].matmul(&v[1]), &[a, b]);
        }
    }

    #[test]
    fn norm2_axis(s in shape(4, 4), seed in any::<u64>(), keep in any::<bool>(), strided in any::<bool>()) {
        let axis = (seed as usize) % s.len();
        let x = storage(&rand_arr(seed, &s), strided);
        assert_grad(|_, v| logical(&v[0], strided).norm2_axis(axis, keep), std::slice::from_ref(&x));
    }

    #[test]
    fn softmax_family(s in shape(4, 5), seed in any::<u64>(), keep in any::<bool>(), strided in any::<bool>()) {
        let axis = (seed as usize) % s.len();
        let x = storage(&rand_arr(seed, &s).mapv(|v| v * 4.0), strided);
        assert_grad(|_, v| logical(&v[0], strided).softmax(axis), std::slice::from_ref(&x));
        assert_grad(|_, v| logical(&v[0], strided).log_softmax(axis), std::slice::from_ref(&x));
        assert_grad(|_, v| logical(&v[0], strided).logsumexp(axis, keep), std::slice::from_ref(&x));
    }
}

trait SwapLastTwo {
    fn swapped_axes_owned(self, rank: usize) -> ArrayD<f64>;
}

impl SwapLastTwo for autograd::ndarray::ArrayViewD<'_, f64> {
    /// The array with its last two axes swapped, stored contiguously.
    fn swapped_axes_owned(mut self, rank: usize) -> ArrayD<f64> {
        self.swap_axes(rank - 2, rank - 1);
        self.as_standard_layout().into_owned()
    }
}

#[test]
fn reductions_take_strided_upstream_gradients() {
    // the gradient reaching sum/max/norm2 comes through a permute, so it is strided
    let x = rand_arr(3, &[3, 4, 5]);
    assert_grad(|_, v| v[0].sum_axes(&[1], false).permute(&[1, 0]).exp(), std::slice::from_ref(&x));
    assert_grad(|_, v| v[0].max_axes(&[2], true).permute(&[2, 1, 0]).sigmoid(), std::slice::from_ref(&x));
    assert_grad(|_, v| v[0].norm2_axis(0, false).permute(&[1, 0]).tanh(), std::slice::from_ref(&x));
    assert_grad(|_, v| v[0].add(&v[0].narrow(0, 0, 1)).permute(&[2, 0, 1]).exp(), std::slice::from_ref(&x));
}

#[test]
fn norm2_of_a_zero_vector_has_zero_gradient() {
    let g = autograd::Graph::<f64>::new();
    let x = g.param(ArrayD::zeros(IxDyn(&[2, 3])));
    let grads = x.norm2_axis(1, false).sum_all().backward();
    assert!(grads.get(&x).unwrap().iter().all(|&v| v == 0.0));
}
