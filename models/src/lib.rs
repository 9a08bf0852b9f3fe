//! Layers and the stereo networks under PyTorch's parameter names: GwcNet-G/GC, SpixelNet,
//! SCVE and GwcNet-GC-TH, with the published weight initialisation and presets.

pub mod ctx;
pub mod gwcnet;
pub mod init;
pub mod layers;
pub mod network;
pub mod preset;
pub mod scve;
pub mod spixelnet;

pub use ctx::Ctx;
pub use network::{Kind, Network, Outputs};
pub use preset::Preset;
