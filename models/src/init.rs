//! Weight initialisation as the published code does it.

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::Float;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Uniform};

/// How a convolution's weight (and bias) start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    /// GwcNet's `init_like_official`: `N(0, sqrt(2 / (k^dims * out_channels)))`; a bias
    /// keeps PyTorch's default.
    Official,
    /// SpixelFCN: Kaiming normal with negative slope `a` (fan-in), bias 0.
    KaimingNormal(f64),
    /// PyTorch's defaults: weight and bias uniform in `+-1 / sqrt(fan_in)`.
    TorchDefault,
}

/// `fan_in` as PyTorch computes it: `weight.size(1) * receptive field` (for a transposed
/// convolution that is its output channels).
pub fn fan_in(shape: &[usize]) -> usize {
    shape[1] * shape[2..].iter().product::<usize>()
}

fn sample<T: Float>(shape: &[usize], rng: &mut ChaCha8Rng, d: impl Distribution<f64>) -> ArrayD<T> {
    ArrayD::from_shape_fn(IxDyn(shape), |_| T::from_f64(d.sample(rng)))
}

/// A convolution weight of `shape` (`[out, in, k..]`, or `[in, out, k..]` transposed;
/// `out_channels` is the module's output channel count).
pub fn weight<T: Float>(init: Init, shape: &[usize], out_channels: usize, rng: &mut ChaCha8Rng) -> ArrayD<T> {
    match init {
        Init::Official => {
            let n = shape[2..].iter().product::<usize>() * out_channels;
            sample(shape, rng, Normal::new(0.0, (2.0 / n as f64).sqrt()).expect("positive std"))
        }
        Init::KaimingNormal(a) => {
            let std = (2.0 / (1.0 + a * a)).sqrt() / (fan_in(shape) as f64).sqrt();
            sample(shape, rng, Normal::new(0.0, std).expect("positive std"))
        }
        Init::TorchDefault => uniform(shape, fan_in(shape), rng),
    }
}

/// A bias of `n` for a weight of `weight_shape`.
pub fn bias<T: Float>(init: Init, n: usize, weight_shape: &[usize], rng: &mut ChaCha8Rng) -> ArrayD<T> {
    match init {
        Init::KaimingNormal(_) => ArrayD::zeros(IxDyn(&[n])),
        Init::Official | Init::TorchDefault => uniform(&[n], fan_in(weight_shape), rng),
    }
}

fn uniform<T: Float>(shape: &[usize], fan_in: usize, rng: &mut ChaCha8Rng) -> ArrayD<T> {
    let b = 1.0 / (fan_in.max(1) as f64).sqrt();
    let u = Uniform::new_inclusive(-b, b).expect("valid bounds");
    ArrayD::from_shape_fn(IxDyn(shape), |_| T::from_f64(u.sample(rng)))
}

/// A seeded generator for a network's initial weights.
pub fn rng(seed: u64) -> ChaCha8Rng {
    use rand::SeedableRng;
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let _: u32 = r.random();
    r
}
