//! Layers and the stereo networks under PyTorch's parameter names: GwcNet-G/GC, PSMNet,
//! SpixelNet, and the training head that attaches to any of them through [`CostNet`]
//! (SCVE, GwcNet-GC-TH, PSMNet-TH), with the published weight initialisation and presets;
//! and the contract between a network and the training loss: [`StereoOutputs`], what a
//! network hands the loss, and [`Kernels`], whether the head's fused ops or their tape-op
//! references run.
//!
//! | module | holds |
//! |---|---|
//! | [`network`] | the table of networks (one line each): names, build, forward |
//! | [`stereo`] | [`CostNet`], the one interface between a cost-volume network and what follows |
//! | [`gwcnet`], [`psmnet`], [`msnet`], [`pcwnet`], [`spixelnet`] | the networks, under the published key names |
//! | [`head`] | the SCVE training head, attachable to any [`CostNet`] |
//! | [`layers`], [`init`], [`preset`] | layers under PyTorch's names, the published initialisation, the sizes |
//! | [`ctx`] | what a forward reads and writes: graph, parameters, buffers, mode |
//! | [`outputs`], [`kernels`] | the model -> loss contract: [`StereoOutputs`], [`Kernels`] |
//!
//! Depends on `autograd` and `ops`; `losses` reads this crate's contract, never the reverse.

pub mod ctx;
pub mod gwcnet;
pub mod head;
pub mod init;
pub mod kernels;
pub mod layers;
pub mod msnet;
pub mod network;
pub mod outputs;
pub mod pcwnet;
pub mod preset;
pub mod psmnet;
pub mod spixelnet;
pub mod stereo;

pub use ctx::Ctx;
pub use head::{TrainingHead, WithHead};
pub use kernels::Kernels;
pub use network::{HeadKind, Kind, Network};
pub use outputs::StereoOutputs;
pub use preset::Preset;
pub use stereo::{CostNet, Excite, StereoModel, STAGE_WEIGHTS};
