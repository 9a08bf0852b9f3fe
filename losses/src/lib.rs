//! The SCVE training head (Eq. 2-8 of the paper) and the stereo metrics.

pub use ops;
