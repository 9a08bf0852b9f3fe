//! Finite-difference gradchecks of the convolutions over random shapes and attributes:
//! strides 1-3, padding 0-2, dilation 1-2, output_padding below the stride, odd sizes,
//! batch above 1, with and without bias.

mod common;

use common::*;
use ops::conv::geometry::{conv_out, conv_transpose_out};
use ops::conv::knobs::tweak;
use proptest::prelude::*;

#[derive(Debug, Clone)]
struct Case {
    batch: usize,
    cin: usize,
    cout: usize,
    size: Vec<usize>,
    k: Vec<usize>,
    stride: Vec<usize>,
    pad: Vec<usize>,
    dil: Vec<usize>,
    out_pad: Vec<usize>,
    bias: bool,
    seed: u64,
}

fn case(n: usize) -> impl Strategy<Value = Case> {
    let axes = |r: std::ops::RangeInclusive<usize>| prop::collection::vec(r, n);
    (1usize..=2, 1usize..=3, 1usize..=3, axes(1..=6), axes(1..=3), axes(1..=3), axes(0..=2), axes(1..=2), axes(0..=2))
        .prop_flat_map(move |(batch, cin, cout, size, k, stride, pad, dil, op)| {
            (any::<bool>(), any::<u64>()).prop_map(move |(bias, seed)| Case {
                batch,
                cin,
                cout,
                size: size.clone(),
                k: k.clone(),
                stride: stride.clone(),
                pad: pad.clone(),
                dil: dil.clone(),
                // output_padding must stay below max(stride, dilation)
                out_pad: op.iter().zip(&stride).zip(&dil).map(|((&o, &s), &d)| o % s.max(d)).collect(),
                bias,
                seed,
            })
        })
}

fn conv_inputs(c: &Case, transpose: bool) -> Vec<autograd::ndarray::ArrayD<f64>> {
    let mut xs = vec![c.batch, c.cin];
    xs.extend(&c.size);
    let mut ws = if transpose { vec![c.cin, c.cout] } else { vec![c.cout, c.cin] };
    ws.extend(&c.k);
    let mut v = vec![rand_arr(c.seed, &xs), rand_arr(c.seed ^ 1, &ws)];
    if c.bias {
        v.push(rand_arr(c.seed ^ 2, &[c.cout]));
    }
    v
}

fn fits(c: &Case) -> bool {
    (0..c.size.len()).all(|a| conv_out(c.size[a], c.k[a], c.stride[a], c.pad[a], c.dil[a]).is_some())
}

fn fits_transpose(c: &Case) -> bool {
    (0..c.size.len())
        .all(|a| conv_transpose_out(c.size[a], c.k[a], c.stride[a], c.pad[a], c.dil[a], c.out_pad[a]).is_some())
}

fn a2(v: &[usize]) -> [usize; 2] {
    [v[0], v[1]]
}
fn a3(v: &[usize]) -> [usize; 3] {
    [v[0], v[1], v[2]]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn conv2d(c in case(2)) {
        prop_assume!(fits(&c));
        assert_grad(|_, v| ops::conv2d(&v[0], &v[1], v.get(2), a2(&c.stride), a2(&c.pad), a2(&c.dil)), &conv_inputs(&c, false));
    }

    #[test]
    fn conv3d(c in case(3)) {
        prop_assume!(fits(&c));
        assert_grad(|_, v| ops::conv3d(&v[0], &v[1], v.get(2), a3(&c.stride), a3(&c.pad), a3(&c.dil)), &conv_inputs(&c, false));
    }

    #[test]
    fn conv_transpose2d(c in case(2)) {
        prop_assume!(fits_transpose(&c));
        assert_grad(
            |_, v| ops::conv_transpose2d(&v[0], &v[1], v.get(2), a2(&c.stride), a2(&c.pad), a2(&c.out_pad), a2(&c.dil)),
            &conv_inputs(&c, true),
        );
    }

    #[test]
    fn conv_transpose3d(c in case(3)) {
        prop_assume!(fits_transpose(&c));
        assert_grad(
            |_, v| ops::conv_transpose3d(&v[0], &v[1], v.get(2), a3(&c.stride), a3(&c.pad), a3(&c.out_pad), a3(&c.dil)),
            &conv_inputs(&c, true),
        );
    }

    /// Strided (non-contiguous) input and weight views give the same gradients.
    #[test]
    fn conv2d_strided_inputs(c in case(2)) {
        prop_assume!(fits(&c));
        let inputs = conv_inputs(&c, false);
        let stored: Vec<_> = inputs.iter().map(|a| storage(a, true)).collect();
        assert_grad(
            |_, v| ops::conv2d(&logical(&v[0], true), &logical(&v[1], true), v.get(2), a2(&c.stride), a2(&c.pad), a2(&c.dil)),
            &stored,
        );
    }
}

