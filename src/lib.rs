//! The `scve` library: the parity runner, benchmarks, the optimiser and (as they land)
//! data, training and evaluation. The binary `scve` is a thin command line over it.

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
