//! The SCVE training head and the stereo metrics. One file per term, each reading like its
//! equation (the numbers are the paper's); [`terms`] registers them and [`total`] sums them:
//!
//! - [`smooth_l1`]: the regression loss `L_reg` (term `regression`).
//! - [`ce`]: the cross-entropy term, with [`superpixel_ce`] (`L_sce`, Eq. 2, 3, 6) or
//!   [`pixel_ce`] (`L_ce`, the pixel-level baseline) against the Laplace ground truth.
//! - [`conf_nll`]: the confidence regulariser (term `nll`).
//! - [`recon`]: `L_recon`, Eq. 7, disparity and colour variants (term `recon`).
//! - [`smoothness`]: an edge-aware smoothness of the disparity (term `smoothness`).
//! - [`total`]: the weighted sum, Eq. 8 with the paper's weights, and the switches.
//! - [`metrics`]: EPE, bad-1/2/3, D1, SEE.
//!
//! Every fused term (`smooth_l1`, `pixel_ce`, `superpixel_ce`) has a `*_reference` beside it
//! built from tape ops alone.

pub mod ce;
pub mod conf_nll;
pub mod mask;
pub mod metrics;
pub mod pixel_ce;
pub mod recon;
pub mod smooth_l1;
pub mod smoothness;
pub mod superpixel_ce;
pub mod terms;
pub mod total;

pub use conf_nll::{conf_nll, conf_nll_logits};
pub use mask::{masked_mean, valid_mask};
pub use metrics::{mean_over_images, metrics, on_discontinuity, per_image, Metrics};
pub use ops;
pub use pixel_ce::{pixel_ce, pixel_ce_reference};
pub use recon::{recon_loss, FeatureNorm};
pub use smooth_l1::{regression_loss, smooth_l1, smooth_l1_reference};
pub use smoothness::edge_aware_smoothness;
pub use superpixel_ce::{superpixel_ce, superpixel_ce_reference};
pub use terms::{registry, Term, TermInputs};
pub use total::{total_loss, CeKind, HeadConfig, LossParts, ReconKind};