/// Tiles of the engine: an output larger than one tile (and not a multiple of it) must
/// still be exact; compared against a direct sum.
#[test]
fn conv3d_across_tile_boundaries_matches_direct_sum() {
    use autograd::Graph;
    let (cin, cout, d, h, w) = (2, 3, 5, 19, 37); // 3515 positions: several tiles, one partial
    let tile = ops::conv::tile_len(cin * 27);
    assert!(d * h * w > tile && (d * h * w) % tile != 0);
    let x = rand_arr(1, &[2, cin, d, h, w]);
    let k = rand_arr(2, &[cout, cin, 3, 3, 3]);
    let g = Graph::<f64>::new();
    let y = ops::conv3d(&g.constant(x.clone()), &g.constant(k.clone()), None, [1; 3], [1; 3], [1; 3]);
    let y = y.value();
    for &(b, co, z, yy, xx) in &[(0, 0, 0, 0, 0), (1, 2, 2, 8, 36), (0, 1, 1, 4, 20), (1, 0, 2, 0, 13)] {
        let mut want = 0.0;
        for ci in 0..cin {
            for (kz, ky, kx) in itertools(3) {
                let (iz, iy, ix) = (z as isize + kz - 1, yy as isize + ky - 1, xx as isize + kx - 1);
                if iz >= 0 && iy >= 0 && ix >= 0 && (iz as usize) < d && (iy as usize) < h && (ix as usize) < w {
                    want += x[[b, ci, iz as usize, iy as usize, ix as usize]]
                        * k[[co, ci, kz as usize, ky as usize, kx as usize]];
                }
            }
        }
        let got = y[[b, co, z, yy, xx]];
        approx::assert_abs_diff_eq!(got, want, epsilon = 1e-12);
    }
}

fn itertools(k: isize) -> Vec<(isize, isize, isize)> {
    let mut v = Vec::new();
    for a in 0..k {
        for b in 0..k {
            for c in 0..k {
                v.push((a, b, c));
            }
        }
    }
    v
}

/// f32 (the AVX-512 or AVX2 tile kernels where the CPU has them) equals f64 to f32 rounding, over
/// random shapes: channel counts that leave a partial register block (1 to 29), position
/// counts that leave a partial vector, strides, padding, dilation, bias. Checked: the
/// convolution's forward, its input gradient (the second kernel use), and the transposed
/// convolution's forward (which is that input gradient). With the kernels switched off,
/// f32 takes the general GEMM, which must agree too.
fn f32_matches_f64(c: &Case) -> Result<(), TestCaseError> {
    f32_in_both_settings(c, |on| tweak(|k| k.tile_kernel = on), || tweak(|k| k.tile_kernel = true), 1.0, "kernel")
}

/// [`run_n`] in f64, then in f32 with `set(true)` and `set(false)` (each followed by
/// `reset()`), each compared by [`outputs_close`] with its bound times `factor`.
fn f32_in_both_settings(
    c: &Case,
    set: impl Fn(bool),
    reset: impl Fn(),
    factor: f64,
    label: &str,
) -> Result<(), TestCaseError> {
    use autograd::Graph;
    let inputs = conv_inputs(c, false);
    let want = {
        let g = Graph::<f64>::new();
        let v: Vec<_> = inputs.iter().map(|a| g.param(a.clone())).collect();
        run_n(&g, &v, c)
    };
    let ck = (c.cin.max(c.cout) * c.k.iter().product::<usize>()) as f64;
    for on in [true, false] {
        set(on);
        let g = Graph::<f32>::new();
        let v: Vec<_> = inputs.iter().map(|a| g.param(a.mapv(|x| x as f32))).collect();
        let got = run_n(&g, &v, c);
        reset();
        outputs_close(&got, &want, ck, factor, &format!("{label} {on}"))?;
    }
    Ok(())
}

