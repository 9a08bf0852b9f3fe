//! Where `scve infer` and `scve predict` put their results, the same way in both: `-o` is
//! a file for one pair (its extension names the format) or a folder for a set (one
//! sub-folder per format of `--format`), and the side outputs (`--confidence`,
//! `--superpixels`, depth and point cloud) follow the same rule.
//!
//! Every output is checked before any work: a picture written under a name that promises
//! another format would mislead whoever opens it.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use autograd::ndarray::{Array2, Array3};
use trainer::data::{image_io, pfm};

use crate::colormap::Colormap;
use crate::depth::Camera;

/// A format of the disparity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Format {
    /// KITTI's submission format: uint16 PNG of `round(256 d)`, 0 where invalid.
    Kitti,
    /// The raw disparity in px as PFM.
    Pfm,
    /// A colour map with a colour bar in px.
    Color,
    /// The raw disparity in px as a NumPy `.npy` (float32, `[H, W]`).
    Npy,
}

impl FromStr for Format {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "kitti" => Ok(Format::Kitti),
            "pfm" => Ok(Format::Pfm),
            "color" | "colour" => Ok(Format::Color),
            "npy" => Ok(Format::Npy),
            other => Err(format!("unknown format '{other}' (known: kitti, pfm, color, npy)")),
        }
    }
}

impl Format {
    /// Sub-folder (in a folder of outputs) and extension.
    fn place(self) -> (&'static str, &'static str) {
        match self {
            Format::Kitti => ("disp_0", "png"),
            Format::Pfm => ("pfm", "pfm"),
            Format::Color => ("color", "png"),
            Format::Npy => ("npy", "npy"),
        }
    }
}

/// The formats a folder of outputs gets without `--format`.
pub const DEFAULT_FORMATS: [Format; 3] = [Format::Kitti, Format::Pfm, Format::Color];

/// How a colour map is drawn: the map and its range in px (`None`: the prediction's own
/// robust range, [`auto_range`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Picture {
    pub map: Colormap,
    pub range: Option<(f32, f32)>,
}

/// `--range MIN:MAX` in px.
pub fn parse_range(s: &str) -> Result<(f32, f32), String> {
    let bad = || format!("'{s}': expected MIN:MAX in px, e.g. 0:192");
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    let (lo, hi) = (a.trim().parse::<f32>().map_err(|_| bad())?, b.trim().parse::<f32>().map_err(|_| bad())?);
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        return Err(format!("'{s}': MIN must be below MAX"));
    }
    Ok((lo, hi))
}

/// The 1st to 99th percentile of `v` within `(floor, ceil)`, at least `span` wide: a
/// flat map gets `span` around its value, kept within the bounds; no values, (0, 1).
fn percentile_range(mut v: Vec<f32>, span: f32, (floor, ceil): (f32, f32)) -> (f32, f32) {
    if v.is_empty() {
        return (0.0, 1.0);
    }
    v.sort_by(f32::total_cmp);
    let at = |p: usize| v[(v.len() - 1) * p / 100].clamp(floor, ceil);
    let (lo, hi) = (at(1), at(99));
    if hi - lo >= span {
        (lo, hi)
    } else {
        let lo = (0.5 * (lo + hi) - 0.5 * span).clamp(floor, ceil - span);
        (lo, lo + span)
    }
}

/// The range of a colour map for `d`: its 1st to 99th percentile of valid (positive)
/// values, so that a scene of 13 px under a maxdisp of 96 fills the map and a few outliers
/// saturate instead of compressing the rest; at least 1 px wide, not below 0.
pub fn auto_range(d: &Array2<f32>) -> (f32, f32) {
    percentile_range(d.iter().copied().filter(|x| *x > 0.0 && x.is_finite()).collect(), 1.0, (0.0, f32::INFINITY))
}

/// `d` colour-mapped as `picture` says, with its colour bar on the right.
pub fn colour_picture(d: &Array2<f32>, picture: Picture) -> Result<Array3<f32>, String> {
    let (min, max) = picture.range.unwrap_or_else(|| auto_range(d));
    crate::plot::with_colour_bar(
        &picture.map.colours(d, (min, max)),
        crate::plot::Bar::Disparity { min, max, map: picture.map },
    )
}

