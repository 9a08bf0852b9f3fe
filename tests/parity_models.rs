//! The whole-network PyTorch cases (../shared/parity/models.json, universality.json and table3.json, with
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

/// Table 3's other networks, eval and train: MobileStereoNet-2D and MSNet2D-TH (32x192,
/// maxdisp 192), PCW-Net and PCW-Net-TH (Mish, 64x64, maxdisp 64; most of their weights
/// computed by the case's weights rule).
#[test]
fn table3_cases_pass_in_f64() {
    check("parity/table3.json", 8, Precision::F64);
}

/// In f32 the deep networks drift in PyTorch too (MSNet2D's gradients to 6e-2 relative L2,
/// PCW-Net-TH's refinement after a top-k swap; parity README), so the f32 rule does not
/// decide these cases: our f32 error within 2x of PyTorch's own on each case does. At the
/// accurate convolution setting for all; MSNet2D's at the fast one too (PCW-Net's 3-D
/// volumes reach 3.5-5x there, and one top-k swap of PCW-Net-TH's eval case 196x).
#[test]
fn table3_f32_error_within_2x_of_pytorch() {
    let Some(path) = common::shared_file("parity/table3.json") else { return };
    common::f32_within_torch(&path, "table3.json", ops::conv::Accuracy::Accurate, None);
    common::f32_within_torch(&path, "table3.json", ops::conv::Accuracy::Fast, Some("msnet2d"));
}
