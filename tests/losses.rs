//! Finite-difference gradchecks of every training-head loss and of the total (Eq. 8) with
//! each switch, over random B, D, H, W, cell sizes and masks, including masks that leave
//! superpixels and whole images without a valid pixel.

mod common;

use autograd::ndarray::{ArrayD, Axis, IxDyn};
use autograd::{Graph, Var};
use common::*;
use losses::HeadConfig;
use models::StereoOutputs;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A 0/1 mask of `[b, h, w]` with validity probability `p`; image `empty` (if < b) has none.
fn mask(seed: u64, b: usize, h: usize, w: usize, p: f64, empty: usize) -> ArrayD<f64> {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    ArrayD::from_shape_fn(IxDyn(&[b, h, w]), |i| if i[0] != empty && r.random_bool(p) { 1.0 } else { 0.0 })
}

/// Association logits `[b, 9, h, w]` whose argmax leads every other channel by > 1, so a
/// finite-difference step never changes the superpixel labels.
fn q_logits(seed: u64, b: usize, h: usize, w: usize) -> ArrayD<f64> {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let mut q = rand_arr(seed, &[b, 9, h, w]);
    for bi in 0..b {
        for y in 0..h {
            for x in 0..w {
                q[[bi, r.random_range(0..9), y, x]] += 2.5;
            }
        }
    }
    q
}

fn labels_of(q: &ArrayD<f64>, cell: usize) -> ArrayD<i64> {
    let g = Graph::<f64>::inference();
    ops::spixel_labels(g.constant(q.clone()).softmax(1).value(), cell)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(20))]

    #[test]
    fn smooth_l1(b in 1usize..=2, h in 1usize..=4, w in 1usize..=4, p in 0.0f64..1.0, seed in any::<u64>()) {
        let target = rand_range(seed, &[b, h, w], 0.0, 5.0);
        // differences kept away from the kinks at +-1
        let diff = away_from(seed ^ 1, &[b, h, w], &[-1.0, 1.0], 0.05, 3.0);
        let m = mask(seed ^ 2, b, h, w, p, usize::MAX);
        assert_grad(|_, v| losses::smooth_l1(&v[0], &v[1], &m), &[&target + &diff, target]);
    }

    #[test]
    fn pixel_ce(b in 1usize..=2, d in 1usize..=6, h in 1usize..=3, w in 1usize..=3, p in 0.0f64..1.0, empty in 0usize..3, seed in any::<u64>()) {
        let m = mask(seed ^ 2, b, h, w, p, empty);
        let inputs = [rand_arr(seed, &[b, d, h, w]), rand_arr(seed ^ 1, &[b, d, h, w])];
        assert_grad(|_, v| losses::pixel_ce(&v[0].softmax(1), &v[1].softmax(1), &m), &inputs);
    }

    #[test]
    fn superpixel_ce(b in 1usize..=2, d in 1usize..=6, cell in 1usize..=3, gh in 1usize..=3, gw in 1usize..=3,
                     p in 0.0f64..1.0, empty in 0usize..3, seed in any::<u64>()) {
        let (h, w) = (gh * cell, gw * cell);
        let m = mask(seed ^ 2, b, h, w, p, empty);
        let labels = labels_of(&q_logits(seed ^ 3, b, h, w), cell);
        let inputs = [rand_arr(seed, &[b, d, h, w]), rand_arr(seed ^ 1, &[b, d, h, w])];
        let segs = gh * gw;
        assert_grad(|_, v| losses::superpixel_ce(&v[0].softmax(1), &v[1].softmax(1), &m, &labels, segs), &inputs);
    }

    #[test]
    fn conf_nll(b in 1usize..=2, h in 1usize..=4, w in 1usize..=4, p in 0.0f64..1.0, seed in any::<u64>()) {
        let m = mask(seed ^ 2, b, h, w, p, usize::MAX);
        assert_grad(|_, v| losses::conf_nll(&v[0], &m), &[rand_range(seed, &[b, h, w], 0.05, 0.95)]);
    }

    #[test]
    fn conf_nll_from_logits(b in 1usize..=2, h in 1usize..=4, w in 1usize..=4, p in 0.0f64..1.0, seed in any::<u64>()) {
        let m = mask(seed ^ 2, b, h, w, p, usize::MAX);
        let x = rand_arr(seed, &[b, h, w]).mapv(|v| v * 6.0);
        assert_grad(|_, v| losses::conf_nll_logits(&v[0], &m), std::slice::from_ref(&x));
        // the same value as the probability form
        let g = Graph::<f64>::inference();
        let xv = g.constant(x);
        let (a, c) = (losses::conf_nll_logits(&xv, &m).item(), losses::conf_nll(&xv.sigmoid(), &m).item());
        prop_assert!(approx::relative_eq!(a, c, epsilon = 1e-12, max_relative = 1e-12), "{} vs {}", a, c);
    }

    #[test]
    fn recon_loss(b in 1usize..=2, c in 1usize..=3, cell in 1usize..=3, gh in 1usize..=3, gw in 1usize..=3,
                  p in 0.0f64..1.0, empty in 0usize..3, l2 in any::<bool>(), weight in 0.0f64..5.0, seed in any::<u64>()) {
        let (h, w) = (gh * cell, gw * cell);
        let m = mask(seed ^ 2, b, h, w, p, empty);
        let norm = if l2 { losses::FeatureNorm::L2 } else { losses::FeatureNorm::L1 };
        let inputs = [rand_arr(seed, &[b, c, h, w]), rand_arr(seed ^ 1, &[b, 9, h, w])];
        assert_grad(|_, v| losses::recon_loss(&v[0], &v[1].softmax(1), &m, cell, weight, norm, models::Kernels::Fused), &inputs);
    }

    /// The whole head (Eq. 8) under every switch: gradients to the disparities, the
    /// probability logits, the confidence logits and the association logits.
    #[test]
    fn total_loss(b in 1usize..=2, d in 2usize..=6, cell in 1usize..=2, gh in 1usize..=2, gw in 1usize..=3,
                  ce in 0usize..3, recon in 0usize..3, seed in any::<u64>()) {
        let (h, w) = (gh * cell, gw * cell);
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        // ground truth with invalid (0) and out-of-range (>= d) pixels
        let dgt = ArrayD::from_shape_fn(IxDyn(&[b, h, w]), |_| match r.random_range(0..6) {
            0 => 0.0,
            1 => d as f64 + 0.5,
            _ => r.random_range(0.1..(d as f64 - 0.1)),
        });
        let mut cfg = HeadConfig { cell, ..HeadConfig::scve(d) }
            .with_switches(["sce", "pixel", "none"][ce], ["disp", "color", "none"][recon], 1.0, 0.1)
            .unwrap();
        cfg.set_weight("smoothness", 0.1).unwrap();
        let m = losses::valid_mask(&dgt, d);
        let dm = &dgt * &m;
        let mut inputs: Vec<ArrayD<f64>> = (0..4)
            .map(|i| &dm + &away_from(seed ^ (10 + i), &[b, h, w], &[-1.0, 1.0], 0.05, 2.0))
            .collect();
        inputs.extend((0..4).map(|i| rand_arr(seed ^ (20 + i), &[b, d, h, w])));
        inputs.extend((0..4).map(|i| rand_arr(seed ^ (30 + i), &[b, h, w])));
        inputs.push(q_logits(seed ^ 40, b, h, w));
        inputs.push(rand_arr(seed ^ 41, &[b, 3, h, w]));
        let f = |_: &Graph<f64>, v: &[Var<f64>]| {
            let out = StereoOutputs {
                disp: v[0..4].to_vec(),
                logits: v[4..8].to_vec(),
                weights: vec![0.5, 0.5, 0.7, 1.0],
                prob: v[4..8].iter().map(|l| l.softmax(1)).collect(),
                conf: v[8..12].iter().map(|c| c.sigmoid()).collect(),
                conf_logit: v[8..12].to_vec(),
                q: Some(v[12].softmax(1)),
                init: None,
            };
            losses::total_loss(&cfg, &out, None, &v[13], &dgt).total
        };
        assert_grad(f, &inputs);
    }
}

