//! Winograd F(2, 3) and F(4, 3) (`winograd/`) on and off against the direct f64
//! convolution, F(2x4x4) forced, and the broken variant caught.

use super::*;

/// Cases for Winograd: 3x3(x3) kernels at stride 1 and dilation 1, padding 0-2, outputs
/// odd and even (partial tiles), lines up to 140 wide (one to several tile rows per
/// chunk, and chunks of one row), up to 29 output channels (partial register blocks), and
/// in a quarter of the cases 32, 48 or 64 output and 32-40 input channels (the weight
/// gradient's outer-product kernel, lines up to 40 wide). In 3-D a quarter of the kernels
/// are 1x3x3 (F(4x4, 3x3) plane by plane, `ops/src/conv/winograd/f43.rs`).
pub(super) fn winograd_case(n: usize) -> impl Strategy<Value = Case> {
    let wide = prop_oneof![3 => Just(None), 1 => (prop_oneof![Just(32usize), Just(48), Just(64)], 32usize..=40).prop_map(Some)];
    (wide_case(n), prop::collection::vec(0usize..=2, n), 1usize..=140, wide, prop::bool::weighted(0.25)).prop_map(
        move |(mut c, pad, last, wide, flat)| {
            c.k = vec![3; n];
            if n == 3 && flat {
                c.k[0] = 1;
            }
            c.stride = vec![1; n];
            c.dil = vec![1; n];
            c.pad = pad;
            for a in 0..n {
                // at least one output: size + 2 pad >= 3
                c.size[a] = c.size[a].clamp(1, 7).max(3usize.saturating_sub(2 * c.pad[a]));
            }
            c.size[n - 1] = last.max(3usize.saturating_sub(2 * c.pad[n - 1]));
            if let Some((cout, cin)) = wide {
                (c.cout, c.cin) = (cout, cin);
                c.size[n - 1] = c.size[n - 1].min(40);
            }
            c
        },
    )
}

/// Winograd (on and off) against the direct f64 convolution: forward, input gradient
/// (a stride-1 convolution of `dy`, so Winograd too), transposed forward and weight
/// gradient. The bounds are the direct f32 check's, twice over for F(2, 3) (its transforms
/// add a few roundings per value), 8 times in 2-D and 16 times with F(2x4x4, 3x3x3)
/// forced: F(4, 3)'s coefficients (up to 5 and 8) round more, and the forward's error
/// reaches the weight gradient too, whose `dy` is `y`.
pub(super) fn winograd_matches_f64(c: &Case, broken: bool) -> Result<(), TestCaseError> {
    winograd_matches_f64_as(c, broken, false)
}

/// [`winograd_matches_f64`], with every 3x3x3 forward on F(2x4x4, 3x3x3) if `f244` (the
/// test shapes are too small for it to be chosen by itself).
pub(super) fn winograd_matches_f64_as(c: &Case, broken: bool, f244: bool) -> Result<(), TestCaseError> {
    let set = |on: bool| {
        tweak(|k| k.winograd = on);
        tweak(|k| k.broken_winograd = broken);
        tweak(|k| k.f244_forced = f244);
    };
    let reset = || {
        tweak(|k| k.winograd = true);
        tweak(|k| k.broken_winograd = false);
        tweak(|k| k.f244_forced = false);
    };
    let factor = if f244 {
        16.0
    } else if c.size.len() == 2 {
        8.0
    } else {
        2.0
    };
    f32_in_both_settings(c, set, reset, factor, "winograd")
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn conv2d_winograd_matches_f64(c in winograd_case(2)) {
        winograd_matches_f64(&c, false)?;
    }

    #[test]
    fn conv3d_winograd_matches_f64(c in winograd_case(3)) {
        winograd_matches_f64(&c, false)?;
    }

    #[test]
    fn conv3d_f244_winograd_matches_f64(c in winograd_case(3)) {
        winograd_matches_f64_as(&c, false, true)?;
    }
}

/// The comparison above catches a Winograd kernel with one sign wrong in its output
/// transform (where the CPU runs Winograd at all).
#[test]
pub(super) fn a_broken_winograd_fails_the_comparison() {
    if !crate::conv::kernel::available() {
        eprintln!("no AVX2 or AVX-512: Winograd does not run on this CPU, nothing to break");
        return;
    }
    // 5 output channels: the weight gradient on the dot kernel; 32: on the outer product
    for (n, cin, cout) in [(2, 3, 5), (3, 3, 5), (2, 32, 32), (3, 32, 32)] {
        let c = Case {
            batch: 1,
            cin,
            cout,
            size: vec![6; n],
            k: vec![3; n],
            stride: vec![1; n],
            pad: vec![1; n],
            dil: vec![1; n],
            out_pad: vec![0; n],
            bias: true,
            seed: 3,
        };
        assert!(winograd_matches_f64(&c, false).is_ok(), "{n}-D {cin}->{cout}: the sound kernel passes");
        assert!(winograd_matches_f64(&c, true).is_err(), "{n}-D {cin}->{cout}: the broken kernel must fail");
        if n == 3 {
            assert!(
                winograd_matches_f64_as(&c, false, true).is_ok(),
                "F(2x4x4) {cin}->{cout}: the sound kernel passes"
            );
            assert!(
                winograd_matches_f64_as(&c, true, true).is_err(),
                "F(2x4x4) {cin}->{cout}: the broken kernel must fail"
            );
        }
    }
}
