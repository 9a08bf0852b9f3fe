//! A model over pairs of views (`scve infer` and `scve predict`): the disparity of one
//! pair, and a whole set run and written as [`crate::outputs`] says (for a folder,
//! KITTI's submission layout `disp_0/NAME.png` and the others beside it), named after the
//! left views.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use autograd::ndarray::{Array2, Array3, Axis};
use autograd::ParamStore;
use models::Network;

use crate::outputs::{Outputs, Result1};
use crate::resize;
use trainer::data::dataset::{normalise, pad_to, Entry};
use trainer::data::image_io;

/// The disparity `[H, W]` of one pair of views read from files (any size: padded by the
/// network's rule and cropped back).
pub fn disparity(net: &Network, store: &mut ParamStore<f32>, left: &Path, right: &Path) -> Result<Array2<f32>, String> {
    let (l, r) =
        (image_io::read_rgb(left).map_err(|e| e.to_string())?, image_io::read_rgb(right).map_err(|e| e.to_string())?);
    disparity_of(net, store, &l, &r, left, right)
}

/// [`disparity`] of views already in memory (`[3, H, W]` in [0, 1]).
pub fn disparity_of(
    net: &Network,
    store: &mut ParamStore<f32>,
    l: &Array3<f32>,
    r: &Array3<f32>,
    left: &Path,
    right: &Path,
) -> Result<Array2<f32>, String> {
    let batch = batch_of(net, l, r, left, right)?;
    let d = trainer::step::predict(net, store, &batch);
    Ok(d.into_dimensionality::<autograd::ndarray::Ix2>().expect("[H, W]"))
}

/// [`disparity_of`] and the superpixel labels `[H, W]` of cell `cell` (from the network's
/// Q; `None` for a network without the superpixel branch).
pub fn disparity_and_superpixels(
    net: &Network,
    store: &mut ParamStore<f32>,
    l: &Array3<f32>,
    r: &Array3<f32>,
    (left, right): (&Path, &Path),
    cell: usize,
) -> Result<(Array2<f32>, Option<Array2<i64>>), String> {
    let batch = batch_of(net, l, r, left, right)?;
    let (d, labels) = trainer::step::predict_with_labels(net, store, &batch, cell);
    Ok((d.into_dimensionality::<autograd::ndarray::Ix2>().expect("[H, W]"), labels))
}

/// The one-pair batch of two views, padded by the network's rule and checked against it.
fn batch_of(
    net: &Network,
    l: &Array3<f32>,
    r: &Array3<f32>,
    left: &Path,
    right: &Path,
) -> Result<trainer::data::loader::Batch, String> {
    if l.dim() != r.dim() {
        return Err(format!("{} is {:?} but {} is {:?}", left.display(), l.dim(), right.display(), r.dim()));
    }
    let (lp, top, pad_right) = pad_to(&normalise(l), net.pad_rule());
    let (rp, _, _) = pad_to(&normalise(r), net.pad_rule());
    let batch = trainer::data::loader::Batch {
        left: lp.insert_axis(Axis(0)),
        right: rp.insert_axis(Axis(0)),
        disp: autograd::ndarray::Array3::zeros((1, l.dim().1, l.dim().2)),
        names: vec![left.display().to_string()],
        pad: (top, pad_right),
    };
    let (h, w) = (batch.left.dim().2, batch.left.dim().3);
    net.check_input(1, h, w, false).map_err(|e| format!("{} (padded to {h}x{w}): {e}", left.display()))?;
    Ok(batch)
}

