//! Whole-network gradient checks: `scve gradcheck` passes for SCVE and GwcNet-GC (tiny
//! presets), and the same check fails when one tensor's backprop gradient is wrong.

use std::process::Command;

use models::{Kind, Preset};
use scve::netcheck::{run, NetCheckConfig};

fn gradcheck_cli(model: &str) {
    let out = Command::new(env!("CARGO_BIN_EXE_scve"))
        .args(["gradcheck", "--model", model, "--preset", "tiny", "--seed", "1"])
        .output()
        .expect("run scve");
    let text = String::from_utf8_lossy(&out.stdout);
    let last = text.lines().last().unwrap_or("");
    assert!(out.status.success() && last.starts_with("PASS"), "{model}:\n{text}");
}

#[test]
fn scve_gradients_match_finite_differences() {
    gradcheck_cli("scve");
}

#[test]
fn gwcnet_gc_gradients_match_finite_differences() {
    gradcheck_cli("gwcnet-gc");
}

#[test]
fn a_wrong_gradient_fails_the_check() {
    let mut cfg = NetCheckConfig::new(Kind::GwcNetGc, Preset::TINY, 2);
    cfg.corrupt = Some(("classif3.2.weight".to_string(), 1.5));
    let report = run(&cfg, |_| {});
    assert!(!report.passed(), "a gradient off by 50% must fail");
    let t = report.tensors.iter().find(|t| t.name == "classif3.2.weight").unwrap();
    assert!(t.misses == t.checked && t.worst > 0.3, "{t:?}");
}
