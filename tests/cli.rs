//! The `scve` command line: help, version, errors naming the flag at fault, and the
//! machine-readable outputs.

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
    assert!(String::from_utf8_lossy(&out.stderr).contains("known: matmul, conv, stereo, data, train, psmnet"));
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
    for (model, maxdisp, want) in [
        ("gwcnet-gc", "192", "6,909,728"),
        ("gwcnet-g", "192", "6,518,560"),
        ("scve", "48", "9,309,508"),
        ("psmnet", "192", "5,224,768"),
        ("psmnet-th", "192", "7,761,988"),
        ("psmnet-th", "48", "7,528,384"),
    ] {
        let size = if model.starts_with("psmnet") { "256x512" } else { "64x128" };
        let out = scve(&["info", "--model", model, "--maxdisp", maxdisp, "--size", size]);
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
fn synth_stats_prints_the_datas_character_without_writing() {
    let args = ["synth", "--stats", "--count", "2", "--size", "48x96", "--maxdisp", "16"];
    let out = scve(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    for want in ["delta -2 px", "delta +0 px", "delta +2 px", "to +-2 px", "spectral slope", "natural style"] {
        assert!(text.contains(want), "{want}: {text}");
    }
    // the classic style with one texture family is refused, naming the flags
    let out = scve(&["synth", "--stats", "--style", "classic", "--texture", "leaves"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--texture"));
    // without --stats an output folder is needed
    let out = scve(&["synth", "--count", "1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--out"));
}

#[test]
fn train_rejects_bad_flags_by_name() {
    for (args, flag) in [
        (vec!["--crop", "100x192"], "--crop"),
        (vec!["--maxdisp", "50"], "--maxdisp"),
        (vec!["--model", "gwcnet-gc", "--ce", "sce"], "--ce"),
        (vec!["--lrepochs", "3,x:2"], "--lrepochs"),
        (vec!["--preset", "huge"], "--preset"),
        (vec!["--term", "ce=0.5", "--lambda", "2"], "--term ce=0.5 contradicts --lambda 2"),
        (vec!["--term", "nope=1"], "unknown loss term 'nope' (known: regression, ce, nll, recon, smoothness)"),
        (vec!["--testlist", "val.txt"], "--testlist needs --dataset sceneflow, kitti or middlebury"),
        (vec!["--datapath", "/data", "--trainlist", "t.txt"], "--datapath needs --dataset"),
        (
            vec!["--model", "pcwnet", "--maxdisp", "48"],
            "--maxdisp: pcwnet: maxdisp 48 is not a positive multiple of 32",
        ),
        (vec!["--act", "relu"], "--act: relu: the activation is PCW-Net's choice"),
        (vec!["--model", "pcwnet", "--act", "gelu"], "--act: activation 'gelu' (mish or relu)"),
    ] {
        let mut a = vec!["train"];
        a.extend(args);
        let out = scve(&a);
        assert_eq!(out.status.code(), Some(2), "{a:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(flag), "{a:?}: {err}");
    }
}

/// `scve train` for one tiny epoch (tiny preset, maxdisp 16, 32x64 crops, 4 synthetic
/// pairs) into `out`, with `extra` flags.
fn tiny_train(out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    // PCW-Net's maxdisp is a multiple of 32
    let maxdisp = if extra.iter().any(|a| a.starts_with("pcwnet")) { "32" } else { "16" };
    let mut args = vec!["train", "--preset", "tiny", "--maxdisp", maxdisp, "--crop", "32x64", "--synthetic-train", "4"];
    args.extend(["--epochs", "1", "--out", out.to_str().unwrap()]);
    args.extend(extra);
    scve(&args)
}

/// `model` (a network with the training head) trains a tiny epoch, then eval and infer run
/// from its checkpoint.
fn train_then_eval_and_infer(model: &str) {
    let dir = std::env::temp_dir().join(format!("scve-cli-train-{model}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = tiny_train(&dir, &["--model", model, "--synthetic-test", "2"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("validation (mean over images)"), "{text}");
    let log = std::fs::read_to_string(dir.join("metrics.jsonl")).unwrap();
    let first: serde_json::Value = serde_json::from_str(log.lines().find(|l| l.contains("train")).unwrap()).unwrap();
    assert!(first["loss_ce"].as_f64().unwrap() > 0.0 && first["loss_recon"].as_f64().unwrap() > 0.0, "{first}");
    let ckpt = dir.join("checkpoint_000001.safetensors");
    let out =
        scve(&["eval", "--weights", ckpt.to_str().unwrap(), "--synthetic-test", "2", "--size", "32x64", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["images"].as_array().unwrap().len(), 2);
    for key in ["epe", "bad1", "bad2", "bad3", "d1", "see"] {
        assert!(v.get(key).is_some() && v["images"][0].get(key).is_some(), "{key}");
    }
    // by default eval takes the checkpoint's own validation split: it repeats the run's
    // last validation exactly
    let out = scve(&["eval", "--weights", ckpt.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let log = std::fs::read_to_string(dir.join("metrics.jsonl")).unwrap();
    let last_val: serde_json::Value = log
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|l| l["split"] == "val")
        .last()
        .unwrap();
    assert_eq!(v["images"].as_array().unwrap().len(), 2);
    assert_eq!(v["epe"], last_val["epe"], "eval {v} vs the run's validation {last_val}");
    // a model-only copy is smaller and evaluates the same
    let stripped = dir.join("model.safetensors");
    let out = scve(&["strip", ckpt.to_str().unwrap(), stripped.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let size = |p: &std::path::Path| std::fs::metadata(p).unwrap().len();
    assert!(size(&stripped) * 2 < size(&ckpt), "the optimiser state is left out");
    let out = scve(&["eval", "--weights", stripped.to_str().unwrap(), "--json"]);
    let w: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(w["epe"], v["epe"]);
    let out = scve(&["strip", dir.join("metrics.jsonl").to_str().unwrap(), stripped.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1), "not a checkpoint");
    assert!(String::from_utf8_lossy(&out.stderr).contains("metrics.jsonl"));
    // infer on an odd-sized pair (padded to 16 and cropped back)
    let syn = dir.join("pair");
    assert!(scve(&["synth", "--out", syn.to_str().unwrap(), "--count", "1", "--size", "37x61", "--maxdisp", "16"])
        .status
        .success());
    let (png, pfm, sp) = (dir.join("d.png"), dir.join("d.pfm"), dir.join("sp.png"));
    let out = scve(&[
        "infer",
        "--weights",
        ckpt.to_str().unwrap(),
        syn.join("left/000000.png").to_str().unwrap(),
        syn.join("right/000000.png").to_str().unwrap(),
        "-o",
        png.to_str().unwrap(),
        "--pfm",
        pfm.to_str().unwrap(),
        "--superpixels",
        sp.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let d = trainer::data::pfm::read_pfm(&pfm).unwrap();
    assert_eq!(d.dim(), (1, 37, 61));
    // the colour map with its bar (130 px wide, the canvas at least 200 px high)
    assert_eq!(trainer::data::image_io::read_rgb(&png).unwrap().dim(), (3, 200, 61 + 130));
    // the superpixel boundaries over the left view, at its size
    assert_eq!(trainer::data::image_io::read_rgb(&sp).unwrap().dim(), (3, 37, 61));
}

#[test]
fn scve_trains_then_evaluates_and_infers_from_the_checkpoint() {
    train_then_eval_and_infer("scve");
}

/// The same through PSMNet-TH: the head on a second network, by the ordinary commands.
#[test]
fn psmnet_th_trains_then_evaluates_and_infers_from_the_checkpoint() {
    train_then_eval_and_infer("psmnet-th");
}

/// And through MobileStereoNet-2D-TH (depthwise convolutions, the interlaced volume) and
/// PCW-Net-TH (its refinement; the 37x61 pair padded to its multiples of 32).
#[test]
fn msnet2d_th_trains_then_evaluates_and_infers_from_the_checkpoint() {
    train_then_eval_and_infer("msnet2d-th");
}

#[test]
fn pcwnet_th_trains_then_evaluates_and_infers_from_the_checkpoint() {
    train_then_eval_and_infer("pcwnet-th");
}

/// PSMNet's input limits are errors naming the size and the rule, before any work.
#[test]
fn psmnet_input_limits_are_clear_errors() {
    let out = scve(&["info", "--model", "psmnet", "--size", "64x128"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("64x128") && err.contains("16x32") && err.contains("at least 256x256"), "{err}");
    let dir = std::env::temp_dir().join(format!("scve-cli-psm-{}", std::process::id()));
    for (crop, batch, want) in [("16x64", "2", "at least 32x32"), ("32x32", "1", "at least 2 values per channel")] {
        let out = scve(&[
            "train",
            "--model",
            "psmnet",
            "--preset",
            "tiny",
            "--maxdisp",
            "16",
            "--crop",
            crop,
            "--batch-size",
            batch,
            "--synthetic-train",
            "2",
            "--synthetic-test",
            "1",
            "--epochs",
            "1",
            "--out",
            dir.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(crop) && err.contains(want), "{crop}: {err}");
    }
}

/// MobileStereoNet-2D's limits name the size and the rule: its volume's 48 disparities at
/// 1/4 need an input width of 192, and train-mode batch norm at 1/16 two values.
#[test]
fn msnet2d_input_limits_are_clear_errors() {
    let out = scve(&["info", "--model", "msnet2d", "--size", "64x128"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("64x128") && err.contains("48 disparities") && err.contains("at least 192"), "{err}");
    let dir = std::env::temp_dir().join(format!("scve-cli-ms-{}", std::process::id()));
    let args = |crop: &'static str| {
        let d = dir.to_str().unwrap().to_string();
        let mut v: Vec<String> =
            ["train", "--model", "msnet2d-th", "--preset", "tiny", "--maxdisp", "16", "--crop", crop]
                .map(String::from)
                .to_vec();
        v.extend(
            ["--batch-size", "1", "--synthetic-train", "2", "--synthetic-test", "1", "--epochs", "1", "--out"]
                .map(String::from),
        );
        v.push(d);
        v
    };
    for (crop, want) in [("16x16", "at least 2 values per channel"), ("24x64", "multiples of 16")] {
        let a = args(crop);
        let out = scve(&a.iter().map(String::as_str).collect::<Vec<_>>());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(want), "{crop}: {err}");
    }
}

/// `scve train --profile` ends with the per-op table of a training step.
#[test]
fn train_profile_prints_the_ops_of_a_step() {
    let dir = std::env::temp_dir().join(format!("scve-cli-profile-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = tiny_train(&dir, &["--synthetic-test", "1", "--batch-size", "2", "--profile"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("profile of the training step (mean of 2 steps)"), "{text}");
    for op in ["conv3d", "conv2d", "batch_norm", "superpixel_ce", "topk_regression", "outside ops"] {
        assert!(text.contains(op), "{op} missing:\n{text}");
    }
}

/// The parity runner cannot be fooled: a case with nothing to compare fails, an attribute
/// the runner does not read fails naming it, and a skipped case (an unknown op) makes
/// `scve parity` exit non-zero.
#[test]
fn parity_cases_that_prove_nothing_fail() {
    let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/parity");
    let dir = std::env::temp_dir().join(format!("scve-cli-parity-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(fixtures.join("ops.safetensors"), dir.join("ops.safetensors")).unwrap();
    let ops: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixtures.join("ops.json")).unwrap()).unwrap();
    let softmax = ops["cases"].as_array().unwrap().iter().find(|c| c["name"] == "softmax/dim1").unwrap().clone();
    let case = |name: &str, edit: &dyn Fn(&mut serde_json::Value)| {
        let mut c = softmax.clone();
        c["name"] = name.into();
        edit(&mut c);
        c
    };
    let run = |cases: Vec<serde_json::Value>| {
        let file = dir.join("cases.json");
        let doc = serde_json::json!({"format": "parity/1", "tensors": "ops.safetensors", "cases": cases});
        std::fs::write(&file, doc.to_string()).unwrap();
        scve(&["parity", file.to_str().unwrap()])
    };
    let out = run(vec![case("good", &|_| {})]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stdout));
    let empty = case("empty", &|c| {
        c["outputs"] = serde_json::json!({});
        c["grads"] = serde_json::json!({});
    });
    let extra = case("extra", &|c| c["attrs"]["temperature"] = 2.into());
    let unknown = case("unknown", &|c| c["op"] = "no_such_op".into());
    for (c, want) in [(empty, "FAIL"), (extra, "unknown attribute(s) temperature"), (unknown, "SKIP")] {
        let out = run(vec![c]);
        let text = String::from_utf8_lossy(&out.stdout);
        assert_eq!(out.status.code(), Some(1), "{text}");
        assert!(text.contains(want), "{want}: {text}");
    }
}

/// A full disk in the middle of `predict` over a list: the error names the file that could
/// not be written, the outputs of the pairs before it stay whole (the same bytes as an
/// undisturbed run), nothing of the failed pair and no temporary file is left.
#[test]
fn predict_on_a_full_disk_keeps_what_it_wrote() {
    let root = std::env::temp_dir().join(format!("scve-predict-full-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let data = root.join("data");
    let s = |p: &std::path::Path| p.display().to_string();
    let out = scve(&["synth", "--out", &s(&data), "--count", "4", "--size", "64x128", "--maxdisp", "16", "-q"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let run = |dir: &std::path::Path, fail: Option<&str>| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_scve"));
        c.args(["predict", "-q", "--threads=1", "--format", "kitti,pfm", "--datapath", &s(&data), "--testlist"])
            .arg(data.join("list.txt"))
            .arg("--out")
            .arg(dir);
        if let Some(f) = fail {
            c.env("SCVE_TEST_FAIL_WRITES", f);
        }
        c.output().unwrap()
    };
    let (whole, full) = (root.join("whole"), root.join("full"));
    assert!(run(&whole, None).status.success());
    // the third pair's PFM fails as on a full disk
    let out = run(&full, Some("pfm/000002.pfm"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains(&s(&full.join("pfm/000002.pfm"))) && err.contains("no space left"), "{err}");
    for name in ["000000", "000001"] {
        for (dir, ext) in [("disp_0", "png"), ("pfm", "pfm")] {
            let rel = format!("{dir}/{name}.{ext}");
            assert_eq!(std::fs::read(full.join(&rel)).unwrap(), std::fs::read(whole.join(&rel)).unwrap(), "{rel}");
        }
    }
    assert!(!full.join("pfm/000002.pfm").exists() && !full.join("pfm/000003.pfm").exists());
    for dir in ["disp_0", "pfm"] {
        let stray = std::fs::read_dir(full.join(dir))
            .unwrap()
            .any(|e| e.unwrap().file_name().to_string_lossy().ends_with(".tmp"));
        assert!(!stray, "no temporary file left in {dir}");
    }
}

/// `eval` with a list but no `--dataset` fails naming the flag instead of scoring the
/// synthetic split in its place.
#[test]
fn eval_with_a_list_needs_its_dataset() {
    for args in [vec!["eval", "--testlist", "val.txt"], vec!["eval", "--datapath", "/data"]] {
        let out = scve(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(&format!("{} needs --dataset", args[1])), "{args:?}: {err}");
    }
}
