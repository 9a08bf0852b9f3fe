//! The training loop: the optimiser of the configuration over the network's parameters,
//! GwcNet's learning-rate schedule, validation before training (epoch 0) and after every
//! epoch, one checkpoint per epoch (atomic), `metrics.jsonl`, `config.toml`, exact resume.
//! Everything a caller sees of a run comes as [`Event`]s.

use std::path::{Path, PathBuf};
use std::time::Instant;

use losses::Metrics;
use models::Network;

use crate::checkpoint::{self, Meta};
use crate::config::{TrainConfig, TrainOptions};
use crate::data::dataset::Dataset;
use crate::data::loader::{train_batches_with, Prefetch};
use crate::data::synthetic::SynthConfig;
pub use crate::events::{Event, Probe};
use crate::record::{self, MetricsLog};
use crate::{grad_stats, step};

/// Seeds of the synthetic splits: fixed, so that validation is the same in every run.
pub const SYNTH_TRAIN_SEED: u64 = 11;
pub const SYNTH_VAL_SEED: u64 = 22;

/// The newest `checkpoint_NNNNNN.safetensors` in `dir`.
pub fn newest_checkpoint(dir: &Path) -> Option<PathBuf> {
    let mut found: Vec<(usize, PathBuf)> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().to_string();
            let n = name.strip_prefix("checkpoint_")?.strip_suffix(".safetensors")?.parse().ok()?;
            Some((n, e.path()))
        })
        .collect();
    found.sort();
    found.pop().map(|(_, p)| p)
}

/// The datasets of a run.
pub fn datasets(cfg: &TrainConfig) -> Result<(Dataset, Dataset), String> {
    if cfg.dataset == crate::data::dataset::DatasetKind::Synthetic {
        let (h, w) = cfg.crop;
        // training pairs a little larger than the crop, so that crops vary
        // pairs larger than the crop by the scale augmentation's reach and a margin
        let m = cfg.augment.margin();
        let (th, tw) = ((h as f32 * m).ceil() as usize + 16, (w as f32 * m).ceil() as usize + 32);
        let train = SynthConfig::of_style(cfg.synth_style, th, tw, cfg.head.maxdisp);
        let val = SynthConfig::of_style(cfg.synth_style, h, w, cfg.head.maxdisp);
        return Ok((
            Dataset::synthetic(train, cfg.synthetic_train, SYNTH_TRAIN_SEED),
            Dataset::synthetic(val, cfg.synthetic_test, SYNTH_VAL_SEED),
        ));
    }
    let root = cfg.datapath.as_deref().expect("checked by resolve");
    let tr =
        Dataset::files(cfg.dataset, root, cfg.trainlist.as_deref().expect("checked")).map_err(|e| e.to_string())?;
    let va = Dataset::files(cfg.dataset, root, cfg.testlist.as_deref().expect("checked")).map_err(|e| e.to_string())?;
    Ok((tr, va))
}

/// What a run ended with.
pub struct Outcome {
    /// Validation means by epoch (0 = before training).
    pub validation: Vec<(usize, Option<Metrics>)>,
    pub last_checkpoint: Option<PathBuf>,
    /// Training steps this run took, and their wall time (data waits excluded).
    pub steps: usize,
    pub step_seconds: f64,
}

