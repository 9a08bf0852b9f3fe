//! The tile kernel (on, and off: the general GEMM) against the direct f64 convolution, on
//! wide random cases.

use super::*;

/// f32 (the AVX-512 or AVX2 tile kernels where the CPU has them) equals f64 to f32 rounding, over
/// random shapes: channel counts that leave a partial register block (1 to 29), position
/// counts that leave a partial vector, strides, padding, dilation, bias. Checked: the
/// convolution's forward, its input gradient (the second kernel use), and the transposed
/// convolution's forward (which is that input gradient). With the kernels switched off,
/// f32 takes the general GEMM, which must agree too.
pub(super) fn f32_matches_f64(c: &Case) -> Result<(), TestCaseError> {
    f32_in_both_settings(c, |on| tweak(|k| k.tile_kernel = on), || tweak(|k| k.tile_kernel = true), 1.0, "kernel")
}

/// Stride-1 cases whose output lines are 29-32 or 57-64 wide: the direct (im2col-free)
/// forward's cases, with padding and dilation.
pub(super) fn direct_case(n: usize) -> impl Strategy<Value = Case> {
    (wide_case(n), prop_oneof![29usize..=32, 57usize..=64]).prop_map(move |(mut c, width)| {
        c.stride = vec![1; n];
        let last = n - 1;
        let span = c.dil[last] * (c.k[last] - 1);
        // an input width that gives this output width (padding may have to shrink)
        c.pad[last] = c.pad[last].min((width + span) / 2);
        c.size[last] = (width + span).saturating_sub(2 * c.pad[last]).max(1);
        c
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn conv2d_direct_f32_matches_f64(c in direct_case(2)) {
        prop_assume!(fits(&c));
        f32_matches_f64(&c)?;
    }

    #[test]
    fn conv3d_direct_f32_matches_f64(c in direct_case(3)) {
        prop_assume!(fits(&c));
        f32_matches_f64(&c)?;
    }

    #[test]
    fn conv2d_f32_matches_f64(c in wide_case(2)) {
        prop_assume!(fits(&c));
        f32_matches_f64(&c)?;
    }

    #[test]
    fn conv3d_f32_matches_f64(c in wide_case(3)) {
        prop_assume!(fits(&c));
        f32_matches_f64(&c)?;
    }
}
