//! The `scve` command line: help, version, plain refusals of what is not there yet, and
//! the machine-readable outputs.

use std::process::Command;

fn scve(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_scve")).args(args).output().expect("run scve")
}

#[test]
fn help_lists_every_subcommand() {
    let out = scve(&["--help"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for sub in ["train", "eval", "infer", "convert", "info", "parity", "gradcheck", "synth", "bench"] {
        assert!(text.contains(sub), "--help lacks {sub}:\n{text}");
    }
    let v = scve(&["--version"]);
    assert!(String::from_utf8_lossy(&v.stdout).contains(env!("CARGO_PKG_VERSION")));
}

#[test]
fn unavailable_subcommands_say_so_and_fail() {
    let out = scve(&["eval", "--weights", "x"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not available yet"));
}

#[test]
fn parity_prints_a_summary_line_and_fails_on_a_missing_file() {
    let fixture = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/parity/ops.json");
    let out = scve(&["parity", fixture, "--filter", "softmax"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(text.lines().last().unwrap(), "4 passed, 0 failed, 0 skipped", "{text}");
    let out = scve(&["parity", "/nonexistent/cases.json"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/cases.json"));
}

#[test]
fn bench_rejects_an_unknown_suite() {
    let out = scve(&["bench", "nope"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("known: matmul"));
}

#[test]
fn demo_loss_falls() {
    let out = scve(&["demo", "--steps", "300", "--threads", "1"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let last = text.lines().last().unwrap();
    let nums: Vec<f64> = last.split_whitespace().filter_map(|w| w.parse().ok()).collect();
    assert!(nums.len() >= 2 && nums[1] < nums[0] / 10.0, "{last}");
}

#[test]
fn info_prints_the_official_parameter_counts() {
    for (model, maxdisp, want) in
        [("gwcnet-gc", "192", "6,909,728"), ("gwcnet-g", "192", "6,518,560"), ("scve", "48", "9,309,508")]
    {
        let out = scve(&["info", "--model", model, "--maxdisp", maxdisp, "--size", "64x128"]);
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success() && text.contains(&format!("parameters: {want}")), "{model}: {text}");
        assert!(text.contains("GFLOP"), "{text}");
    }
    let bad = scve(&["info", "--model", "scve", "--maxdisp", "50"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--maxdisp"));
}

#[test]
fn convert_requires_maxdisp_for_stereo_networks() {
    let out = scve(&["convert", "in.ckpt", "out.safetensors", "--model", "scve"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--maxdisp is required"));
}

#[test]
fn synth_writes_a_sceneflow_layout() {
    let dir = std::env::temp_dir().join(format!("scve-cli-synth-{}", std::process::id()));
    let out = scve(&[
        "synth",
        "--out",
        dir.to_str().unwrap(),
        "--count",
        "3",
        "--size",
        "32x48",
        "--maxdisp",
        "16",
        "--seed",
        "4",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let list = std::fs::read_to_string(dir.join("list.txt")).unwrap();
    assert_eq!(list.lines().count(), 3);
    assert!(list.lines().next().unwrap() == "left/000000.png right/000000.png disp/000000.pfm");
    assert!(dir.join("disp/000002.pfm").exists());
}

#[test]
fn train_rejects_bad_flags_by_name() {
    for (args, flag) in [
        (vec!["--crop", "100x192"], "--crop"),
        (vec!["--maxdisp", "50"], "--maxdisp"),
        (vec!["--model", "gwcnet-gc", "--ce", "sce"], "--ce"),
        (vec!["--lrepochs", "3,x:2"], "--lrepochs"),
        (vec!["--preset", "huge"], "--preset"),
    ] {
        let mut a = vec!["train"];
        a.extend(args);
        let out = scve(&a);
        assert_eq!(out.status.code(), Some(2), "{a:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(flag), "{a:?}: {err}");
    }
}
