//! Every fused op of the training head against its reference built from tape ops alone
//! (`f` and `f_reference`): values and gradients agree in f64 to a relative 1e-10, over
//! random shapes that cross the fused kernels' pixel blocks (256 for top-k, 512 for the
//! Laplace ground truth, and past 1024), with empty masks, single-pixel superpixels and
//! ties in top-k.

mod common;

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Graph, Var};
use common::*;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

type Op<'a> = dyn Fn(&[Var<f64>]) -> Var<f64> + 'a;

/// `|got - want| <= 1e-10 max(max|want|, 1e-3)` for every element. The floor is for
/// results that are small by cancellation: the inputs and upstream weights here are O(1),
/// so a gradient that is a difference of O(1) terms carries an absolute rounding error of
/// about 1e-15 in either implementation, which a bound relative to its own size alone
/// calls a mismatch (a one-pixel image pools its own features back: the gradient to its
/// association map peaked at 8e-6 there, the two implementations 6e-15 apart; see
/// [`spixel_poolfeat_of_one_pixel`]).
fn close(what: &str, got: &ArrayD<f64>, want: &ArrayD<f64>) -> Result<(), TestCaseError> {
    prop_assert_eq!(got.shape(), want.shape(), "{}: shapes", what);
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-3);
    let worst = got.iter().zip(want).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    prop_assert!(worst <= 1e-10 * scale, "{}: max |diff| {:e} against max |value| {:e}", what, worst, scale);
    Ok(())
}

/// Runs `fused` and `reference` on the same inputs, contracts each output with one fixed
/// random weight (so every output element carries its own upstream gradient), and compares
/// the outputs and the gradients of every input.
fn same(fused: &Op<'_>, reference: &Op<'_>, inputs: &[ArrayD<f64>], seed: u64) -> Result<(), TestCaseError> {
    let run = |f: &Op<'_>| {
        let g = Graph::<f64>::new();
        let vs: Vec<Var<f64>> = inputs.iter().map(|x| g.param(x.clone())).collect();
        let y = f(&vs);
        let w = g.constant(rand_arr(seed ^ 0xabc, y.shape()));
        let grads = (&y * &w).sum_all().backward();
        (y.value().clone(), vs.iter().map(|v| grads.get_or_zeros(v)).collect::<Vec<_>>())
    };
    let (yf, gf) = run(fused);
    let (yr, gr) = run(reference);
    close("value", &yf, &yr)?;
    for (i, (a, b)) in gf.iter().zip(&gr).enumerate() {
        close(&format!("gradient of input {i}"), a, b)?;
    }
    Ok(())
}

/// A 0/1 mask `[b, h, w]`: all valid, all invalid, or random.
fn mask(seed: u64, shape: &[usize], kind: u8) -> ArrayD<f64> {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    ArrayD::from_shape_fn(IxDyn(shape), |_| match kind % 3 {
        0 => 1.0,
        1 => 0.0,
        _ => f64::from(r.random_bool(0.7)),
    })
}

/// Labels `[b, n..]` in `0..segments`, drawn from a few segments so that some hold a single
/// element and some none.
fn labels(seed: u64, shape: &[usize], segments: usize) -> ArrayD<i64> {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let lone = r.random_range(0..segments);
    let mut first = true;
    ArrayD::from_shape_fn(IxDyn(shape), |_| {
        if std::mem::take(&mut first) {
            return lone as i64; // a segment of one element
        }
        let l = r.random_range(0..segments.div_ceil(2));
        (if segments > 1 && l == lone { (l + 1) % segments } else { l }) as i64
    })
}