#[test]
fn losses_over_no_valid_pixel_are_zero_with_zero_gradient() {
    let g = Graph::<f64>::new();
    let (b, d, h, w) = (2, 4, 4, 4);
    let none = ArrayD::zeros(IxDyn(&[b, h, w]));
    let prob = g.param(rand_arr(1, &[b, d, h, w])).softmax(1);
    let gt = g.param(rand_arr(2, &[b, d, h, w])).softmax(1);
    let labels = ArrayD::zeros(IxDyn(&[b, h, w]));
    let pred = g.param(rand_arr(3, &[b, h, w]));
    let total = losses::pixel_ce(&prob, &gt, &none)
        .add(&losses::superpixel_ce(&prob, &gt, &none, &labels, 4))
        .add(&losses::smooth_l1(&pred, &g.constant(rand_arr(4, &[b, h, w])), &none));
    assert_eq!(total.item(), 0.0);
    let grads = total.backward();
    assert!(grads.get(&pred).is_none_or(|a| a.iter().all(|&v| v == 0.0)));
}

#[test]
fn superpixel_ce_pools_each_image_separately() {
    // two images with identical content: the loss equals the single-image loss
    let (d, h, w) = (5, 4, 4);
    let g = Graph::<f64>::inference();
    let one_p = rand_arr(1, &[1, d, h, w]);
    let one_g = rand_arr(2, &[1, d, h, w]);
    let m1 = mask(3, 1, h, w, 0.7, usize::MAX);
    let l1 = labels_of(&q_logits(4, 1, h, w), 2);
    let single = losses::superpixel_ce(
        &g.constant(one_p.clone()).softmax(1),
        &g.constant(one_g.clone()).softmax(1),
        &m1,
        &l1,
        4,
    );
    let cat = |a: &ArrayD<f64>| autograd::ndarray::concatenate(Axis(0), &[a.view(), a.view()]).unwrap();
    let labels2 = autograd::ndarray::concatenate(Axis(0), &[l1.view(), l1.view()]).unwrap();
    let double = losses::superpixel_ce(
        &g.constant(cat(&one_p)).softmax(1),
        &g.constant(cat(&one_g)).softmax(1),
        &cat(&m1),
        &labels2,
        4,
    );
    approx::assert_abs_diff_eq!(single.item(), double.item(), epsilon = 1e-12);
}