/// The record first, then the caller: what the caller is told is already logged.
fn tell(
    log: &MetricsLog,
    on: &mut impl FnMut(Event<'_>) -> Result<(), String>,
    event: Event<'_>,
) -> Result<(), String> {
    log.observe(&event)?;
    on(event)
}

/// Validation: per-image metrics, their mean logged as a `val` line.
#[allow(clippy::too_many_arguments)]
fn validate(
    net: &Network,
    store: &mut autograd::ParamStore<f32>,
    ds: &Dataset,
    (maxdisp, batch): (usize, usize),
    log: &MetricsLog,
    epoch: usize,
    global: usize,
    on: &mut impl FnMut(Event<'_>) -> Result<(), String>,
) -> Result<Option<Metrics>, String> {
    let of = ds.len();
    // a failing observer of the progress stops the validation at its next image
    let mut failed = Ok(());
    let per = step::evaluate(net, store, ds, maxdisp, batch, |i, _, _| {
        if failed.is_ok() {
            failed = on(Event::Validating { epoch, done: i + 1, of });
        }
    })?;
    failed?;
    let ms: Vec<Option<Metrics>> = per.iter().map(|(_, m)| *m).collect();
    let mean = losses::mean_over_images(&ms);
    tell(log, on, Event::Validation { epoch, global, mean: &mean, probe: Probe { net, store, val: ds } })?;
    Ok(mean)
}

/// Runs training; `resume` continues from the newest checkpoint in the output folder.
/// `on` sees every event after the record has it; an error it returns stops the run (the
/// checkpoints written so far stay).
pub fn run(
    cfg: &TrainConfig,
    resume: bool,
    mut on: impl FnMut(Event<'_>) -> Result<(), String>,
) -> Result<Outcome, String> {
    std::fs::create_dir_all(&cfg.out).map_err(|e| format!("{}: {e}", cfg.out.display()))?;
    // one run at a time in a folder; released when this run ends, however it ends
    let _lock = record::RunLock::take(&cfg.out)?;
    let toml_text = toml::to_string(&cfg.options).map_err(|e| e.to_string())?;
    autograd::io::write_atomic(&cfg.out.join("config.toml"), toml_text.as_bytes()).map_err(|e| e.to_string())?;
    let config_json = serde_json::to_string(&cfg.options).map_err(|e| e.to_string())?;
    let (train_ds, val_ds) = datasets(cfg)?;
    let (net, mut store) = Network::new::<f32>(cfg.model, &cfg.preset, cfg.head.maxdisp, cfg.seed);
    // the sizes this run feeds the network, checked before any work (PSMNet's pyramid has
    // limits); the last batch of an epoch may be smaller
    let smallest = match train_ds.len() % cfg.batch_size {
        0 => cfg.batch_size,
        r => r,
    };
    net.check_input(smallest, cfg.crop.0, cfg.crop.1, true)
        .map_err(|e| format!("--crop {}x{} with batches of {smallest}: {e}", cfg.crop.0, cfg.crop.1))?;
    let mut opt = cfg.optimizer.build::<f32>(cfg.lr);
    let mut start_epoch = 0;
    let mut step = 0usize;
    let log = MetricsLog::new(&cfg.out);
    let mut last_checkpoint = None;
    let mut resumed_without_val = false;
    if resume {
        let path = newest_checkpoint(&cfg.out)
            .ok_or_else(|| format!("--resume: no checkpoint_*.safetensors in {}", cfg.out.display()))?;
        let file = autograd::TensorFile::read(&path).map_err(|e| e.to_string())?;
        let meta = Meta::from_map(&file.metadata)?.ok_or_else(|| format!("{}: no run metadata", path.display()))?;
        if meta.model != cfg.model || meta.preset != cfg.preset.name || meta.maxdisp != cfg.head.maxdisp {
            return Err(format!(
                "--resume: {} holds {} ({}, maxdisp {}), the run asks for {} ({}, maxdisp {})",
                path.display(),
                meta.model,
                meta.preset,
                meta.maxdisp,
                cfg.model,
                cfg.preset.name,
                cfg.head.maxdisp
            ));
        }
        // the options the checkpoint's run resolved to, normalised as this run's are
        let then = TrainOptions::from_meta(&meta);
        if let Ok(then) = TrainConfig::resolve(then) {
            let then = serde_json::to_string(&then.options).map_err(|e| e.to_string())?;
            let diff = record::differing_options(&then, &config_json);
            if !diff.is_empty() {
                return Err(format!(
                    "--resume: {} was trained with other options ({}); resume with the same options, or train \
                     into a new --out",
                    path.display(),
                    diff.join(", ")
                ));
            }
        }
        checkpoint::load_weights(&mut store, &path, false)?;
        opt.load_tensors(&file.tensors).map_err(|e| format!("{}: {e}", path.display()))?;
        start_epoch = meta.epoch;
        step = meta.step;
        // each row once, nothing after the checkpoint (a killed run logged past it)
        resumed_without_val = !record::repair_log(log.path(), start_epoch, step)?;
        tell(&log, &mut on, Event::Resumed { from: &path, epoch: start_epoch })?;
        last_checkpoint = Some(path);
    } else {
        if log.path().exists() {
            std::fs::remove_file(log.path()).map_err(|e| format!("{}: {e}", log.path().display()))?;
        }
        if let Some(init) = &cfg.loadckpt {
            let report = checkpoint::load_weights(&mut store, init, cfg.allow_fresh)?;
            if !report.missing.is_empty() {
                tell(&log, &mut on, Event::FreshKeys(&report.missing))?;
            }
        }
    }
    let (mut steps_run, mut step_seconds) = (0usize, 0.0f64);
    let mut validation = Vec::new();
    // before training, or where a killed run lost the validation of its last checkpoint
    if !resume || resumed_without_val {
        let mean = validate(
            &net,
            &mut store,
            &val_ds,
            (cfg.head.maxdisp, cfg.test_batch_size),
            &log,
            start_epoch,
            step,
            &mut on,
        )?;
        validation.push((start_epoch, mean));
    }
    for epoch in start_epoch..cfg.epochs {
        opt.set_lr(cfg.schedule.lr(cfg.lr, epoch));
        let t0 = Instant::now();
        let ds = train_ds.clone();
        let (batch, crop, seeds, augment) = (cfg.batch_size, cfg.crop, (cfg.seed, cfg.crop_seed), cfg.augment);
        let mut batches =
            Prefetch::new(2, move || Box::new(train_batches_with(ds, batch, crop, seeds, epoch, augment)));
        let of = train_ds.len().div_ceil(cfg.batch_size);
        let (mut pairs, mut epe_sum, mut epe_n) = (0usize, 0.0, 0usize);
        let mut i = 0;
        while let Some(b) = batches.next() {
            let b = b.map_err(|e| e.to_string())?;
            // a started profiler (scve train --profile) collects the training steps only
            // --grad-stats: on the parameters before this step's update, on its batch
            if cfg.grad_stats > 0 && (step + 1) % cfg.grad_stats == 0 {
                let rows = grad_stats::grad_stats(&net, &store, &cfg.head, &b);
                tell(&log, &mut on, Event::GradStats { epoch: epoch + 1, global: step + 1, rows: &rows })?;
            }
            let t_step = Instant::now();
            autograd::profile::set_running(true);
            let stats = step::train_step(&net, &mut store, opt.as_mut(), &cfg.head, &b);
            autograd::profile::set_running(false);
            step_seconds += t_step.elapsed().as_secs_f64();
            steps_run += 1;
            let stats = stats.map_err(|e| {
                let kept = last_checkpoint.as_ref().map_or("none yet".to_string(), |p| p.display().to_string());
                format!(
                    "step {} (epoch {}): {e}; training stopped, the last good checkpoint is {kept}",
                    step + 1,
                    epoch + 1
                )
            })?;
            step += 1;
            i += 1;
            pairs += b.names.len();
            if let Some(m) = &stats.metrics {
                epe_sum += m.epe;
                epe_n += 1;
            }
            // --summary-freq: every N-th step and the epoch's last are logged (and plotted)
            let logged = step % cfg.summary_freq == 0 || i == of;
            let rate = pairs as f64 / t0.elapsed().as_secs_f64().max(1e-9);
            tell(
                &log,
                &mut on,
                Event::Step {
                    epoch: epoch + 1,
                    step: i,
                    of,
                    global: step,
                    stats: &stats,
                    lr: opt.lr(),
                    epe: epe_sum / epe_n.max(1) as f64,
                    pairs_per_s: rate,
                    logged,
                },
            )?;
        }
        let data_wait = batches.waited().as_secs_f64();
        drop(batches);
        let meta = Meta {
            model: cfg.model,
            preset: cfg.preset.name.to_string(),
            maxdisp: cfg.head.maxdisp,
            epoch: epoch + 1,
            step,
            config: config_json.clone(),
            act: cfg.preset.act.map(|a| a.name().to_string()),
        };
        // --save-freq: every N-th epoch and the last get a checkpoint
        if (epoch + 1) % cfg.save_freq == 0 || epoch + 1 == cfg.epochs {
            let path = cfg.out.join(format!("checkpoint_{:06}.safetensors", epoch + 1));
            checkpoint::save(&path, &store, Some(opt.as_ref()), &meta)?;
            autograd::io::test_hold("SCVE_TEST_HOLD_AFTER_CHECKPOINT_MS");
            tell(&log, &mut on, Event::Checkpoint(&path))?;
            last_checkpoint = Some(path);
        }
        tell(&log, &mut on, Event::EpochDone { epoch: epoch + 1, seconds: t0.elapsed().as_secs_f64(), data_wait })?;
        let mean = validate(
            &net,
            &mut store,
            &val_ds,
            (cfg.head.maxdisp, cfg.test_batch_size),
            &log,
            epoch + 1,
            step,
            &mut on,
        )?;
        validation.push((epoch + 1, mean));
    }
    Ok(Outcome { validation, last_checkpoint, steps: steps_run, step_seconds })
}
