//! Stereo-network ops with forward and backward kernels side by side (convolutions,
//! normalisation, pooling, resampling, cost volumes, regression, superpixel ops), built on
//! `autograd`.
//!
//! | module | holds |
//! |---|---|
//! | [`conv`] | 2-D/3-D (transposed) convolutions: `plan.rs` decides which kernel runs each pass (its doc has the table), `engine.rs` matches on the plan, `geometry.rs` the shapes, `winograd/` the Winograd kernels, `phase.rs`, `lanes.rs`, `dilated.rs` and the GEMM micro-kernels, `simd/` the AVX2/AVX-512 layer, `knobs.rs` the test switches (`test-hooks`), `tests/` the kernels' own tests |
//! | [`batch_norm`] | batch norm in train and eval mode, fused with ReLU |
//! | [`pool`], [`interpolate`] | average pooling; nearest, bilinear and trilinear resampling |
//! | [`cost_volume`] | GwcNet's group-wise correlation and concatenation volumes |
//! | [`interlace`] | MobileStereoNet's interlaced volume, with its per-disparity matching network |
//! | [`correlation`], [`warp`] | PCW-Net's refinement: the correlation window, the 1-D warp by a disparity |
//! | [`regression`] | soft-argmin and top-k disparity regression |
//! | [`laplace`] | the training head's Laplace ground truth |
//! | [`superpixel`] | superpixel labels, pooling and up-sampling (SpixelNet's ops) |
//! | [`layout`], [`parallel`] | contiguous views, and the deterministic parallel loops |
//!
//! Depends on `autograd` alone; `models` and everything above it build on this crate.

pub mod batch_norm;
pub mod conv;
pub mod correlation;
pub mod cost_volume;
pub mod interlace;
pub mod interpolate;
pub mod laplace;
pub mod layout;
pub mod parallel;
pub mod pool;
pub mod regression;
pub mod superpixel;
pub mod warp;

pub use autograd;
pub use batch_norm::{batch_norm, batch_norm_relu};
pub use conv::{
    conv2d, conv2d_grouped, conv2d_relu, conv3d, conv3d_relu, conv_transpose2d, conv_transpose3d, count_macs,
};
pub use correlation::corr_window;
pub use cost_volume::{concat_volume, gwc_volume};
pub use interlace::{interlace, interlaced_volume};
pub use interpolate::{interpolate_bilinear, interpolate_nearest, interpolate_trilinear};
pub use laplace::laplace_gt;
pub use pool::avg_pool2d;
pub use regression::{disparity_regression, topk_regression, topk_selection};
pub use superpixel::{scatter_mean, spixel_labels, spixel_poolfeat, spixel_upfeat};
pub use warp::warp_x;
