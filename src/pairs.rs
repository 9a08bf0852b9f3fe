//! The pairs that `scve infer LEFT RIGHT` names: two files, two folders (views paired by
//! file name, as KITTI's `image_2/` and `image_3/`), or two glob patterns (matches paired
//! in sorted order, as Middlebury's `*/im0.png` and `*/im1.png`).

use std::path::{Path, PathBuf};

use trainer::data::dataset::Entry;

/// The file extensions read as views.
const VIEWS: [&str; 5] = ["png", "jpg", "jpeg", "webp", "bmp"];

/// What LEFT and RIGHT named.
#[derive(Debug)]
pub struct Pairs {
    pub entries: Vec<Entry>,
    /// The folder the left views' output names are taken below (see
    /// [`crate::predict::output_names`]).
    pub root: PathBuf,
    /// Two files: one pair, whose outputs may be files.
    pub single: bool,
}

fn is_view(p: &Path) -> bool {
    p.is_file()
        && p.extension().and_then(|e| e.to_str()).is_some_and(|e| VIEWS.contains(&e.to_ascii_lowercase().as_str()))
}

fn is_pattern(p: &Path) -> bool {
    !p.exists() && p.to_string_lossy().contains(['*', '?', '['])
}

/// The views of a folder, sorted by name.
fn views_in(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_view(p))
        .collect();
    v.sort();
    Ok(v)
}

/// The views matching a glob pattern, sorted.
fn views_matching(pattern: &Path) -> Result<Vec<PathBuf>, String> {
    let text = pattern.to_string_lossy();
    let paths = glob::glob(&text).map_err(|e| format!("{text}: not a valid pattern: {e}"))?;
    let mut v: Vec<PathBuf> = paths.filter_map(Result::ok).filter(|p| is_view(p)).collect();
    v.sort();
    Ok(v)
}

/// The deepest folder holding every path.
fn common_folder(paths: &[PathBuf]) -> PathBuf {
    let mut root = paths.first().and_then(|p| p.parent()).map(Path::to_path_buf).unwrap_or_default();
    for p in paths {
        while !p.starts_with(&root) {
            root = root.parent().map(Path::to_path_buf).unwrap_or_default();
        }
    }
    root
}

fn pair(left: PathBuf, right: PathBuf) -> Entry {
    Entry { left, right, disp: None }
}

/// The pairs of LEFT and RIGHT; an error naming the argument at fault when they are of
/// different kinds, missing, empty, or do not pair up.
pub fn expand(left: &Path, right: &Path) -> Result<Pairs, String> {
    let what = |p: &Path| {
        if p.is_dir() {
            "a folder"
        } else if is_pattern(p) {
            "a pattern"
        } else if p.exists() {
            "a file"
        } else {
            "missing"
        }
    };
    match (what(left), what(right)) {
        ("a file", "a file") => Ok(Pairs {
            entries: vec![pair(left.into(), right.into())],
            root: left.parent().map(Path::to_path_buf).unwrap_or_default(),
            single: true,
        }),
        ("a folder", "a folder") => {
            let lefts = views_in(left)?;
            if lefts.is_empty() {
                return Err(format!("{}: no views in this folder ({})", left.display(), VIEWS.join(", ")));
            }
            let mut entries = Vec::with_capacity(lefts.len());
            for l in lefts {
                let r = right.join(l.file_name().expect("a file"));
                if !r.is_file() {
                    return Err(format!("{}: no right view of that name for {}", r.display(), l.display()));
                }
                entries.push(pair(l, r));
            }
            let unpaired = views_in(right)?.len() - entries.len();
            if unpaired > 0 {
                return Err(format!(
                    "{}: {unpaired} view(s) with no left view of the same name in {}",
                    right.display(),
                    left.display()
                ));
            }
            Ok(Pairs { entries, root: left.to_path_buf(), single: false })
        }
        ("a pattern", "a pattern") => {
            let (lefts, rights) = (views_matching(left)?, views_matching(right)?);
            if lefts.is_empty() {
                return Err(format!("{}: the pattern matches no view", left.display()));
            }
            if lefts.len() != rights.len() {
                return Err(format!(
                    "{} matches {} views but {} matches {}: the patterns must pair up in sorted order",
                    left.display(),
                    lefts.len(),
                    right.display(),
                    rights.len()
                ));
            }
            let root = common_folder(&lefts);
            Ok(Pairs { entries: lefts.into_iter().zip(rights).map(|(l, r)| pair(l, r)).collect(), root, single: false })
        }
        ("missing", _) => Err(format!("{}: no such file or folder", left.display())),
        (_, "missing") => Err(format!("{}: no such file or folder", right.display())),
        (a, b) => Err(format!(
            "LEFT {} is {a} but RIGHT {} is {b}: give two files, two folders or two patterns",
            left.display(),
            right.display()
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch(p: &Path) {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, b"x").unwrap();
    }

    #[test]
    fn folders_pair_by_name_and_patterns_in_order() {
        let d = std::env::temp_dir().join(format!("scve-pairs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        for n in ["b.png", "a.png"] {
            touch(&d.join("l").join(n));
            touch(&d.join("r").join(n));
        }
        touch(&d.join("l/notes.txt"));
        let p = expand(&d.join("l"), &d.join("r")).unwrap();
        assert!(!p.single);
        assert_eq!(
            p.entries.iter().map(|e| e.left.file_name().unwrap().to_str().unwrap()).collect::<Vec<_>>(),
            ["a.png", "b.png"]
        );
        assert_eq!(p.entries[1].right, d.join("r/b.png"));
        touch(&d.join("r/c.png"));
        assert!(expand(&d.join("l"), &d.join("r")).unwrap_err().contains("1 view(s) with no left view"));
        touch(&d.join("l/d.png"));
        let e = expand(&d.join("l"), &d.join("r")).unwrap_err();
        assert!(e.contains("d.png") && e.contains("no right view"), "{e}");

        for s in ["x", "y"] {
            touch(&d.join(format!("scenes/{s}/im0.png")));
            touch(&d.join(format!("scenes/{s}/im1.png")));
        }
        let p = expand(&d.join("scenes/*/im0.png"), &d.join("scenes/*/im1.png")).unwrap();
        assert_eq!(p.entries.len(), 2);
        assert_eq!(
            (p.entries[1].left.clone(), p.entries[1].right.clone()),
            (d.join("scenes/y/im0.png"), d.join("scenes/y/im1.png"))
        );
        assert_eq!(p.root, d.join("scenes"));
        let e = expand(&d.join("scenes/*/im0.png"), &d.join("scenes/x/im1*")).unwrap_err();
        assert!(e.contains("matches 2 views") && e.contains("matches 1") && e.contains("pair up"), "{e}");
        let e = expand(&d.join("scenes/*/none.png"), &d.join("scenes/*/im1.png")).unwrap_err();
        assert!(e.contains("none.png") && e.contains("matches no view"), "{e}");

        let one = expand(&d.join("l/a.png"), &d.join("r/a.png")).unwrap();
        assert!(one.single && one.entries.len() == 1);
        let e = expand(&d.join("l/a.png"), &d.join("r")).unwrap_err();
        assert!(e.contains("is a file") && e.contains("is a folder"), "{e}");
        let e = expand(&d.join("l/zz.png"), &d.join("r/a.png")).unwrap_err();
        assert!(e.contains("zz.png") && e.contains("no such file"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
