//! The `scve` library: data (readers, lists, the synthetic generator), the optimiser,
//! checkpoints and the PyTorch reader, training (the step, the loop, gradient statistics)
//! and evaluation, the ablation, the parity runner, benchmarks, plots and the whole-network
//! gradient check. The binary `scve` is the command line over it.

pub mod ablate;
pub mod bench;
pub mod checkpoint;
pub mod data;
pub mod demo;
pub mod grad_plot;
pub mod info;
pub mod inspect;
pub mod netcheck;
pub mod optim;
pub mod parity;
pub mod plot;
pub mod predict;
pub mod progress;
pub mod threads;
pub mod torch;
pub mod train;

pub use autograd;
pub use losses;
pub use models;
pub use ops;
