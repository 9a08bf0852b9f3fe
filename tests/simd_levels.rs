//! The convolution kernels on AVX2 against the same kernels on AVX-512, bit for bit
//! (`ops/src/conv/simd/`): forwards, both gradients and transposed convolutions, over the
//! paths (Winograd in 2-D and 3-D, F(2x2x2) and F(2x4x4), the stride-2 Winograd, the lane, phase, dilated, dot
//! and outer-product kernels). It needs a CPU with AVX-512 (where AVX2 can be forced);
//! elsewhere it says so and checks nothing.

mod common;

use autograd::ndarray::ArrayD;
use autograd::{Graph, Var};
use common::rand_arr;
use ops::conv::geometry::{conv_out, conv_transpose_out};
use proptest::prelude::*;

/// One convolution: 2-D when `size` has two axes; `transpose` for a transposed one.
#[derive(Debug, Clone)]
struct Conv {
    batch: usize,
    cin: usize,
    cout: usize,
    size: Vec<usize>,
    k: usize,
    stride: usize,
    pad: usize,
    dil: usize,
    transpose: bool,
    seed: u64,
}

/// The output and the gradients of `sum(y * y) / 2` for the input, the weight and the bias,
/// all as bits.
fn bits(c: &Conv) -> Vec<Vec<u32>> {
    let n = c.size.len();
    let mut xs = vec![c.batch, c.cin];
    xs.extend(&c.size);
    let mut ws = if c.transpose { vec![c.cin, c.cout] } else { vec![c.cout, c.cin] };
    ws.extend(vec![c.k; n]);
    let g = Graph::<f32>::new();
    let p = |seed: u64, shape: &[usize]| g.param(rand_arr(seed, shape).mapv(|v| v as f32));
    let v: Vec<Var<f32>> = vec![p(c.seed, &xs), p(c.seed ^ 1, &ws), p(c.seed ^ 2, &[c.cout])];
    let (s, pd, d, op) = (c.stride, c.pad, c.dil, (c.stride > 1) as usize);
    let y = match (n, c.transpose) {
        (2, false) => ops::conv2d(&v[0], &v[1], Some(&v[2]), [s; 2], [pd; 2], [d; 2]),
        (2, true) => ops::conv_transpose2d(&v[0], &v[1], Some(&v[2]), [s; 2], [pd; 2], [op; 2], [d; 2]),
        (_, false) => ops::conv3d(&v[0], &v[1], Some(&v[2]), [s; 3], [pd; 3], [d; 3]),
        (_, true) => ops::conv_transpose3d(&v[0], &v[1], Some(&v[2]), [s; 3], [pd; 3], [op; 3], [d; 3]),
    };
    let grads = y.backward_with(y.value().clone());
    let as_bits = |a: &ArrayD<f32>| a.iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
    let mut out = vec![as_bits(y.value())];
    out.extend(v.iter().map(|v| as_bits(grads.get(v).expect("gradient"))));
    out
}

fn fits(c: &Conv) -> bool {
    let op = (c.stride > 1) as usize;
    c.size.iter().all(|&n| {
        if c.transpose {
            conv_transpose_out(n, c.k, c.stride, c.pad, c.dil, op).is_some()
        } else {
            conv_out(n, c.k, c.stride, c.pad, c.dil).is_some()
        }
    })
}

/// Whether AVX2 can be compared with AVX-512 here; says so when not.
fn both_sets() -> bool {
    let here = std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma");
    if !here {
        eprintln!("notice: no AVX-512 on this CPU, so AVX2 is not compared with it here");
    }
    here
}

/// The level switch is process-wide: the tests of this file take turns with it.
static LEVEL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn same_bits_on_both_sets(c: &Conv) -> Result<(), TestCaseError> {
    let _turn = LEVEL.lock().unwrap_or_else(|e| e.into_inner());
    ops::conv::knobs::set_avx2_only(false);
    let wide = bits(c);
    ops::conv::knobs::set_avx2_only(true);
    let narrow = bits(c);
    ops::conv::knobs::set_avx2_only(false);
    for (what, (a, b)) in
        ["output", "input gradient", "weight gradient", "bias gradient"].iter().zip(wide.iter().zip(&narrow))
    {
        prop_assert!(a == b, "{:?}: the {} differs between AVX-512 and AVX2", c, what);
    }
    Ok(())
}

/// The networks' shapes, one per path.
#[test]
fn every_path_gives_the_same_bits_on_avx2_and_avx512() {
    if !both_sets() {
        return;
    }
    let conv = |cin, cout, size: &[usize], k, stride, pad, dil, transpose| Conv {
        batch: 1,
        cin,
        cout,
        size: size.to_vec(),
        k,
        stride,
        pad,
        dil,
        transpose,
        seed: (cin * 31 + cout) as u64,
    };
    let cases = [
        // Winograd 3-D and 2-D, with the outer-product and the dot kernel's weight gradients
        conv(32, 32, &[6, 9, 21], 3, 1, 1, 1, false),
        conv(8, 20, &[5, 7, 33], 3, 1, 1, 1, false),
        conv(32, 48, &[18, 37], 3, 1, 1, 1, false),
        // F(2x4x4, 3x3x3): lines of 64 and 512 tiles
        conv(16, 24, &[16, 16, 64], 3, 1, 1, 1, false),
        // the stride-2 Winograd (a strided convolution's input gradient) and the lane path
        conv(32, 64, &[10, 8, 34], 3, 2, 1, 1, false),
        conv(64, 32, &[5, 4, 17], 3, 2, 1, 1, true),
        conv(32, 64, &[20, 45], 3, 2, 1, 1, false),
        // the phase kernels (few output channels), dilated convolutions, 1x1
        conv(3, 16, &[22, 41], 3, 2, 1, 1, false),
        conv(16, 16, &[19, 30], 3, 1, 2, 2, false),
        conv(40, 24, &[13, 27], 1, 1, 0, 1, false),
    ];
    for c in &cases {
        same_bits_on_both_sets(c).unwrap();
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    /// Random shapes across every tile and tail, strides, dilations and transposition.
    #[test]
    fn random_convolutions_give_the_same_bits(
        (batch, cin, cout) in (1usize..=2, 1usize..=40, 1usize..=40),
        size in prop::collection::vec(1usize..=24, 2..=3),
        (k, stride, pad, dil) in (1usize..=3, 1usize..=2, 0usize..=2, 1usize..=2),
        transpose in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let c = Conv { batch, cin, cout, size, k, stride, pad, dil, transpose, seed };
        prop_assume!(fits(&c));
        if both_sets() {
            same_bits_on_both_sets(&c)?;
        }
    }
}