/// The colour range of a confidence map: its 1st to 99th percentile, at least 0.01 wide
/// (within [0, 1]). A trained head is confident almost everywhere, so a fixed [0, 1]
/// scale shows one colour; the stretched one shows where it is less sure.
pub fn confidence_range(c: &Array2<f32>) -> (f32, f32) {
    percentile_range(c.iter().copied().filter(|x| x.is_finite()).collect(), 0.01, (0.0, 1.0))
}

/// The confidence `[H, W]` as a colour picture in `map` over [`confidence_range`], with a
/// bar labelled in confidence.
pub fn confidence_picture(c: &Array2<f32>, map: Colormap) -> Result<Array3<f32>, String> {
    let (min, max) = confidence_range(c);
    // `colours` leaves values <= 0 black (no disparity); a confidence is never 0 exactly
    crate::plot::with_colour_bar(&map.colours(c, (min, max)), crate::plot::Bar::Confidence { min, max, map })
}

/// What one pair gives: the disparity, and where the network has them and they are asked
/// for, its superpixel labels and its head's confidence, all at the views' size.
pub struct Result1 {
    pub disp: Array2<f32>,
    pub labels: Option<Array2<i64>>,
    pub conf: Option<Array2<f32>>,
}

/// Where the disparity goes.
#[derive(Clone, Debug, PartialEq)]
pub enum Target {
    /// One pair's, in this format.
    File { path: PathBuf, format: Format },
    /// Each pair's as `dir/<format's folder>/NAME.<ext>`.
    Folder { dir: PathBuf, formats: Vec<Format> },
}

/// Everything a command was asked to write.
#[derive(Clone, Debug, PartialEq)]
pub struct Outputs {
    pub target: Target,
    pub picture: Picture,
    /// The confidence: a `.png` (grey) or `.pfm` file for one pair, a folder of PNGs for
    /// a set.
    pub confidence: Option<PathBuf>,
    /// The superpixel boundaries over the left view: a `.png` for one pair, a folder of
    /// them for a set.
    pub superpixels: Option<PathBuf>,
    /// Depth (PFM) and a coloured point cloud (PLY) in this geometry.
    pub camera: Option<Camera>,
    /// An extra PFM of the disparity (`infer --pfm`, one pair only).
    pub pfm: Option<PathBuf>,
}

/// The flags that say what to write, as given.
#[derive(Clone, Debug, Default)]
pub struct Request {
    pub out: PathBuf,
    pub formats: Option<Vec<Format>>,
    pub kitti: bool,
    pub picture: Picture,
    pub confidence: Option<PathBuf>,
    pub superpixels: Option<PathBuf>,
    pub camera: Option<Camera>,
    pub pfm: Option<PathBuf>,
}

fn extension(p: &Path) -> Option<String> {
    p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase)
}

/// `true` for a PFM, `false` for a PNG, by `path`'s extension; an error naming `flag`
/// otherwise.
fn png_or_pfm(path: &Path, flag: &str, png: &str, pfm: &str) -> Result<bool, String> {
    match extension(path).as_deref() {
        Some("png") => Ok(false),
        Some("pfm") => Ok(true),
        _ => Err(format!("{flag} {}: the extension names the output: .png ({png}) or .pfm ({pfm})", path.display())),
    }
}

