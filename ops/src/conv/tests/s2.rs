//! The stride-2 Winograd (`winograd/s2/`) on and off against the direct f64 convolution:
//! its input gradient, forward and weight gradient, each broken variant caught.

use super::*;

/// Cases for the stride-2 Winograd (`ops/src/conv/winograd/s2/`): 3x3x3 kernels of stride 2 and
/// padding 1, 8-40 channels each way (the tile kernel's register blocks, partial ones),
/// inputs odd and even on every axis (partial 4x4x4 tiles; `dy` one longer than half of
/// an odd size), lines up to 70 wide (one to several tile rows per chunk, a partial last
/// vector of 16 tiles), batch 1-2, output padding 0 or 1.
pub(super) fn s2_case() -> impl Strategy<Value = Case> {
    (case(3), 8usize..=40, 8usize..=40, prop::collection::vec(1usize..=9, 2), 1usize..=70).prop_map(
        |(mut c, cin, cout, dh, last)| {
            (c.cin, c.cout) = (cin, cout);
            c.size = vec![dh[0], dh[1], last];
            c.k = vec![3; 3];
            c.stride = vec![2; 3];
            c.pad = vec![1; 3];
            c.dil = vec![1; 3];
            c.out_pad = c.out_pad.iter().map(|o| o % 2).collect();
            c
        },
    )
}

