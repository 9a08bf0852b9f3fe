//! Stereo-network ops with forward and backward kernels side by side (convolutions,
//! normalisation, pooling, resampling, cost volumes, superpixel ops), built on `autograd`.

pub mod batch_norm;
pub mod conv;
pub mod interpolate;
pub mod parallel;
pub mod pool;

pub use autograd;
pub use batch_norm::batch_norm;
pub use conv::{conv2d, conv3d, conv_transpose2d, conv_transpose3d};
pub use interpolate::{interpolate_bilinear, interpolate_nearest, interpolate_trilinear};
pub use pool::avg_pool2d;
