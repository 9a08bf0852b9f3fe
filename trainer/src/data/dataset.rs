//! Datasets: synthetic (generated on the fly from a fixed seed per split), Scene Flow
//! (PNG + PFM), KITTI 2012/2015 (PNG, 16-bit disparity / 256, 0 invalid) and Middlebury
//! (PNG + PFM, inf invalid), each from a folder and a GwcNet list file (`left right disp`
//! per line, relative to the folder). Readers hand every invalid disparity (0, inf, NaN)
//! on as 0.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use autograd::ndarray::{s, Array2, Array3, Axis};

use super::synthetic::{generate, SynthConfig};
use super::{image_io, pfm, DataError};

/// The dataset layouts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DatasetKind {
    Synthetic,
    SceneFlow,
    Kitti,
    Middlebury,
}

impl FromStr for DatasetKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "synthetic" => DatasetKind::Synthetic,
            "sceneflow" => DatasetKind::SceneFlow,
            "kitti" => DatasetKind::Kitti,
            "middlebury" => DatasetKind::Middlebury,
            other => return Err(format!("unknown dataset '{other}' (known: synthetic, sceneflow, kitti, middlebury)")),
        })
    }
}

impl fmt::Display for DatasetKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            DatasetKind::Synthetic => "synthetic",
            DatasetKind::SceneFlow => "sceneflow",
            DatasetKind::Kitti => "kitti",
            DatasetKind::Middlebury => "middlebury",
        })
    }
}

/// One stereo sample before transforms: views `[3, H, W]` in [0, 1], disparity `[H, W]`
/// (0 where invalid), and a name for reports.
#[derive(Clone, Debug)]
pub struct RawSample {
    pub left: Array3<f32>,
    pub right: Array3<f32>,
    pub disp: Array2<f32>,
    pub name: String,
}

/// One line of a list file: the views and, in a three-column list, the disparity.
#[derive(Clone, Debug, PartialEq)]
pub struct Entry {
    pub left: PathBuf,
    pub right: PathBuf,
    pub disp: Option<PathBuf>,
}

/// Parses a GwcNet list file: `left right disp` (or, for a test list without ground truth,
/// `left right`) per non-empty line, relative to `root`. Every line has the same columns.
pub fn read_list(list: &Path, root: &Path) -> Result<Vec<Entry>, DataError> {
    let bytes = std::fs::read(list).map_err(|e| DataError::io(list, e))?;
    let text = String::from_utf8(bytes).map_err(|e| DataError::format(list, format!("not UTF-8 text: {e}")))?;
    let mut out = Vec::new();
    let mut columns = None;
    for (n, line) in text.lines().enumerate() {
        let cols: Vec<&str> = line.split_whitespace().collect();
        if cols.is_empty() {
            continue;
        }
        if !matches!(cols.len(), 2 | 3) {
            return Err(DataError::format(
                list,
                format!(
                    "line {}: {} columns, expected 3 (left right disp) or 2 (left right): '{line}'",
                    n + 1,
                    cols.len()
                ),
            ));
        }
        match columns {
            Some(c) if c != cols.len() => {
                return Err(DataError::format(
                    list,
                    format!(
                        "line {}: {} columns after lines of {c}; every line needs the same columns",
                        n + 1,
                        cols.len()
                    ),
                ))
            }
            _ => columns = Some(cols.len()),
        }
        out.push(Entry {
            left: root.join(cols[0]),
            right: root.join(cols[1]),
            disp: cols.get(2).map(|d| root.join(d)),
        });
    }
    if out.is_empty() {
        return Err(DataError::format(list, "the list file names no pairs"));
    }
    Ok(out)
}

/// Invalid disparities (non-finite, negative) become 0.
fn clean(d: Array2<f32>) -> Array2<f32> {
    d.mapv(|v| if v.is_finite() && v > 0.0 { v } else { 0.0 })
}

/// A dataset: a list of files, or synthetic pairs from a seed.
#[derive(Clone, Debug)]
pub enum Dataset {
    Files { kind: DatasetKind, entries: Vec<Entry> },
    Synthetic { cfg: SynthConfig, count: usize, seed: u64 },
}

