//! `scve export` at the tiny preset: every exported graph run by an independent runtime
//! (ONNX Runtime, from PyPI, in an environment of its own that `.ci/run` installs:
//! `tools/onnx_run.py`) gives the disparity `scve infer` gives, within 1e-3 px, on random
//! views and synthetic pairs (and the shipped small model on a synthetic pair; the top-k
//! networks at 99.9% of the pixels, as the parity cases' f32 rule has it, against
//! `--conv accurate`); and misuse is an error before anything is written. The small and official presets:
//! `onnx_presets.rs`. Without the runtime the comparisons fail under `CI=true` and are
//! skipped with a notice elsewhere.

mod onnx;

use std::path::{Path, PathBuf};

use autograd::ndarray::ArrayD;
use autograd::Graph;
use onnx::{dir, distances, export, max_diff, quantile, runtime, scve, theirs, view_sets};
use ops::conv::{with_accuracy, Accuracy};

/// Our disparity of normalised views, as `scve infer` computes it.
fn ours(ckpt: &Path, l: &ArrayD<f32>, r: &ArrayD<f32>) -> ArrayD<f32> {
    let (net, mut store, _) = trainer::checkpoint::load_network(ckpt, None, None).unwrap();
    let g = Graph::<f32>::inference();
    let (lv, rv) = (g.constant(l.clone()), g.constant(r.clone()));
    let mut c = models::Ctx::new(&g, &mut store, false);
    let out = net.forward(&mut c, &lv, &rv);
    out.disp.last().unwrap().value().clone()
}

