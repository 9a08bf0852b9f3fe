//! The fused convolution + ReLU (in the Winograd output transforms, or a pass after the
//! other kernels) against the convolution then `relu`, bit for bit.

use super::*;

/// `conv2d_relu` / `conv3d_relu` against the convolution then `relu`, bit for bit, in f32
/// and f64: on a graph that records nothing (one fused op: the ReLU inside the Winograd
/// output transforms, F(2x4x4) forced in half the 3-D cases, or one pass after the other
/// kernels) and on a recording graph (the two ops, gradients included). The outputs have
/// both signs, so a ReLU left out fails the comparison.
pub(super) fn conv_relu_is_conv_then_relu(c: &Case, f244: bool) -> Result<(), TestCaseError> {
    use autograd::ndarray::ArrayD;
    fn run<T: autograd::Float>(c: &Case, v: &[ArrayD<f64>], fused: bool, record: bool) -> Vec<Vec<u64>> {
        let t = |a: &ArrayD<f64>| a.mapv(T::from_f64);
        let g = if record { autograd::Graph::<T>::new() } else { autograd::Graph::<T>::inference() };
        let vars: Vec<_> = v.iter().map(|a| if record { g.param(t(a)) } else { g.constant(t(a)) }).collect();
        let b = vars.get(2);
        let n = c.size.len();
        let y = match (n, fused) {
            (2, true) => crate::conv2d_relu(&vars[0], &vars[1], b, a2(&c.stride), a2(&c.pad), a2(&c.dil)),
            (2, false) => crate::conv2d(&vars[0], &vars[1], b, a2(&c.stride), a2(&c.pad), a2(&c.dil)).relu(),
            (_, true) => crate::conv3d_relu(&vars[0], &vars[1], b, a3(&c.stride), a3(&c.pad), a3(&c.dil)),
            (_, false) => crate::conv3d(&vars[0], &vars[1], b, a3(&c.stride), a3(&c.pad), a3(&c.dil)).relu(),
        };
        let bits = |a: &ArrayD<T>| a.iter().map(|e| e.as_f64().to_bits()).collect::<Vec<_>>();
        let mut out = vec![bits(y.value())];
        if record {
            let up = g.constant(t(&rand_arr(c.seed ^ 9, y.shape())));
            let grads = (&y * &up).sum_all().backward();
            out.extend(vars.iter().map(|v| bits(&grads.get_or_zeros(v))));
        }
        out
    }
    let v = conv_inputs(c, false);
    tweak(|k| k.f244_forced = f244);
    for record in [false, true] {
        let (f32s, f64s) = (
            (run::<f32>(c, &v, true, record), run::<f32>(c, &v, false, record)),
            (run::<f64>(c, &v, true, record), run::<f64>(c, &v, false, record)),
        );
        tweak(|k| k.f244_forced = false);
        prop_assert!(f32s.0 == f32s.1, "f32, recording {}: the fused op differs from conv then relu", record);
        prop_assert!(f64s.0 == f64s.1, "f64, recording {}: the fused op differs from conv then relu", record);
        tweak(|k| k.f244_forced = f244);
    }
    tweak(|k| k.f244_forced = false);
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    #[test]
    fn conv2d_relu_winograd_is_conv_then_relu(c in winograd_case(2)) {
        conv_relu_is_conv_then_relu(&c, false)?;
    }

    #[test]
    fn conv3d_relu_winograd_is_conv_then_relu(c in winograd_case(3), f244 in any::<bool>()) {
        conv_relu_is_conv_then_relu(&c, f244)?;
    }

    #[test]
    fn conv_relu_on_other_kernels_is_conv_then_relu(c in case(3).prop_filter("fits", fits), flat in any::<bool>()) {
        // strided, dilated, any kernel size: the lane, phase and dilated kernels, one pass after
        let mut c = c;
        if flat {
            c.size.truncate(2);
            c.k.truncate(2);
            c.stride.truncate(2);
            c.pad.truncate(2);
            c.dil.truncate(2);
        }
        conv_relu_is_conv_then_relu(&c, false)?;
    }
}

/// The fused op really is one op where nothing records, and its outputs really went
/// through the ReLU (the same shapes' plain convolution has negative outputs).
#[test]
pub(super) fn conv_relu_is_one_op_in_inference() {
    let g = autograd::Graph::<f32>::inference();
    let x = g.constant(rand_arr(3, &[1, 8, 6, 10, 12]).mapv(|v| v as f32));
    let w = g.constant(rand_arr(4, &[16, 8, 3, 3, 3]).mapv(|v| v as f32));
    let before = g.len();
    let y = crate::conv3d_relu(&x, &w, None, [1; 3], [1; 3], [1; 3]);
    assert_eq!(g.len(), before + 1, "one node for the fused op");
    assert!(y.value().iter().all(|&v| v >= 0.0 && v.to_bits() != (-0.0f32).to_bits()));
    let plain = crate::conv3d(&x, &w, None, [1; 3], [1; 3], [1; 3]);
    assert!(plain.value().iter().any(|&v| v < 0.0), "the case has negative outputs to clip");
}
