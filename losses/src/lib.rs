//! The SCVE training head and the stereo metrics. One file per term, each reading like its
//! equation (the numbers are the paper's) and its options; [`registry`] lists them and
//! [`total`] sums them:
//!
//! - [`smooth_l1`]: the regression loss `L_reg` (term `regression`).
//! - [`ce`]: the cross-entropy term, with [`superpixel_ce`] (`L_sce`, Eq. 2, 3, 6) or
//!   [`pixel_ce`] (`L_ce`, the pixel-level baseline) against the Laplace ground truth.
//! - [`conf_nll`]: the confidence regulariser (term `nll`).
//! - [`recon`]: `L_recon`, Eq. 7, disparity and colour variants (term `recon`).
//! - [`smoothness`]: an edge-aware smoothness of the disparity (term `smoothness`).
//! - [`total`]: the weighted sum, Eq. 8 with the paper's weights.
//! - [`config`]: the head's settings as plain data (every term's weight and options);
//!   [`switches`]: the one place where `--term` and the paper's shorthands (`--ce`,
//!   `--lambda`, `--recon`, `--mu`, `--pos-weight`) become those settings.
//! - [`terms`]: the [`Term`] trait and what a term reads; [`stages`]: the stage weights.
//! - [`metrics`]: EPE, bad-1/2/3, D1, SEE.
//!
//! Dependencies: `models` (the network's [`models::StereoOutputs`] and the
//! fused-or-reference [`models::Kernels`]) <- this crate. Inside it, the term files read
//! `config`, `terms` and `stages`; `registry` reads the term files; `switches` and `total`
//! read the registry: no module reads one that reads it back.
//!
//! Every fused term (`smooth_l1`, `pixel_ce`, `superpixel_ce`) has a `*_reference` beside it
//! built from tape ops alone.

pub mod ce;
pub mod conf_nll;
pub mod config;
pub mod mask;
pub mod metrics;
pub mod pixel_ce;
pub mod recon;
pub mod registry;
pub mod smooth_l1;
pub mod smoothness;
pub mod stages;
pub mod superpixel_ce;
pub mod switches;
pub mod terms;
pub mod total;

pub use ce::CeKind;
pub use conf_nll::{conf_nll, conf_nll_logits};
pub use config::{HeadConfig, TermOption};
pub use mask::{masked_mean, valid_mask};
pub use metrics::{mean_over_images, metrics, on_discontinuity, per_image, Metrics};
pub use models;
pub use ops;
pub use pixel_ce::{pixel_ce, pixel_ce_reference};
pub use recon::ReconKind;
pub use recon::{recon_loss, FeatureNorm};
pub use registry::{register, registry};
pub use smooth_l1::{regression_loss, smooth_l1, smooth_l1_reference};
pub use smoothness::edge_aware_smoothness;
pub use superpixel_ce::{superpixel_ce, superpixel_ce_reference};
pub use switches::{Settings, Shorthands, TermArg};
pub use terms::{Term, TermInputs};
pub use total::{total_loss, LossParts};
