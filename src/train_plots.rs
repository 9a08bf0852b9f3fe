//! A run's `plots/` folder, written after every validation by the command line (an
//! observer of [`trainer::run::Event::Validation`]): `curves.png`, the curves of
//! `metrics.jsonl` (rewritten), and `epoch_NNN/pair_KKK.png`, one composite panel per
//! validation pair of the first `--panels` (kept per epoch, so progress can be seen): left
//! view, prediction, ground truth, error and superpixels, upscaled and titled with the
//! pair's EPE (the curves and colour bars are drawn by [`crate::plot`]).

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

/// How many validation pairs get a panel each epoch when `--panels` is not given.
pub const DEFAULT_PANELS: usize = 4;

/// The observer of a run's events that keeps `plots/` current: it draws after every
/// validation (panels of the first `panels` validation pairs) and ignores the other
/// events.
pub fn observe(cfg: &TrainConfig, panels: usize, event: Event<'_>) -> Result<(), String> {
    match event {
        Event::Validation { probe, epoch, .. } => write(cfg, panels, epoch, probe),
        _ => Ok(()),
    }
}

/// The smallest whole factor that makes a tile `w` px wide at least 512 px wide (at most
/// 8; 1 for wide views).
fn upscale(w: usize) -> usize {
    512usize.div_ceil(w.max(1)).clamp(1, 8)
}

/// `img` `[C, H, W]` enlarged `k` times by repeating pixels (crisp: each pixel a block).
pub fn enlarge(img: &Array3<f32>, k: usize) -> Array3<f32> {
    let (c, h, w) = img.dim();
    Array3::from_shape_fn((c, h * k, w * k), |(ch, y, x)| img[[ch, y / k, x / k]])
}

/// The composite panel of one validation pair: left view, prediction, ground truth (both
/// in the ground truth's colour range, so they compare), error and, for networks with
/// the branch, superpixels, each enlarged `k` times and titled, under a header with the
/// pair's EPE and bad-3.
pub fn panel(
    title: &str,
    left: &Array3<f32>,
    (pred, gt): (&Array2<f32>, &Array2<f32>),
    labels: Option<&Array2<i64>>,
    maxdisp: usize,
) -> Result<Array3<f32>, String> {
    let k = upscale(gt.dim().1);
    let big = |img: &Array3<f32>| enlarge(img, k);
    let valid = gt.mapv(|g| if g < maxdisp as f32 { g } else { 0.0 });
    let picture = crate::outputs::Picture { range: Some(crate::outputs::auto_range(&valid)), ..Default::default() };
    let (min, max) = picture.range.expect("set");
    let bar = crate::plot::Bar::Disparity { min, max, map: picture.map };
    let disp = |d: &Array2<f32>| crate::plot::with_colour_bar(&big(&picture.map.colours(d, (min, max))), bar);
    let m = losses::metrics(&pred.clone().into_dyn(), &gt.clone().into_dyn(), maxdisp);
    let header = match m {
        Some(m) => format!("{title}   EPE {:.2} px   bad-3 {:.1}%", m.epe, m.bad3),
        None => format!("{title}   (no valid ground truth)"),
    };
    let mut tiles = vec![
        ("left view".to_string(), big(left)),
        ("prediction".into(), disp(pred)?),
        ("ground truth".into(), disp(gt)?),
        (
            "error (KITTI devkit colours)".into(),
            crate::plot::with_colour_bar(&big(&error_map(pred, gt, maxdisp)), crate::plot::Bar::Error)?,
        ),
    ];
    if let Some(l) = labels {
        tiles.push((
            "superpixels (boundaries of Q)".into(),
            boundaries(&big(left), &crate::resize::labels_back(l, (gt.dim().0 * k, gt.dim().1 * k))),
        ));
    }
    crate::plot::column(&header, &tiles)
}

/// Rewrites `plots/curves.png` of the run `cfg` and writes the panels of `epoch`.
pub fn write(cfg: &TrainConfig, panels: usize, epoch: usize, probe: Probe<'_>) -> Result<(), String> {
    let Probe { net, store, val } = probe;
    let dir = cfg.out.join("plots");
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    // the curves come from the log itself, so the plots always match it
    let name = crate::plot::run_name(&cfg.out);
    let log = trainer::record::MetricsLog::new(&cfg.out);
    let curves = crate::plot::RunCurves::from_log(log.path(), &name)?;
    save(&dir, "curves.png", &crate::plot::curves_chart(&[curves])?)?;
    let count = panels.min(val.len());
    if count == 0 {
        return Ok(());
    }
    let at = dir.join(format!("epoch_{epoch:03}"));
    std::fs::create_dir_all(&at).map_err(|e| format!("{}: {e}", at.display()))?;
    let cell = if cfg.model.has_superpixels() { cfg.head.cell } else { 0 };
    for i in 0..count {
        let b = trainer::data::loader::eval_batch(val, i, net.pad_rule()).map_err(|e| e.to_string())?;
        let (pred, labels) = trainer::step::predict_with_labels(net, store, &b, cell);
        let pred = pred.into_dimensionality::<Ix2>().expect("[H, W]");
        let gt = b.disp.index_axis(Axis(0), 0).to_owned();
        let (h, w) = gt.dim();
        let left = b.left.index_axis(Axis(0), 0).to_owned();
        let (top, _) = b.pad;
        let left = denormalise(&left.slice(s![.., top..top + h, 0..w]).to_owned());
        let title = format!("{}, epoch {epoch}, pair {i} ({})", name, b.names[0]);
        let img = panel(&title, &left, (&pred, &gt), labels.as_ref(), cfg.head.maxdisp)?;
        save(&at, &format!("pair_{i:03}.png"), &img)?;
    }
    Ok(())
}
