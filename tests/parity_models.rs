//! The whole-network PyTorch cases (../shared/parity/models.json, with the official
//! weights) pass in f64 with the cases' tolerance and in f32 by the f32 rule. The files are
//! large and stay in ../shared: outside CI a missing file skips with a notice, in CI it fails.

mod common;

use scve::parity::{run_file, Precision, Status};

fn check(precision: Precision) {
    let Some(path) = common::shared_file("parity/models.json") else { return };
    let results = run_file(&path, precision, None).expect("models.json readable");
    assert_eq!(results.len(), 6, "six network cases");
    for r in &results {
        eprintln!("{precision:?} {r}");
        assert_eq!(r.status, Status::Pass, "{r}");
    }
}

#[test]
fn network_cases_pass_in_f64() {
    check(Precision::F64);
}

#[test]
fn network_cases_pass_in_f32() {
    check(Precision::F32);
}
