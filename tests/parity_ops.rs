//! The PyTorch op cases (tests/fixtures/parity, a copy of ../shared/parity/ops.json) pass
//! through the same runner as `scve parity`, in f64 with each case's tolerance and in f32
//! by the f32 rule. Every op that exists in the project must pass and must not be skipped.

use std::path::Path;

use scve::parity::{run_file, Precision, Status};

/// The ops the project implements; a case of any of them that is skipped or fails
/// fails this test.
const IMPLEMENTED: &[&str] = &[
    "softmax",
    "log_softmax",
    "leaky_relu",
    "sigmoid",
    "conv2d",
    "conv3d",
    "conv_transpose2d",
    "conv_transpose3d",
    "batch_norm",
    "avg_pool2d",
    "interpolate_bilinear",
    "interpolate_trilinear",
    "interpolate_nearest",
];

fn fixture() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/parity/ops.json"))
}

fn check(precision: Precision) {
    let results = run_file(fixture(), precision, None).expect("fixture readable");
    let mut ran = 0;
    for r in &results {
        let op = r.name.split('/').next().unwrap();
        if IMPLEMENTED.contains(&op) {
            assert_eq!(r.status, Status::Pass, "{r}");
            ran += 1;
        }
        if let Status::Fail(_) = r.status {
            panic!("{r}");
        }
    }
    assert!(ran >= 33, "expected the cases of {IMPLEMENTED:?}, ran {ran}");
}

#[test]
fn op_cases_pass_in_f64() {
    check(Precision::F64);
}

#[test]
fn op_cases_pass_in_f32() {
    check(Precision::F32);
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
