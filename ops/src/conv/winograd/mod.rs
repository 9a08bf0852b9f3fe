//! Winograd convolution for f32: F(2x2x2, 3x3x3) for a stride-1 3x3x3 kernel and
//! F(2x2, 3x3) for a 2-D 3x3 one (a 1x3x3 kernel, see `geometry.rs`). At
//! [`super::Accuracy::Fast`] (the default) the 2-D forward (and so the input gradient) takes
//! F(4x4, 3x3) instead (`f43.rs`, through the same chunked driver, [`scheme::Scheme`]),
//! and long 3-D lines F(2x4x4, 3x3x3); the weight gradient takes the forward's scheme.
//!
//! Along an axis of kernel 3, F(2, 3) computes two outputs of a 4-long input tile `d` as
//! `A^T [(G g) .* (B^T d)]` with
//! ```text
//! B^T = [1  0 -1  0]    G = [1    0   0 ]    A^T = [1 1  1  0]
//!       [0  1  1  0]        [1/2 1/2 1/2]          [0 1 -1 -1]
//!       [0 -1  1  0]        [1/2 -1/2 1/2]
//!       [0  1  0 -1]        [0    0   1 ]
//! ```
//! and the 3-D transform is that product on every axis (Lavin and Gray, "Fast Algorithms
//! for Convolutional Neural Networks", 2016). Per 2x2x2 output tile and channel pair it
//! takes 64 multiplies where the direct convolution takes 216 (3.4x fewer; 2.25x in 2-D):
//! - the weight, once: `U[p, ci, co]`, the 64 (16 in 2-D) transformed points `p` of
//!   `w[co, ci]`;
//! - per chunk of tiles: the input transform `V[p, ci, t]`, then for every point one GEMM
//!   `M[p, co, t] = sum_ci U[p, ci, co] V[p, ci, t]` on the tile kernel (`conv/kernel.rs`, the
//!   rows of `V[p]` are its right operand as they lie), then the output transform of `M`.
//!
//! The weight gradient is the same algorithm transposed ([`weight_grad()`]): `V` as above,
//! the output gradient transformed by `A` (`D[p, co, t]`), one GEMM per point summing
//! `V[p] D[p]^T` over the tiles (`conv/outer_kernel.rs` or `conv/dot_kernel.rs`), and `G^T` back to
//! the taps. The input gradient is a stride-1 convolution of `dy` with the flipped kernel
//! (`conv/engine.rs`), so the forward.
//!
//! Tiles are grouped by rows (image, tile depth, tile row) of whole tile lines. The
//! transforms take 16 tiles of a row at once, one vector lane each (`simd/`), with the whole
//! 4x4x4 patch in registers: the input is read where it lies (masked loads supply the
//! zero padding, one permute splits a line's even and odd columns), and the outputs are
//! written straight into `y`. Each row belongs to one chunk, so every output is written
//! once and sums in a fixed order whatever the threads. f64 keeps the direct convolution,
//! so its parity stays exact; f32 differs from it by rounding only (the transforms'
//! coefficients are 0, +-1/2 and +-1).

//!
//! | file | holds |
//! |---|---|
//! | `driver.rs` | [`forward`], [`forward_relu`], [`weight_grad()`]: which algorithm, and the chunked forward |
//! | `scheme.rs` | the tiling in rows and chunks, the [`scheme::Scheme`] trait of an algorithm |
//! | `transforms.rs` | `G`, `B^T`, `A^T`, `A` of F(2, 3), the weight transform, the masked line loads |
//! | `f23.rs` | F(2x2x2, 3x3x3) and F(2x2, 3x3) as a scheme |
//! | `f43.rs` | F(4x4, 3x3) and F(2x4x4, 3x3x3) as a scheme |
//! | `weight_grad.rs` | the weight gradient by any scheme |
//! | `s2/` | the stride-2 3x3x3 convolution by F(2, 3) on its input's phases |
//!
//! Dependencies run one way: `driver` <- `f23`, `f43`, `weight_grad` <- `scheme`,
//! `transforms`; `s2` takes `scheme` and `transforms` alone.

#[cfg(target_arch = "x86_64")]
mod driver;
#[cfg(target_arch = "x86_64")]
mod f23;
#[cfg(target_arch = "x86_64")]
mod f43;
pub mod s2;
#[cfg(target_arch = "x86_64")]
pub(crate) mod scheme;
#[cfg(target_arch = "x86_64")]
pub(crate) mod transforms;
#[cfg(target_arch = "x86_64")]
mod weight_grad;

#[cfg(target_arch = "x86_64")]
pub use driver::{forward, forward_relu, weight_grad};
