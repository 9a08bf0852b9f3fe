//! The whole-network PyTorch cases (../shared/parity/models.json and universality.json, with
//! the official weights) pass in f64 with the cases' tolerance and in f32 by the f32 rule.
//! The files are large and stay in ../shared: outside CI a missing file skips with a
//! notice, in CI it fails. Any case the runner skips fails the test.

mod common;

use scve::parity::{run_file, Precision, Status};

fn check(file: &str, cases: usize, precision: Precision) {
    check_some(file, None, cases, precision)
}

/// [`check`] of the cases whose name contains `filter`.
fn check_some(file: &str, filter: Option<&str>, cases: usize, precision: Precision) {
    let Some(path) = common::shared_file(file) else { return };
    let results = run_file(&path, precision, filter).unwrap_or_else(|e| panic!("{file}: {e}"));
    assert_eq!(results.len(), cases, "{file}: {cases} network cases");
    for r in &results {
        eprintln!("{precision:?} {r}");
        assert_eq!(r.status, Status::Pass, "{r}");
    }
}

#[test]
fn network_cases_pass_in_f64() {
    check("parity/models.json", 6, Precision::F64);
}

#[test]
fn network_cases_pass_in_f32() {
    check("parity/models.json", 6, Precision::F32);
}

/// PSMNet and PSMNet-TH (eval and train), at 256x512.
#[test]
fn universality_cases_pass_in_f64() {
    check("parity/universality.json", 4, Precision::F64);
}

#[test]
fn universality_cases_pass_in_f32() {
    check("parity/universality.json", 4, Precision::F32);
}

/// GwcNet-GC, SpixelNet and SCVE in f32 (eval and train, the official weights): each
/// case's worst output and worst gradient error within 2x of PyTorch's own f32 error on the
/// same case, at the accurate convolution setting (at the fast one, 2.2-3.1x; the f32 rule
/// holds at both: `network_cases_pass_in_f32`).
#[test]
fn network_f32_error_within_2x_of_pytorch() {
    let Some(path) = common::shared_file("parity/models.json") else { return };
    common::f32_within_torch(&path, "models.json", ops::conv::Accuracy::Accurate, None);
}

/// PSMNet and PSMNet-TH likewise.
#[test]
fn universality_f32_error_within_2x_of_pytorch() {
    let Some(path) = common::shared_file("parity/universality.json") else { return };
    common::f32_within_torch(&path, "universality.json", ops::conv::Accuracy::Accurate, None);
}

/// MobileStereoNet-2D and MSNet2D-TH (eval and train, 32x192, maxdisp 192) of Table 3.
#[test]
fn msnet2d_cases_pass_in_f64() {
    check_some("parity/table3.json", Some("msnet2d"), 4, Precision::F64);
}

/// In f32 the deep MobileNet trunk drifts in PyTorch too (its gradients to 6e-2 relative
/// L2, parity README), so the f32 rule does not decide these cases: our f32 error within
/// 2x of PyTorch's own on each case does, at both convolution settings.
#[test]
fn msnet2d_f32_error_within_2x_of_pytorch() {
    let Some(path) = common::shared_file("parity/table3.json") else { return };
    for acc in [ops::conv::Accuracy::Fast, ops::conv::Accuracy::Accurate] {
        common::f32_within_torch(&path, "table3.json", acc, Some("msnet2d"));
    }
}
