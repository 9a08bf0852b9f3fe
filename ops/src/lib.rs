//! Stereo-network ops with forward and backward kernels (convolutions, normalisation,
//! pooling, resampling, cost volumes, superpixel ops), built on `autograd`.

pub use autograd;
