//! Stereo-network ops with forward and backward kernels side by side (convolutions,
//! normalisation, pooling, resampling, cost volumes, superpixel ops), built on `autograd`.

pub mod conv;
pub mod parallel;

pub use autograd;
pub use conv::{conv2d, conv3d, conv_transpose2d, conv_transpose3d};
