//! The training configuration as plain data: [`TrainOptions`] as given (a TOML file, the
//! flags the command line maps onto it, a checkpoint's record), merged source over source
//! ([`TrainOptions::over`]) and resolved with every default into a checked
//! [`TrainConfig`]; an error names the option (as its flag, `--name`).

use std::path::PathBuf;

use losses::HeadConfig;
use models::{Kind, Preset};
use serde::{Deserialize, Serialize};

use crate::data::augment::Augment;
use crate::data::dataset::DatasetKind;
use crate::data::synthetic::Style;
use crate::optim::Choice;
use crate::schedule::LrSchedule;

/// Every option, as given: TOML keys, and the flags of the same names with `-` for `_`
/// (the command line's help describes each). `None`: not given.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainOptions {
    pub model: Option<String>,
    /// Preset: small (default; official with --dataset sceneflow/kitti/middlebury), tiny,
    /// official.
    pub preset: Option<String>,
    /// Maximum disparity, a multiple of 16 (default 64; 192 with a real --dataset).
    pub maxdisp: Option<usize>,
    /// Dataset: synthetic (default), sceneflow, kitti, middlebury.
    pub dataset: Option<String>,
    /// Folder the list files' paths are relative to.
    pub datapath: Option<PathBuf>,
    /// Training list file (`left right disp` per line).
    pub trainlist: Option<PathBuf>,
    /// Validation list file.
    pub testlist: Option<PathBuf>,
    /// Synthetic training pairs (default 256).
    pub synthetic_train: Option<usize>,
    /// Synthetic validation pairs (default 32).
    pub synthetic_test: Option<usize>,
    /// Synthetic data style: natural (default; dead leaves, fine detail, curved surfaces,
    /// camera differences) or classic (the earlier smooth textures on planes).
    pub synth_style: Option<String>,
    /// Colour jitter per view, strength in [0, 1) (default 0: off): contrast and
    /// saturation 1 +- J, brightness +- J/4, gamma 1 +- J/2, drawn for each view.
    pub color_jitter: Option<f64>,
    /// Random scale of each training pair, LO,HI (e.g. 0.8,1.25), the disparity scaled
    /// with it (default: none).
    pub scale_aug: Option<String>,
    /// A named set of defaults under the other flags: pretrain (SCVE small, maxdisp 96,
    /// 64x256 crops, augmentation for real pairs; see docs/results.md, "The pretrained model").
    pub recipe: Option<String>,
    /// Training crop HxW, multiples of 16 (default 64x128; synthetic training pairs are
    /// generated at this size plus a margin, validation pairs at this size).
    pub crop: Option<String>,
    /// Batch size (default 4).
    pub batch_size: Option<usize>,
    /// Validation batch size (default 1; consecutive images of one size share a pass).
    pub test_batch_size: Option<usize>,
    /// Log a training row to metrics.jsonl every N steps (default 1; the last step of
    /// each epoch is always logged).
    pub summary_freq: Option<usize>,
    /// Every N steps, each loss term's gradient alone against the regression term's (norm,
    /// cosine, sign disagreement; overall and per parameter group) as `split: "grad"` rows of
    /// metrics.jsonl (default 0: off). Costs one extra forward and backward per term on
    /// those steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grad_stats: Option<usize>,
    /// Write a checkpoint every N epochs (default 1; the last epoch always gets one).
    pub save_freq: Option<usize>,
    /// Epochs (default 8).
    pub epochs: Option<usize>,
    /// Learning rate (default 0.001).
    pub lr: Option<f64>,
    /// Learning-rate schedule, GwcNet syntax "10,12,14,16:2" (default "6,7:2").
    pub lrepochs: Option<String>,
    /// PCW-Net's activation: mish (default, as published) or relu.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub act: Option<String>,
    /// The optimiser: adam (default) or sgd.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub optimizer: Option<String>,
    /// SGD's momentum (default 0.9).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub momentum: Option<f64>,
    /// Seed of weights, data order and crops (default 1).
    pub seed: Option<u64>,
    /// Seed of the random crops alone (default: --seed). Fixing it while --seed varies
    /// keeps every run on the same crops, as `scve ablate` does.
    pub crop_seed: Option<u64>,
    /// Output folder (default runs/<model>-<preset>).
    pub out: Option<PathBuf>,
    /// Initial weights (a checkpoint of ours or converted).
    pub loadckpt: Option<PathBuf>,
    /// With --loadckpt: keys the file lacks keep their fresh initialisation (fine-tuning
    /// SCVE from GwcNet-GC); they are listed.
    #[serde(default)]
    pub allow_fresh: bool,
    /// A loss term's weight and options, NAME=WEIGHT[:KEY=VALUE...] or NAME:KEY=VALUE
    /// (repeatable; weight 0 switches it off; e.g. recon=0.1:feature=color). The terms,
    /// their defaults and options are listed below.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub term: Vec<String>,
    /// Shorthand: the ce term's cross-entropy (ce:kind): sce (default), pixel; none switches
    /// off ce and nll.
    pub ce: Option<String>,
    /// Shorthand: the recon term's feature (recon:feature): disp (default), color; none
    /// switches it off.
    pub recon: Option<String>,
    /// Shorthand: the weight of the ce and nll terms (default 1 with the head).
    pub lambda: Option<f64>,
    /// Shorthand: the weight of the recon term (default 0.1 with the head).
    pub mu: Option<f64>,
    /// Shorthand: the reconstruction's position weight (recon:pos; default 0.005 disp, 5
    /// color).
    pub pos_weight: Option<f64>,
    /// Train with the tape-op references of the fused head ops (slower; the same values and
    /// gradients to rounding): a check of a changed loss before porting it to a kernel.
    /// Batch norm and its ReLU then run as two ops as well (the same bits either way).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub reference_ops: bool,
}

