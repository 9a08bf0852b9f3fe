//! Helpers of the ONNX export tests: the ONNX Runtime environment (`tools/setup_ort.sh`,
//! which `.ci/run` calls), running `scve` and `tools/onnx_run.py`, random views, and the
//! distances between two disparity maps.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use autograd::ndarray::{Array4, ArrayD};
use rand::{Rng, SeedableRng};

/// The Python of the ONNX Runtime environment: `SCVE_ORT_PYTHON`, else `.ci/run`'s.
fn ort_python() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("SCVE_ORT_PYTHON") {
        return Some(PathBuf::from(p));
    }
    let p = PathBuf::from(std::env::var_os("HOME")?).join(".cache/scve-ort/bin/python");
    p.is_file().then_some(p)
}

/// The runtime's Python; a panic under `CI=true` without it, else `None` and a notice.
pub fn runtime() -> Option<PathBuf> {
    match ort_python() {
        Some(p) => Some(p),
        None if std::env::var("CI").is_ok_and(|v| v == "true") => {
            panic!("ONNX Runtime is missing: .ci/run installs it into ~/.cache/scve-ort (or set SCVE_ORT_PYTHON)")
        }
        None => {
            eprintln!(
                "notice: ONNX Runtime not found (~/.cache/scve-ort or SCVE_ORT_PYTHON): export comparisons skipped"
            );
            None
        }
    }
}

/// A fresh scratch folder of this process.
pub fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("scve-onnx-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs the `scve` binary on two threads, quietly.
pub fn scve(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_scve")).args(["--threads", "2", "-q"]).args(args).output().expect("run scve")
}

/// `scve export --weights CKPT --size HxW -o D/net.onnx`, which must succeed.
pub fn export(ckpt: &Path, (h, w): (usize, usize), d: &Path) -> PathBuf {
    let onnx = d.join("net.onnx");
    let size = format!("{h}x{w}");
    let o = scve(&["export", "--weights", ckpt.to_str().unwrap(), "--size", &size, "-o", onnx.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    onnx
}

/// Normalised random views `[b, 3, h, w]`.
pub fn views(seed: u64, b: usize, h: usize, w: usize) -> (ArrayD<f32>, ArrayD<f32>) {
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut v = || Array4::from_shape_fn((b, 3, h, w), |_| r.random_range(-2.0f32..2.0)).into_dyn();
    (v(), v())
}

/// The views of synthetic pair `seed` (disparities below `maxdisp`), normalised as
/// `scve infer` normalises images: `[1, 3, h, w]` each.
pub fn synthetic_views(seed: u64, h: usize, w: usize, maxdisp: usize) -> (ArrayD<f32>, ArrayD<f32>) {
    use trainer::data::synthetic;
    let pair = synthetic::generate(&synthetic::SynthConfig::new(h, w, maxdisp), seed);
    let n = |img| trainer::data::dataset::normalise(img).insert_axis(autograd::ndarray::Axis(0)).into_dyn();
    (n(&pair.left), n(&pair.right))
}

/// The views the export tests compare on: random ones (seed `seed`) and synthetic pair
/// `seed`, each named.
pub fn view_sets(seed: u64, h: usize, w: usize, maxdisp: usize) -> Vec<(String, ArrayD<f32>, ArrayD<f32>)> {
    let (l, r) = views(seed, 1, h, w);
    let (sl, sr) = synthetic_views(seed, h, w, maxdisp);
    vec![(format!("random views {seed}"), l, r), (format!("synthetic pair {seed}"), sl, sr)]
}

/// ONNX Runtime's disparity of the views, and `onnx_run.py`'s report (outputs, metadata).
pub fn theirs(py: &Path, model: &Path, d: &Path, l: &ArrayD<f32>, r: &ArrayD<f32>) -> (ArrayD<f32>, serde_json::Value) {
    ndarray_npy::write_npy(d.join("left.npy"), l).unwrap();
    ndarray_npy::write_npy(d.join("right.npy"), r).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/onnx_run.py");
    let out = Command::new(py)
        .arg(script)
        .arg(model)
        .arg(d)
        .arg(format!("left={}", d.join("left.npy").display()))
        .arg(format!("right={}", d.join("right.npy").display()))
        .output()
        .expect("run python");
    assert!(out.status.success(), "onnx_run.py: {}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let disp: ArrayD<f32> = ndarray_npy::read_npy(d.join("disparity.npy")).unwrap();
    (disp, report)
}

/// `|a - b|` per pixel, in f64, sorted ascending.
pub fn distances<A: Copy + Into<f64>, B: Copy + Into<f64>>(a: &ArrayD<A>, b: &ArrayD<B>) -> Vec<f64> {
    assert_eq!(a.shape(), b.shape());
    let mut d: Vec<f64> = a.iter().zip(b.iter()).map(|(&x, &y)| (x.into() - y.into()).abs()).collect();
    d.sort_by(f64::total_cmp);
    d
}

/// The `q` quantile of sorted distances (`q = 1`: the largest).
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

pub fn max_diff(a: &ArrayD<f32>, b: &ArrayD<f32>) -> f32 {
    quantile(&distances(a, b), 1.0) as f32
}
