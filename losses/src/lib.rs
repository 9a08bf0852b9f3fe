//! The SCVE training head and the stereo metrics. One file per term, each reading like its
//! equation (the numbers are the paper's):
//!
//! - [`smooth_l1`]: the regression loss `L_reg`.
//! - [`superpixel_ce`]: `L_sce`, Eq. 2, 3, 6.
//! - [`pixel_ce`]: `L_ce`, the pixel-level baseline.
//! - [`conf_nll`]: the confidence regulariser.
//! - [`recon`]: `L_recon`, Eq. 7 (disparity and colour variants).
//! - [`total`]: Eq. 8 with the ablation switches.
//! - [`metrics`]: EPE, bad-1/2/3, D1, SEE.

pub mod conf_nll;
pub mod mask;
pub mod metrics;
pub mod pixel_ce;
pub mod recon;
pub mod smooth_l1;
pub mod superpixel_ce;
pub mod total;

pub use conf_nll::{conf_nll, conf_nll_logits};
pub use mask::{masked_mean, valid_mask};
pub use metrics::{mean_over_images, metrics, per_image, Metrics};
pub use ops;
pub use pixel_ce::pixel_ce;
pub use recon::{recon_loss, FeatureNorm};
pub use smooth_l1::{regression_loss, smooth_l1};
pub use superpixel_ce::superpixel_ce;
pub use total::{total_loss, CeKind, HeadConfig, LossParts, ReconKind};
