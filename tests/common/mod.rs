//! Helpers shared by the integration tests: seeded random arrays, proptest shape
//! strategies and a gradcheck assertion.
#![allow(dead_code)]

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{gradcheck, GradcheckConfig, Graph, Var};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Uniform(-1, 1) array of `shape` from `seed`.
pub fn rand_arr(seed: u64, shape: &[usize]) -> ArrayD<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    ArrayD::from_shape_fn(IxDyn(shape), |_| rng.random_range(-1.0..1.0))
}

/// Uniform(lo, hi) array of `shape` from `seed`.
pub fn rand_range(seed: u64, shape: &[usize], lo: f64, hi: f64) -> ArrayD<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    ArrayD::from_shape_fn(IxDyn(shape), |_| rng.random_range(lo..hi))
}

/// Values in (-1, 1) kept at least `gap` away from each of `kinks`, so a finite
/// difference never straddles a point where the function is not differentiable.
pub fn away_from(seed: u64, shape: &[usize], kinks: &[f64], gap: f64, scale: f64) -> ArrayD<f64> {
    rand_arr(seed, shape).mapv(|v| {
        let mut v = v * scale;
        for &k in kinks {
            if (v - k).abs() < gap {
                v = if v >= k { k + gap } else { k - gap };
            }
        }
        v
    })
}

/// A shape of 1 to `max_rank` axes, each of size 1 to `max_dim`.
pub fn shape(max_rank: usize, max_dim: usize) -> impl Strategy<Value = Vec<usize>> {
    prop::collection::vec(1..=max_dim, 1..=max_rank)
}

/// The logical view of an input stored by [`storage`]: with `strided` it is stored with its axes
/// reversed and permuted back on the tape, so the op sees a non-contiguous array.
pub fn logical(v: &Var<f64>, strided: bool) -> Var<f64> {
    if strided && v.ndim() > 1 {
        let rev: Vec<usize> = (0..v.ndim()).rev().collect();
        v.permute(&rev)
    } else {
        v.clone()
    }
}

/// Storage for `logical`: the data with reversed axes when `strided`.
pub fn storage(x: &ArrayD<f64>, strided: bool) -> ArrayD<f64> {
    if strided && x.ndim() > 1 {
        x.view().reversed_axes().as_standard_layout().into_owned()
    } else {
        x.clone()
    }
}

/// The default tolerances of the op gradchecks (f64, eps 1e-6).
pub fn cfg() -> GradcheckConfig {
    GradcheckConfig { eps: 1e-6, atol: 1e-6, rtol: 1e-5, max_elements: Some(48), seed: 7 }
}

/// Asserts that `f` passes the gradcheck, printing the report otherwise.
pub fn assert_grad(f: impl Fn(&Graph<f64>, &[Var<f64>]) -> Var<f64>, inputs: &[ArrayD<f64>]) {
    let report = gradcheck(f, inputs, &cfg());
    assert!(report.passed(), "gradcheck failed: {report}");
}

/// A file under `../shared` (the reference data beside the checkout). Outside CI a
/// missing file gives `None` with a printed notice; in CI (`CI` set) it fails loudly.
pub fn shared_file(rel: &str) -> Option<std::path::PathBuf> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared").join(rel);
    if path.exists() {
        return Some(path);
    }
    assert!(std::env::var_os("CI").is_none(), "CI: reference file {} is missing", path.display());
    eprintln!("notice: skipped, {} not found (it is only required in CI)", path.display());
    None
}

/// CRC-32 (PNG's chunk checksum).
pub fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &byte in data {
        c ^= u32::from(byte);
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xedb8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

/// `png` (a valid PNG's bytes) with its IHDR width and height replaced, CRC recomputed.
pub fn with_png_size(mut png: Vec<u8>, w: u32, h: u32) -> Vec<u8> {
    // signature (8), length (4), "IHDR" (4), width, height, ...; the CRC covers type + data
    png[16..20].copy_from_slice(&w.to_be_bytes());
    png[20..24].copy_from_slice(&h.to_be_bytes());
    let crc = crc32(&png[12..29]);
    png[29..33].copy_from_slice(&crc.to_be_bytes());
    png
}

/// Runs `file` in f32 at convolution accuracy `acc` and holds each case's worst value and
/// worst gradient error within 2x of PyTorch's own f32 errors on it (the report
/// `tests/fixtures/parity/torch_f32/REPORT` of `tools/torch_f32.py`, plus the floor of
/// `scve::parity::torch_f32`). Prints every tensor's ratio and each case's verdict.
pub fn f32_within_torch(file: &std::path::Path, report: &str, acc: ops::conv::Accuracy, filter: Option<&str>) {
    use scve::parity::torch_f32::{by_case, versus, TorchF32};
    let rp = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/parity/torch_f32").join(report);
    let report = TorchF32::read(&rp).unwrap_or_else(|e| panic!("{e}"));
    let results = ops::conv::with_accuracy(acc, || scve::parity::run_file(file, scve::parity::Precision::F32, filter));
    let results = results.unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    let rows = versus(&results, &report).unwrap_or_else(|e| panic!("{}: {e}", rp.display()));
    assert!(!rows.is_empty(), "{}: no tensor compared", file.display());
    for v in &rows {
        eprintln!("{v}");
    }
    let cases = by_case(&rows);
    for c in &cases {
        eprintln!("{c}");
    }
    let worse: Vec<String> = cases.iter().filter(|c| !c.ok()).map(|c| c.to_string()).collect();
    assert!(
        worse.is_empty(),
        "{} of {} worse than 2x PyTorch's f32 error:\n{}",
        worse.len(),
        cases.len(),
        worse.join("\n")
    );
}
