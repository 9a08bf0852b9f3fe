//! The `conv` suite: forward plus input and weight gradients of the convolutions that
//! dominate training, in f32 (sizes as in GwcNet's 3-D aggregation and 2-D features, a
//! strided and a 1x1 2-D convolution, PCW-Net's dilated full-resolution refinement); and
//! the 3-D forward alone, by Winograd (the default), by the direct tile kernel, and by the
//! general GEMM (rates count the direct convolution's multiply-adds throughout).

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

/// Times `y = f(x, w)` and the gradients of `<y, dy>` with respect to x and w.
fn fwd_bwd(
    name: &str,
    xs: &[usize],
    ws: &[usize],
    f: impl Fn(&Var<f32>, &Var<f32>) -> Var<f32>,
) -> Option<Measurement> {
    if !super::wanted(name) {
        return None;
    }
    let (x, w) = (random(xs, 1), random(ws, 2));
    let probe = Graph::<f32>::inference();
    let out = f(&probe.constant_shared(x.clone()), &probe.constant_shared(w.clone()));
    let dy = random(out.shape(), 3);
    // forward and backward each cost one GEMM pass of this size, backward two
    let macs: usize = out.len() * ws[1..].iter().product::<usize>();
    let macs = if name.contains("transpose") { x.len() * ws[1..].iter().product::<usize>() } else { macs };
    measure(name, Some(3.0 * 2.0 * macs as f64), || {
        let g = Graph::new();
        let (xv, wv) = (g.param_shared(x.clone()), g.param_shared(w.clone()));
        let y = f(&xv, &wv);
        let grads = y.backward_with((*dy).clone());
        std::hint::black_box((grads.get(&xv).is_some(), grads.get(&wv).is_some()));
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

pub fn suite() -> Vec<Measurement> {
    [
        fwd3d("conv3d_fwd", true, true),
        fwd3d("conv3d_fwd_direct", false, true),
        fwd3d("conv3d_fwd_gemm", false, false),
        fwd_bwd("conv3d_fwd_bwd", &[1, 32, 16, 32, 64], &[32, 32, 3, 3, 3], |x, w| {
            ops::conv3d(x, w, None, [1; 3], [1; 3], [1; 3])
        }),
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
