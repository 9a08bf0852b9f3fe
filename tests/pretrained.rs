//! The shipped pretrained model (`weights/scve-pretrain.safetensors`): it loads, the
//! commands use it when no `--weights` is given and say so, and it reproduces the
//! synthetic validation EPE recorded beside it (`weights/scve-pretrain.json`): exactly on
//! a CPU with AVX-512 or AVX2 at the recorded thread count, within 1e-3 elsewhere (another
//! GEMM path rounds differently).

use std::process::Command;

fn scve(args: &[&str], threads: usize) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_scve"))
        .args(["--threads", &threads.to_string()])
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run scve")
}

#[test]
fn the_shipped_model_reproduces_its_recorded_validation() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("weights/scve-pretrain.json")).unwrap()).unwrap();
    let threads = rec["threads"].as_u64().unwrap() as usize;
    let out = scve(&["-q", "eval", "--json"], threads);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("using the shipped pretrained model"), "says which weights: {err}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let (epe, want) = (v["epe"].as_f64().unwrap(), rec["epe"].as_f64().unwrap());
    // the vector kernels give the same bits on AVX-512 and AVX2 (`ops/src/conv/simd/`)
    let exact = ops::conv::kernel::available();
    eprintln!("validation EPE {epe} (recorded {want}, {})", if exact { "bit for bit" } else { "within 1e-3" });
    if exact {
        assert_eq!(epe, want, "the recorded EPE, bit for bit at {threads} threads");
    } else {
        assert!((epe - want).abs() < 1e-3, "{epe} against {want}");
    }
    assert_eq!(v["images"].as_array().unwrap().len(), rec["pairs"].as_u64().unwrap() as usize);
}

#[test]
fn infer_and_predict_default_to_the_shipped_model() {
    let dir = std::env::temp_dir().join(format!("scve-pretrained-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let syn = dir.join("pair");
    let out =
        scve(&["-q", "synth", "--out", syn.to_str().unwrap(), "--count", "1", "--size", "48x96", "--maxdisp", "32"], 2);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (l, r) = (syn.join("left/000000.png"), syn.join("right/000000.png"));
    let png = dir.join("d.png");
    let out = scve(&["-q", "infer", l.to_str().unwrap(), r.to_str().unwrap(), "-o", png.to_str().unwrap()], 2);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("using the shipped pretrained model"));
    assert!(png.is_file());
    // -o by its extension: a .pfm holds the raw disparity, equal to --pfm's
    let (raw, side) = (dir.join("d.pfm"), dir.join("side.pfm"));
    let args = ["-q", "infer", l.to_str().unwrap(), r.to_str().unwrap(), "-o", raw.to_str().unwrap()];
    let out = scve(&[&args[..], &["--pfm", side.to_str().unwrap()]].concat(), 2);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let d = trainer::data::pfm::read_pfm(&raw).unwrap();
    assert_eq!((d.dim(), &d), ((1, 48, 96), &trainer::data::pfm::read_pfm(&side).unwrap()));
    // an extension it cannot write is an error before any work, and nothing is written
    let jpg = dir.join("d.jpg");
    let out = scve(&["-q", "infer", l.to_str().unwrap(), r.to_str().unwrap(), "-o", jpg.to_str().unwrap()], 2);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("d.jpg") && err.contains(".png") && err.contains(".pfm"), "{err}");
    assert!(!jpg.exists());
    // a network without the superpixel branch has no boundaries to draw
    let msnet = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/msnet2d_tiny.safetensors");
    let (l_, r_) = (l.to_str().unwrap(), r.to_str().unwrap());
    let sp = dir.join("sp.png");
    let args = ["-q", "infer", "--weights", msnet.to_str().unwrap(), "--model", "msnet2d", "--maxdisp", "32", l_, r_];
    let out = scve(&[&args[..], &["-o", png.to_str().unwrap(), "--superpixels", sp.to_str().unwrap()]].concat(), 2);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--superpixels") && err.contains("msnet2d"), "{err}");
    assert!(!sp.exists());
    let args = ["-q", "infer", "--weights", msnet.to_str().unwrap(), "--model", "msnet2d", "--maxdisp", "32", l_, r_];
    let out = scve(&[&args[..], &["-o", png.to_str().unwrap(), "--confidence", raw.to_str().unwrap()]].concat(), 2);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--confidence") && err.contains("no confidence head"), "{err}");
    // the head's confidence as raw values in [0, 1], at the view's size; a .jpg is refused
    let conf = dir.join("conf.pfm");
    let out = scve(&["-q", "infer", l_, r_, "-o", png.to_str().unwrap(), "--confidence", conf.to_str().unwrap()], 2);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let c = trainer::data::pfm::read_pfm(&conf).unwrap();
    assert_eq!(c.dim(), (1, 48, 96));
    assert!(c.iter().all(|v| (0.0..=1.0).contains(v)));
    let out = scve(&["-q", "infer", l_, r_, "-o", png.to_str().unwrap(), "--confidence", jpg.to_str().unwrap()], 2);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains(".pfm"));
    let pred = dir.join("pred");
    let out = scve(&["-q", "predict", l.to_str().unwrap(), r.to_str().unwrap(), "--out", pred.to_str().unwrap()], 2);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("using the shipped pretrained model"));
    assert!(pred.join("pfm/000000.pfm").is_file(), "{:?}", std::fs::read_dir(&pred).map(|d| d.count()));
}
