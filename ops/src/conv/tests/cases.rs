//! The random convolution cases that the convolution tests share: those of the ops crate
//! beside the kernels (`conv/tests/`) and the workspace's public-API tests
//! (`tests/ops_conv.rs`, which includes this file). It names nothing of either crate but
//! `super::geometry`, which both provide.
#![allow(dead_code)]

use autograd::ndarray::{ArrayD, IxDyn};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};

use super::geometry::{conv_out, conv_transpose_out};

/// Uniform(-1, 1) array of `shape` from `seed`.
pub fn rand_arr(seed: u64, shape: &[usize]) -> ArrayD<f64> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    ArrayD::from_shape_fn(IxDyn(shape), |_| rng.random_range(-1.0..1.0))
}

/// A convolution: sizes, kernel and attributes per axis, bias or not, the inputs' seed.
#[derive(Debug, Clone)]
pub struct Case {
    pub batch: usize,
    pub cin: usize,
    pub cout: usize,
    pub size: Vec<usize>,
    pub k: Vec<usize>,
    pub stride: Vec<usize>,
    pub pad: Vec<usize>,
    pub dil: Vec<usize>,
    pub out_pad: Vec<usize>,
    pub bias: bool,
    pub seed: u64,
}

/// Small cases of `n` axes for the gradchecks: strides 1-3, padding 0-2, dilation 1-2,
/// output padding below the stride.
pub fn case(n: usize) -> impl Strategy<Value = Case> {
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

/// `x`, `w` (transposed: `[cin, cout, k..]`) and the bias if any.
pub fn conv_inputs(c: &Case, transpose: bool) -> Vec<ArrayD<f64>> {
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

/// Whether the convolution has an output on every axis.
pub fn fits(c: &Case) -> bool {
    (0..c.size.len()).all(|a| conv_out(c.size[a], c.k[a], c.stride[a], c.pad[a], c.dil[a]).is_some())
}

/// Whether the transposed convolution has an output on every axis.
pub fn fits_transpose(c: &Case) -> bool {
    (0..c.size.len())
        .all(|a| conv_transpose_out(c.size[a], c.k[a], c.stride[a], c.pad[a], c.dil[a], c.out_pad[a]).is_some())
}

pub fn a2(v: &[usize]) -> [usize; 2] {
    [v[0], v[1]]
}
pub fn a3(v: &[usize]) -> [usize; 3] {
    [v[0], v[1], v[2]]
}