/// The forward, the input gradient of `sum(y * y) / 2` (upstream gradient y), and the
/// transposed convolution of `y` with the same weight (stride 1, so any padding fits).
fn run_n<T: autograd::Float>(
    g: &autograd::Graph<T>,
    v: &[autograd::Var<T>],
    c: &Case,
) -> Vec<autograd::ndarray::ArrayD<T>> {
    let y = if c.size.len() == 2 {
        ops::conv2d(&v[0], &v[1], v.get(2), a2(&c.stride), a2(&c.pad), a2(&c.dil))
    } else {
        ops::conv3d(&v[0], &v[1], v.get(2), a3(&c.stride), a3(&c.pad), a3(&c.dil))
    };
    let grads = y.backward_with(y.value().clone());
    let dx = grads.get(&v[0]).expect("x gradient").clone();
    let dw = grads.get(&v[1]).expect("w gradient").clone();
    // [cout, cin, k..] is a transposed convolution's [in, out, k..] from cout to cin channels
    let yc = g.constant(y.value().clone());
    let one = vec![1; c.size.len()];
    let zero = vec![0; c.size.len()];
    let t = if c.size.len() == 2 {
        ops::conv_transpose2d(&yc, &v[1], None, a2(&one), a2(&zero), a2(&zero), a2(&c.dil))
    } else {
        ops::conv_transpose3d(&yc, &v[1], None, a3(&one), a3(&zero), a3(&zero), a3(&c.dil))
    };
    vec![y.value().clone(), dx, t.value().clone(), dw]
}

/// The outputs of [`run_n`] in f32 against f64. A forward value sums at most `ck`
/// products of values below 1 in magnitude, hence the bound; the input gradient and the
/// transposed forward sum products of weights (below 1) and values of `y`, so their bound
/// scales with the largest `|y|` (where above 1); a weight-gradient value sums over every
/// position, so its bound is relative to the largest.
fn outputs_close(
    got: &[autograd::ndarray::ArrayD<f32>],
    want: &[autograd::ndarray::ArrayD<f64>],
    ck: f64,
    factor: f64,
    label: &str,
) -> Result<(), TestCaseError> {
    let names = ["forward", "input gradient", "transposed forward", "weight gradient"];
    let largest = |a: &autograd::ndarray::ArrayD<f64>| a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let y_scale = largest(&want[0]).max(1.0);
    for (what, (a, b)) in names.iter().zip(got.iter().zip(want)) {
        prop_assert_eq!(a.shape(), b.shape());
        let eps = match *what {
            "weight gradient" => factor * 1e-6 * (1.0 + largest(b)),
            "forward" => factor * 1e-6 * (ck + 1.0),
            _ => factor * 1e-6 * (ck + 1.0) * y_scale,
        };
        for (x, y) in a.iter().zip(b.iter()) {
            prop_assert!(approx::abs_diff_eq!(*x as f64, *y, epsilon = eps), "{}: {} {} vs {}", label, what, x, y);
        }
    }
    Ok(())
}

/// Wider cases than the gradchecks: up to 29 output channels and 70 positions a row.
fn wide_case(n: usize) -> impl Strategy<Value = Case> {
    (case(n), 1usize..=29, 1usize..=8, prop::collection::vec(3usize..=12, n), 20usize..=70).prop_map(
        |(mut c, cout, cin, mut size, last)| {
            c.cout = cout;
            c.cin = cin;
            *size.last_mut().expect("n > 0") = last;
            c.size = size;
            c
        },
    )
}

