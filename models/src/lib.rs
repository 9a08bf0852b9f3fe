//! Layers and the stereo networks (GwcNet-G/GC, SpixelNet, SCVE, GwcNet-GC-TH) under
//! PyTorch parameter names.

pub use ops;
