//! A run's `plots/` folder, rewritten after every validation by the command line (an
//! observer of [`trainer::run::Event::Validation`]): the curves of `metrics.jsonl`, and the
//! first validation image with its prediction, ground truth, error and superpixels (the
//! curves and colour bars are drawn by [`crate::plot`]).

use std::path::Path;

use autograd::ndarray::{s, Array2, Array3, Axis, Ix2};
use trainer::config::TrainConfig;
use trainer::run::{Event, Probe};

use trainer::data::dataset::{MEAN, STD};
use trainer::data::image_io::write_rgb;

/// The left view as displayed: undo the ImageNet normalisation.
pub fn denormalise(img: &Array3<f32>) -> Array3<f32> {
    let mut out = img.clone();
    for c in 0..3 {
        out.index_axis_mut(autograd::ndarray::Axis(0), c).mapv_inplace(|v| (v * STD[c] + MEAN[c]).clamp(0.0, 1.0));
    }
    out
}

/// The error map in the KITTI devkit's error colours (blue below 1/16 of the outlier
/// threshold, the larger of 3 px and 5%; red from 16 times it); pixels without ground
/// truth (or beyond `maxdisp`) black.
pub fn error_map(pred: &Array2<f32>, gt: &Array2<f32>, maxdisp: usize) -> Array3<f32> {
    let gt = gt.mapv(|g| if g < maxdisp as f32 { g } else { 0.0 });
    crate::colormap::error_colours(pred, &gt)
}

/// The left view with superpixel boundaries (label changes to the right or below) in red.
pub fn boundaries(left: &Array3<f32>, labels: &Array2<i64>) -> Array3<f32> {
    let mut out = left.clone();
    let (h, w) = labels.dim();
    for y in 0..h {
        for x in 0..w {
            let l = labels[[y, x]];
            if (x + 1 < w && labels[[y, x + 1]] != l) || (y + 1 < h && labels[[y + 1, x]] != l) {
                for (c, v) in [1.0, 0.1, 0.1].iter().enumerate() {
                    out[[c, y, x]] = *v;
                }
            }
        }
    }
    out
}

/// Writes an image into `dir`, naming the file in the error.
pub fn save(dir: &Path, name: &str, img: &Array3<f32>) -> Result<(), String> {
    write_rgb(&dir.join(name), img).map_err(|e| e.to_string())
}

/// The observer of a run's events that keeps `plots/` current: it draws after every
/// validation and ignores the other events.
pub fn observe(cfg: &TrainConfig, event: Event<'_>) -> Result<(), String> {
    match event {
        Event::Validation { probe, .. } => write(cfg, probe),
        _ => Ok(()),
    }
}

/// Rewrites `plots/` of the run `cfg` from the model as validated.
pub fn write(cfg: &TrainConfig, probe: Probe<'_>) -> Result<(), String> {
    let Probe { net, store, val } = probe;
    let dir = cfg.out.join("plots");
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    // the curves come from the log itself, so the plots always match it
    let name = crate::plot::run_name(&cfg.out);
    let log = trainer::record::MetricsLog::new(&cfg.out);
    let curves = crate::plot::RunCurves::from_log(log.path(), &name)?;
    save(&dir, "curves.png", &crate::plot::curves_chart(&[curves])?)?;
    if val.is_empty() {
        return Ok(());
    }
    let b = trainer::data::loader::eval_batch(val, 0, net.pad_rule()).map_err(|e| e.to_string())?;
    let cell = if cfg.model.has_superpixels() { cfg.head.cell } else { 0 };
    let (pred, labels) = trainer::step::predict_with_labels(net, store, &b, cell);
    let pred = pred.into_dimensionality::<Ix2>().expect("[H, W]");
    let gt = b.disp.index_axis(Axis(0), 0).to_owned();
    let (h, w) = gt.dim();
    let left = b.left.index_axis(Axis(0), 0).to_owned();
    let (top, _) = b.pad;
    let left = denormalise(&left.slice(s![.., top..top + h, 0..w]).to_owned());
    let md = cfg.head.maxdisp as f32;
    save(&dir, "val_left.png", &left)?;
    let bar = crate::plot::Bar::Disparity { max: md };
    let disp = |d| crate::plot::with_colour_bar(&crate::colormap::disparity_colours(d, md), bar);
    save(&dir, "val_pred.png", &disp(&pred)?)?;
    save(&dir, "val_gt.png", &disp(&gt)?)?;
    let error = error_map(&pred, &gt, cfg.head.maxdisp);
    save(&dir, "val_error.png", &crate::plot::with_colour_bar(&error, crate::plot::Bar::Error)?)?;
    if let Some(l) = labels {
        save(&dir, "val_superpixels.png", &boundaries(&left, &l))?;
    }
    Ok(())
}
