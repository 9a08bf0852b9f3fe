//! `scve train` and `scve ablate`: their flags, mapped onto the trainer's plain-data
//! options, and the observers of a run (the progress bar, `plots/`).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use trainer::config::{TrainConfig, TrainOptions};
use trainer::run::Event;

use super::predict::metrics_row;

#[derive(Args)]
pub struct TrainArgs {
    /// A TOML file with any of the options below (keys as the flags, '-' written '_');
    /// flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Continue from the newest checkpoint in --out (same options).
    #[arg(long)]
    resume: bool,
    /// At the end, print per op name the time of a training step (forward, backward,
    /// calls, share of the step) and the time outside ops.
    #[arg(long)]
    profile: bool,
    /// Validation pairs that get a composite panel each epoch (plots/epoch_NNN/): left
    /// view, prediction, ground truth, error and superpixels. 0: none.
    #[arg(long, default_value_t = crate::train_plots::DEFAULT_PANELS)]
    panels: usize,
    #[command(flatten)]
    options: TrainFlags,
}

#[derive(Args)]
pub struct AblateArgs {
    #[arg(long, help = format!("Rows, comma-separated (default: the paper's six): {}", crate::ablate::row_names()))]
    rows: Option<String>,
    /// Seeds per row (1, 2, ...; 3 by default). A seed moves initialisation and data
    /// order; every run has the same crops (--crop-seed, 1 by default).
    #[arg(long, default_value_t = 3)]
    seeds: usize,
    /// Cross a training option with the rows and seeds, OPTION=V1,V2,... (repeatable; e.g.
    /// epochs=8,24, lambda=0.1,0.3,1, term=ce:0.1,0.3,1; lrepochs and scale-aug, whose
    /// values hold commas, take semicolons between values: "lrepochs=6,7:2;18,21:2"). Each point runs in DIR/POINT/ROW/seed-S; a loss weight applies only
    /// to the rows with that term.
    #[arg(long, value_name = "OPTION=V1,V2")]
    grid: Vec<String>,
    /// The shared budget (--out is the ablation's folder; --model, --ce, --recon, --term,
    /// --lambda, --mu and --seed belong to the rows and are errors here).
    #[command(flatten)]
    options: TrainFlags,
}

