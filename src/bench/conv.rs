//! The `conv` suite: forward plus input and weight gradients of the convolutions that
//! dominate training, in f32 (sizes as in GwcNet's 3-D aggregation and 2-D features, a
//! strided and a 1x1 2-D convolution, PCW-Net's dilated full-resolution refinement); and
//! the 3-D forward alone, by Winograd (the default), by the direct tile kernel, and by the
//! general GEMM; and the 3-D forward with its input or its weight gradient alone (rates
//! count the direct convolution's multiply-adds throughout).

use std::rc::Rc;

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Graph, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{measure, Measurement};

fn random(shape: &[usize], seed: u64) -> Rc<ArrayD<f32>> {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    Rc::new(ArrayD::from_shape_fn(IxDyn(shape), |_| r.random_range(-1.0f32..1.0)))
}

/// Which gradients a workload computes after its forward.
#[derive(Clone, Copy, PartialEq)]
enum Grads {
    Both,
    /// The input's alone (`w` a constant).
    Input,
    /// The weight's alone (`x` a constant).
    Weight,
}

/// Times `y = f(x, w)` and the gradients of `<y, dy>` with respect to x and w.
fn fwd_bwd(
    name: &str,
    xs: &[usize],
    ws: &[usize],
    f: impl Fn(&Var<f32>, &Var<f32>) -> Var<f32>,
) -> Option<Measurement> {
    fwd_grads(name, xs, ws, Grads::Both, f)
}

/// Times `y = f(x, w)` and the gradients `grads` asks for: the forward with one pass of the
/// backward, to tell the input gradient's cost from the weight gradient's.
fn fwd_grads(
    name: &str,
    xs: &[usize],
    ws: &[usize],
    grads: Grads,
    f: impl Fn(&Var<f32>, &Var<f32>) -> Var<f32>,
) -> Option<Measurement> {
    if !super::wanted(name) {
        return None;
    }
    let (x, w) = (random(xs, 1), random(ws, 2));
    let probe = Graph::<f32>::inference();
    let out = f(&probe.constant_shared(x.clone()), &probe.constant_shared(w.clone()));
    let dy = random(out.shape(), 3);
    // the forward and each gradient cost one GEMM pass of this size
    let macs: usize = out.len() * ws[1..].iter().product::<usize>();
    let macs = if name.contains("transpose") { x.len() * ws[1..].iter().product::<usize>() } else { macs };
    let passes = if grads == Grads::Both { 3.0 } else { 2.0 };
    measure(name, Some(passes * 2.0 * macs as f64), || {
        let g = Graph::new();
        let leaf = |v: &Rc<ArrayD<f32>>, param: bool| {
            if param {
                g.param_shared(v.clone())
            } else {
                g.constant_shared(v.clone())
            }
        };
        let (xv, wv) = (leaf(&x, grads != Grads::Weight), leaf(&w, grads != Grads::Input));
        let y = f(&xv, &wv);
        let got = y.backward_with((*dy).clone());
        std::hint::black_box((got.get(&xv).is_some(), got.get(&wv).is_some()));
    })
}

/// Times the forward `conv3d` of the official aggregation (`[1, 32, 48, 32, 64]`, 32
/// channels, 3x3x3), with Winograd and the f32 tile kernel each on or off (off needs the
/// `test-hooks` feature; without it those workloads are skipped with a notice).
fn fwd3d(name: &str, winograd: bool, kernel: bool) -> Option<Measurement> {
    if !super::wanted(name) {
        return None;
    }
    let (xs, ws) = ([1, 32, 48, 32, 64], [32, 32, 3, 3, 3]);
    let (x, w) = (random(&xs, 1), random(&ws, 2));
    let macs = xs.iter().product::<usize>() * ws[1..].iter().product::<usize>();
    let run = || {
        measure(name, Some(2.0 * macs as f64), || {
            let g = Graph::<f32>::inference();
            let y =
                ops::conv3d(&g.constant_shared(x.clone()), &g.constant_shared(w.clone()), None, [1; 3], [1; 3], [1; 3]);
            std::hint::black_box(y.len());
        })
    };
    if winograd && kernel {
        return run();
    }
    #[cfg(feature = "test-hooks")]
    {
        let knobs = ops::conv::knobs::Knobs { winograd, tile_kernel: kernel, ..Default::default() };
        ops::conv::knobs::with(knobs, run)
    }
    #[cfg(not(feature = "test-hooks"))]
    {
        eprintln!("{name}: skipped (Winograd or the tile kernel off needs `--features test-hooks`)");
        None
    }
}

/// Times the forward `conv2d` (3x3, stride 1, padding = dilation) of PCW-Net's full-resolution
/// refinement at 128x256: `[1, cin, 128, 256]` to `cout` channels.
fn fwd2d(name: &str, cin: usize, cout: usize, dil: usize) -> Option<Measurement> {
    if !super::wanted(name) {
        return None;
    }
    let (xs, ws) = ([1, cin, 128, 256], [cout, cin, 3, 3]);
    let (x, w) = (random(&xs, 1), random(&ws, 2));
    let macs = 128 * 256 * ws.iter().product::<usize>();
    measure(name, Some(2.0 * macs as f64), || {
        let g = Graph::<f32>::inference();
        let y =
            ops::conv2d(&g.constant_shared(x.clone()), &g.constant_shared(w.clone()), None, [1; 2], [dil; 2], [dil; 2]);
        std::hint::black_box(y.len());
    })
}

