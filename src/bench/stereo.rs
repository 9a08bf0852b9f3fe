//! The `stereo` suite: the fused stereo and training-head kernels at the network's sizes,
//! forward plus backward, in f32.

use std::rc::Rc;

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Graph, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{measure, Measurement};

fn random(shape: &[usize], seed: u64, lo: f32, hi: f32) -> Rc<ArrayD<f32>> {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    Rc::new(ArrayD::from_shape_fn(IxDyn(shape), |_| r.random_range(lo..hi)))
}

/// Times `f` on fresh leaves and the backward of `<f(..), dy>` (or of the scalar).
fn fwd_bwd(
    name: &str,
    inputs: &[Rc<ArrayD<f32>>],
    f: impl Fn(&Graph<f32>, &[Var<f32>]) -> Var<f32>,
) -> Option<Measurement> {
    if !super::wanted(name) {
        return None;
    }
    let probe = Graph::<f32>::inference();
    let leaves: Vec<_> = inputs.iter().map(|x| probe.constant_shared(x.clone())).collect();
    let shape = f(&probe, &leaves).shape().to_vec();
    let dy = random(&shape, 99, -1.0, 1.0);
    measure(name, None, || {
        let g = Graph::new();
        let vs: Vec<_> = inputs.iter().map(|x| g.param_shared(x.clone())).collect();
        let y = f(&g, &vs);
        let grads = if y.len() == 1 { y.backward() } else { y.backward_with((*dy).clone()) };
        std::hint::black_box(grads.len());
    })
}

pub fn suite() -> Vec<Measurement> {
    let (h, w, d) = (128, 256, 192);
    let labels_q = random(&[1, 9, h, w], 7, 0.0, 1.0);
    let labels = ops::spixel_labels(&labels_q, 16);
    let dgt = random(&[1, h, w], 8, 0.5, 180.0);
    let mask = losses::valid_mask(&dgt, d);
    let segments = (h / 16) * (w / 16);
    [
        fwd_bwd(
            "gwc_volume_fwd_bwd",
            &[random(&[1, 320, 32, 64], 1, -1.0, 1.0), random(&[1, 320, 32, 64], 2, -1.0, 1.0)],
            |_, v| ops::gwc_volume(&v[0], &v[1], 48, 40),
        ),
        fwd_bwd("topk_regression_fwd_bwd", &[random(&[1, d, h, w], 3, -4.0, 4.0)], |_, v| {
            ops::topk_regression(&v[0], 6)
        }),
        fwd_bwd("trilinear_fwd_bwd", &[random(&[1, 1, 48, 32, 64], 4, -1.0, 1.0)], |_, v| {
            ops::interpolate_trilinear(&v[0], [d, h, w], false)
        }),
        fwd_bwd("sce_fwd_bwd", &[random(&[1, d, h, w], 5, -4.0, 4.0), random(&[1, h, w], 6, 0.01, 0.99)], |g, v| {
            let prob = v[0].softmax(1);
            let sigma = v[1].mul_scalar(-3.0).add_scalar(3.5);
            let gt = ops::laplace_gt(&g.constant((*dgt).clone()), &sigma, d);
            losses::superpixel_ce(&prob, &gt, &mask, &labels, segments)
        }),
    ]
    .into_iter()
    .flatten()
    .collect()
}