/// The training options as flags: one per field of [`TrainOptions`], of the same name
/// (`--batch-size` for `batch_size`), with the help text of each.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct TrainFlags {
    #[arg(long, help = format!("Network: {} (default scve)", models::Kind::stereo_names()))]
    pub model: Option<String>,
    /// Preset: small (default; official with --dataset sceneflow/kitti/middlebury), tiny,
    /// official.
    #[arg(long)]
    pub preset: Option<String>,
    /// Maximum disparity, a multiple of 16 (default 64; 192 with a real --dataset).
    /// msnet2d(-th) keeps its volume's disparities at 1/4 whatever this is (48 official, 16
    /// small, 4 tiny) and stretches them over maxdisp, as published: official 192 maps them
    /// one to one.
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
    #[arg(long, alias = "synthetic_train")]
    pub synthetic_train: Option<usize>,
    /// Synthetic validation pairs (default 32).
    #[arg(long, alias = "synthetic_test")]
    pub synthetic_test: Option<usize>,
    /// Synthetic data style: natural (default; dead leaves, fine detail, curved surfaces,
    /// camera differences) or classic (the earlier smooth textures on planes).
    #[arg(long, alias = "synth_style")]
    pub synth_style: Option<String>,
    /// Colour jitter per view, strength in [0, 1) (default 0: off): contrast and
    /// saturation 1 +- J, brightness +- J/4, gamma 1 +- J/2, drawn for each view.
    #[arg(long, alias = "color_jitter")]
    pub color_jitter: Option<f64>,
    /// Random scale of each training pair, LO,HI (e.g. 0.8,1.25), the disparity scaled
    /// with it (default: none).
    #[arg(long, alias = "scale_aug")]
    pub scale_aug: Option<String>,
    /// A named set of defaults under the other flags: pretrain (SCVE small, maxdisp 96,
    /// 64x256 crops, augmentation for real pairs; see docs/results.md, "The pretrained model").
    #[arg(long)]
    pub recipe: Option<String>,
    /// Training crop HxW, multiples of 16 (default 64x128; synthetic training pairs are
    /// generated at this size plus a margin, validation pairs at this size).
    #[arg(long)]
    pub crop: Option<String>,
    /// Batch size (default 4).
    #[arg(long, alias = "batch_size")]
    pub batch_size: Option<usize>,
    /// Validation batch size (default 1; consecutive images of one size share a pass).
    #[arg(long, alias = "test_batch_size")]
    pub test_batch_size: Option<usize>,
    /// Log a training row to metrics.jsonl every N steps (default 1; the last step of
    /// each epoch is always logged).
    #[arg(long, alias = "summary_freq")]
    pub summary_freq: Option<usize>,
    /// Every N steps, each loss term's gradient alone against the regression term's (norm,
    /// cosine, sign disagreement; overall and per parameter group) as `split: "grad"` rows of
    /// metrics.jsonl (default 0: off). Costs one extra forward and backward per term on
    /// those steps.
    #[arg(long, alias = "grad_stats", value_name = "N")]
    pub grad_stats: Option<usize>,
    /// Write a checkpoint every N epochs (default 1; the last epoch always gets one).
    #[arg(long, alias = "save_freq")]
    pub save_freq: Option<usize>,
    /// Epochs (default 8).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Learning rate (default 0.001).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Learning-rate schedule, GwcNet syntax "10,12,14,16:2" (default "6,7:2").
    #[arg(long)]
    pub lrepochs: Option<String>,
    /// PCW-Net's activation: mish (default, as published) or relu (the published relu/
    /// copy). Only pcwnet and pcwnet-th take it; checkpoints record it.
    #[arg(long)]
    pub act: Option<String>,
    /// Optimiser: adam (default; betas 0.9, 0.999, eps 1e-8, as GwcNet) or sgd (with
    /// --momentum).
    #[arg(long)]
    pub optimizer: Option<String>,
    /// SGD's momentum, in [0, 1) (default 0.9; PyTorch's form: no dampening, not Nesterov).
    #[arg(long)]
    pub momentum: Option<f64>,
    /// Seed of weights, data order and crops (default 1).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Seed of the random crops alone (default: --seed). Fixing it while --seed varies
    /// keeps every run on the same crops, as `scve ablate` does.
    #[arg(long, alias = "crop_seed")]
    pub crop_seed: Option<u64>,
    /// Output folder (default runs/<model>-<preset>).
    #[arg(long, alias = "logdir")]
    pub out: Option<PathBuf>,
    /// Initial weights (a checkpoint of ours or converted).
    #[arg(long)]
    pub loadckpt: Option<PathBuf>,
    /// With --loadckpt: keys the file lacks keep their fresh initialisation (fine-tuning
    /// SCVE from GwcNet-GC); they are listed.
    #[arg(long, alias = "allow_fresh")]
    pub allow_fresh: bool,
    /// A loss term's weight and options, NAME=WEIGHT[:KEY=VALUE...] or NAME:KEY=VALUE
    /// (repeatable; weight 0 switches it off; e.g. recon=0.1:feature=color). The terms,
    /// their defaults and options are listed below.
    #[arg(long = "term", value_name = "NAME=WEIGHT[:KEY=VALUE]")]
    pub term: Vec<String>,
    /// Shorthand: the ce term's cross-entropy (ce:kind): sce (default), pixel; none switches
    /// off ce and nll.
    #[arg(long)]
    pub ce: Option<String>,
    /// Shorthand: the recon term's feature (recon:feature): disp (default), color; none
    /// switches it off.
    #[arg(long)]
    pub recon: Option<String>,
    /// Shorthand: the weight of the ce and nll terms (default 1 with the head).
    #[arg(long)]
    pub lambda: Option<f64>,
    /// Shorthand: the weight of the recon term (default 0.1 with the head).
    #[arg(long)]
    pub mu: Option<f64>,
    /// Shorthand: the reconstruction's position weight (recon:pos; default 0.005 disp, 5
    /// color).
    #[arg(long, alias = "pos_weight")]
    pub pos_weight: Option<f64>,
    /// Train with the tape-op references of the fused head ops (slower; the same values and
    /// gradients to rounding): a check of a changed loss before porting it to a kernel.
    /// Batch norm and its ReLU then run as two ops as well (the same bits either way).
    #[arg(long, alias = "reference_ops")]
    pub reference_ops: bool,
}