impl TrainOptions {
    /// Reads a TOML config (`--config`, or a run's `config.toml`); errors name the file.
    pub fn read_toml(path: &std::path::Path) -> Result<TrainOptions, String> {
        let text = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let text = String::from_utf8(text).map_err(|e| format!("{}: not UTF-8 text: {e}", path.display()))?;
        toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// The options of the run that wrote a checkpoint (empty for converted files, or when
    /// the stored configuration does not parse).
    pub fn from_meta(meta: &crate::checkpoint::Meta) -> TrainOptions {
        serde_json::from_str(&meta.config).unwrap_or_default()
    }

    /// The paper's switches as given here.
    fn shorthands(&self) -> losses::Shorthands {
        losses::Shorthands {
            ce: self.ce.clone(),
            recon: self.recon.clone(),
            lambda: self.lambda,
            mu: self.mu,
            pos_weight: self.pos_weight,
        }
    }

    /// The term weights and options these options ask for (`losses::switches`: the
    /// shorthands first, then each `--term`; a contradiction is an error naming both).
    pub fn term_settings(&self) -> Result<losses::Settings, String> {
        losses::switches::expand(&self.shorthands(), &self.term, true)
    }

    /// `self` where set, else `base`. Term weights merge term by term (with `self`'s
    /// shorthands expanded first, so a flag's `--lambda` overrides the file's `ce` and
    /// `nll`), and the merged options carry them all as `term` entries.
    pub fn over(self, base: TrainOptions) -> Result<TrainOptions, String> {
        let expand = |o: &TrainOptions| losses::switches::expand(&o.shorthands(), &o.term, false);
        let (mine, mut theirs) = (expand(&self)?, expand(&base)?);
        // a variant given here switches back on what the other source switched off
        let on = |v: &Option<String>| v.as_deref().is_some_and(|v| v != "none");
        let revived: &[&str] = match (on(&self.ce), on(&self.recon)) {
            (true, true) => &["ce", "nll", "recon"],
            (true, false) => &["ce", "nll"],
            (false, true) => &["recon"],
            (false, false) => &[],
        };
        theirs.weights.retain(|(n, w)| !(*w == 0.0 && revived.contains(n)));
        theirs.weights.retain(|(n, _)| !mine.weights.iter().any(|(m, _)| m == n));
        theirs.options.retain(|(n, k, _)| !mine.options.iter().any(|(m, mk, _)| m == n && mk == k));
        theirs.weights.extend(mine.weights);
        theirs.options.extend(mine.options);
        // every weight and option is now in the term entries; a variant in force stays as
        // well (its weights come from it where no entry sets them: `--ce sce` on a network
        // without the head is an error)
        let in_force = |v: &Option<String>, (t, k): (&str, &str)| {
            v.clone().filter(|v| {
                theirs.options.iter().rev().find(|(n, ok, _)| *n == t && *ok == k).is_some_and(|o| o.2 == *v)
            })
        };
        let ce = in_force(&self.ce, ("ce", "kind")).or_else(|| in_force(&base.ce, ("ce", "kind")));
        let recon = in_force(&self.recon, ("recon", "feature")).or_else(|| in_force(&base.recon, ("recon", "feature")));
        let term = theirs.to_args();
        macro_rules! pick { ($($f:ident),*) => { TrainOptions {
            $($f: self.$f.or(base.$f),)*
            allow_fresh: self.allow_fresh || base.allow_fresh,
            reference_ops: self.reference_ops || base.reference_ops,
            term,
            ce,
            recon,
            lambda: None,
            mu: None,
            pos_weight: None,
        } } }
        Ok(pick!(
            model,
            preset,
            maxdisp,
            dataset,
            datapath,
            trainlist,
            testlist,
            synthetic_train,
            synthetic_test,
            synth_style,
            color_jitter,
            scale_aug,
            recipe,
            crop,
            batch_size,
            test_batch_size,
            summary_freq,
            grad_stats,
            save_freq,
            epochs,
            lr,
            lrepochs,
            act,
            optimizer,
            momentum,
            seed,
            crop_seed,
            out,
            loadckpt
        ))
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
    pub synth_style: Style,
    /// Training-time augmentation.
    pub augment: Augment,
    pub crop: (usize, usize),
    pub batch_size: usize,
    pub test_batch_size: usize,
    pub summary_freq: usize,
    /// Steps between gradient statistics (0: none).
    pub grad_stats: usize,
    pub save_freq: usize,
    pub epochs: usize,
    pub lr: f64,
    pub schedule: LrSchedule,
    pub optimizer: Choice,
    pub seed: u64,
    /// Seed of the random crops (`seed` unless set).
    pub crop_seed: u64,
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
        let o = match o.recipe.as_deref() {
            None => o,
            Some(name) => {
                let base = recipe(name)?;
                let recipe = o.recipe.clone();
                TrainOptions { recipe, ..o.over(base)? }
            }
        };
        let model: Kind = o.model.as_deref().unwrap_or("scve").parse().map_err(|e| bad("model", e))?;
        if !model.is_stereo() {
            return Err(bad("model", "spixelnet is not a stereo network"));
        }
        // a real dataset defaults to the published configuration, synthetic data to a CPU one
        let dataset_name = o.dataset.as_deref().unwrap_or("synthetic");
        let real = dataset_name != "synthetic";
        let mut preset: Preset = o
            .preset
            .as_deref()
            .unwrap_or(if real { "official" } else { "small" })
            .parse()
            .map_err(|e| bad("preset", e))?;
        if let Some(act) = &o.act {
            if !model.chooses_act() {
                return Err(bad("act", format!("{act}: the activation is PCW-Net's choice, {model} has ReLU")));
            }
            preset.act = Some(act.parse().map_err(|e| bad("act", e))?);
        }
        let maxdisp = o.maxdisp.unwrap_or(if real { 192 } else { 64 });
        model.check_maxdisp(maxdisp).map_err(|e| bad("maxdisp", e))?;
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
        // list files on synthetic data would be ignored: say so rather than train on other data
        let lists = [("datapath", &o.datapath), ("trainlist", &o.trainlist), ("testlist", &o.testlist)];
        if let (DatasetKind::Synthetic, Some((flag, _))) = (dataset, lists.iter().find(|(_, v)| v.is_some())) {
            return Err(format!(
                "--{flag} needs --dataset sceneflow, kitti or middlebury (the layout of the lists); \
                 without it training uses the built-in synthetic data"
            ));
        }
        let synth_style = match o.synth_style.as_deref().unwrap_or("natural") {
            "natural" => Style::Natural,
            "classic" => Style::Classic,
            other => return Err(bad("synth-style", format!("'{other}' is not natural or classic"))),
        };
        let jitter = o.color_jitter.unwrap_or(0.0);
        if !(0.0..1.0).contains(&jitter) {
            return Err(bad("color-jitter", format!("{jitter} is not in [0, 1)")));
        }
        let scale = match o.scale_aug.as_deref() {
            None | Some("none") => None,
            Some(t) => {
                let parsed = t
                    .split_once(',')
                    .and_then(|(a, b)| Some((a.trim().parse::<f32>().ok()?, b.trim().parse::<f32>().ok()?)));
                match parsed {
                    Some((lo, hi)) if lo > 0.0 && lo <= hi && hi.is_finite() => Some((lo, hi)),
                    _ => return Err(bad("scale-aug", format!("'{t}' is not LO,HI with 0 < LO <= HI"))),
                }
            }
        };
        let augment = Augment { jitter: jitter as f32, scale };
        let batch_size = o.batch_size.unwrap_or(4);
        if batch_size == 0 {
            return Err(bad("batch-size", "must be at least 1"));
        }
        let positive = |v: Option<usize>, flag: &str| match v.unwrap_or(1) {
            0 => Err(bad(flag, "must be at least 1")),
            n => Ok(n),
        };
        let test_batch_size = positive(o.test_batch_size, "test-batch-size")?;
        let summary_freq = positive(o.summary_freq, "summary-freq")?;
        let save_freq = positive(o.save_freq, "save-freq")?;
        let lr = o.lr.unwrap_or(1e-3);
        if !(lr > 0.0 && lr.is_finite()) {
            return Err(bad("lr", format!("{lr} is not a positive number")));
        }
        let schedule = LrSchedule::parse(o.lrepochs.as_deref().unwrap_or("6,7:2"))?;
        let optimizer = Choice::parse(o.optimizer.as_deref().unwrap_or("adam"), o.momentum)?;
        let with_head = model.has_superpixels();
        let mut head = HeadConfig::defaults(maxdisp, with_head);
        o.term_settings()?.apply(&mut head)?;
        for t in losses::registry::<f32>() {
            if t.needs_head() && head.weight(t.name()) != 0.0 && !with_head {
                let with: Vec<&str> = Kind::ALL.iter().filter(|k| k.has_superpixels()).map(|k| k.name()).collect();
                return Err(format!(
                    "loss term {} (weight {}, set by --term or the shorthands --ce/--lambda/--recon/--mu) needs the \
                     training head, and {model} has none: the models with the head are {}",
                    t.name(),
                    head.weight(t.name()),
                    with.join(", ")
                ));
            }
        }
        if o.reference_ops {
            head.kernels = models::Kernels::Reference;
        }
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
            synth_style,
            augment,
            crop,
            batch_size,
            test_batch_size,
            summary_freq,
            grad_stats: o.grad_stats.unwrap_or(0),
            save_freq,
            epochs: o.epochs.unwrap_or(8),
            lr,
            schedule,
            optimizer,
            seed: o.seed.unwrap_or(1),
            crop_seed: o.crop_seed.or(o.seed).unwrap_or(1),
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
            synth_style: Some(self.synth_style.name().to_string()),
            color_jitter: Some(self.augment.jitter as f64),
            scale_aug: Some(self.augment.scale.map_or("none".to_string(), |(lo, hi)| format!("{lo},{hi}"))),
            recipe: self.options.recipe.clone(),
            crop: Some(format!("{}x{}", self.crop.0, self.crop.1)),
            batch_size: Some(self.batch_size),
            test_batch_size: Some(self.test_batch_size),
            summary_freq: Some(self.summary_freq),
            grad_stats: (self.grad_stats > 0).then_some(self.grad_stats),
            save_freq: Some(self.save_freq),
            epochs: Some(self.epochs),
            lr: Some(self.lr),
            lrepochs: self.options.lrepochs.clone().or_else(|| Some("6,7:2".into())),
            act: self.preset.act.map(|a| a.name().to_string()),
            // Adam, the default, is not written: the records of runs from before the choice
            // existed stay equal to a resume's
            optimizer: (self.optimizer != Choice::Adam).then(|| self.optimizer.name().to_string()),
            momentum: match self.optimizer {
                Choice::Sgd { momentum } => Some(momentum),
                Choice::Adam => None,
            },
            seed: Some(self.seed),
            crop_seed: Some(self.crop_seed),
            out: Some(self.out.clone()),
            loadckpt: self.loadckpt.clone(),
            allow_fresh: self.allow_fresh,
            term: losses::Settings {
                weights: h.weights.clone(),
                options: h.options.iter().map(|o| (o.term, o.spec.key, o.value.clone())).collect(),
            }
            .to_args(),
            ce: None,
            recon: None,
            lambda: None,
            mu: None,
            pos_weight: None,
            reference_ops: h.kernels.is_reference(),
        }
    }
}