/// A tiny checkpoint of `model` (one epoch on 4 synthetic pairs: trained weights, batch
/// norm statistics moved from their start).
fn tiny(d: &Path, model: &str, maxdisp: usize) -> PathBuf {
    let out = d.join(model);
    let md = maxdisp.to_string();
    let args = ["train", "--model", model, "--preset", "tiny", "--maxdisp", &md, "--crop", "32x64"];
    let rest =
        ["--synthetic_train", "4", "--synthetic_test", "1", "--epochs", "1", "--batch_size", "2", "--panels", "0"];
    let o = scve(&[&args[..], &rest, &["--out", out.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out.join("checkpoint_000001.safetensors")
}

fn check(model: &str, maxdisp: usize, (h, w): (usize, usize)) {
    let Some(py) = runtime() else { return };
    let d = dir(model);
    let ckpt = tiny(&d, model, maxdisp);
    let onnx = export(&ckpt, (h, w), &d);
    let size = format!("{h}x{w}");
    let top_k = model.parse::<models::Kind>().unwrap().head() != Some(models::HeadKind::None);
    for (what, l, r) in [1, 2].into_iter().flat_map(|seed| view_sets(seed, h, w, maxdisp)) {
        // top-k picks among logits that one epoch leaves nearly equal, so the default
        // kernels' larger rounding (F(4x4, 3x3), 2-7x a direct convolution's) swaps some,
        // and PCW-Net-TH's refinement spreads a swap over its neighbours (one checkpoint:
        // 0.33 px from the f64 answer at the 99.9th percentile pixel, where `--conv
        // accurate` is 4.1e-4 px and ONNX Runtime 3.8e-4): the top-k networks are held
        // to `--conv accurate`, the others to the default
        let fast = ours(&ckpt, &l, &r);
        let a = if top_k { with_accuracy(Accuracy::Accurate, || ours(&ckpt, &l, &r)) } else { fast.clone() };
        let (b, report) = theirs(&py, &onnx, &d, &l, &r);
        let diff = max_diff(&a, &b);
        let mean = a.iter().zip(b.iter()).map(|(x, y)| (x - y).abs()).sum::<f32>() / a.len() as f32;
        let top = a.iter().fold(0f32, |m, v| m.max(v.abs()));
        eprintln!("{model} at {size}, {what}: |ours - ONNX Runtime| max {diff:.2e}, mean {mean:.2e} px (|d| up to {top:.1} px)");
        // 1e-3 px over the network's range; an untrained network on random views predicts
        // far beyond it (PCW-Net: hundreds of px), where f32 rounding grows in proportion
        let allowed = 1e-3 * (top / maxdisp as f32).max(1.0);
        if top_k {
            // top-k may swap two logits equal to rounding, which moves that pixel (the
            // parity cases' f32 rule): every pixel but one in a thousand within bounds
            let apart = distances(&a, &b);
            let (p999, over) = (quantile(&apart, 0.999), apart.iter().filter(|&&v| v > allowed as f64).count());
            let fast_p999 = quantile(&distances(&fast, &b), 0.999);
            eprintln!("  {over} of {} pixels beyond {allowed:.0e} px (the default kernels: {fast_p999:.1e} px at the 99.9th percentile)", apart.len());
            assert!(p999 <= allowed as f64, "{model}, {what}: {p999} px apart at the 99.9th percentile");
        } else {
            assert!(diff <= allowed, "{model}, {what}: {diff} px apart (allowed {allowed})");
        }
        assert_eq!(report["metadata"]["network"], model);
        assert_eq!(report["metadata"]["maxdisp"], maxdisp.to_string());
        assert!(report["metadata"]["normalisation"].as_str().unwrap().contains("0.485"));
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn gwcnet_g_exports_and_runs_in_onnx_runtime() {
    check("gwcnet-g", 16, (64, 128));
}

#[test]
fn gwcnet_gc_exports_and_runs_in_onnx_runtime() {
    check("gwcnet-gc", 16, (64, 128));
}

/// The shipped model on a synthetic pair (disparities in its range): within 1e-3 px.
#[test]
fn the_shipped_model_matches_on_a_synthetic_pair() {
    let Some(py) = runtime() else { return };
    let d = dir("shipped");
    let o = scve(&[
        "synth",
        "--out",
        d.join("pair").to_str().unwrap(),
        "--count",
        "1",
        "--size",
        "64x128",
        "--maxdisp",
        "48",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // into a folder that does not exist yet: export makes it
    let onnx = d.join("models/scve.onnx");
    let o = scve(&["export", "--size", "64x128", "-o", onnx.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = |side: &str| {
        let img = trainer::data::image_io::read_rgb(&d.join(format!("pair/{side}/000000.png"))).unwrap();
        trainer::data::dataset::normalise(&img).insert_axis(autograd::ndarray::Axis(0)).into_dyn()
    };
    let (l, r) = (read("left"), read("right"));
    let ckpt = scve::shipped::weights().unwrap();
    let (a, (b, report)) = (ours(&ckpt, &l, &r), theirs(&py, &onnx, &d, &l, &r));
    let diff = max_diff(&a, &b);
    eprintln!("the shipped model on a synthetic pair: max |ours - ONNX Runtime| = {diff:.2e} px");
    assert!(diff <= 1e-3, "{diff} px apart");
    assert_eq!(report["metadata"]["network"], "scve");
    assert_eq!(report["metadata"]["preset"], "small");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn misuse_is_an_error_before_anything_is_written() {
    let d = dir("misuse");
    let ckpt = tiny(&d, "gwcnet-g", 16);
    let c = ckpt.to_str().unwrap();
    let out = d.join("x.onnx");
    let fails = |args: &[&str], wanted: &[&str]| {
        let o = scve(args);
        let e = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(!o.status.success(), "{args:?} should fail");
        for w in wanted {
            assert!(e.contains(w), "'{w}' not in: {e}");
        }
    };
    fails(&["export", "--weights", c, "--size", "60x128", "-o", out.to_str().unwrap()], &["--size 60x128", "16"]);
    fails(&["export", "--weights", c, "--size", "64x128", "-o", d.join("x.onx").to_str().unwrap()], &[".onnx"]);
    fails(&["export", "--weights", c, "--model", "gwcnet-gc", "--size", "64x128", "-o", out.to_str().unwrap()], &["x"]);
    fails(
        &["export", "--weights", c, "--model", "nosuchnet", "--size", "64x128", "-o", out.to_str().unwrap()],
        &["nosuchnet"],
    );
    assert!(!out.exists(), "nothing written");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn gwcnet_gc_th_exports_and_runs_in_onnx_runtime() {
    check("gwcnet-gc-th", 16, (64, 128));
}

#[test]
fn scve_exports_and_runs_in_onnx_runtime() {
    check("scve", 16, (64, 128));
}

#[test]
fn psmnet_exports_and_runs_in_onnx_runtime() {
    check("psmnet", 16, (64, 128));
}

#[test]
fn psmnet_th_exports_and_runs_in_onnx_runtime() {
    check("psmnet-th", 16, (64, 128));
}

#[test]
fn msnet2d_exports_and_runs_in_onnx_runtime() {
    check("msnet2d", 16, (64, 128));
}

#[test]
fn msnet2d_th_exports_and_runs_in_onnx_runtime() {
    check("msnet2d-th", 16, (64, 128));
}

#[test]
fn pcwnet_exports_and_runs_in_onnx_runtime() {
    check("pcwnet", 32, (64, 128));
}

#[test]
fn pcwnet_th_exports_and_runs_in_onnx_runtime() {
    check("pcwnet-th", 32, (64, 128));
}
