//! `scve predict`: a model over every pair of a list (or one pair), writing what a
//! benchmark takes: KITTI's submission layout (`disp_0/NAME.png`, uint16, disparity x 256),
//! PFM (`pfm/NAME.pfm`) and colour PNGs in the KITTI devkit's map (`color/NAME.png`),
//! named after the left view.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Instant;

use autograd::ndarray::{Array2, Array3, Axis};
use autograd::ParamStore;
use models::Network;

use crate::colormap;
use trainer::data::dataset::{normalise, pad_to, Entry};
use trainer::data::{image_io, pfm};

/// An output format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Format {
    Kitti,
    Pfm,
    Color,
}

impl FromStr for Format {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "kitti" => Ok(Format::Kitti),
            "pfm" => Ok(Format::Pfm),
            "color" | "colour" => Ok(Format::Color),
            other => Err(format!("unknown format '{other}' (known: kitti, pfm, color)")),
        }
    }
}

impl Format {
    /// Sub-folder and extension.
    fn place(self) -> (&'static str, &'static str) {
        match self {
            Format::Kitti => ("disp_0", "png"),
            Format::Pfm => ("pfm", "pfm"),
            Format::Color => ("color", "png"),
        }
    }
}

/// The disparity `[H, W]` of one pair of views read from files (any size: padded to
/// multiples of 16 and cropped back).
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

/// The top of a colour map's range for `d`: its 99th percentile of positive values, so
/// that a scene of 13 px under a maxdisp of 96 fills the map (a few outliers saturate),
/// at least 1 px.
pub fn auto_range(d: &Array2<f32>) -> f32 {
    let mut v: Vec<f32> = d.iter().copied().filter(|x| *x > 0.0 && x.is_finite()).collect();
    if v.is_empty() {
        return 1.0;
    }
    v.sort_by(f32::total_cmp);
    v[(v.len() - 1) * 99 / 100].max(1.0)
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

/// Writes `d` under `out` in each format, named `name`.
pub fn write_outputs(
    d: &Array2<f32>,
    out: &Path,
    name: &str,
    formats: &[Format],
    maxdisp: usize,
) -> Result<Vec<PathBuf>, String> {
    let mut written = Vec::new();
    for &f in formats {
        let (dir, ext) = f.place();
        let dir = out.join(dir);
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let path = dir.join(format!("{name}.{ext}"));
        match f {
            Format::Kitti => image_io::write_disparity_u16(&path, d).map_err(|e| e.to_string())?,
            Format::Pfm => {
                pfm::write_pfm(&path, &d.clone().insert_axis(Axis(0)).into_dyn()).map_err(|e| e.to_string())?
            }
            Format::Color => image_io::write_rgb(&path, &colormap::disparity_colours(d, maxdisp as f32))
                .map_err(|e| e.to_string())?,
        }
        written.push(path);
    }
    Ok(written)
}

/// Runs the model over `entries`, writing each pair's outputs; `each` sees every result as
/// it is made.
pub fn run(
    net: &Network,
    store: &mut ParamStore<f32>,
    maxdisp: usize,
    entries: &[Entry],
    names: &[String],
    out: &Path,
    formats: &[Format],
    mut each: impl FnMut(usize, &Predicted),
) -> Result<Vec<Predicted>, String> {
    let mut all = Vec::with_capacity(entries.len());
    for (i, (e, name)) in entries.iter().zip(names).enumerate() {
        let t = Instant::now();
        let d = disparity(net, store, &e.left, &e.right)?;
        let seconds = t.elapsed().as_secs_f64();
        let written = write_outputs(&d, out, name, formats, maxdisp)?;
        let p = Predicted { name: name.clone(), size: d.dim(), seconds, written };
        each(i, &p);
        all.push(p);
    }
    Ok(all)
}
