//! Whole-network gradient checks: `scve gradcheck` passes for every network with a training
//! loss (tiny presets), by the rules of `trainer/src/netcheck/`: Richardson estimates decided by
//! the relative rule for most elements, at least 3 decided checks per tensor, misses only
//! at detected kinks. And the check fails on a wrong gradient: a sign flip, a zeroed
//! gradient, a 2% error.

use std::process::Command;

use models::{Kind, Preset};
use trainer::netcheck::{run, Corruption, NetCheckConfig, NetCheckReport};

/// Runs the CLI; returns its summary line after asserting it passed.
fn gradcheck_cli(model: &str, seed: &str) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_scve"))
        .args(["gradcheck", "--model", model, "--preset", "tiny", "--seed", seed])
        .output()
        .expect("run scve");
    let text = String::from_utf8_lossy(&out.stdout);
    let last = text.lines().last().unwrap_or("").to_string();
    assert!(out.status.success() && last.starts_with("PASS"), "{model}:\n{text}");
    last
}

/// Reads "N by the relative rule" and "M decided checks" from a summary line.
fn count_before(line: &str, words: &str) -> usize {
    let end = line.find(words).unwrap_or_else(|| panic!("'{words}' in {line}"));
    line[..end].trim_end().rsplit([' ', '(']).next().unwrap().parse().unwrap()
}

fn assert_mostly_relative(line: &str) {
    let (rel, decided) = (count_before(line, "by the relative rule"), count_before(line, "decided checks"));
    let undecided = count_before(line, "undecided");
    assert!(rel * 2 > decided + undecided, "most sampled elements must be decided by the relative rule: {line}");
}

#[test]
fn scve_gradients_match_finite_differences() {
    assert_mostly_relative(&gradcheck_cli("scve", "1"));
}

#[test]
fn gwcnet_gc_gradients_match_finite_differences() {
    assert_mostly_relative(&gradcheck_cli("gwcnet-gc", "1"));
}

/// PSMNet with the training head, on the 64x64 input the check picks for the tiny preset
/// (its largest pyramid pool yields 2x2 values there).
#[test]
fn psmnet_th_gradients_match_finite_differences() {
    assert_eq!(NetCheckConfig::new(Kind::PsmNetTh, Preset::TINY, 0).height, 64);
    assert_mostly_relative(&gradcheck_cli("psmnet-th", "1"));
}

/// PSMNet alone (soft-argmin, the regression loss).
#[test]
fn psmnet_gradients_match_finite_differences() {
    assert_mostly_relative(&gradcheck_cli("psmnet", "2"));
}

/// The check of `tensors` only, with one of them corrupted.
fn corrupted(kind: Kind, seed: u64, tensor: &str, factor: f64, also: &[&str]) -> NetCheckReport {
    let mut cfg = NetCheckConfig::new(kind, Preset::TINY, seed);
    cfg.corrupt = Some(Corruption { tensor: tensor.to_string(), factor });
    cfg.only = std::iter::once(tensor).chain(also.iter().copied()).map(String::from).collect();
    run(&cfg, |_| {})
}

fn assert_caught(report: &NetCheckReport, tensor: &str) {
    assert!(!report.passed(), "a wrong gradient of {tensor} must fail the check: {report:?}");
    let t = report.tensors.iter().find(|t| t.name == tensor).unwrap();
    assert!(t.misses >= 1, "{t:?}");
    // the uncorrupted tensors checked beside it still pass
    for other in report.tensors.iter().filter(|t| t.name != tensor) {
        assert!(other.misses == 0 && other.covered(), "{other:?}");
    }
}

#[test]
fn a_sign_flip_in_a_confidence_head_convolution_fails() {
    let name = "conf.2.conf_net.0.0.weight";
    let r = corrupted(Kind::Scve, 1, name, -1.0, &["classif3.2.weight"]);
    assert_caught(&r, name);
    let t = r.tensors.iter().find(|t| t.name == name).unwrap();
    assert_eq!(t.misses + t.kink_misses.len(), t.relative + t.floor, "every decided element misses: {t:?}");
}