impl Request {
    /// The outputs of `pairs` pairs (`single`: two files were given, so the outputs may be
    /// files); an error naming the flag at fault.
    pub fn plan(self, single: bool, pairs: usize) -> Result<Outputs, String> {
        let known = |p: &Path| matches!(extension(p).as_deref(), Some("png" | "pfm" | "npy"));
        let as_file = single && !self.out.is_dir() && self.out.extension().is_some();
        let target = if as_file {
            if self.formats.is_some() {
                return Err(format!(
                    "--format: -o {} is one file, whose extension names its format; --format picks a folder's",
                    self.out.display()
                ));
            }
            let format = match extension(&self.out).as_deref() {
                Some("png") if self.kitti => Format::Kitti,
                Some("png") => Format::Color,
                Some("pfm") => Format::Pfm,
                Some("npy") => Format::Npy,
                _ => {
                    return Err(format!(
                        "-o {}: the extension names the output: .png (a colour map with a colour bar in px; KITTI's \
                         uint16 PNG with --kitti), .pfm or .npy (the raw disparity in px), or no extension for a folder",
                        self.out.display()
                    ))
                }
            };
            if self.kitti && format != Format::Kitti {
                return Err(format!("--kitti: KITTI's format is a PNG, not -o {}", self.out.display()));
            }
            Target::File { path: self.out.clone(), format }
        } else {
            if known(&self.out) && !self.out.is_dir() {
                return Err(format!(
                    "-o {}: {pairs} pairs go to a folder (one sub-folder per --format), not to one file",
                    self.out.display()
                ));
            }
            if self.kitti {
                return Err("--kitti: applies to one .png output; a folder takes --format kitti".into());
            }
            let formats = self.formats.clone().unwrap_or_else(|| DEFAULT_FORMATS.to_vec());
            if formats.is_empty() {
                return Err("--format names no output (kitti, pfm, color, npy)".into());
            }
            Target::Folder { dir: self.out.clone(), formats }
        };
        let file = matches!(target, Target::File { .. });
        let side = |p: &Option<PathBuf>, flag: &str, check: &dyn Fn(&Path) -> Result<(), String>| match p {
            Some(p) if file => check(p),
            Some(p) if known(p) && !p.is_dir() => {
                Err(format!("{flag} {}: a set of pairs writes into a folder, not one file", p.display()))
            }
            _ => Ok(()),
        };
        side(&self.confidence, "--confidence", &|p| {
            png_or_pfm(
                p,
                "--confidence",
                "a colour map stretched to its 1st-99th percentile, with a bar",
                "the raw confidence in [0, 1]",
            )
            .map(|_| ())
        })?;
        side(&self.superpixels, "--superpixels", &|p| match extension(p).as_deref() {
            Some("png") => Ok(()),
            _ => Err(format!("--superpixels {}: the boundaries are a picture: give a .png", p.display())),
        })?;
        if let Some(p) = &self.pfm {
            if !file {
                return Err(format!("--pfm {}: a folder of outputs takes --format pfm", p.display()));
            }
            if extension(p).as_deref() != Some("pfm") {
                return Err(format!("--pfm {}: give a .pfm", p.display()));
            }
        }
        Ok(Outputs {
            target,
            picture: self.picture,
            confidence: self.confidence,
            superpixels: self.superpixels,
            camera: self.camera,
            pfm: self.pfm,
        })
    }
}

/// Creates the folder holding `path`.
pub(crate) fn parent_of(path: &Path) -> Result<(), String> {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => std::fs::create_dir_all(d).map_err(|e| format!("{}: {e}", d.display())),
        _ => Ok(()),
    }
}

/// Writes `d` in `format` to `path` (atomically, as every writer here).
pub fn write_disparity(path: &Path, d: &Array2<f32>, format: Format, picture: Picture) -> Result<(), String> {
    parent_of(path)?;
    match format {
        Format::Kitti => image_io::write_disparity_u16(path, d).map_err(|e| e.to_string()),
        Format::Pfm => pfm::write_pfm(path, &d.clone().into_dyn()).map_err(|e| e.to_string()),
        Format::Color => image_io::write_rgb(path, &colour_picture(d, picture)?).map_err(|e| e.to_string()),
        Format::Npy => {
            use ndarray_npy::WriteNpyExt;
            let mut bytes = Vec::new();
            d.write_npy(&mut bytes).map_err(|e| format!("{}: {e}", path.display()))?;
            autograd::io::write_atomic(path, &bytes).map_err(|e| e.to_string())
        }
    }
}

impl Outputs {
    /// Whether the head's confidence must be computed.
    pub fn wants_confidence(&self) -> bool {
        self.confidence.is_some()
    }

    /// Whether superpixel labels must be computed.
    pub fn wants_labels(&self) -> bool {
        self.superpixels.is_some()
    }

    /// The path of a side output: `file` itself for one pair, else `NAME.ext` in folder
    /// `file`.
    fn side(&self, file: &Path, name: &str, ext: &str) -> PathBuf {
        match self.target {
            Target::File { .. } => file.to_path_buf(),
            Target::Folder { .. } => file.join(format!("{name}.{ext}")),
        }
    }