/// The named recipes (`--recipe`).
pub const RECIPES: &str = "pretrain";

/// The options of a named recipe (`--recipe`): defaults under the other options.
pub fn recipe(name: &str) -> Result<TrainOptions, String> {
    match name {
        // SCVE to transfer to real pairs: disparities up to 96, crops wide enough for
        // them, the natural synthetic data, augmentation real pairs need. About 50 minutes
        // on 2 cores (7 epochs of 1024 pairs, 380-440 s each); resumable (`--resume`).
        "pretrain" => Ok(TrainOptions {
            model: Some("scve".into()),
            preset: Some("small".into()),
            maxdisp: Some(96),
            crop: Some("64x256".into()),
            synth_style: Some("natural".into()),
            synthetic_train: Some(1024),
            synthetic_test: Some(32),
            batch_size: Some(4),
            epochs: Some(7),
            lrepochs: Some("5,6:2".into()),
            color_jitter: Some(0.2),
            scale_aug: Some("0.8,1.25".into()),
            out: Some("runs/pretrain".into()),
            ..TrainOptions::default()
        }),
        other => Err(bad("recipe", format!("unknown recipe '{other}' (known: {RECIPES})"))),
    }
}

impl TrainOptions {
    /// The options that are set, as the flags that would set them (`--batch-size 4`), in
    /// the order of the fields.
    pub fn as_flags(&self) -> Vec<String> {
        let serde_json::Value::Object(map) = serde_json::to_value(self).expect("serialisable") else {
            unreachable!("a struct serialises to an object")
        };
        let order: Vec<String> = toml::to_string(self)
            .expect("serialisable")
            .lines()
            .filter_map(|l| l.split_once(" = ").map(|(k, _)| k.to_string()))
            .collect();
        let mut out = Vec::new();
        for k in order {
            let flag = format!("--{}", k.replace('_', "-"));
            match &map[&k] {
                serde_json::Value::Bool(true) => out.push(flag),
                serde_json::Value::Array(items) => {
                    for v in items {
                        out.extend([flag.clone(), v.as_str().map_or_else(|| v.to_string(), str::to_string)]);
                    }
                }
                serde_json::Value::String(v) => out.extend([flag, v.clone()]),
                v @ serde_json::Value::Number(_) => out.extend([flag, v.to_string()]),
                _ => {}
            }
        }
        out
    }
}