/// `[b, d, h, w]` probabilities (softmax over d of random logits).
fn probs(seed: u64, shape: &[usize]) -> ArrayD<f64> {
    Graph::<f64>::inference().constant(rand_range(seed, shape, -3.0, 3.0)).softmax(1).value().clone()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    #[test]
    fn laplace_gt(b in 1usize..=2, h in 1usize..=24, w in 1usize..=60, d in 2usize..=7, seed in any::<u64>()) {
        let mut dgt = rand_range(seed, &[b, h, w], 0.0, d as f64);
        dgt[[0, 0, 0]] = 0.0;
        let sigma = rand_range(seed ^ 1, &[b, h, w], 0.5, 3.5);
        same(&|v| ops::laplace_gt(&v[0], &v[1], d), &|v| ops::laplace::laplace_gt_reference(&v[0], &v[1], d),
             &[dgt, sigma], seed)?;
    }

    #[test]
    fn disparity_regression(b in 1usize..=2, h in 1usize..=24, w in 1usize..=60, d in 1usize..=7, seed in any::<u64>()) {
        same(&|v| ops::disparity_regression(&v[0]), &|v| ops::regression::disparity_regression_reference(&v[0]),
             &[probs(seed, &[b, d, h, w])], seed)?;
    }

    /// Logits on a coarse grid of values, so equal logits (ties) are common.
    #[test]
    fn topk_regression(b in 1usize..=2, h in 1usize..=24, w in 1usize..=60, d in 1usize..=8, k in 1usize..=8,
                       seed in any::<u64>()) {
        let k = k.min(d);
        let cost = rand_range(seed, &[b, d, h, w], -2.0, 2.0).mapv(|v| (v * 2.0).round() / 2.0);
        same(&|v| ops::topk_regression(&v[0], k), &|v| ops::regression::topk_regression_reference(&v[0], k),
             &[cost], seed)?;
    }

    /// Sizes that are not whole cells (the rest is ignored) and grids of one cell.
    #[test]
    fn spixel_poolfeat(b in 1usize..=2, c in 1usize..=3, cell in 1usize..=4, gh in 1usize..=5, gw in 1usize..=6,
                       extra in 0usize..3, seed in any::<u64>()) {
        let (h, w) = (gh * cell + extra.min(cell - 1), gw * cell + extra.min(cell - 1));
        let feat = rand_arr(seed, &[b, c, h, w]);
        let q = probs(seed ^ 1, &[b, 9, h, w]);
        same(&|v| ops::spixel_poolfeat(&v[0], &v[1], cell),
             &|v| ops::superpixel::spixel_poolfeat_reference(&v[0], &v[1], cell), &[feat, q], seed)?;
    }

    #[test]
    fn spixel_upfeat(b in 1usize..=2, c in 1usize..=3, cell in 1usize..=4, gh in 1usize..=5, gw in 1usize..=6,
                     seed in any::<u64>()) {
        let cf = rand_arr(seed, &[b, c, gh, gw]);
        let q = probs(seed ^ 1, &[b, 9, gh * cell, gw * cell]);
        same(&|v| ops::spixel_upfeat(&v[0], &v[1], cell),
             &|v| ops::superpixel::spixel_upfeat_reference(&v[0], &v[1], cell), &[cf, q], seed)?;
    }

    #[test]
    fn scatter_mean(b in 1usize..=2, c in 1usize..=3, n in 1usize..=1100, segments in 1usize..=40, seed in any::<u64>()) {
        let l = labels(seed, &[b, n], segments);
        same(&|v| ops::scatter_mean(&v[0], &l, segments),
             &|v| ops::superpixel::scatter_mean_reference(&v[0], &l, segments), &[rand_arr(seed, &[b, c, n])], seed)?;
    }

    /// Differences around the kink at |x| = 1 (never on it), all-invalid and partial masks.
    #[test]
    fn smooth_l1(b in 1usize..=2, h in 1usize..=24, w in 1usize..=60, kind in any::<u8>(), seed in any::<u64>()) {
        let pred = away_from(seed, &[b, h, w], &[-1.0, 0.0, 1.0], 1e-3, 2.5);
        let m = mask(seed ^ 2, &[b, h, w], kind);
        same(&|v| losses::smooth_l1(&v[0], &v[1], &m), &|v| losses::smooth_l1_reference(&v[0], &v[1], &m),
             &[pred, ArrayD::zeros(IxDyn(&[b, h, w]))], seed)?;
    }

    #[test]
    fn pixel_ce(b in 1usize..=2, d in 1usize..=6, h in 1usize..=16, w in 1usize..=40, kind in any::<u8>(), seed in any::<u64>()) {
        let m = mask(seed ^ 2, &[b, h, w], kind);
        same(&|v| losses::pixel_ce(&v[0], &v[1], &m), &|v| losses::pixel_ce_reference(&v[0], &v[1], &m),
             &[probs(seed, &[b, d, h, w]), probs(seed ^ 1, &[b, d, h, w])], seed)?;
    }

    #[test]
    fn superpixel_ce(b in 1usize..=2, d in 1usize..=6, h in 1usize..=16, w in 1usize..=40, segments in 1usize..=24,
                     kind in any::<u8>(), seed in any::<u64>()) {
        let m = mask(seed ^ 2, &[b, h, w], kind);
        let l = labels(seed ^ 3, &[b, h, w], segments);
        same(&|v| losses::superpixel_ce(&v[0], &v[1], &m, &l, segments),
             &|v| losses::superpixel_ce_reference(&v[0], &v[1], &m, &l, segments),
             &[probs(seed, &[b, d, h, w]), probs(seed ^ 1, &[b, d, h, w])], seed)?;
    }

    /// The worked example's term (tape ops only) against finite differences.
    #[test]
    fn smoothness_gradcheck(b in 1usize..=2, c in 1usize..=3, h in 1usize..=6, w in 1usize..=7, seed in any::<u64>()) {
        let disp = rand_range(seed, &[b, h, w], 0.5, 4.0);
        let image = rand_arr(seed ^ 1, &[b, c, h, w]);
        assert_grad(|_, v| losses::edge_aware_smoothness(&v[0], &v[1]), &[disp, image]);
    }
}