impl Dataset {
    /// A file dataset from a folder and a list file.
    /// Every line needs its disparity: a two-column list has no ground truth to train or
    /// evaluate against (`scve predict` takes those).
    pub fn files(kind: DatasetKind, root: &Path, list: &Path) -> Result<Dataset, DataError> {
        assert!(kind != DatasetKind::Synthetic, "use Dataset::synthetic");
        let entries = read_list(list, root)?;
        if entries.iter().any(|e| e.disp.is_none()) {
            return Err(DataError::format(
                list,
                "ground truth is missing: the list has two columns (left right), training and evaluation need a third \
                 (the disparity); `scve predict` runs a model over a two-column list",
            ));
        }
        Ok(Dataset::Files { kind, entries })
    }

    /// `count` synthetic pairs; the split's `seed` fixes them.
    pub fn synthetic(cfg: SynthConfig, count: usize, seed: u64) -> Dataset {
        Dataset::Synthetic { cfg, count, seed }
    }

    pub fn len(&self) -> usize {
        match self {
            Dataset::Files { entries, .. } => entries.len(),
            Dataset::Synthetic { count, .. } => *count,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Sample `i`, read or generated; sizes that disagree are an error naming the files.
    pub fn get(&self, i: usize) -> Result<RawSample, DataError> {
        match self {
            Dataset::Synthetic { cfg, seed, .. } => {
                let p = generate(cfg, super::synth_files::pair_seed(*seed, i));
                Ok(RawSample { left: p.left, right: p.right, disp: p.disp, name: format!("synthetic/{i:06}") })
            }
            Dataset::Files { kind, entries } => {
                let e = &entries[i];
                let disp_path = e.disp.as_ref().expect("Dataset::files keeps three-column lists only");
                let left = image_io::read_rgb(&e.left)?;
                let right = image_io::read_rgb(&e.right)?;
                let disp = match kind {
                    DatasetKind::Kitti => image_io::read_disparity_u16(disp_path)?,
                    _ => {
                        let d = pfm::read_pfm(disp_path)?;
                        if d.dim().0 != 1 {
                            return Err(DataError::format(disp_path, "a disparity PFM has one channel (Pf)"));
                        }
                        d.index_axis(Axis(0), 0).to_owned()
                    }
                };
                let (lh, lw) = (left.dim().1, left.dim().2);
                if right.dim() != left.dim() || disp.dim() != (lh, lw) {
                    return Err(DataError::format(
                        &e.left,
                        format!(
                            "sizes disagree: left {}x{lw}, right {}x{} ({}), disparity {}x{} ({})",
                            lh,
                            right.dim().1,
                            right.dim().2,
                            e.right.display(),
                            disp.dim().0,
                            disp.dim().1,
                            disp_path.display()
                        ),
                    ));
                }
                Ok(RawSample { left, right, disp: clean(disp), name: e.left.display().to_string() })
            }
        }
    }
}

/// ImageNet mean and standard deviation (GwcNet's normalisation).
pub const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const STD: [f32; 3] = [0.229, 0.224, 0.225];

/// `(x - mean) / std` per channel.
pub fn normalise(img: &Array3<f32>) -> Array3<f32> {
    let mut out = img.clone();
    for (c, mut plane) in out.axis_iter_mut(Axis(0)).enumerate() {
        plane.mapv_inplace(|v| (v - MEAN[c]) / STD[c]);
    }
    out
}

/// The crop `[y0..y0+h, x0..x0+w]` of a `[C, H, W]` image.
pub fn crop3(img: &Array3<f32>, y0: usize, x0: usize, h: usize, w: usize) -> Array3<f32> {
    img.slice(s![.., y0..y0 + h, x0..x0 + w]).to_owned()
}

/// Zero padding on top and right (after normalisation, as GwcNet's test-time transform) by
/// a network's rule ([`models::Network::pad_rule`]): height and width to multiples of
/// `multiple` (16 for most networks), the width to at least `min_width`; returns the padded
/// image and the (top, right) pads.
pub fn pad_to(img: &Array3<f32>, (multiple, min_width): (usize, usize)) -> (Array3<f32>, usize, usize) {
    let (c, h, w) = img.dim();
    let (ph, pw) = (h.div_ceil(multiple) * multiple, w.max(min_width).div_ceil(multiple) * multiple);
    let mut out = Array3::zeros((c, ph, pw));
    out.slice_mut(s![.., ph - h.., ..w]).assign(img);
    (out, ph - h, pw - w)
}

/// Undoes [`pad_to`] on a prediction `[H', W']`.
pub fn unpad(pred: &Array2<f32>, top: usize, right: usize) -> Array2<f32> {
    let (h, w) = pred.dim();
    pred.slice(s![top..h, 0..w - right]).to_owned()
}
