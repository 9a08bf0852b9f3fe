//! Stereo-network ops with forward and backward kernels side by side (convolutions,
//! normalisation, pooling, resampling, cost volumes, regression, superpixel ops), built on
//! `autograd`.

pub mod batch_norm;
pub mod conv;
pub mod cost_volume;
pub mod interpolate;
pub mod laplace;
pub mod layout;
pub mod parallel;
pub mod pool;
pub mod regression;
pub mod superpixel;

pub use autograd;
pub use batch_norm::{batch_norm, batch_norm_relu};
pub use conv::{conv2d, conv2d_relu, conv3d, conv3d_relu, conv_transpose2d, conv_transpose3d, count_macs};
pub use cost_volume::{concat_volume, gwc_volume};
pub use interpolate::{interpolate_bilinear, interpolate_nearest, interpolate_trilinear};
pub use laplace::laplace_gt;
pub use pool::avg_pool2d;
pub use regression::{disparity_regression, topk_regression, topk_selection};
pub use superpixel::{scatter_mean, spixel_labels, spixel_poolfeat, spixel_upfeat};
