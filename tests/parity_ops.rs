//! The PyTorch op cases (tests/fixtures/parity, a copy of ../shared/parity/ops.json) pass
//! through the same runner as `scve parity`, in f64 with each case's tolerance and in f32
//! by the f32 rule. Every case must pass: none may fail and none may be skipped. So must
//! the random-shape cases of tests/fixtures/parity/sweep.json (`tools/parity_sweep.py ops
//! --seed 4`: strides, paddings, dilations, output paddings, odd sizes, empty masks, ties).

mod common;

use std::path::{Path, PathBuf};

use scve::parity::{run_file, Precision, Status};

/// A case file of tests/fixtures/parity.
fn fixture_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/parity").join(name)
}

fn fixture() -> PathBuf {
    fixture_file("ops.json")
}

fn sweep() -> PathBuf {
    fixture_file("sweep.json")
}

fn check(file: &Path, precision: Precision, cases: usize) {
    let results = run_file(file, precision, None).expect("fixture readable");
    for r in &results {
        assert_eq!(r.status, Status::Pass, "{r}");
    }
    assert_eq!(results.len(), cases, "{} holds {cases} cases", file.display());
}

#[test]
fn op_cases_pass_in_f64() {
    check(&fixture(), Precision::F64, 58);
}

#[test]
fn op_cases_pass_in_f32() {
    check(&fixture(), Precision::F32, 58);
}

#[test]
fn random_shape_cases_pass_in_f64() {
    check(&sweep(), Precision::F64, 147);
}

#[test]
fn random_shape_cases_pass_in_f32() {
    check(&sweep(), Precision::F32, 147);
}

/// Our f32 error within 2x of PyTorch's own f32 error on every op case
/// (tests/fixtures/parity/torch_f32/, from `tools/torch_f32.py`) at the accurate
/// convolution setting. At the fast one (Winograd F(4x4, 3x3)) the 2-D 3x3 cases reach
/// 5-9x PyTorch's error, inside the f32 rule; every other op is the same at both.
#[test]
fn op_cases_f32_error_within_2x_of_pytorch() {
    common::f32_within_torch(&fixture(), "ops.json", ops::conv::Accuracy::Accurate, None);
}

#[test]
fn random_shape_cases_f32_error_within_2x_of_pytorch() {
    common::f32_within_torch(&sweep(), "sweep.json", ops::conv::Accuracy::Fast, None);
    common::f32_within_torch(&sweep(), "sweep.json", ops::conv::Accuracy::Accurate, None);
}

#[test]
fn fixture_matches_the_shared_reference() {
    let shared = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/parity/ops.json"));
    if !shared.exists() {
        assert!(std::env::var_os("CI").is_none(), "CI: {} is missing", shared.display());
        eprintln!("notice: skipped, {} not found", shared.display());
        return;
    }
    assert_eq!(
        std::fs::read(shared).unwrap(),
        std::fs::read(fixture()).unwrap(),
        "tests/fixtures/parity is stale: copy ops.json again"
    );
}
