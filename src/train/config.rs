//! The training configuration: defaults, then a TOML file (`--config`), then flags; every
//! value checked with an error naming the flag.

use std::path::PathBuf;

use losses::{CeKind, HeadConfig, ReconKind};
use models::{Kind, Preset};
use serde::{Deserialize, Serialize};

use crate::data::dataset::DatasetKind;
use crate::train::schedule::LrSchedule;

/// Every option, as given (flags or TOML keys of the same names, with `-` as `_`).
#[derive(Clone, Debug, Default, Serialize, Deserialize, clap::Args)]
#[serde(deny_unknown_fields)]
pub struct TrainOptions {
    /// Network: scve (default), gwcnet-gc, gwcnet-g, gwcnet-gc-th, psmnet, psmnet-th.
    #[arg(long)]
    pub model: Option<String>,
    /// Preset: small (default), tiny, official.
    #[arg(long)]
    pub preset: Option<String>,
    /// Maximum disparity, a multiple of 16 (default 64).
    #[arg(long)]
    pub maxdisp: Option<usize>,
    /// Dataset: synthetic (default), sceneflow, kitti, middlebury.
    #[arg(long)]
    pub dataset: Option<String>,
    /// Folder the list files' paths are relative to.
    #[arg(long)]
    pub datapath: Option<PathBuf>,
    /// Training list file (`left right disp` per line).
    #[arg(long)]
    pub trainlist: Option<PathBuf>,
    /// Validation list file.
    #[arg(long)]
    pub testlist: Option<PathBuf>,
    /// Synthetic training pairs (default 256).
    #[arg(long)]
    pub synthetic_train: Option<usize>,
    /// Synthetic validation pairs (default 32).
    #[arg(long)]
    pub synthetic_test: Option<usize>,
    /// Training crop HxW, multiples of 16 (default 64x128; synthetic training pairs are
    /// generated at this size plus a margin, validation pairs at this size).
    #[arg(long)]
    pub crop: Option<String>,
    /// Batch size (default 4).
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Epochs (default 8).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Learning rate (default 0.001).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Learning-rate schedule, GwcNet syntax "10,12,14,16:2" (default "6,7:2").
    #[arg(long)]
    pub lrepochs: Option<String>,
    /// Seed of weights, data order and crops (default 1).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output folder (default runs/<model>-<preset>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Initial weights (a checkpoint of ours or converted).
    #[arg(long)]
    pub loadckpt: Option<PathBuf>,
    /// With --loadckpt: keys the file lacks keep their fresh initialisation (fine-tuning
    /// SCVE from GwcNet-GC); they are listed.
    #[arg(long)]
    #[serde(default)]
    pub allow_fresh: bool,
    /// Cross-entropy term: sce (default for scve, gwcnet-gc-th), pixel, none.
    #[arg(long)]
    pub ce: Option<String>,
    /// Reconstruction term: disp (default for scve, gwcnet-gc-th), color, none.
    #[arg(long)]
    pub recon: Option<String>,
    /// Weight of the cross-entropy and NLL terms (default 1).
    #[arg(long)]
    pub lambda: Option<f64>,
    /// Weight of the reconstruction term (default 0.1).
    #[arg(long)]
    pub mu: Option<f64>,
    /// Position weight of the reconstruction (default 0.005 disp, 5 color).
    #[arg(long)]
    pub pos_weight: Option<f64>,
}

impl TrainOptions {
    /// The options of the run that wrote a checkpoint (empty for converted files, or when
    /// the stored configuration does not parse).
    pub fn from_meta(meta: &crate::checkpoint::Meta) -> TrainOptions {
        serde_json::from_str(&meta.config).unwrap_or_default()
    }

    /// `self` where set, else `base`.
    pub fn over(self, base: TrainOptions) -> TrainOptions {
        macro_rules! pick { ($($f:ident),*) => { TrainOptions { $($f: self.$f.or(base.$f),)* allow_fresh: self.allow_fresh || base.allow_fresh } } }
        pick!(
            model,
            preset,
            maxdisp,
            dataset,
            datapath,
            trainlist,
            testlist,
            synthetic_train,
            synthetic_test,
            crop,
            batch_size,
            epochs,
            lr,
            lrepochs,
            seed,
            out,
            loadckpt,
            ce,
            recon,
            lambda,
            mu,
            pos_weight
        )
    }
}

/// The resolved configuration.
#[derive(Clone, Debug)]
pub struct TrainConfig {
    pub model: Kind,
    pub preset: Preset,
    pub dataset: DatasetKind,
    pub datapath: Option<PathBuf>,
    pub trainlist: Option<PathBuf>,
    pub testlist: Option<PathBuf>,
    pub synthetic_train: usize,
    pub synthetic_test: usize,
    pub crop: (usize, usize),
    pub batch_size: usize,
    pub epochs: usize,
    pub lr: f64,
    pub schedule: LrSchedule,
    pub seed: u64,
    pub out: PathBuf,
    pub loadckpt: Option<PathBuf>,
    pub allow_fresh: bool,
    pub head: HeadConfig,
    /// The options as resolved, for `config.toml` and the checkpoints.
    pub options: TrainOptions,
}

