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

/// A disparity map `[b, 1, h, w]` whose sampling points `x - d` keep at least 0.1 from every
/// integer (the warp's floor and its mask change only there), reaching past both borders.
fn warp_disp(seed: u64, b: usize, h: usize, w: usize) -> ArrayD<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    ArrayD::from_shape_fn(IxDyn(&[b, 1, h, w]), |_| {
        rng.random_range(-2..=w as i64 + 1) as f64 + rng.random_range(0.1..0.9)
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn warp_x(b in 1usize..=2, c in 1usize..=3, h in 1usize..=3, w in 1usize..=7, seed in any::<u64>()) {
        let inputs = [rand_arr(seed, &[b, c, h, w]), warp_disp(seed ^ 1, b, h, w)];
        assert_grad(|_, v| ops::warp_x(&v[0], &v[1]), &inputs);
    }

    #[test]
    fn corr_window(b in 1usize..=2, c in 1usize..=3, h in 1usize..=3, w in 1usize..=7, radius in 0usize..=8,
                   seed in any::<u64>()) {
        let inputs = [rand_arr(seed, &[b, c, h, w]), rand_arr(seed ^ 1, &[b, c, h, w])];
        assert_grad(|_, v| ops::corr_window(&v[0], &v[1], radius), &inputs);
    }

    /// The interlaced volume with a matching network of a depth-spanning 3-D convolution,
    /// train-mode batch norm (its statistics per call) and tanh.
    #[test]
    fn interlaced_volume(b in 1usize..=2, c in 1usize..=2, h in 1usize..=3, w in 2usize..=6, nd in 1usize..=6,
                         seed in any::<u64>()) {
        // train-mode batch norm wants two values behind each call, the last on width W - nd + 1
        let nd = nd.min(if b * h > 1 { w } else { w - 1 });
        let inputs = [
            rand_arr(seed, &[b, c, h, w]),
            rand_arr(seed ^ 1, &[b, c, h, w]),
            rand_arr(seed ^ 2, &[1, 1, 2 * c, 3, 3]),
            rand_range(seed ^ 3, &[1], 0.5, 1.5),
            rand_arr(seed ^ 4, &[1]),
        ];
        assert_grad(
            |_, v| {
                let (mut rm, mut rv) = (ArrayD::zeros(IxDyn(&[1])), ArrayD::ones(IxDyn(&[1])));
                ops::interlaced_volume(&v[0], &v[1], nd, |pair| {
                    let y = ops::conv3d(&pair.unsqueeze(1), &v[2], None, [2 * c, 1, 1], [0, 1, 1], [1; 3]).squeeze(2);
                    ops::batch_norm(&y, Some(&v[3]), Some(&v[4]), &mut rm, &mut rv, true, 0.1, 1e-5).tanh()
                })
                .unwrap()
            },
            &inputs,
        );
    }
}

#[test]
fn interlaced_volume_refuses_a_width_below_its_disparities() {
    let g = autograd::Graph::<f64>::new();
    let x = g.constant(ArrayD::zeros(IxDyn(&[1, 2, 3, 4])));
    let err = ops::interlaced_volume(&x, &x, 5, |p| p.narrow(1, 0, 1)).unwrap_err();
    assert!(err.contains("at least 5") && err.contains("got 4"), "{err}");
    // the matching network runs once per disparity, d = 0, 1, .. in that order, on the
    // width cropped to W - d
    let mut widths = Vec::new();
    let v = ops::interlaced_volume(&x, &x, 3, |p| {
        widths.push(p.shape()[3]);
        p.narrow(1, 0, 1)
    })
    .unwrap();
    assert_eq!(widths, [4, 3, 2]);
    assert_eq!(v.shape(), [1, 3, 3, 4]);
}