/// The smoothness term's value by its definition, computed by hand on a small case.
#[test]
fn smoothness_matches_its_definition() {
    let (b, c, h, w) = (2, 3, 4, 5);
    let disp = rand_range(5, &[b, h, w], 0.5, 4.0);
    let image = rand_arr(6, &[b, c, h, w]);
    let g = Graph::<f64>::inference();
    let got = losses::edge_aware_smoothness(&g.constant(disp.clone()), &g.constant(image.clone())).item();
    let (mut sx, mut sy) = (0.0, 0.0);
    for bi in 0..b {
        let mean: f64 = (0..h).flat_map(|y| (0..w).map(move |x| (y, x))).map(|(y, x)| disp[[bi, y, x]]).sum::<f64>()
            / (h * w) as f64;
        let ds = |y: usize, x: usize| disp[[bi, y, x]] / (mean + 1e-7);
        let di = |y0: usize, x0: usize, y1: usize, x1: usize| {
            (0..c).map(|ch| (image[[bi, ch, y1, x1]] - image[[bi, ch, y0, x0]]).abs()).sum::<f64>() / c as f64
        };
        for y in 0..h {
            for x in 0..w {
                if x + 1 < w {
                    sx += (ds(y, x + 1) - ds(y, x)).abs() * (-di(y, x, y, x + 1)).exp();
                }
                if y + 1 < h {
                    sy += (ds(y + 1, x) - ds(y, x)).abs() * (-di(y, x, y + 1, x)).exp();
                }
            }
        }
    }
    let want = sx / (b * h * (w - 1)) as f64 + sy / (b * (h - 1) * w) as f64;
    approx::assert_relative_eq!(got, want, max_relative = 1e-12);
}

/// The case that showed the need for [`close`]'s floor: a 1x1 image, one superpixel, three
/// channels, whose gradient to the association map nearly cancels.
#[test]
fn spixel_poolfeat_of_one_pixel() {
    let seed = 1810742537701333305;
    let feat = rand_arr(seed, &[1, 3, 1, 1]);
    let q = probs(seed ^ 1, &[1, 9, 1, 1]);
    same(
        &|v| ops::spixel_poolfeat(&v[0], &v[1], 1),
        &|v| ops::superpixel::spixel_poolfeat_reference(&v[0], &v[1], 1),
        &[feat, q],
        seed,
    )
    .unwrap();
}
