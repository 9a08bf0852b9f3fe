//! The `matmul` suite: f32 GEMM through the tape's `matmul` (forward only) and through the
//! raw kernel, at the sizes that matter for convolutions.

use autograd::ndarray::{Array2, ArrayD, IxDyn};
use autograd::{gemm, Graph};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{measure, Measurement};

fn random(shape: &[usize], seed: u64) -> ArrayD<f32> {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    ArrayD::from_shape_fn(IxDyn(shape), |_| r.random_range(-1.0f32..1.0))
}

/// `[m,k] x [k,n]` through the raw GEMM.
fn raw(name: &str, m: usize, k: usize, n: usize) -> Option<Measurement> {
    let a = random(&[m, k], 1).into_dimensionality::<autograd::ndarray::Ix2>().expect("2-D");
    let b = random(&[k, n], 2).into_dimensionality::<autograd::ndarray::Ix2>().expect("2-D");
    let mut c = Array2::<f32>::zeros((m, n));
    measure(name, Some(2.0 * (m * k * n) as f64), || gemm(1.0, &a.view(), &b.view(), 0.0, &mut c.view_mut()))
}

pub fn suite() -> Vec<Measurement> {
    let a = std::rc::Rc::new(random(&[1024, 1024], 3));
    let b = std::rc::Rc::new(random(&[1024, 1024], 4));
    let tape = measure("matmul_f32_1024x1024x1024", Some(2.0 * 1024f64.powi(3)), || {
        let g = Graph::<f32>::inference();
        let y = g.constant_shared(a.clone()).matmul(&g.constant_shared(b.clone()));
        std::hint::black_box(y.value());
    });
    [
        tape,
        raw("gemm_f32_1024x1024x1024", 1024, 1024, 1024),
        raw("gemm_f32_8192x864x32", 8192, 864, 32),
        raw("gemm_f32_32x864x8192", 32, 864, 8192),
    ]
    .into_iter()
    .flatten()
    .collect()
}