/// Output names after the left views: the file stem where stems are unique (KITTI), else
/// the path below `root` with `/` as `_` (Scene Flow repeats stems across sequences).
pub fn output_names(entries: &[Entry], root: &Path) -> Vec<String> {
    let stem = |p: &Path| p.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
    let stems: Vec<String> = entries.iter().map(|e| stem(&e.left)).collect();
    let mut seen = HashMap::new();
    for s in &stems {
        *seen.entry(s.clone()).or_insert(0) += 1;
    }
    if seen.values().all(|&n| n == 1) {
        return stems;
    }
    entries
        .iter()
        .map(|e| {
            let rel = e.left.strip_prefix(root).unwrap_or(&e.left).with_extension("");
            rel.to_string_lossy().replace(['/', '\\'], "_")
        })
        .collect()
}

/// One pair's result.
pub struct Predicted {
    pub name: String,
    pub size: (usize, usize),
    pub seconds: f64,
    pub written: Vec<PathBuf>,
}

/// The checkpoint a set of pairs is run through.
pub struct Model<'a> {
    pub net: &'a Network,
    pub store: &'a mut ParamStore<f32>,
    /// The checkpoint's file (named in errors) and its maxdisp.
    pub weights: &'a Path,
    pub maxdisp: usize,
    /// The superpixel cell of the network's training head (0: no superpixel branch).
    pub cell: usize,
}

/// One pair through `model`: the disparity, and what `outputs` asks for of the labels
/// and the confidence, at the views' size. With `size` (`HxW`) the views are resized to
/// it first and the results brought back (the disparity scaled by the ratio of widths).
pub fn compute(
    model: &mut Model<'_>,
    (l, r): (&Array3<f32>, &Array3<f32>),
    (left, right): (&Path, &Path),
    outputs: &Outputs,
    size: Option<(usize, usize)>,
) -> Result<Result1, String> {
    if l.dim() != r.dim() {
        return Err(format!("{} is {:?} but {} is {:?}", left.display(), l.dim(), right.display(), r.dim()));
    }
    let own = (l.dim().1, l.dim().2);
    let (ls, rs) = match size {
        Some(s) if s != own => (resize::image(l, s), resize::image(r, s)),
        _ => (l.clone(), r.clone()),
    };
    let cell = if outputs.wants_labels() { model.cell } else { 0 };
    let (disp, labels, conf) = if outputs.wants_confidence() {
        let v = crate::inspect::view_keeping(
            model.net,
            model.store,
            (model.weights, model.maxdisp),
            (&ls, &rs),
            model.cell,
            false,
        )?;
        (v.disp, v.labels, v.conf.map(|c| c.mapv(|v| v as f32)))
    } else {
        let (d, labels) = disparity_and_superpixels(model.net, model.store, &ls, &rs, (left, right), cell)?;
        (d, labels, None)
    };
    if (ls.dim().1, ls.dim().2) == own {
        return Ok(Result1 { disp, labels, conf });
    }
    Ok(Result1 {
        disp: resize::disparity_back(&disp, own),
        labels: labels.map(|l| resize::labels_back(&l, own)),
        conf: conf.map(|c| resize::bilinear(c.view(), own)),
    })
}

/// Runs `model` over `entries`, writing each pair's outputs under its name; `each` sees
/// every result as it is made.
pub fn run(
    model: &mut Model<'_>,
    entries: &[Entry],
    names: &[String],
    outputs: &Outputs,
    size: Option<(usize, usize)>,
    mut each: impl FnMut(usize, &Predicted),
) -> Result<Vec<Predicted>, String> {
    let mut all = Vec::with_capacity(entries.len());
    for (i, (e, name)) in entries.iter().zip(names).enumerate() {
        let (l, r) = (
            image_io::read_rgb(&e.left).map_err(|e| e.to_string())?,
            image_io::read_rgb(&e.right).map_err(|e| e.to_string())?,
        );
        let t = Instant::now();
        let res = compute(model, (&l, &r), (&e.left, &e.right), outputs, size)?;
        let seconds = t.elapsed().as_secs_f64();
        let written = outputs.write(name, &res, &l)?;
        let p = Predicted { name: name.clone(), size: res.disp.dim(), seconds, written };
        each(i, &p);
        all.push(p);
    }
    Ok(all)
}
