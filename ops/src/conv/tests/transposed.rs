//! The transposed convolutions' backward on the f32 kernels against f64, and the broken
//! variant caught.

use super::*;

/// The f32 backward of a transposed convolution (both gradients from one phase split of
/// `dy`, `engine::forward_and_weight_grad`) against f64, and bit for bit against each
/// gradient asked for alone (which split `dy` on their own).
pub(super) fn transpose_backward_matches_f64(c: &Case) -> Result<(), TestCaseError> {
    use autograd::{Float, Graph, Var};
    let n = c.size.len();
    // output_padding below the case's own stride or dilation (phase_case changes both)
    let mut c = c.clone();
    c.out_pad = (0..n).map(|a| c.out_pad[a] % c.stride[a].max(c.dil[a])).collect();
    // (a smaller output padding can leave no output)
    prop_assume!(fits_transpose(&c));
    let c = &c;
    let inputs = conv_inputs(c, true);
    // y = convT(x, w); the gradients of sum(y * y) / 2 with respect to the inputs marked
    fn grads<T: Float>(
        inputs: &[autograd::ndarray::ArrayD<f64>],
        c: &Case,
        params: [bool; 2],
    ) -> Vec<Option<autograd::ndarray::ArrayD<T>>> {
        let g = Graph::<T>::new();
        let v: Vec<Var<T>> = inputs
            .iter()
            .take(2)
            .zip(params)
            .map(|(a, p)| {
                let a = a.mapv(T::from_f64);
                if p {
                    g.param(a)
                } else {
                    g.constant(a)
                }
            })
            .collect();
        let y = if c.size.len() == 2 {
            crate::conv_transpose2d(&v[0], &v[1], None, a2(&c.stride), a2(&c.pad), a2(&c.out_pad), a2(&c.dil))
        } else {
            crate::conv_transpose3d(&v[0], &v[1], None, a3(&c.stride), a3(&c.pad), a3(&c.out_pad), a3(&c.dil))
        };
        let gr = y.backward_with(y.value().clone());
        v.iter().zip(params).map(|(v, p)| p.then(|| gr.get(v).expect("gradient").clone())).collect()
    }
    let want = grads::<f64>(&inputs, c, [true, true]);
    let both = grads::<f32>(&inputs, c, [true, true]);
    let (dx_alone, dw_alone) = (grads::<f32>(&inputs, c, [true, false]), grads::<f32>(&inputs, c, [false, true]));
    prop_assert_eq!(both[0].as_ref(), dx_alone[0].as_ref(), "input gradient: both asked vs alone");
    prop_assert_eq!(both[1].as_ref(), dw_alone[1].as_ref(), "weight gradient: both asked vs alone");
    // the input gradient sums cout * kvol products of the upstream gradient (below
    // cin * kvol in magnitude) and the weight
    let kvol = c.k[..n].iter().product::<usize>() as f64;
    let bound = 1e-6 * (c.cout as f64 * kvol) * (c.cin as f64 * kvol + 1.0);
    for (what, (got, want)) in ["input gradient", "weight gradient"].iter().zip(both.iter().zip(&want)) {
        let (got, want) = (got.as_ref().expect("asked"), want.as_ref().expect("asked"));
        prop_assert_eq!(got.shape(), want.shape());
        let eps = if *what == "weight gradient" {
            4.0 * bound * (1.0 + want.iter().fold(0.0f64, |m, v| m.max(v.abs())))
        } else {
            bound
        };
        for (a, b) in got.iter().zip(want.iter()) {
            prop_assert!(approx::abs_diff_eq!(*a as f64, *b, epsilon = eps), "{}: {} vs {}", what, a, b);
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    #[test]
    fn conv_transpose2d_backward_f32_matches_f64(c in phase_case(2)) {
        prop_assume!(fits_transpose(&c));
        transpose_backward_matches_f64(&c)?;
    }

    #[test]
    fn conv_transpose3d_backward_f32_matches_f64(c in phase_case(3)) {
        prop_assume!(fits_transpose(&c));
        transpose_backward_matches_f64(&c)?;
    }
}

/// The transposed backward's comparison passes on a strided case (the hourglasses' shape:
/// kernel 3, stride 2, padding 1, output padding 1) and catches phase kernels that drop a
/// tap.
#[test]
pub(super) fn a_broken_transposed_backward_fails_the_comparison() {
    if !crate::conv::kernel::available() {
        eprintln!("no AVX2 or AVX-512: the phase kernels do not run on this CPU, nothing to break");
        return;
    }
    // 6 and 20 input channels: the weight gradient (a convolution's to 6 or 20 output
    // channels) on the dot kernel and on the outer product
    for (n, cin) in [(2, 6), (3, 6), (2, 20), (3, 20)] {
        let c = Case {
            batch: 2,
            cin,
            cout: 5,
            size: vec![5; n],
            k: vec![3; n],
            stride: vec![2; n],
            pad: vec![1; n],
            dil: vec![1; n],
            out_pad: vec![1; n],
            bias: false,
            seed: 7,
        };
        assert!(transpose_backward_matches_f64(&c).is_ok(), "{n}-D cin {cin}: the sound kernels pass");
        tweak(|k| k.broken_phase = true);
        let broken = transpose_backward_matches_f64(&c);
        tweak(|k| k.broken_phase = false);
        assert!(broken.is_err(), "{n}-D cin {cin}: the broken kernels must fail");
    }
}

/// A stride-1 dilated transposed convolution with output padding: its forward is a
/// dilated convolution of `x` whose output runs past the natural count, which the dilated
/// Winograd once read from outside its phases (a CI run's random case, kept).
#[test]
pub(super) fn a_dilated_transposed_convolution_with_output_padding() {
    let c = Case {
        batch: 1,
        cin: 4,
        cout: 29,
        size: vec![7, 6, 36],
        k: vec![3, 3, 3],
        stride: vec![1, 1, 1],
        pad: vec![2, 1, 1],
        dil: vec![2, 2, 3],
        out_pad: vec![1, 1, 0],
        bias: false,
        seed: 1,
    };
    transpose_backward_matches_f64(&c).expect("f32 gradients match f64");
}
