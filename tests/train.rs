//! Training: resume is exact (two epochs in one run equal one epoch plus --resume, bit for
//! bit), a non-finite loss stops with the step number and keeps the last good checkpoint,
//! and metrics.jsonl holds the train and val lines.

use std::path::{Path, PathBuf};

use autograd::TensorFile;
use scve::train::config::{TrainConfig, TrainOptions};
use scve::train::run;

fn opts(out: &Path, epochs: usize) -> TrainOptions {
    TrainOptions {
        preset: Some("tiny".into()),
        maxdisp: Some(16),
        crop: Some("32x64".into()),
        synthetic_train: Some(6),
        synthetic_test: Some(2),
        batch_size: Some(2),
        epochs: Some(epochs),
        out: Some(out.to_path_buf()),
        ..TrainOptions::default()
    }
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("scve-train-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn resume_is_bit_identical() {
    let (a, b) = (dir("a"), dir("b"));
    run(&TrainConfig::resolve(opts(&a, 2)).unwrap(), false, |_| {}).unwrap();
    run(&TrainConfig::resolve(opts(&b, 1)).unwrap(), false, |_| {}).unwrap();
    let mut resumed = false;
    run(&TrainConfig::resolve(opts(&b, 2)).unwrap(), true, |e| {
        resumed |= matches!(e, scve::train::Event::Resumed { .. })
    })
    .unwrap();
    assert!(resumed);
    let fa = TensorFile::read(a.join("checkpoint_000002.safetensors")).unwrap();
    let fb = TensorFile::read(b.join("checkpoint_000002.safetensors")).unwrap();
    assert_eq!(fa.tensors.len(), fb.tensors.len());
    for (k, v) in &fa.tensors {
        assert_eq!(Some(v), fb.tensors.get(k), "{k} differs after resume");
    }
    assert!(fa.tensors.keys().any(|k| k.starts_with("optimizer.")));
    // the metadata agree but for the output folder inside the config
    let strip = |m: &std::collections::BTreeMap<String, String>| {
        let mut m = m.clone();
        m.remove("config");
        m
    };
    assert_eq!(strip(&fa.metadata), strip(&fb.metadata));
    assert!(fa.metadata["config"].contains("\"lr\":0.001"), "{}", fa.metadata["config"]);
    // the log: train lines with a loss, val lines for epochs 0, 1, 2
    let log = std::fs::read_to_string(a.join("metrics.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = log.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let vals: Vec<_> = lines.iter().filter(|l| l["split"] == "val").map(|l| l["epoch"].as_u64().unwrap()).collect();
    assert_eq!(vals, vec![0, 1, 2]);
    let train = lines.iter().find(|l| l["split"] == "train").unwrap();
    for key in ["loss", "epe", "bad1", "bad2", "bad3", "d1", "see", "step", "epoch"] {
        assert!(train.get(key).is_some(), "train line lacks {key}: {train}");
    }
    assert!(a.join("config.toml").exists());
    for plot in
        ["loss.png", "epe.png", "val_left.png", "val_pred.png", "val_gt.png", "val_error.png", "val_superpixels.png"]
    {
        let p = a.join("plots").join(plot);
        assert!(scve::data::png_io::read_rgb(&p).is_ok(), "{} missing or unreadable", p.display());
    }
}

#[test]
fn a_non_finite_loss_stops_training_and_keeps_the_last_good_checkpoint() {
    let d = dir("nan");
    run(&TrainConfig::resolve(opts(&d, 1)).unwrap(), false, |_| {}).unwrap();
    let good = std::fs::read(d.join("checkpoint_000001.safetensors")).unwrap();
    let mut o = opts(&d, 2);
    o.lr = Some(1e38);
    let err = run(&TrainConfig::resolve(o).unwrap(), true, |_| {}).err().expect("must stop");
    assert!(err.contains("step") && err.contains("checkpoint_000001"), "{err}");
    assert_eq!(
        std::fs::read(d.join("checkpoint_000001.safetensors")).unwrap(),
        good,
        "the good checkpoint is untouched"
    );
    assert!(!d.join("checkpoint_000002.safetensors").exists());
}
