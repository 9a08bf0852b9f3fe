//! The `scve` application: the command line over the library crates, and what it draws.
//! Training, data, optimisers and checkpoints are the `trainer` crate; this crate maps
//! flags onto its plain-data configuration and watches its events (progress bars, the
//! pictures of `plots/`), and holds the commands that are tools rather than library: the
//! ablation, the parity runner, the benchmarks, `inspect`, `predict`/`infer`.

pub mod ablate;
pub mod bench;
pub mod cli;
pub mod colormap;
pub mod demo;
pub mod depth;
pub mod export;
pub mod grad_plot;
pub mod info;
pub mod inspect;
pub mod outputs;
pub mod pairs;
pub mod parity;
pub mod plot;
pub mod predict;
pub mod progress;
pub mod resize;
pub mod shipped;
pub mod threads;
pub mod train_plots;

pub use autograd;
pub use losses;
pub use models;
pub use ops;
pub use trainer;