impl From<TrainFlags> for TrainOptions {
    fn from(f: TrainFlags) -> TrainOptions {
        let TrainFlags {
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
            loadckpt,
            allow_fresh,
            term,
            ce,
            recon,
            lambda,
            mu,
            pos_weight,
            reference_ops,
        } = f;
        TrainOptions {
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
            loadckpt,
            allow_fresh,
            term,
            ce,
            recon,
            lambda,
            mu,
            pos_weight,
            reference_ops,
        }
    }
}

/// The loss terms, their defaults and equations, for `scve train --help`.
pub fn terms_help() -> String {
    let mut s = String::from(
        "Loss terms (--term NAME=WEIGHT[:KEY=VALUE...]; the total is the weighted sum, Eq. 8 with the defaults; \
         the defaults shown are for networks with the training head, the others default to regression alone):\n",
    );
    for t in losses::registry::<f32>() {
        s += &format!("  {:<12} {:<5} {}\n", t.name(), t.default_weight(), t.help());
        for o in t.options() {
            let mut takes = o.words.join("|");
            if o.number {
                takes += "|NUMBER";
            }
            s += &format!("  {:<18} {}:{}={takes} (default {}): {}\n", "", t.name(), o.key, o.default, o.help);
        }
    }
    s
}

pub fn run_train(a: TrainArgs, quiet: bool) -> ExitCode {
    let panels = a.panels;
    let from_file = match &a.config {
        Some(p) => match TrainOptions::read_toml(p) {
            Ok(o) => o,
            Err(e) => {
                eprintln!("scve train: --config {e}");
                return ExitCode::from(2);
            }
        },
        None => TrainOptions::default(),
    };
    let cfg = match TrainOptions::from(a.options).over(from_file).and_then(TrainConfig::resolve) {
        Ok(c) => c,
        Err(e) => {
            match &a.config {
                Some(p) => eprintln!("scve train: {e} (options from the flags and --config {})", p.display()),
                None => eprintln!("scve train: {e}"),
            }
            return ExitCode::from(2);
        }
    };
    if let Some(name) = &cfg.options.recipe {
        let flags = trainer::config::recipe(name).expect("resolved").as_flags();
        println!("recipe {name}: {} (flags given beside it take precedence)", flags.join(" "));
    }
    let aug = &cfg.augment;
    if !aug.is_none() {
        let scale = aug.scale.map_or("none".to_string(), |(lo, hi)| format!("{lo}-{hi}"));
        println!("augmentation: colour jitter {} per view, scale {scale}", aug.jitter);
    }
    let terms: Vec<String> =
        cfg.head.weights.iter().filter(|(_, w)| *w != 0.0).map(|(n, w)| format!("{n} {w}")).collect();
    println!(
        "training {} ({} preset), maxdisp {}, {} data, crop {}x{}, batch {}, {} epochs, lr {} ({:?}), loss: {} (ce {}, recon {}{}) -> {}",
        cfg.model, cfg.preset, cfg.head.maxdisp, cfg.dataset, cfg.crop.0, cfg.crop.1, cfg.batch_size, cfg.epochs, cfg.lr,
        cfg.schedule.milestones, terms.join(" + "), cfg.head.option("ce", "kind"), cfg.head.option("recon", "feature"),
        if cfg.head.kernels.is_reference() { ", reference ops" } else { "" }, cfg.out.display()
    );
    let bar = crate::progress::bar(0, "epoch", quiet);
    let estimated = std::cell::Cell::new(false);
    let say = |msg: String| crate::progress::say(&bar, msg);
    let table = |epoch: usize, m: &Option<losses::Metrics>| metrics_row(&format!("{epoch:>5}"), 5, m);
    if a.profile {
        autograd::profile::start();
        autograd::profile::set_running(false);
    }
    let result = trainer::run::run(&cfg, a.resume, |e| {
        match &e {
            Event::Resumed { from, epoch } => println!("resumed from {} (after epoch {epoch})", from.display()),
            Event::FreshKeys(keys) => println!("initialised fresh ({}): {}", keys.len(), keys.join(", ")),
            Event::GradStats { .. } => {}
            Event::Step { epoch, step, of, stats, epe, pairs_per_s, .. } => {
                let (step, of, epe, pairs_per_s) = (*step, *of, *epe, *pairs_per_s);
                if step == 1 {
                    bar.reset();
                    bar.set_length(of as u64);
                    bar.set_prefix(format!("epoch {epoch}"));
                }
                bar.set_position(step as u64);
                if step == 3.min(of) && !estimated.replace(true) {
                    say(format!(
                        "estimated {:.0} s of training per epoch ({of} steps of {} pairs at {pairs_per_s:.2} pairs/s), plus validation",
                        of as f64 * cfg.batch_size as f64 / pairs_per_s.max(1e-9),
                        cfg.batch_size
                    ));
                }
                // the terms in use (nonzero weight), each before its weight
                let parts: Vec<String> = stats
                    .terms
                    .iter()
                    .filter(|(n, _)| cfg.head.weight(n) != 0.0)
                    .map(|(n, v)| format!("{n} {v:.3}"))
                    .collect();
                bar.set_message(format!(
                    "loss {:.4} ({})  epe {epe:.3}  {pairs_per_s:.1} pairs/s",
                    stats.loss,
                    parts.join(" ")
                ));
            }
            Event::Validating { epoch, done, of } => {
                if *done == 1 {
                    bar.reset();
                    bar.set_length(*of as u64);
                    bar.set_prefix(format!("val {epoch}"));
                    bar.set_message("");
                }
                bar.set_position(*done as u64);
            }
            Event::Validation { epoch, mean, .. } => say(format!("val   {}", table(*epoch, mean))),
            Event::Checkpoint(p) => say(format!("saved {}", p.display())),
            Event::EpochDone { epoch, seconds, data_wait } => {
                say(format!("epoch {epoch} took {seconds:.1} s (waited {data_wait:.2} s for data)"))
            }
        }
        crate::train_plots::observe(&cfg, panels, e)
    });
    bar.finish_and_clear();
    match result {
        Ok(out) => {
            println!("validation (mean over images):\nepoch       epe    bad1    bad2    bad3      d1     see");
            for (epoch, m) in &out.validation {
                println!("{}", table(*epoch, m));
            }
            if let Some(p) = out.last_checkpoint {
                println!("last checkpoint: {}", p.display());
            }
            if let Some(p) = autograd::profile::stop().filter(|_| a.profile) {
                println!("\nprofile of the training step (mean of {} steps)", out.steps);
                print!("{}", p.table(std::time::Duration::from_secs_f64(out.step_seconds), out.steps, "step"));
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("scve train: {e}");
            ExitCode::from(1)
        }
    }
}

pub fn run_ablate(a: AblateArgs, quiet: bool) -> Result<(), String> {
    let rows = crate::ablate::pick_rows(a.rows.as_deref())?;
    let (base, out) = crate::ablate::budget(a.options.into())?;
    let axes = a.grid.iter().map(|g| crate::ablate::grid::Axis::parse(g)).collect::<Result<Vec<_>, _>>()?;
    let points = crate::ablate::grid::points(&axes).len();
    let bar = crate::progress::bar(rows.len() * points * a.seeds, "ablate", quiet);
    let t = std::time::Instant::now();
    let results = crate::ablate::run(&base, &rows, &axes, a.seeds, &out, &mut |i, _, name, e| {
        bar.set_position(i as u64);
        match e {
            Event::Step { epoch, step, of, stats, .. } => {
                bar.set_message(format!("{}: epoch {epoch} step {step}/{of} loss {:.3}", name, stats.loss))
            }
            Event::Validation { epoch, mean: Some(m), .. } => {
                crate::progress::say(&bar, format!("{name}: epoch {epoch} validation EPE {:.3}", m.epe))
            }
            _ => {}
        }
    })?;
    bar.finish_and_clear();
    print!("{}", crate::ablate::table_md(&results));
    println!("{} runs in {:.0} s -> {}", rows.len() * points * a.seeds, t.elapsed().as_secs_f64(), out.display());
    Ok(())
}