    /// Where depth and the point cloud go: beside one file's output (`OUT.depth.pfm`,
    /// `OUT.ply`), or in a folder's `depth/` and `ply/`.
    fn depth_paths(&self, name: &str) -> (PathBuf, PathBuf) {
        match &self.target {
            Target::File { path, .. } => (path.with_extension("depth.pfm"), path.with_extension("ply")),
            Target::Folder { dir, .. } => {
                (dir.join("depth").join(format!("{name}.pfm")), dir.join("ply").join(format!("{name}.ply")))
            }
        }
    }

    /// Writes one pair's results, named `name` in folders; `left` is the left view
    /// (`[3, H, W]` in [0, 1]) the boundaries and points are coloured from. Returns the
    /// files written.
    pub fn write(&self, name: &str, r: &Result1, left: &Array3<f32>) -> Result<Vec<PathBuf>, String> {
        let mut written = Vec::new();
        match &self.target {
            Target::File { path, format } => {
                write_disparity(path, &r.disp, *format, self.picture)?;
                written.push(path.clone());
            }
            Target::Folder { dir, formats } => {
                for &f in formats {
                    let (sub, ext) = f.place();
                    let path = dir.join(sub).join(format!("{name}.{ext}"));
                    write_disparity(&path, &r.disp, f, self.picture)?;
                    written.push(path);
                }
            }
        }
        if let Some(p) = &self.pfm {
            write_disparity(p, &r.disp, Format::Pfm, self.picture)?;
            written.push(p.clone());
        }
        if let (Some(p), Some(conf)) = (&self.confidence, &r.conf) {
            let path = self.side(p, name, "png");
            parent_of(&path)?;
            if extension(&path).as_deref() == Some("pfm") {
                pfm::write_pfm(&path, &conf.clone().into_dyn()).map_err(|e| e.to_string())?;
            } else {
                image_io::write_rgb(&path, &confidence_picture(conf, self.picture.map)?).map_err(|e| e.to_string())?;
            }
            written.push(path);
        }
        if let (Some(p), Some(labels)) = (&self.superpixels, &r.labels) {
            let path = self.side(p, name, "png");
            parent_of(&path)?;
            image_io::write_rgb(&path, &crate::train_plots::boundaries(left, labels)).map_err(|e| e.to_string())?;
            written.push(path);
        }
        if let Some(cam) = &self.camera {
            let (dp, ply) = self.depth_paths(name);
            let depth = cam.depth(&r.disp);
            parent_of(&dp)?;
            pfm::write_pfm(&dp, &depth.clone().into_dyn()).map_err(|e| e.to_string())?;
            parent_of(&ply)?;
            crate::depth::write_ply(&ply, &cam.points(&depth, left))?;
            written.extend([dp, ply]);
        }
        Ok(written)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(out: &str) -> Request {
        Request { out: out.into(), ..Default::default() }
    }

    /// A confident head spans a few hundredths: the range is its own 1st to 99th
    /// percentile; a flat map gets 0.01 around its value, kept within [0, 1].
    #[test]
    fn the_confidence_range_stretches_to_the_values() {
        let c = Array2::from_shape_fn((10, 100), |(y, x)| 0.95 + 0.05 * (y * 100 + x) as f32 / 999.0);
        let (lo, hi) = confidence_range(&c);
        assert!((lo - 0.9505).abs() < 1e-3 && (hi - 0.9995).abs() < 1e-3, "{lo} {hi}");
        assert_eq!(confidence_range(&Array2::from_elem((4, 4), 1.0)), (0.99, 1.0));
        let (lo, hi) = confidence_range(&Array2::from_elem((4, 4), 0.5));
        assert!((lo - 0.495).abs() < 1e-6 && (hi - 0.505).abs() < 1e-6, "{lo} {hi}");
        let pic = confidence_picture(&c, Colormap::Inferno).unwrap();
        assert_eq!(pic.dim(), (3, 200, 100 + 130), "the map with its bar");
        // the least and the most confident pixels take the two ends of the map
        let (lo_c, hi_c) = (Colormap::Inferno.colour(0.0), Colormap::Inferno.colour(1.0));
        for ch in 0..3 {
            assert!((pic[[ch, 0, 0]] - lo_c[ch]).abs() < 1e-6 && (pic[[ch, 9, 99]] - hi_c[ch]).abs() < 1e-6);
        }
    }

    #[test]
    fn one_pair_writes_a_file_by_extension_and_a_set_a_folder() {
        let plan = |r: Request, single| r.plan(single, if single { 1 } else { 3 });
        let file = |p: &str, f| Target::File { path: p.into(), format: f };
        assert_eq!(plan(req("d.png"), true).unwrap().target, file("d.png", Format::Color));
        assert_eq!(plan(req("d.PFM"), true).unwrap().target, file("d.PFM", Format::Pfm));
        assert_eq!(plan(req("d.npy"), true).unwrap().target, file("d.npy", Format::Npy));
        assert_eq!(plan(Request { kitti: true, ..req("d.png") }, true).unwrap().target, file("d.png", Format::Kitti));
        let e = plan(req("d.jpg"), true).unwrap_err();
        assert!(e.contains("d.jpg") && e.contains(".png") && e.contains(".npy"), "{e}");
        assert!(plan(Request { kitti: true, ..req("d.pfm") }, true).unwrap_err().contains("--kitti"));
        // a folder, one pair or many: the formats asked for, else kitti, pfm and color
        let folder = Target::Folder { dir: "out".into(), formats: DEFAULT_FORMATS.to_vec() };
        assert_eq!(plan(req("out"), true).unwrap().target, folder);
        assert_eq!(plan(req("out"), false).unwrap().target, folder);
        let npy = Request { formats: Some(vec![Format::Npy]), ..req("out") };
        assert_eq!(plan(npy, false).unwrap().target, Target::Folder { dir: "out".into(), formats: vec![Format::Npy] });
        assert!(plan(req("d.png"), false).unwrap_err().contains("3 pairs go to a folder"));
        assert!(plan(Request { formats: Some(vec![Format::Pfm]), ..req("d.png") }, true)
            .unwrap_err()
            .contains("--format"));
        assert!(plan(Request { kitti: true, ..req("out") }, false).unwrap_err().contains("--format kitti"));
        assert!(plan(Request { formats: Some(vec![]), ..req("out") }, false).unwrap_err().contains("--format"));
        // the side outputs follow the disparity's rule
        let conf = |p: &str| Request { confidence: Some(p.into()), ..req("d.png") };
        assert!(plan(conf("c.pfm"), true).is_ok() && plan(conf("c.png"), true).is_ok());
        assert!(plan(conf("c.jpg"), true).unwrap_err().contains("--confidence c.jpg"));
        let sp = Request { superpixels: Some("s.png".into()), ..req("out") };
        assert!(plan(sp, false).unwrap_err().contains("--superpixels s.png"));
        let sp = Request { superpixels: Some("s.bmp".into()), ..req("d.png") };
        assert!(plan(sp, true).unwrap_err().contains("give a .png"));
        assert!(plan(Request { pfm: Some("x.pfm".into()), ..req("out") }, false).unwrap_err().contains("--format pfm"));
    }

    #[test]
    fn ranges_parse_and_auto_ranges_are_robust() {
        assert_eq!(parse_range("0:192"), Ok((0.0, 192.0)));
        assert_eq!(parse_range(" 2.5 : 40 "), Ok((2.5, 40.0)));
        assert!(parse_range("40:2").unwrap_err().contains("below"));
        assert!(parse_range("40").unwrap_err().contains("MIN:MAX"));
        // 1..99 with one wild outlier: the outlier saturates, the range is the bulk's
        let mut v: Vec<f32> = (1..=99).map(|i| i as f32).collect();
        v.push(5000.0);
        let d = Array2::from_shape_vec((10, 10), v).unwrap();
        assert_eq!(auto_range(&d), (1.0, 99.0));
        assert_eq!(auto_range(&Array2::zeros((2, 2))), (0.0, 1.0));
        assert_eq!(auto_range(&Array2::from_elem((2, 2), 7.0)), (6.5, 7.5));
    }
}