#[test]
fn metrics_pool_valid_pixels_and_average_images() {
    let gt = ArrayD::from_shape_vec(IxDyn(&[2, 1, 3]), vec![10.0, 0.0, 100.0, 5.0, 5.0, 5.0]).unwrap();
    let pred = ArrayD::from_shape_vec(IxDyn(&[2, 1, 3]), vec![14.0, 3.0, 101.0, 5.5, 5.0, 4.0]).unwrap();
    let m = losses::metrics(&pred, &gt, 192).unwrap();
    // valid: 10 (err 4), 100 (err 1), 5 (0.5), 5 (0), 5 (1)
    approx::assert_abs_diff_eq!(m.epe, 6.5 / 5.0, epsilon = 1e-12);
    approx::assert_abs_diff_eq!(m.bad1, 20.0, epsilon = 1e-12);
    approx::assert_abs_diff_eq!(m.bad3, 20.0, epsilon = 1e-12);
    // error 4 on gt 10 is > 3 px and > 5%
    approx::assert_abs_diff_eq!(m.d1, 20.0, epsilon = 1e-12);
    let per = losses::per_image(&pred, &gt, 192);
    let mean = losses::mean_over_images(&per).unwrap();
    approx::assert_abs_diff_eq!(mean.epe, ((5.0 / 2.0) + (1.5 / 3.0)) / 2.0, epsilon = 1e-12);
}

#[test]
fn conf_nll_from_logits_stays_finite_where_the_sigmoid_underflows() {
    let g = Graph::<f32>::new();
    let x = g.param(ArrayD::from_shape_vec(IxDyn(&[1, 1, 2]), vec![-120.0f32, 3.0]).unwrap());
    let m = ArrayD::from_shape_vec(IxDyn(&[1, 1, 2]), vec![0.0f32, 1.0]).unwrap();
    let l = losses::conf_nll_logits(&x, &m);
    let grads = l.backward();
    assert!(l.item().is_finite() && grads.get(&x).unwrap().iter().all(|v| v.is_finite()));
}

/// A refinement stage's disparity (PCW-Net's sixth output: one disparity and weight more
/// than the network has probability volumes) enters the regression term alone: the total
/// grows by its weight times its SmoothL1 and by nothing else.
#[test]
fn a_refined_disparity_enters_the_regression_term_alone() {
    let (b, d, h, w) = (1, 8, 16, 16);
    let g = Graph::<f64>::new();
    let c = |seed: u64, shape: &[usize]| g.constant(rand_arr(seed, shape));
    let logits: Vec<Var<f64>> = (0..2).map(|i| c(i, &[b, d, h, w]).mul_scalar(3.0)).collect();
    let disp: Vec<Var<f64>> = (0..3).map(|i| c(10 + i, &[b, h, w]).add_scalar(1.0).mul_scalar(3.0)).collect();
    let conf: Vec<Var<f64>> = (0..2).map(|i| c(20 + i, &[b, h, w])).collect();
    let q = g.constant(q_logits(30, b, h, w)).softmax(1);
    let left = c(31, &[b, 3, h, w]);
    let dgt = rand_arr(32, &[b, h, w]).mapv(|v| (v + 1.0) * 3.0);
    let outputs = |n: usize| StereoOutputs {
        disp: disp[..n].to_vec(),
        logits: logits.clone(),
        weights: [0.5, 1.0, 1.3][..n].to_vec(),
        prob: logits.iter().map(|l| l.softmax(1)).collect(),
        conf: conf.iter().map(|x| x.sigmoid()).collect(),
        conf_logit: conf.clone(),
        q: Some(q.clone()),
        init: None,
    };
    let cfg = HeadConfig { cell: 8, ..HeadConfig::scve(d) };
    let with = losses::total_loss(&cfg, &outputs(3), None, &left, &dgt);
    let without = losses::total_loss(&cfg, &outputs(2), None, &left, &dgt);
    let m = dgt.mapv(|v| if v > 0.0 && v < d as f64 { 1.0 } else { 0.0 });
    let dm = g.constant(&dgt * &m);
    let extra = 1.3 * losses::smooth_l1(&disp[2], &dm, &m).item();
    approx::assert_relative_eq!(with.total.item(), without.total.item() + extra, max_relative = 1e-12);
    for term in ["ce", "nll", "recon"] {
        assert_eq!(with.get(term).map(|v| v.item()), without.get(term).map(|v| v.item()), "{term}");
    }
}
