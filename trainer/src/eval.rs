//! Evaluation of a checkpoint over a dataset (`scve eval`): which pairs (a real dataset's
//! list, or by default the synthetic validation split of the run that wrote the
//! checkpoint), the per-image metrics and their mean, and the JSON report.

use std::path::PathBuf;

use losses::Metrics;
use serde_json::{json, Value};

use crate::checkpoint::Meta;
use crate::config::{TrainConfig, TrainOptions};
use crate::data::dataset::{Dataset, DatasetKind};
use crate::data::synthetic::{Style, SynthConfig};
use crate::record::metrics_json;
use crate::run::SYNTH_VAL_SEED;

/// Which pairs to evaluate on, as given (`None`: the default).
#[derive(Clone, Debug, Default)]
pub struct EvalData {
    pub dataset: Option<DatasetKind>,
    pub datapath: Option<PathBuf>,
    pub testlist: Option<PathBuf>,
    /// Synthetic pairs: size `(H, W)`, count and style.
    pub size: Option<(usize, usize)>,
    pub count: Option<usize>,
    pub style: Option<Style>,
}

/// A synthetic validation split: what it is, for the user to see.
#[derive(Clone, Debug, PartialEq)]
pub struct SplitInfo {
    pub count: usize,
    pub size: (usize, usize),
    pub style: Style,
}

impl EvalData {
    /// The dataset for a checkpoint with `meta`. A list without `dataset` is an error naming
    /// the flag (it would otherwise be ignored); synthetic pairs default to the validation
    /// split of the checkpoint's run, else that of a default run.
    pub fn dataset(&self, meta: &Meta) -> Result<(Dataset, Option<SplitInfo>), String> {
        let kind = self.dataset.unwrap_or(DatasetKind::Synthetic);
        if kind != DatasetKind::Synthetic {
            let (Some(root), Some(list)) = (&self.datapath, &self.testlist) else {
                return Err(format!("--dataset {kind} needs --datapath and --testlist"));
            };
            return Ok((Dataset::files(kind, root, list).map_err(|e| e.to_string())?, None));
        }
        let given = [(self.datapath.is_some(), "--datapath"), (self.testlist.is_some(), "--testlist")];
        if let Some(flag) = given.into_iter().find_map(|(set, f)| set.then_some(f)) {
            return Err(format!(
                "{flag} needs --dataset sceneflow, kitti or middlebury (the layout of the list); without it eval \
                 scores the synthetic validation split"
            ));
        }
        let run = TrainConfig::resolve(TrainOptions::from_meta(meta))
            .or_else(|_| TrainConfig::resolve(TrainOptions::default()))
            .expect("the default training options resolve");
        let info = SplitInfo {
            size: self.size.unwrap_or(run.crop),
            count: self.count.unwrap_or(run.synthetic_test),
            style: self.style.unwrap_or(run.synth_style),
        };
        let cfg = SynthConfig::of_style(info.style, info.size.0, info.size.1, meta.maxdisp);
        Ok((Dataset::synthetic(cfg, info.count, SYNTH_VAL_SEED), Some(info)))
    }
}

/// Per-image metrics and their mean over the images.
#[derive(Clone, Debug)]
pub struct Report {
    pub images: Vec<(String, Option<Metrics>)>,
    pub mean: Option<Metrics>,
}

impl Report {
    pub fn new(images: Vec<(String, Option<Metrics>)>) -> Report {
        let ms: Vec<Option<Metrics>> = images.iter().map(|(_, m)| *m).collect();
        Report { mean: losses::mean_over_images(&ms), images }
    }

    /// The mean's metrics, and `images`: each image's, with its `left` path.
    pub fn json(&self) -> Value {
        let mut out = metrics_json(&self.mean);
        out["images"] = Value::Array(
            self.images
                .iter()
                .map(|(name, m)| {
                    let mut v = metrics_json(m);
                    v["left"] = json!(name);
                    v
                })
                .collect(),
        );
        out
    }
}