fn bad(flag: &str, msg: impl std::fmt::Display) -> String {
    format!("--{flag}: {msg}")
}

impl TrainConfig {
    /// Resolves options (flags over TOML over defaults) and checks them.
    pub fn resolve(o: TrainOptions) -> Result<TrainConfig, String> {
        let model: Kind = o.model.as_deref().unwrap_or("scve").parse().map_err(|e| bad("model", e))?;
        if !model.is_stereo() {
            return Err(bad("model", "spixelnet is not a stereo network"));
        }
        let preset: Preset = o.preset.as_deref().unwrap_or("small").parse().map_err(|e| bad("preset", e))?;
        let maxdisp = o.maxdisp.unwrap_or(64);
        if maxdisp == 0 || maxdisp % 16 != 0 {
            return Err(bad("maxdisp", format!("{maxdisp} is not a positive multiple of 16")));
        }
        let dataset: DatasetKind =
            o.dataset.as_deref().unwrap_or("synthetic").parse().map_err(|e| bad("dataset", e))?;
        let crop_s = o.crop.clone().unwrap_or_else(|| "64x128".into());
        let crop = crop_s
            .split_once('x')
            .and_then(|(h, w)| Some((h.trim().parse::<usize>().ok()?, w.trim().parse::<usize>().ok()?)))
            .ok_or_else(|| bad("crop", format!("'{crop_s}' is not HxW")))?;
        if crop.0 == 0 || crop.1 == 0 || crop.0 % 16 != 0 || crop.1 % 16 != 0 {
            return Err(bad("crop", format!("{}x{} must be positive multiples of 16", crop.0, crop.1)));
        }
        if dataset != DatasetKind::Synthetic && (o.datapath.is_none() || o.trainlist.is_none() || o.testlist.is_none())
        {
            return Err(format!("--dataset {dataset} needs --datapath, --trainlist and --testlist"));
        }
        let batch_size = o.batch_size.unwrap_or(4);
        if batch_size == 0 {
            return Err(bad("batch-size", "must be at least 1"));
        }
        let lr = o.lr.unwrap_or(1e-3);
        if !(lr > 0.0 && lr.is_finite()) {
            return Err(bad("lr", format!("{lr} is not a positive number")));
        }
        let schedule = LrSchedule::parse(o.lrepochs.as_deref().unwrap_or("6,7:2"))?;
        let sp = model.has_superpixels();
        let ce: CeKind =
            o.ce.as_deref().unwrap_or(if sp { "sce" } else { "none" }).parse().map_err(|e| bad("ce", e))?;
        let recon: ReconKind =
            o.recon.as_deref().unwrap_or(if sp { "disp" } else { "none" }).parse().map_err(|e| bad("recon", e))?;
        if !sp && (ce != CeKind::None || recon != ReconKind::None) {
            return Err(format!("--ce {ce} / --recon {recon}: {model} has no superpixel branch, so both must be none"));
        }
        let head = HeadConfig {
            maxdisp,
            cell: 16,
            lambda: o.lambda.unwrap_or(1.0),
            mu: o.mu.unwrap_or(0.1),
            ce,
            recon,
            pos_weight: o.pos_weight,
        };
        let out = o.out.clone().unwrap_or_else(|| PathBuf::from(format!("runs/{model}-{}", preset.name)));
        Ok(TrainConfig {
            model,
            preset,
            dataset,
            datapath: o.datapath.clone(),
            trainlist: o.trainlist.clone(),
            testlist: o.testlist.clone(),
            synthetic_train: o.synthetic_train.unwrap_or(256),
            synthetic_test: o.synthetic_test.unwrap_or(32),
            crop,
            batch_size,
            epochs: o.epochs.unwrap_or(8),
            lr,
            schedule,
            seed: o.seed.unwrap_or(1),
            out,
            loadckpt: o.loadckpt.clone(),
            allow_fresh: o.allow_fresh,
            head,
            options: o,
        })
        .map(|mut c| {
            c.options = c.resolved_options();
            c
        })
    }

    /// Every option with the value in force, for `config.toml` and the checkpoints.
    fn resolved_options(&self) -> TrainOptions {
        let h = &self.head;
        TrainOptions {
            model: Some(self.model.to_string()),
            preset: Some(self.preset.name.to_string()),
            maxdisp: Some(h.maxdisp),
            dataset: Some(self.dataset.to_string()),
            datapath: self.datapath.clone(),
            trainlist: self.trainlist.clone(),
            testlist: self.testlist.clone(),
            synthetic_train: Some(self.synthetic_train),
            synthetic_test: Some(self.synthetic_test),
            crop: Some(format!("{}x{}", self.crop.0, self.crop.1)),
            batch_size: Some(self.batch_size),
            epochs: Some(self.epochs),
            lr: Some(self.lr),
            lrepochs: self.options.lrepochs.clone().or_else(|| Some("6,7:2".into())),
            seed: Some(self.seed),
            out: Some(self.out.clone()),
            loadckpt: self.loadckpt.clone(),
            allow_fresh: self.allow_fresh,
            ce: Some(h.ce.to_string()),
            recon: Some(h.recon.to_string()),
            lambda: Some(h.lambda),
            mu: Some(h.mu),
            pos_weight: Some(h.pos_weight()),
        }
    }
}
