//! The whole-batch GEMM route (`gemm.rs`) against the direct f64 convolution (forward,
//! input gradient, transposed forward, weight gradient), and the plan taking it exactly for
//! its shapes and not with its switch off.

use super::*;
use crate::conv::geometry::{conv_out, Geom};
use crate::conv::plan::{gemm_shape, plan, Dtype, Isa, Pass, Plan, Route};

/// Cases of 128-144 channels each way over few positions (the gradchecks' sizes: at most
/// 6 a side), every stride, padding and dilation of [`case`], batches of 1 and 2.
fn gemm_case(n: usize) -> impl Strategy<Value = Case> {
    (case(n), 128usize..=144, 128usize..=144).prop_map(|(mut c, cin, cout)| {
        (c.cin, c.cout) = (cin, cout);
        c
    })
}

/// The geometry of case `c` (one image).
fn geom_of(c: &Case) -> Geom {
    let n = c.size.len();
    let pad3 =
        |v: &[usize], fill| -> [usize; 3] { std::array::from_fn(|a| if a + n < 3 { fill } else { v[a + n - 3] }) };
    let (inp, k, stride, pad, dil) =
        (pad3(&c.size, 1), pad3(&c.k, 1), pad3(&c.stride, 1), pad3(&c.pad, 0), pad3(&c.dil, 1));
    let out = std::array::from_fn(|a| conv_out(inp[a], k[a], stride[a], pad[a], dil[a]).expect("fits"));
    Geom { cin: c.cin, cout: c.cout, inp, out, k, stride, pad, dil }
}

fn gemm_matches_f64(c: &Case) -> Result<(), TestCaseError> {
    let g = geom_of(c);
    prop_assume!(gemm_shape(&g));
    if crate::conv::kernel::enabled() {
        prop_assert_eq!(plan(&g, Pass::Forward, Dtype::F32, Isa::here()), Plan::Run(Route::Gemm));
        prop_assert_eq!(plan(&g, Pass::WeightGrad, Dtype::F32, Isa::here()), Plan::Run(Route::Gemm));
        prop_assert_eq!(plan(&g, Pass::InputGrad, Dtype::F32, Isa::here()), Plan::Run(Route::Gemm));
    }
    // the route against f64 at the tightest bound (the other routes, which these channel
    // counts would take with it off, are held to their own bounds in their own tests:
    // Winograd's weight gradient at 139 channels needs more than this one)
    let inputs = conv_inputs(c, false);
    let want = {
        let g = autograd::Graph::<f64>::new();
        let v: Vec<_> = inputs.iter().map(|a| g.param(a.clone())).collect();
        run_n(&g, &v, c)
    };
    let g = autograd::Graph::<f32>::new();
    let v: Vec<_> = inputs.iter().map(|a| g.param(a.mapv(|x| x as f32))).collect();
    let got = run_n(&g, &v, c);
    let ck = (c.cin.max(c.cout) * c.k.iter().product::<usize>()) as f64;
    outputs_close(&got, &want, ck, 1.0, "gemm")
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(8))]

    #[test]
    fn conv2d_gemm_matches_f64(c in gemm_case(2)) {
        prop_assume!(fits(&c));
        gemm_matches_f64(&c)?;
    }

    #[test]
    fn conv3d_gemm_matches_f64(c in gemm_case(3)) {
        prop_assume!(fits(&c));
        gemm_matches_f64(&c)?;
    }
}

/// The route's bounds: PCW-Net's 1/32 trunk (512 channels at 4x8) and its stride-2 entry
/// take it; 129 positions, or 127 x 128 channel pairs, do not; off by its switch.
#[test]
fn the_plan_takes_gemm_for_few_positions_and_many_channels() {
    let g2 = |cin, cout, h, w, stride| {
        let out = |n: usize| (n + 2 - 3) / stride + 1;
        Geom {
            cin,
            cout,
            inp: [1, h, w],
            out: [1, out(h), out(w)],
            k: [1, 3, 3],
            stride: [1, stride, stride],
            pad: [0, 1, 1],
            dil: [1; 3],
        }
    };
    let on = Isa { tile_kernel: true, knobs: crate::conv::knobs::Knobs::DEFAULT };
    let route = |g: &Geom| plan(g, Pass::Forward, Dtype::F32, on);
    assert_eq!(route(&g2(512, 512, 4, 8, 1)), Plan::Run(Route::Gemm));
    assert_eq!(route(&g2(256, 512, 8, 16, 2)), Plan::Run(Route::Gemm));
    assert_eq!(plan(&g2(256, 512, 8, 16, 2), Pass::InputGrad, Dtype::F32, on), Plan::Run(Route::Gemm));
    assert_eq!(plan(&g2(512, 512, 4, 8, 1), Pass::InputGrad, Dtype::F32, on), Plan::Run(Route::Gemm));
    assert_eq!(plan(&g2(512, 512, 4, 8, 1), Pass::ForwardAndWeightGrad, Dtype::F32, on), Plan::Apart);
    assert_eq!(route(&g2(256, 256, 1, 129, 1)), Plan::Run(Route::Winograd));
    assert_eq!(route(&g2(127, 128, 4, 8, 1)), Plan::Run(Route::Winograd));
    let off = Isa { knobs: crate::conv::knobs::Knobs { gemm: false, ..crate::conv::knobs::Knobs::DEFAULT }, ..on };
    assert_eq!(plan(&g2(512, 512, 4, 8, 1), Pass::Forward, Dtype::F32, off), Plan::Run(Route::Winograd));
    assert_eq!(plan(&g2(512, 512, 4, 8, 1), Pass::Forward, Dtype::F64, on), Plan::Run(Route::Tiles));
}
