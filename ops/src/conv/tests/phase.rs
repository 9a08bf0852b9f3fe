//! The phase kernels (`phase.rs`) and the dilated Winograd (`dilated.rs`) on and off
//! against the direct f64 convolution, the broken variants caught, and a convolution whose
//! taps take several passes.

use super::*;

/// Cases for the phase kernels (`phase.rs`): strides 1-3, dilation 1-3, kernels 1-3,
/// padding 0-2, output lines from 1 to about 40 wide (several rows a kernel call, tails
/// of 1-16 and 17-31 positions), up to 29 output channels, and in a quarter of the cases
/// 30-70 output and 16-40 input channels: the weight gradient's outer-product kernel at
/// every register-block width (one to four vectors of channels, a partial last one), for
/// a convolution's channels and a transposed one's.
pub(super) fn phase_case(n: usize) -> impl Strategy<Value = Case> {
    let wide = prop_oneof![3 => Just(None), 1 => (30usize..=70, 16usize..=40).prop_map(Some)];
    (wide_case(n), prop::collection::vec(1usize..=3, n), 1usize..=3, 1usize..=80, wide).prop_map(
        move |(mut c, stride, dil, last, wide)| {
            c.stride = stride;
            c.dil = vec![dil.min(2); n];
            *c.dil.last_mut().expect("n > 0") = dil;
            for a in 0..n {
                c.size[a] = c.size[a].clamp(1, 7);
            }
            c.size[n - 1] = last;
            if let Some((cout, cin)) = wide {
                (c.cout, c.cin) = (cout, cin);
            }
            c
        },
    )
}

/// The phase kernels (on, and off: im2col) against the direct f64 convolution.
pub(super) fn phase_matches_f64(c: &Case, broken: bool) -> Result<(), TestCaseError> {
    let set = |on: bool| {
        tweak(|k| k.phase = on);
        tweak(|k| k.broken_phase = broken);
    };
    let reset = || {
        tweak(|k| k.phase = true);
        tweak(|k| k.broken_phase = false);
    };
    f32_in_both_settings(c, set, reset, 1.0, "phase")
}

/// Dilated 3x3(x3) stride-1 cases: Winograd on the input's phases (`dilated.rs`),
/// dilation 2-3, padding 0-3, odd and even sizes (residues with fewer outputs).
pub(super) fn dilated_case(n: usize) -> impl Strategy<Value = Case> {
    (winograd_case(n), 2usize..=3, prop::collection::vec(0usize..=3, n)).prop_map(move |(mut c, dil, pad)| {
        c.dil = vec![dil; n];
        c.pad = pad;
        for a in 0..n {
            // at least one output: size + 2 pad >= 2 dil + 1
            c.size[a] = c.size[a].min(40).max((2 * dil + 1).saturating_sub(2 * c.pad[a]));
        }
        c
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn conv2d_phase_matches_f64(c in phase_case(2)) {
        prop_assume!(fits(&c));
        phase_matches_f64(&c, false)?;
    }

    #[test]
    fn conv3d_phase_matches_f64(c in phase_case(3)) {
        prop_assume!(fits(&c));
        phase_matches_f64(&c, false)?;
    }

    #[test]
    fn conv2d_dilated_winograd_matches_f64(c in dilated_case(2)) {
        prop_assume!(fits(&c));
        winograd_matches_f64(&c, false)?;
    }

    #[test]
    fn conv3d_dilated_winograd_matches_f64(c in dilated_case(3)) {
        prop_assume!(fits(&c));
        winograd_matches_f64(&c, false)?;
    }
}

/// The phase comparison catches phase kernels that drop a tap, on a strided case (the
/// forward, the input gradient by phases, the weight gradient) and on a stride-1 one with
/// a kernel Winograd does not take; the Winograd comparison catches a broken Winograd
/// under a dilated convolution.
#[test]
pub(super) fn broken_phase_and_dilated_kernels_fail_the_comparison() {
    if !crate::conv::kernel::available() {
        eprintln!("no AVX2 or AVX-512: the phase kernels do not run on this CPU, nothing to break");
        return;
    }
    for n in [2, 3] {
        // 5 output channels: the dot kernel's weight gradient; 37: the outer product's
        for (k, stride, dil, cout) in [(3, 2, 1, 5), (2, 1, 2, 5), (3, 2, 1, 37)] {
            let c = Case {
                batch: 2,
                cin: 3,
                cout,
                size: vec![7; n],
                k: vec![k; n],
                stride: vec![stride; n],
                pad: vec![1; n],
                dil: vec![dil; n],
                out_pad: vec![0; n],
                bias: true,
                seed: 5,
            };
            assert!(phase_matches_f64(&c, false).is_ok(), "{n}-D k{k} s{stride} cout {cout}: the sound kernels pass");
            assert!(
                phase_matches_f64(&c, true).is_err(),
                "{n}-D k{k} s{stride} cout {cout}: the broken kernels must fail"
            );
        }
        let c = Case {
            batch: 1,
            cin: 4,
            cout: 6,
            size: vec![9; n],
            k: vec![3; n],
            stride: vec![1; n],
            pad: vec![2; n],
            dil: vec![2; n],
            out_pad: vec![0; n],
            bias: false,
            seed: 6,
        };
        assert!(winograd_matches_f64(&c, false).is_ok(), "{n}-D dilated: the sound kernel passes");
        assert!(winograd_matches_f64(&c, true).is_err(), "{n}-D dilated: the broken kernel must fail");
    }
}

/// A strided 3-D convolution whose kernel takes its 648 taps in several passes and keeps
/// the partial sums between them in a contiguous buffer rather than in `y` (one output
/// line of 32 by 40 channels): forward and both gradients against f64, and a broken
/// kernel caught on the same shape.
#[test]
pub(super) fn a_strided_convolution_of_several_passes_matches_f64() {
    if !crate::conv::kernel::available() {
        eprintln!("no AVX2 or AVX-512: the phase kernels do not run on this CPU");
        return;
    }
    let c = Case {
        batch: 1,
        cin: 24,
        cout: 40,
        size: vec![5, 6, 64],
        k: vec![3; 3],
        stride: vec![2; 3],
        pad: vec![1; 3],
        dil: vec![1; 3],
        out_pad: vec![0; 3],
        bias: true,
        seed: 8,
    };
    let taps = c.cin * 27;
    assert!(taps > crate::conv::kernel::taps_per_pass(taps, c.cout), "the taps must take several passes");
    assert!(c.cout * 32 * 4 <= crate::conv::kernel::SUMS_BYTES, "the sums must fit their buffer");
    // the forward on the phase kernels, not the lane path that takes it by default
    tweak(|k| k.lanes = false);
    let (sound, broken) = (phase_matches_f64(&c, false), phase_matches_f64(&c, true));
    tweak(|k| k.lanes = true);
    assert!(sound.is_ok(), "the sound kernels pass");
    assert!(broken.is_err(), "the broken kernels must fail");
}
