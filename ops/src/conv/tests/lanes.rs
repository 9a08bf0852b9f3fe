//! The lane kernel (`lanes.rs`) on and off against the direct f64 convolution, equal to
//! the phase kernels bit for bit, and the broken variant caught.

use super::*;

/// Strided cases of 32-80 output channels, the lane path's (`lanes.rs`): forward and
/// weight gradient reading the input where it lies, over every border region that
/// padding 0-2 against kernels 1-3 and dilation 1-3 make, channel counts across the
/// kernel's register blocks (and past 64), and positions across its block tails.
pub(super) fn lanes_case(n: usize) -> impl Strategy<Value = Case> {
    (phase_case(n), 32usize..=80, 0usize..=3, 2usize..=3).prop_map(move |(mut c, cout, extra, last)| {
        // the path takes 64 taps or more
        (c.cout, c.cin) = (cout, taps_of(&c.k) + extra);
        c.stride[n - 1] = last;
        c
    })
}

/// The fewest channels that make 64 taps of kernel `k`.
pub(super) fn taps_of(k: &[usize]) -> usize {
    64usize.div_ceil(k.iter().product())
}

/// The lane path (on, and off: the phase kernels) against the direct f64 convolution; with
/// `broken`, the lane path's run drops a tap of every region (the phase kernels' run stays
/// sound, so a failure is the lane path's).
pub(super) fn lanes_matches_f64(c: &Case, broken: bool) -> Result<(), TestCaseError> {
    let set = |on: bool| {
        tweak(|k| k.lanes = on);
        tweak(|k| k.broken_phase = broken && on);
    };
    let reset = || {
        tweak(|k| k.lanes = true);
        tweak(|k| k.broken_phase = false);
    };
    f32_in_both_settings(c, set, reset, 1.0, "lanes")
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    #[test]
    fn conv2d_lanes_matches_f64(c in lanes_case(2)) {
        prop_assume!(fits(&c));
        lanes_matches_f64(&c, false)?;
    }

    #[test]
    fn conv3d_lanes_matches_f64(c in lanes_case(3)) {
        prop_assume!(fits(&c));
        lanes_matches_f64(&c, false)?;
    }

    /// A transposed convolution's backward with 32-72 input channels: both gradients on
    /// the lane path from one plan of its regions.
    #[test]
    fn conv_transpose3d_lanes_backward_matches_f64(c in lanes_case(3), cin in 32usize..=72, extra in 0usize..=3) {
        let mut c = c;
        (c.cin, c.cout) = (cin, taps_of(&c.k) + extra);
        prop_assume!(fits_transpose(&c));
        transpose_backward_matches_f64(&c)?;
    }
}

/// The f32 forward of `c` (a convolution, or with `transpose` the transposed convolution
/// of the same sizes), with the lane path on or off, as bits.
pub(super) fn forward_bits(c: &Case, transpose: bool, lanes: bool) -> Vec<u32> {
    let inputs = conv_inputs(c, transpose);
    let g = autograd::Graph::<f32>::inference();
    let v: Vec<_> = inputs.iter().map(|a| g.constant(a.mapv(|x| x as f32))).collect();
    tweak(|k| k.lanes = lanes);
    let y = match (c.size.len(), transpose) {
        (2, false) => crate::conv2d(&v[0], &v[1], v.get(2), a2(&c.stride), a2(&c.pad), a2(&c.dil)),
        (3, false) => crate::conv3d(&v[0], &v[1], v.get(2), a3(&c.stride), a3(&c.pad), a3(&c.dil)),
        (2, true) => {
            crate::conv_transpose2d(&v[0], &v[1], v.get(2), a2(&c.stride), a2(&c.pad), a2(&c.out_pad), a2(&c.dil))
        }
        _ => crate::conv_transpose3d(&v[0], &v[1], v.get(2), a3(&c.stride), a3(&c.pad), a3(&c.out_pad), a3(&c.dil)),
    };
    tweak(|k| k.lanes = true);
    y.value().iter().map(|v| v.to_bits()).collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    /// The lane path sums each forward and each transposed forward (a strided input
    /// gradient) over the taps in the phase kernels' order, leaving out only taps in the
    /// padding: bit for bit the phase kernels' results.
    #[test]
    fn the_lane_path_equals_the_phase_kernels_bit_for_bit(c in lanes_case(3), transpose in any::<bool>()) {
        let mut c = c;
        c.out_pad = (0..3).map(|a| c.out_pad[a] % c.stride[a].max(c.dil[a])).collect();
        prop_assume!(if transpose { fits_transpose(&c) } else { fits(&c) });
        prop_assert!(forward_bits(&c, transpose, true) == forward_bits(&c, transpose, false));
    }
}

/// The lane path's comparison passes on the hourglasses' strided shape, 2-D and 3-D, with
/// 40 output channels (three vectors, the last partly empty) from 8, and catches a lane
/// path that drops a tap; and so does the transposed backward's, 40 channels to 8.
#[test]
pub(super) fn a_broken_lane_path_fails_the_comparison() {
    if !crate::conv::kernel::available() {
        eprintln!("no AVX2 or AVX-512: the lane kernel does not run on this CPU, nothing to break");
        return;
    }
    for n in [2, 3] {
        let c = Case {
            batch: 2,
            cin: 8,
            cout: 40,
            size: vec![7; n],
            k: vec![3; n],
            stride: vec![2; n],
            pad: vec![1; n],
            dil: vec![1; n],
            out_pad: vec![1; n],
            bias: true,
            seed: 9,
        };
        assert!(lanes_matches_f64(&c, false).is_ok(), "{n}-D: the sound path passes");
        assert!(lanes_matches_f64(&c, true).is_err(), "{n}-D: the broken path must fail");
        let t = Case { cin: 40, cout: 8, bias: false, ..c };
        assert!(transpose_backward_matches_f64(&t).is_ok(), "{n}-D transposed: the sound path passes");
        tweak(|k| k.broken_phase = true);
        let broken = transpose_backward_matches_f64(&t);
        tweak(|k| k.broken_phase = false);
        assert!(broken.is_err(), "{n}-D transposed: the broken path must fail");
    }
}