/// The stride-2 Winograd (on, and off: the lane or phase kernels) against the direct f64
/// convolution: the convolution's input gradient (and the rest of [`run_n`]), and the
/// forward of the transposed convolution of the same sizes.
pub(super) fn s2_matches_f64(c: &Case, broken: bool) -> Result<(), TestCaseError> {
    use autograd::{Float, Graph};
    let set = |on: bool| {
        tweak(|k| k.winograd_s2 = on);
        tweak(|k| k.broken_winograd_s2 = broken);
    };
    let reset = || {
        tweak(|k| k.winograd_s2 = true);
        tweak(|k| k.broken_winograd_s2 = false);
    };
    f32_in_both_settings(c, set, reset, 2.0, "winograd_s2")?;
    if !fits_transpose(c) {
        return Ok(());
    }
    let inputs = conv_inputs(c, true);
    fn forward<T: Float>(inputs: &[autograd::ndarray::ArrayD<f64>], c: &Case) -> autograd::ndarray::ArrayD<T> {
        let g = Graph::<T>::inference();
        let v: Vec<_> = inputs.iter().map(|a| g.constant(a.mapv(T::from_f64))).collect();
        crate::conv_transpose3d(&v[0], &v[1], v.get(2), a3(&c.stride), a3(&c.pad), a3(&c.out_pad), a3(&c.dil))
            .value()
            .clone()
    }
    let want = forward::<f64>(&inputs, c);
    let eps = 2.0 * 1e-6 * ((c.cin.max(c.cout) * 27) as f64 + 1.0);
    for on in [true, false] {
        set(on);
        let got = forward::<f32>(&inputs, c);
        reset();
        prop_assert_eq!(got.shape(), want.shape());
        for (a, b) in got.iter().zip(want.iter()) {
            prop_assert!(
                approx::abs_diff_eq!(*a as f64, *b, epsilon = eps),
                "transposed forward {}: {} vs {}",
                on,
                a,
                b
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    #[test]
    fn conv3d_stride2_winograd_matches_f64(c in s2_case()) {
        prop_assume!(fits(&c));
        s2_matches_f64(&c, false)?;
    }
}

/// A 3x3x3 case of stride 2 and padding 1 with a bias (output padding `out_pad` on every
/// axis, for the transposed convolution of the same sizes).
pub(super) fn s2_fixed(batch: usize, cin: usize, cout: usize, size: Vec<usize>, out_pad: usize, seed: u64) -> Case {
    Case {
        batch,
        cin,
        cout,
        size,
        k: vec![3; 3],
        stride: vec![2; 3],
        pad: vec![1; 3],
        dil: vec![1; 3],
        out_pad: vec![out_pad; 3],
        bias: true,
        seed,
    }
}

/// The comparison above passes on the hourglasses' shape (odd and even sizes, 8 and 40
/// channels) and catches a stride-2 Winograd with one sign of its output transform wrong.
#[test]
pub(super) fn a_broken_stride2_winograd_fails_the_comparison() {
    if !crate::conv::kernel::available() {
        eprintln!("no AVX2 or AVX-512: the stride-2 Winograd does not run on this CPU, nothing to break");
        return;
    }
    for (cin, cout, size) in [(8, 40, vec![5, 6, 19]), (40, 8, vec![4, 7, 8])] {
        let c = s2_fixed(2, cin, cout, size, 1, 11);
        assert!(s2_matches_f64(&c, false).is_ok(), "{cin} -> {cout}: the sound kernels pass");
        assert!(s2_matches_f64(&c, true).is_err(), "{cin} -> {cout}: the broken kernels must fail");
    }
}

/// Cases for the stride-2 Winograd's forward (`ops/src/conv/winograd/s2/forward.rs`), which takes
/// 64 output channels and 31 output columns or more: 8-40 input channels, 64-76 output
/// (the tile kernel's register blocks, partial ones), depth and rows 1-7 (odd and even:
/// partial 2x2x2 tiles, one to several tile rows a chunk), 61-96 columns (31-48 outputs:
/// one and two vectors of 16 tiles, partial ones).
pub(super) fn s2_forward_case() -> impl Strategy<Value = Case> {
    (s2_case(), 64usize..=76, 61usize..=96).prop_map(|(mut c, cout, last)| {
        c.cout = cout;
        c.size[2] = last;
        c.size[0] = c.size[0].min(7);
        c.size[1] = c.size[1].min(7);
        c.batch = 1;
        c
    })
}

/// The f32 forward of the stride-2 Winograd (on, and off: the lane kernel) against f64's
/// direct convolution, bias included (where the case has one); only the forward, so that
/// the broken variant's failure shows this comparison catches it.
pub(super) fn s2_forward_matches_f64(c: &Case, broken: bool) -> Result<(), TestCaseError> {
    use autograd::{Float, Graph};
    let inputs = conv_inputs(c, false);
    fn forward<T: Float>(inputs: &[autograd::ndarray::ArrayD<f64>], c: &Case) -> autograd::ndarray::ArrayD<T> {
        let g = Graph::<T>::inference();
        let v: Vec<_> = inputs.iter().map(|a| g.constant(a.mapv(T::from_f64))).collect();
        crate::conv3d(&v[0], &v[1], v.get(2), a3(&c.stride), a3(&c.pad), a3(&c.dil)).value().clone()
    }
    let want = forward::<f64>(&inputs, c);
    let eps = 2.0 * 1e-6 * ((c.cin * 27) as f64 + 1.0);
    for on in [true, false] {
        tweak(|k| k.winograd_s2 = on);
        tweak(|k| k.broken_winograd_s2 = broken);
        let got = forward::<f32>(&inputs, c);
        tweak(|k| k.winograd_s2 = true);
        tweak(|k| k.broken_winograd_s2 = false);
        prop_assert_eq!(got.shape(), want.shape());
        for (a, b) in got.iter().zip(want.iter()) {
            prop_assert!(approx::abs_diff_eq!(*a as f64, *b, epsilon = eps), "forward {}: {} vs {}", on, a, b);
        }
    }
    Ok(())
}

/// The f32 weight gradient of the stride-2 Winograd (on, and off: the lane path) of
/// `<conv(x, w), dy>` against f64's, `dy` random; a weight-gradient value sums over every
/// position, so the bound is relative to the largest.
pub(super) fn s2_weight_grad_matches_f64(c: &Case, broken: bool) -> Result<(), TestCaseError> {
    use autograd::{Float, Graph};
    let inputs = conv_inputs(c, false);
    fn dw<T: Float>(inputs: &[autograd::ndarray::ArrayD<f64>], c: &Case) -> autograd::ndarray::ArrayD<T> {
        let g = Graph::<T>::new();
        let x = g.constant(inputs[0].mapv(T::from_f64));
        let w = g.param(inputs[1].mapv(T::from_f64));
        let y = crate::conv3d(&x, &w, None, a3(&c.stride), a3(&c.pad), a3(&c.dil));
        let dy = rand_arr(c.seed ^ 5, y.shape()).mapv(T::from_f64);
        y.backward_with(dy).get(&w).expect("w gradient").clone()
    }
    let want = dw::<f64>(&inputs, c);
    let scale = want.iter().fold(1f64, |m, v| m.max(v.abs()));
    for on in [true, false] {
        tweak(|k| k.winograd_s2 = on);
        tweak(|k| k.broken_winograd_s2 = broken);
        let got = dw::<f32>(&inputs, c);
        tweak(|k| k.winograd_s2 = true);
        tweak(|k| k.broken_winograd_s2 = false);
        for (a, b) in got.iter().zip(want.iter()) {
            prop_assert!(
                approx::abs_diff_eq!(*a as f64, *b, epsilon = 1e-5 * scale),
                "weight gradient {}: {} vs {}",
                on,
                a,
                b
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(8))]

    /// The forward alone, then with the rest of [`run_n`] (its gradients through the
    /// training graph, whose forward takes the same path), and the fused ReLU.
    #[test]
    fn conv3d_stride2_winograd_forward_matches_f64(c in s2_forward_case()) {
        s2_forward_matches_f64(&c, false)?;
        s2_weight_grad_matches_f64(&c, false)?;
        let set = |on: bool| tweak(|k| k.winograd_s2 = on);
        f32_in_both_settings(&c, set, || tweak(|k| k.winograd_s2 = true), 2.0, "winograd_s2 forward")?;
        conv_relu_is_conv_then_relu(&c, false)?;
    }

    /// A transposed convolution's backward, whose input gradient is a stride-2 convolution
    /// from its output's channels to 64-76 at 31-48 columns and whose weight gradient is
    /// that convolution's: both from one pass of the stride-2 Winograd, against f64, and
    /// bit for bit against each alone.
    #[test]
    fn conv_transpose3d_backward_on_the_stride2_winograd(c in s2_case(), cin in 64usize..=76, last in 31usize..=48) {
        let mut c = c;
        (c.cin, c.batch, c.size[2]) = (cin, 1, last);
        c.size[0] = c.size[0].min(5);
        c.size[1] = c.size[1].min(5);
        prop_assume!(fits_transpose(&c));
        transpose_backward_matches_f64(&c)?;
    }
}

/// The forward and weight-gradient comparisons pass on sizes with partial tiles
/// everywhere and catch the forward's output transform, and the weight gradient's
/// transform of `dy`, with one sign wrong.
#[test]
pub(super) fn a_broken_stride2_winograd_forward_fails_the_comparison() {
    if !crate::conv::kernel::available() {
        eprintln!("no AVX2 or AVX-512: the stride-2 Winograd does not run on this CPU, nothing to break");
        return;
    }
    for (cin, cout, size) in [(8, 64, vec![3, 4, 62]), (19, 71, vec![6, 1, 95])] {
        let c = s2_fixed(1, cin, cout, size, 0, 12);
        assert!(s2_forward_matches_f64(&c, false).is_ok(), "{cin} -> {cout}: the sound kernels pass");
        assert!(s2_forward_matches_f64(&c, true).is_err(), "{cin} -> {cout}: the broken kernels must fail");
        assert!(s2_weight_grad_matches_f64(&c, false).is_ok(), "{cin} -> {cout}: the sound weight gradient passes");
        assert!(s2_weight_grad_matches_f64(&c, true).is_err(), "{cin} -> {cout}: the broken weight gradient must fail");
    }
}