#[test]
fn a_zeroed_gradient_fails() {
    let name = "dres2.conv4.0.0.weight";
    assert_caught(&corrupted(Kind::GwcNetGc, 0, name, 0.0, &[]), name);
}

#[test]
fn a_two_percent_error_in_the_superpixel_branch_fails() {
    let name = "branch.spixel.conv1_1.0.weight";
    assert_caught(&corrupted(Kind::Scve, 1, name, 1.02, &["branch.spixel.conv0a.0.weight"]), name);
}

#[test]
fn a_wrong_gradient_in_psmnet_th_fails() {
    let name = "classif3.2.weight";
    assert_caught(&corrupted(Kind::PsmNetTh, 0, name, 1.5, &[]), name);
}

/// The tensors a Table 3 network's check covers in the suite (the whole check takes
/// minutes; `scve gradcheck` runs it, docs/testing.md records it): every tensor of the
/// first feature stage, where steps change top-k sets most often and the gradients are
/// largest, the tensors named by `always`, and every `every`-th of the rest in name order.
fn sampled(kind: Kind, always: &[&str], every: usize) -> Vec<String> {
    let cfg = NetCheckConfig::new(kind, Preset::TINY, 0);
    let (_, store) = models::Network::new::<f32>(kind, &cfg.preset, cfg.maxdisp, 0);
    let names = store.param_names();
    let picked: Vec<String> = names
        .iter()
        .enumerate()
        .filter(|(k, n)| n.contains("firstconv") || always.iter().any(|a| n.starts_with(a)) || k % every == 0)
        .map(|(_, n)| n.clone())
        .collect();
    assert!(
        picked.len() * 3 < names.len(),
        "{kind}: a sample, not the whole network ({} of {})",
        picked.len(),
        names.len()
    );
    picked
}

fn assert_passes(kind: Kind, only: Vec<String>) -> NetCheckReport {
    let mut cfg = NetCheckConfig::new(kind, Preset::TINY, 0);
    cfg.only = only;
    let report = run(&cfg, |_| {});
    assert!(report.passed(), "{kind}: {}", report.summary().join("\n"));
    assert_eq!(report.tensors.len(), cfg.only.len());
    assert!(report.relative() * 2 > report.decided() + report.undecided(), "{}", report.summary().join("\n"));
    report
}

/// MobileStereoNet-2D with the head (32x32, maxdisp 16): the depthwise trunk, the
/// interlaced volume's matcher, the 2-D aggregation and the head's branches.
#[test]
fn msnet2d_th_gradients_match_finite_differences() {
    let only = sampled(Kind::MsNet2DTh, &["conv3d.", "feature_extraction.layer1.0."], 7);
    assert_passes(Kind::MsNet2DTh, only);
}

/// PCW-Net with the head (64x64, maxdisp 32, so that batch norm has 2x2 values behind
/// the 1/32 scale): the trunk, the four volumes' fusion, the refinement at full resolution.
#[test]
fn pcwnet_th_gradients_match_finite_differences() {
    let cfg = NetCheckConfig::new(Kind::PcwNetTh, Preset::TINY, 0);
    assert_eq!((cfg.height, cfg.maxdisp), (64, 32));
    let only = sampled(Kind::PcwNetTh, &["dispupsample.", "refinenet3.conv8", "refinenet3.conv1."], 11);
    assert_passes(Kind::PcwNetTh, only);
}

#[test]
fn a_wrong_gradient_in_msnet2d_th_depthwise_trunk_fails() {
    let name = "feature_extraction.layer1.0.conv1.3.weight";
    assert_caught(&corrupted(Kind::MsNet2DTh, 0, name, 1.02, &["feature_extraction.layer1.0.conv1.0.weight"]), name);
}

#[test]
fn a_wrong_gradient_in_pcwnet_th_refinement_fails() {
    let name = "refinenet3.conv8.weight";
    assert_caught(&corrupted(Kind::PcwNetTh, 0, name, -1.0, &["dispupsample.0.0.weight"]), name);
}