/// A 3x3x3 convolution of stride 1 and padding 1.
fn conv3x3x3(x: &Var<f32>, w: &Var<f32>) -> Var<f32> {
    ops::conv3d(x, w, None, [1; 3], [1; 3], [1; 3])
}

pub fn suite() -> Vec<Measurement> {
    [
        fwd3d("conv3d_fwd", true, true),
        fwd3d("conv3d_fwd_direct", false, true),
        fwd3d("conv3d_fwd_gemm", false, false),
        fwd_bwd("conv3d_fwd_bwd", &[1, 32, 16, 32, 64], &[32, 32, 3, 3, 3], |x, w| {
            ops::conv3d(x, w, None, [1; 3], [1; 3], [1; 3])
        }),
        // the same passes apart, at the official aggregation's full size and at the
        // hourglasses' 1/8 (64 channels at 24x16x32) and 1/16 (128 channels at 12x8x16)
        fwd_grads("conv3d_agg_fwd_dx", &[1, 32, 48, 32, 64], &[32, 32, 3, 3, 3], Grads::Input, conv3x3x3),
        fwd_grads("conv3d_agg_fwd_dw", &[1, 32, 48, 32, 64], &[32, 32, 3, 3, 3], Grads::Weight, conv3x3x3),
        fwd_grads("conv3d_hg64_fwd_dx", &[1, 64, 24, 16, 32], &[64, 64, 3, 3, 3], Grads::Input, conv3x3x3),
        fwd_grads("conv3d_hg64_fwd_dw", &[1, 64, 24, 16, 32], &[64, 64, 3, 3, 3], Grads::Weight, conv3x3x3),
        fwd_grads("conv3d_hg128_fwd_dx", &[1, 128, 12, 8, 16], &[128, 128, 3, 3, 3], Grads::Input, conv3x3x3),
        fwd_grads("conv3d_hg128_fwd_dw", &[1, 128, 12, 8, 16], &[128, 128, 3, 3, 3], Grads::Weight, conv3x3x3),
        fwd_bwd("conv2d_fwd_bwd", &[2, 32, 64, 128], &[32, 32, 3, 3], |x, w| {
            ops::conv2d(x, w, None, [1; 2], [1; 2], [1; 2])
        }),
        fwd_bwd("conv_transpose3d_fwd_bwd", &[1, 64, 24, 16, 32], &[64, 32, 3, 3, 3], |x, w| {
            ops::conv_transpose3d(x, w, None, [2; 3], [1; 3], [1; 3], [1; 3])
        }),
        // the phase kernels' other cases: a strided 3x3 (feature downsampling) and a 1x1
        // (PSMNet's last feature convolution), both on the dot kernel's weight gradient
        fwd_bwd("conv2d_s2_fwd_bwd", &[1, 32, 128, 256], &[64, 32, 3, 3], |x, w| {
            ops::conv2d(x, w, None, [2; 2], [1; 2], [1; 2])
        }),
        fwd_bwd("conv2d_1x1_fwd_bwd", &[1, 128, 64, 128], &[32, 128, 1, 1], |x, w| {
            ops::conv2d(x, w, None, [1; 2], [0; 2], [1; 2])
        }),
        // the training head's confidence (maxdisp 192 -> 48 channels at full resolution, one
        // per stage) and SpixelNet's full-resolution level (16 channels)
        fwd_bwd("conv2d_conf_fwd_bwd", &[1, 192, 128, 256], &[48, 192, 3, 3], |x, w| {
            ops::conv2d(x, w, None, [1; 2], [1; 2], [1; 2])
        }),
        fwd_bwd("conv2d_spixel_fwd_bwd", &[1, 16, 128, 256], &[16, 16, 3, 3], |x, w| {
            ops::conv2d(x, w, None, [1; 2], [1; 2], [1; 2])
        }),
        // GwcNet's feature extraction at 1/4 of 128x256 (layer2, layer3; layer4 dilated)
        fwd_bwd("conv2d_feat64_fwd_bwd", &[1, 64, 32, 64], &[64, 64, 3, 3], |x, w| {
            ops::conv2d(x, w, None, [1; 2], [1; 2], [1; 2])
        }),
        fwd_bwd("conv2d_feat128_fwd_bwd", &[1, 128, 32, 64], &[128, 128, 3, 3], |x, w| {
            ops::conv2d(x, w, None, [1; 2], [1; 2], [1; 2])
        }),
        fwd_bwd("conv2d_feat128_dil2_fwd_bwd", &[1, 128, 32, 64], &[128, 128, 3, 3], |x, w| {
            ops::conv2d(x, w, None, [1; 2], [2; 2], [2; 2])
        }),
        // PCW-Net's refinement: full resolution, dilations 1 to 16
        fwd2d("conv2d_refine_fwd", 146, 128, 1),
        fwd2d("conv2d_refine_dil4_fwd", 128, 128, 4),
        fwd2d("conv2d_refine_dil16_fwd", 96, 64, 16),
        fwd_bwd("conv2d_refine_dil2_fwd_bwd", &[1, 128, 128, 256], &[128, 128, 3, 3], |x, w| {
            ops::conv2d(x, w, None, [1; 2], [2; 2], [2; 2])
        }),
    ]
    .into_iter()
    .flatten()
    .collect()
}
