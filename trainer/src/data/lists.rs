//! `scve lists`: GwcNet's list files from a dataset folder laid out as downloaded.
//!
//! - `sceneflow`: every `frames_<pass>/.../left/NAME.png` with its `right/NAME.png` and
//!   `disparity/.../left/NAME.pfm` (FlyingThings3D, Driving and Monkaa merged into one
//!   folder, as GwcNet expects). Pairs under a `TEST` folder form the test list
//!   (FlyingThings3D's test split), all others the training list.
//! - `kitti2015`: `training/image_2|image_3|disp_occ_0/NNNNNN_10.png`; `kitti2012`:
//!   `training/colored_0|colored_1|disp_occ/NNNNNN_10.png`. The training pairs split
//!   into a training and a validation list (every fifth pair, by index, validates); the
//!   `testing/` views form a two-column test list (no ground truth: for `scve predict`).

use std::path::{Path, PathBuf};

/// The dataset layouts `scve lists` knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    SceneFlow,
    Kitti2012,
    Kitti2015,
}

impl std::str::FromStr for Layout {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "sceneflow" => Ok(Layout::SceneFlow),
            "kitti2012" => Ok(Layout::Kitti2012),
            "kitti2015" => Ok(Layout::Kitti2015),
            other => Err(format!("unknown layout '{other}' (known: sceneflow, kitti2012, kitti2015)")),
        }
    }
}

/// One list file: its name and lines (paths relative to the dataset folder).
pub struct ListFile {
    pub name: String,
    pub lines: Vec<String>,
}

fn rel(root: &Path, p: &Path) -> String {
    p.strip_prefix(root).unwrap_or(p).to_string_lossy().replace('\\', "/")
}

/// Files below `dir`, sorted (empty when it does not exist).
fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    if !dir.is_dir() {
        return Ok(());
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)?.map(|e| e.map(|e| e.path())).collect::<Result<_, _>>()?;
    entries.sort();
    for p in entries {
        if p.is_dir() {
            walk(&p, out)?;
        } else {
            out.push(p);
        }
    }
    Ok(())
}

/// The list files of `layout` under `root` (`pass`: finalpass or cleanpass, Scene Flow).
pub fn make_lists(layout: Layout, root: &Path, pass: &str) -> Result<Vec<ListFile>, String> {
    let io = |p: &Path, e: std::io::Error| format!("{}: {e}", p.display());
    match layout {
        Layout::SceneFlow => {
            if pass != "finalpass" && pass != "cleanpass" {
                return Err(format!("--pass {pass}: finalpass or cleanpass"));
            }
            let frames = root.join(format!("frames_{pass}"));
            if !frames.is_dir() {
                return Err(format!("{}: no such folder (the Scene Flow views of the {pass})", frames.display()));
            }
            let mut files = Vec::new();
            walk(&frames, &mut files).map_err(|e| io(&frames, e))?;
            let (mut train, mut test) = (Vec::new(), Vec::new());
            for left in files.iter().filter(|p| {
                p.extension().is_some_and(|e| e == "png")
                    && p.parent().and_then(Path::file_name).is_some_and(|d| d == "left")
            }) {
                let name = left.file_name().expect("a file");
                let right = left.parent().and_then(Path::parent).expect("under left/").join("right").join(name);
                let below = left.strip_prefix(&frames).expect("walked from frames");
                let disp = root.join("disparity").join(below).with_extension("pfm");
                if !right.is_file() || !disp.is_file() {
                    continue;
                }
                let line = format!("{} {} {}", rel(root, left), rel(root, &right), rel(root, &disp));
                if below.components().any(|c| c.as_os_str() == "TEST") {
                    test.push(line);
                } else {
                    train.push(line);
                }
            }
            Ok(vec![
                ListFile { name: format!("sceneflow_{pass}_train.txt"), lines: train },
                ListFile { name: format!("sceneflow_{pass}_test.txt"), lines: test },
            ])
        }
        Layout::Kitti2012 | Layout::Kitti2015 => {
            let (l, r, d, tag) = if layout == Layout::Kitti2015 {
                ("image_2", "image_3", "disp_occ_0", "kitti15")
            } else {
                ("colored_0", "colored_1", "disp_occ", "kitti12")
            };
            let pairs = |split: &str, with_gt: bool| -> Result<Vec<String>, String> {
                let dir = root.join(split).join(l);
                let mut files = Vec::new();
                walk(&dir, &mut files).map_err(|e| io(&dir, e))?;
                Ok(files
                    .iter()
                    .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().ends_with("_10.png")))
                    .filter_map(|left| {
                        let name = left.file_name().expect("a file");
                        let right = root.join(split).join(r).join(name);
                        let disp = root.join(split).join(d).join(name);
                        match (right.is_file(), with_gt, disp.is_file()) {
                            (true, true, true) => {
                                Some(format!("{} {} {}", rel(root, left), rel(root, &right), rel(root, &disp)))
                            }
                            (true, false, _) => Some(format!("{} {}", rel(root, left), rel(root, &right))),
                            _ => None,
                        }
                    })
                    .collect())
            };
            let training = pairs("training", true)?;
            if training.is_empty() {
                return Err(format!(
                    "{}: no training pairs ({l}/NNNNNN_10.png with {r}/ and {d}/ beside it)",
                    root.join("training").display()
                ));
            }
            let (mut train, mut val) = (Vec::new(), Vec::new());
            for (i, line) in training.into_iter().enumerate() {
                if i % 5 == 0 {
                    val.push(line)
                } else {
                    train.push(line)
                }
            }
            Ok(vec![
                ListFile { name: format!("{tag}_train.txt"), lines: train },
                ListFile { name: format!("{tag}_val.txt"), lines: val },
                ListFile { name: format!("{tag}_test.txt"), lines: pairs("testing", false)? },
            ])
        }
    }
}

/// Writes the lists into `out` (atomically, one file each); returns their paths and sizes.
pub fn write_lists(lists: &[ListFile], out: &Path) -> Result<Vec<(PathBuf, usize)>, String> {
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    lists
        .iter()
        .filter(|l| !l.lines.is_empty())
        .map(|l| {
            let p = out.join(&l.name);
            autograd::io::write_atomic(&p, (l.lines.join("\n") + "\n").as_bytes()).map_err(|e| e.to_string())?;
            Ok((p, l.lines.len()))
        })
        .collect()
}
