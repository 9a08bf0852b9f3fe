//! Training and evaluation as a library, for code that builds on the networks and the
//! loss without the command line. Nothing here prints, draws or parses flags: the `scve`
//! binary maps its flags onto [`config::TrainOptions`] and watches [`run::Event`]s to draw
//! progress bars and pictures.
//!
//! | module | holds |
//! |---|---|
//! | [`data`] | image, PFM and list readers, datasets, batches and their prefetching, augmentation, the synthetic generator and its dataset writer |
//! | [`optim`] | the [`optim::Optimizer`] trait: [`optim::Adam`] (GwcNet's), [`optim::Sgd`] with momentum |
//! | [`checkpoint`] | our safetensors checkpoints (atomic, with metadata), conversion, the shipped model |
//! | [`torch`] | the reader of PyTorch checkpoints (zip and legacy pickles), no Python needed |
//! | [`step`] | one training step `train_step(model, store, optimizer, loss, batch)`, evaluation, prediction |
//! | [`config`] | the training options as plain data (TOML, checkpoints) and their checked resolution |
//! | [`schedule`] | GwcNet's learning-rate schedule |
//! | [`run`] | the training loop, exact resume |
//! | [`events`] | what the loop tells its observers: step, validation (with the model, for pictures), checkpoint |
//! | [`record`] | the run's record: `metrics.jsonl` (written as an observer of the events), its repair on resume, the run lock |
//! | [`grad_stats`] | each loss term's gradient against the regression term's (`--grad-stats`) |
//! | [`netcheck`] | the whole-network gradient check against finite differences |
//! | [`eval`] | evaluation over a dataset and its JSON report |
//!
//! Depends on `autograd`, `ops`, `models` and `losses`; nothing depends on it but the app.

pub mod checkpoint;
pub mod config;
pub mod data;
pub mod eval;
pub mod events;
pub mod grad_stats;
pub mod netcheck;
pub mod optim;
pub mod record;
pub mod run;
pub mod schedule;
pub mod step;
pub mod torch;