/// Stride-1 cases whose output lines are 29-32 or 57-64 wide: the direct (im2col-free)
/// forward's cases, with padding and dilation.
fn direct_case(n: usize) -> impl Strategy<Value = Case> {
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

/// Cases for Winograd: 3x3(x3) kernels at stride 1 and dilation 1, padding 0-2, outputs
/// odd and even (partial tiles), lines up to 140 wide (one to several tile rows per
/// chunk, and chunks of one row), up to 29 output channels (partial register blocks), and
/// in a quarter of the cases 32, 48 or 64 output and 32-40 input channels (the weight
/// gradient's outer-product kernel, lines up to 40 wide). In 3-D a quarter of the kernels
/// are 1x3x3 (F(4x4, 3x3) plane by plane, `winograd_f43.rs`).
fn winograd_case(n: usize) -> impl Strategy<Value = Case> {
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
fn winograd_matches_f64(c: &Case, broken: bool) -> Result<(), TestCaseError> {
    winograd_matches_f64_as(c, broken, false)
}

/// [`winograd_matches_f64`], with every 3x3x3 forward on F(2x4x4, 3x3x3) if `f244` (the
/// test shapes are too small for it to be chosen by itself).
fn winograd_matches_f64_as(c: &Case, broken: bool, f244: bool) -> Result<(), TestCaseError> {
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
fn a_broken_winograd_fails_the_comparison() {
    if !ops::conv::kernel::available() {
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

/// Cases for the phase kernels (`phase.rs`): strides 1-3, dilation 1-3, kernels 1-3,
/// padding 0-2, output lines from 1 to about 40 wide (several rows a kernel call, tails
/// of 1-16 and 17-31 positions), up to 29 output channels, and in a quarter of the cases
/// 30-70 output and 16-40 input channels: the weight gradient's outer-product kernel at
/// every register-block width (one to four vectors of channels, a partial last one), for
/// a convolution's channels and a transposed one's.
fn phase_case(n: usize) -> impl Strategy<Value = Case> {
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
fn phase_matches_f64(c: &Case, broken: bool) -> Result<(), TestCaseError> {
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
fn dilated_case(n: usize) -> impl Strategy<Value = Case> {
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
fn broken_phase_and_dilated_kernels_fail_the_comparison() {
    if !ops::conv::kernel::available() {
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
fn a_strided_convolution_of_several_passes_matches_f64() {
    if !ops::conv::kernel::available() {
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
    assert!(taps > ops::conv::kernel::taps_per_pass(taps, c.cout), "the taps must take several passes");
    assert!(c.cout * 32 * 4 <= ops::conv::kernel::SUMS_BYTES, "the sums must fit their buffer");
    // the forward on the phase kernels, not the lane path that takes it by default
    tweak(|k| k.lanes = false);
    let (sound, broken) = (phase_matches_f64(&c, false), phase_matches_f64(&c, true));
    tweak(|k| k.lanes = true);
    assert!(sound.is_ok(), "the sound kernels pass");
    assert!(broken.is_err(), "the broken kernels must fail");
}

/// Strided cases of 32-80 output channels, the lane path's (`lanes.rs`): forward and
/// weight gradient reading the input where it lies, over every border region that
/// padding 0-2 against kernels 1-3 and dilation 1-3 make, channel counts across the
/// kernel's register blocks (and past 64), and positions across its block tails.
fn lanes_case(n: usize) -> impl Strategy<Value = Case> {
    (phase_case(n), 32usize..=80, 0usize..=3, 2usize..=3).prop_map(move |(mut c, cout, extra, last)| {
        // the path takes 64 taps or more
        (c.cout, c.cin) = (cout, taps_of(&c.k) + extra);
        c.stride[n - 1] = last;
        c
    })
}

/// The fewest channels that make 64 taps of kernel `k`.
fn taps_of(k: &[usize]) -> usize {
    64usize.div_ceil(k.iter().product())
}

/// The lane path (on, and off: the phase kernels) against the direct f64 convolution; with
/// `broken`, the lane path's run drops a tap of every region (the phase kernels' run stays
/// sound, so a failure is the lane path's).
fn lanes_matches_f64(c: &Case, broken: bool) -> Result<(), TestCaseError> {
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
fn forward_bits(c: &Case, transpose: bool, lanes: bool) -> Vec<u32> {
    let inputs = conv_inputs(c, transpose);
    let g = autograd::Graph::<f32>::inference();
    let v: Vec<_> = inputs.iter().map(|a| g.constant(a.mapv(|x| x as f32))).collect();
    tweak(|k| k.lanes = lanes);
    let y = match (c.size.len(), transpose) {
        (2, false) => ops::conv2d(&v[0], &v[1], v.get(2), a2(&c.stride), a2(&c.pad), a2(&c.dil)),
        (3, false) => ops::conv3d(&v[0], &v[1], v.get(2), a3(&c.stride), a3(&c.pad), a3(&c.dil)),
        (2, true) => {
            ops::conv_transpose2d(&v[0], &v[1], v.get(2), a2(&c.stride), a2(&c.pad), a2(&c.out_pad), a2(&c.dil))
        }
        _ => ops::conv_transpose3d(&v[0], &v[1], v.get(2), a3(&c.stride), a3(&c.pad), a3(&c.out_pad), a3(&c.dil)),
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
fn a_broken_lane_path_fails_the_comparison() {
    if !ops::conv::kernel::available() {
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

/// The f32 backward of a transposed convolution (both gradients from one phase split of
/// `dy`, `engine::forward_and_weight_grad`) against f64, and bit for bit against each
/// gradient asked for alone (which split `dy` on their own).
fn transpose_backward_matches_f64(c: &Case) -> Result<(), TestCaseError> {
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
            ops::conv_transpose2d(&v[0], &v[1], None, a2(&c.stride), a2(&c.pad), a2(&c.out_pad), a2(&c.dil))
        } else {
            ops::conv_transpose3d(&v[0], &v[1], None, a3(&c.stride), a3(&c.pad), a3(&c.out_pad), a3(&c.dil))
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
fn a_broken_transposed_backward_fails_the_comparison() {
    if !ops::conv::kernel::available() {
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
fn a_dilated_transposed_convolution_with_output_padding() {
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

/// Cases for the stride-2 Winograd (`winograd_s2.rs`): 3x3x3 kernels of stride 2 and
/// padding 1, 8-40 channels each way (the tile kernel's register blocks, partial ones),
/// inputs odd and even on every axis (partial 4x4x4 tiles; `dy` one longer than half of
/// an odd size), lines up to 70 wide (one to several tile rows per chunk, a partial last
/// vector of 16 tiles), batch 1-2, output padding 0 or 1.
fn s2_case() -> impl Strategy<Value = Case> {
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
fn s2_matches_f64(c: &Case, broken: bool) -> Result<(), TestCaseError> {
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
        ops::conv_transpose3d(&v[0], &v[1], v.get(2), a3(&c.stride), a3(&c.pad), a3(&c.out_pad), a3(&c.dil))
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
fn s2_fixed(batch: usize, cin: usize, cout: usize, size: Vec<usize>, out_pad: usize, seed: u64) -> Case {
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
fn a_broken_stride2_winograd_fails_the_comparison() {
    if !ops::conv::kernel::available() {
        eprintln!("no AVX2 or AVX-512: the stride-2 Winograd does not run on this CPU, nothing to break");
        return;
    }
    for (cin, cout, size) in [(8, 40, vec![5, 6, 19]), (40, 8, vec![4, 7, 8])] {
        let c = s2_fixed(2, cin, cout, size, 1, 11);
        assert!(s2_matches_f64(&c, false).is_ok(), "{cin} -> {cout}: the sound kernels pass");
        assert!(s2_matches_f64(&c, true).is_err(), "{cin} -> {cout}: the broken kernels must fail");
    }
}

/// Cases for the stride-2 Winograd's forward (`winograd_s2/forward.rs`), which takes
/// 64 output channels and 31 output columns or more: 8-40 input channels, 64-76 output
/// (the tile kernel's register blocks, partial ones), depth and rows 1-7 (odd and even:
/// partial 2x2x2 tiles, one to several tile rows a chunk), 61-96 columns (31-48 outputs:
/// one and two vectors of 16 tiles, partial ones).
fn s2_forward_case() -> impl Strategy<Value = Case> {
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
fn s2_forward_matches_f64(c: &Case, broken: bool) -> Result<(), TestCaseError> {
    use autograd::{Float, Graph};
    let inputs = conv_inputs(c, false);
    fn forward<T: Float>(inputs: &[autograd::ndarray::ArrayD<f64>], c: &Case) -> autograd::ndarray::ArrayD<T> {
        let g = Graph::<T>::inference();
        let v: Vec<_> = inputs.iter().map(|a| g.constant(a.mapv(T::from_f64))).collect();
        ops::conv3d(&v[0], &v[1], v.get(2), a3(&c.stride), a3(&c.pad), a3(&c.dil)).value().clone()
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
fn s2_weight_grad_matches_f64(c: &Case, broken: bool) -> Result<(), TestCaseError> {
    use autograd::{Float, Graph};
    let inputs = conv_inputs(c, false);
    fn dw<T: Float>(inputs: &[autograd::ndarray::ArrayD<f64>], c: &Case) -> autograd::ndarray::ArrayD<T> {
        let g = Graph::<T>::new();
        let x = g.constant(inputs[0].mapv(T::from_f64));
        let w = g.param(inputs[1].mapv(T::from_f64));
        let y = ops::conv3d(&x, &w, None, a3(&c.stride), a3(&c.pad), a3(&c.dil));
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
fn a_broken_stride2_winograd_forward_fails_the_comparison() {
    if !ops::conv::kernel::available() {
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

/// `conv2d_relu` / `conv3d_relu` against the convolution then `relu`, bit for bit, in f32
/// and f64: on a graph that records nothing (one fused op: the ReLU inside the Winograd
/// output transforms, F(2x4x4) forced in half the 3-D cases, or one pass after the other
/// kernels) and on a recording graph (the two ops, gradients included). The outputs have
/// both signs, so a ReLU left out fails the comparison.
fn conv_relu_is_conv_then_relu(c: &Case, f244: bool) -> Result<(), TestCaseError> {
    use autograd::ndarray::ArrayD;
    fn run<T: autograd::Float>(c: &Case, v: &[ArrayD<f64>], fused: bool, record: bool) -> Vec<Vec<u64>> {
        let t = |a: &ArrayD<f64>| a.mapv(T::from_f64);
        let g = if record { autograd::Graph::<T>::new() } else { autograd::Graph::<T>::inference() };
        let vars: Vec<_> = v.iter().map(|a| if record { g.param(t(a)) } else { g.constant(t(a)) }).collect();
        let b = vars.get(2);
        let n = c.size.len();
        let y = match (n, fused) {
            (2, true) => ops::conv2d_relu(&vars[0], &vars[1], b, a2(&c.stride), a2(&c.pad), a2(&c.dil)),
            (2, false) => ops::conv2d(&vars[0], &vars[1], b, a2(&c.stride), a2(&c.pad), a2(&c.dil)).relu(),
            (_, true) => ops::conv3d_relu(&vars[0], &vars[1], b, a3(&c.stride), a3(&c.pad), a3(&c.dil)),
            (_, false) => ops::conv3d(&vars[0], &vars[1], b, a3(&c.stride), a3(&c.pad), a3(&c.dil)).relu(),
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
fn conv_relu_is_one_op_in_inference() {
    let g = autograd::Graph::<f32>::inference();
    let x = g.constant(rand_arr(3, &[1, 8, 6, 10, 12]).mapv(|v| v as f32));
    let w = g.constant(rand_arr(4, &[16, 8, 3, 3, 3]).mapv(|v| v as f32));
    let before = g.len();
    let y = ops::conv3d_relu(&x, &w, None, [1; 3], [1; 3], [1; 3]);
    assert_eq!(g.len(), before + 1, "one node for the fused op");
    assert!(y.value().iter().all(|&v| v >= 0.0 && v.to_bits() != (-0.0f32).to_bits()));
    let plain = ops::conv3d(&x, &w, None, [1; 3], [1; 3], [1; 3]);
    assert!(plain.value().iter().any(|&v| v < 0.0), "the case has negative outputs to clip");
}
