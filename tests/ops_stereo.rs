//! Finite-difference gradchecks of the stereo and superpixel ops over random batch sizes,
//! disparity ranges, image and cell sizes, group counts and k.

mod common;

use autograd::ndarray::{ArrayD, IxDyn};
use common::*;
use proptest::prelude::*;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Logits whose values per pixel are distinct by at least 0.04, so that a perturbation of
/// 1e-6 never changes which k are the largest.
fn spaced_logits(seed: u64, b: usize, d: usize, h: usize, w: usize) -> ArrayD<f64> {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let mut x = ArrayD::zeros(IxDyn(&[b, d, h, w]));
    for bi in 0..b {
        for y in 0..h {
            for xx in 0..w {
                let mut order: Vec<usize> = (0..d).collect();
                order.shuffle(&mut r);
                for (k, &o) in order.iter().enumerate() {
                    x[[bi, k, y, xx]] = o as f64 * 0.05 + r.random_range(0.0..0.01);
                }
            }
        }
    }
    x
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn gwc_volume(b in 1usize..=2, groups in 1usize..=3, cg in 1usize..=3, h in 1usize..=3, w in 1usize..=6,
                  maxdisp in 1usize..=8, seed in any::<u64>()) {
        let c = groups * cg;
        let inputs = [rand_arr(seed, &[b, c, h, w]), rand_arr(seed ^ 1, &[b, c, h, w])];
        assert_grad(|_, v| ops::gwc_volume(&v[0], &v[1], maxdisp, groups), &inputs);
    }

    #[test]
    fn concat_volume(b in 1usize..=2, c in 1usize..=3, h in 1usize..=3, w in 1usize..=6, maxdisp in 1usize..=8, seed in any::<u64>()) {
        let inputs = [rand_arr(seed, &[b, c, h, w]), rand_arr(seed ^ 1, &[b, c, h, w])];
        assert_grad(|_, v| ops::concat_volume(&v[0], &v[1], maxdisp), &inputs);
    }

    #[test]
    fn disparity_regression(b in 1usize..=2, d in 1usize..=9, h in 1usize..=4, w in 1usize..=4, seed in any::<u64>()) {
        assert_grad(|_, v| ops::disparity_regression(&v[0].softmax(1)), &[rand_arr(seed, &[b, d, h, w])]);
    }

    #[test]
    fn topk_regression(b in 1usize..=2, d in 1usize..=12, h in 1usize..=3, w in 1usize..=4, k in 1usize..=8, seed in any::<u64>()) {
        let k = k.min(d);
        assert_grad(|_, v| ops::topk_regression(&v[0], k), &[spaced_logits(seed, b, d, h, w)]);
    }

    #[test]
    fn scatter_mean(b in 1usize..=2, c in 1usize..=3, n in 1usize..=12, segs in 1usize..=6, seed in any::<u64>()) {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        // labels drawn from a subset, so some segments stay empty
        let used = r.random_range(1..=segs);
        let labels = ArrayD::from_shape_fn(IxDyn(&[b, n]), |_| r.random_range(0..used) as i64);
        assert_grad(|_, v| ops::scatter_mean(&v[0], &labels, segs), &[rand_arr(seed, &[b, c, n])]);
    }

    #[test]
    fn spixel_poolfeat(b in 1usize..=2, c in 1usize..=2, cell in 1usize..=4, h in 1usize..=3, w in 1usize..=3,
                       extra in 0usize..=2, seed in any::<u64>()) {
        // extra rows/columns beyond whole cells are ignored, as avg_pool2d does
        let (hh, ww) = (h * cell + extra.min(cell - 1), w * cell);
        let q = rand_range(seed ^ 1, &[b, 9, hh, ww], 0.05, 1.0);
        assert_grad(|_, v| ops::spixel_poolfeat(&v[0], &v[1], cell), &[rand_arr(seed, &[b, c, hh, ww]), q]);
    }

    #[test]
    fn spixel_upfeat(b in 1usize..=2, c in 1usize..=2, cell in 1usize..=4, h in 1usize..=3, w in 1usize..=3, seed in any::<u64>()) {
        let q = rand_range(seed ^ 1, &[b, 9, h * cell, w * cell], 0.0, 1.0);
        assert_grad(|_, v| ops::spixel_upfeat(&v[0], &v[1], cell), &[rand_arr(seed, &[b, c, h, w]), q]);
    }

    #[test]
    fn laplace_gt(b in 1usize..=2, d in 1usize..=12, h in 1usize..=3, w in 1usize..=4, seed in any::<u64>()) {
        let dgt = rand_range(seed, &[b, h, w], 0.0, d as f64);
        let sigma = rand_range(seed ^ 1, &[b, h, w], 0.5, 3.5);
        assert_grad(|g, v| ops::laplace_gt(&g.constant(dgt.clone()), &v[0], d), &[sigma]);
    }
}

#[test]
fn topk_ties_rank_the_lower_disparity_first() {
    let g = autograd::Graph::<f64>::new();
    // logits 1, 3, 3, 0: k = 1 must pick disparity 1 (the lower of the two 3s)
    let x = g.constant(ArrayD::from_shape_vec(IxDyn(&[1, 4, 1, 1]), vec![1.0, 3.0, 3.0, 0.0]).unwrap());
    assert_eq!(ops::topk_regression(&x, 1).item(), 1.0);
    // k = 2 takes both 3s with equal weight
    assert_eq!(ops::topk_regression(&x, 2).item(), 1.5);
}

#[test]
fn spixel_labels_clamp_to_the_grid() {
    // 2x2 cells of 2 px; every pixel's argmax is channel 0, the top-left neighbour
    let mut q = ArrayD::<f64>::zeros(IxDyn(&[1, 9, 4, 4]));
    q.index_axis_mut(autograd::ndarray::Axis(1), 0).fill(1.0);
    let labels = ops::spixel_labels(&q, 2);
    // cell (0,0) clamps to itself; cell (1,1) points to (0,0); cell (0,1) to (0,0); (1,0) to (0,0)
    assert!(labels.iter().all(|&l| l == 0), "{labels:?}");
    // ties pick the first channel
    let flat = ArrayD::<f64>::from_elem(IxDyn(&[1, 9, 4, 4]), 0.5);
    let l = ops::spixel_labels(&flat, 2);
    assert_eq!(l[[0, 3, 3]], 0, "a tie picks channel 0: cell (1,1) + (-1,-1) = cell 0");
}
