//! What the training loop tells its observers. The run's record (`metrics.jsonl`,
//! [`crate::record::MetricsLog`]) is written from these events, and the command line
//! draws its progress bars and pictures from them: nothing else leaves the loop.

use std::path::Path;

use autograd::ParamStore;
use losses::Metrics;
use models::Network;

use crate::data::dataset::Dataset;
use crate::grad_stats::GradRow;
use crate::step::StepStats;

/// One event of a run, in the order they happen.
pub enum Event<'a> {
    /// A resume from the checkpoint `from`, written after `epoch`.
    Resumed {
        from: &'a Path,
        epoch: usize,
    },
    /// `--loadckpt` with `--allow-fresh`: the keys the file lacked, left at initialisation.
    FreshKeys(&'a [String]),
    /// `--grad-stats`: the rows of a statistics step, measured before step `global` ran.
    GradStats {
        epoch: usize,
        global: usize,
        rows: &'a [GradRow],
    },
    /// Training step `step` of `of` in `epoch` (1-based), run-wide step `global`.
    Step {
        epoch: usize,
        step: usize,
        of: usize,
        global: usize,
        /// The loss, every term's value (before its weight) and the batch's metrics.
        stats: &'a StepStats,
        /// The learning rate the step updated with.
        lr: f64,
        /// The mean EPE over this epoch's steps so far.
        epe: f64,
        pairs_per_s: f64,
        /// Whether the step is a row of the record (`--summary-freq`, and each epoch's last).
        logged: bool,
    },
    /// Validation of `epoch` has evaluated `done` of its `of` images.
    Validating {
        epoch: usize,
        done: usize,
        of: usize,
    },
    /// The validation of `epoch` (0: before training), after run-wide step `global`.
    Validation {
        epoch: usize,
        global: usize,
        mean: &'a Option<Metrics>,
        probe: Probe<'a>,
    },
    /// A checkpoint was written (atomically).
    Checkpoint(&'a Path),
    EpochDone {
        epoch: usize,
        seconds: f64,
        data_wait: f64,
    },
}

/// The model as it was validated, for observers that look at its predictions (pictures).
pub struct Probe<'a> {
    pub net: &'a Network,
    pub store: &'a mut ParamStore<f32>,
    pub val: &'a Dataset,
}
