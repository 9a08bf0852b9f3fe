//! `scve export` at the small and official presets: every network's exported graph, run
//! by ONNX Runtime on random views and on a synthetic pair, computes what our network
//! computes, to f32 rounding.
//!
//! The weights are the seed's initialisation with batch-norm statistics calibrated on
//! train-mode passes (as the parity networks' are), not trained ones: training official
//! networks is beyond a test's budget. Such a network is badly conditioned in f32: its
//! soft-argmin spreads over a near-uniform distribution of 192 disparities, so the
//! rounding of its 30-60 layers reaches the disparity almost undamped, and top-k swaps
//! near-equal logits. Exact f32 arithmetic then already misses the f64 answer by 1e-3 px
//! at the 99th percentile pixel and 3e-3 px at the worst (official PSMNet: ONNX Runtime
//! 1.0e-3 and 2.8e-3 px, our `--conv accurate` 1.2e-3 and 3.5e-3), so the 1e-3 px of the
//! tiny-preset tests (`onnx_export.rs`, trained weights) cannot be asked here of any f32
//! runtime. What is asked instead: ONNX Runtime's distance to our
//! f64 answer (the exact value of the network the graph was exported from) at the 99th
//! and 99.9th percentile pixel is within 2x (plus 1e-4 px) of our own accurate f32
//! inference's. A graph that differs from the network in anything but rounding (a
//! padding, a slice, a folded batch norm) misses it by pixels. The percentiles leave out
//! the few pixels where top-k swapped two logits within rounding of each other.

mod onnx;

use autograd::ndarray::ArrayD;
use autograd::Graph;
use models::{Kind, Network, Preset};
use onnx::{dir, distances, export, quantile, runtime, theirs, view_sets, views};
use ops::conv::{with_accuracy, Accuracy};

/// Train-mode passes that move the batch-norm statistics from their start (mean 0,
/// variance 1) towards the activations' own: 1 - 0.9^12 = 72% of the way (PyTorch's
/// momentum 0.1). Without them an official network's activations grow through its depth
/// until f32 overflows.
const CALIBRATION_PASSES: u64 = 12;

/// The network's disparity of the views in eval mode.
fn disparity<T: autograd::Float>(
    net: &Network,
    store: &mut autograd::ParamStore<T>,
    l: &ArrayD<T>,
    r: &ArrayD<T>,
) -> ArrayD<T> {
    let g = Graph::<T>::inference();
    let (lv, rv) = (g.constant(l.clone()), g.constant(r.clone()));
    let mut c = models::Ctx::new(&g, store, false);
    net.forward(&mut c, &lv, &rv).disp.last().unwrap().value().clone()
}

fn check(model: &str, preset: Preset, maxdisp: usize, (h, w): (usize, usize)) {
    let Some(py) = runtime() else { return };
    let kind: Kind = model.parse().unwrap();
    let name = format!("{model}-{}", preset.name);
    let d = dir(&name);
    let (net, mut store) = Network::new::<f32>(kind, &preset, maxdisp, 7);
    for i in 0..CALIBRATION_PASSES {
        // batch 2: PSMNet's 64x64 pool leaves one value per channel at batch 1 below 256x512
        let (l, r) = views(100 + i, 2, h, w);
        let g = Graph::<f32>::new();
        let (lv, rv) = (g.constant(l), g.constant(r));
        net.forward(&mut models::Ctx::new(&g, &mut store, true), &lv, &rv);
    }
    let ckpt = d.join("calibrated.safetensors");
    trainer::checkpoint::save(&ckpt, &store, None, &trainer::checkpoint::Meta::converted(kind, &preset, maxdisp))
        .unwrap();
    let onnx = export(&ckpt, (h, w), &d);
    let (net64, mut store64) = Network::new::<f64>(kind, &preset, maxdisp, 7);
    trainer::checkpoint::load_weights(&mut store64, &ckpt, false).unwrap();

    for (what, l, r) in view_sets(1, h, w, maxdisp) {
        let (ort, report) = theirs(&py, &onnx, &d, &l, &r);
        let fast = disparity(&net, &mut store, &l, &r);
        let accurate = with_accuracy(Accuracy::Accurate, || disparity(&net, &mut store, &l, &r));
        let exact = disparity(&net64, &mut store64, &l.mapv(f64::from), &r.mapv(f64::from));
        let (ort_err, our_err) = (distances(&ort, &exact), distances(&accurate, &exact));
        let (apart, fast_err) = (distances(&fast, &ort), distances(&fast, &exact));
        let within = apart.iter().filter(|&&v| v <= 1e-3).count() as f64 / apart.len() as f64;
        eprintln!(
            "{name} at {h}x{w}, {what}: |ONNX Runtime - f64| p99 {:.1e} p99.9 {:.1e} max {:.1e} px; |ours \
             accurate - f64| p99 {:.1e} p99.9 {:.1e} max {:.1e}; |scve infer - f64| p99 {:.1e}; |scve infer - ONNX \
             Runtime| max {:.1e}, {:.2}% within 1e-3 px",
            quantile(&ort_err, 0.99),
            quantile(&ort_err, 0.999),
            quantile(&ort_err, 1.0),
            quantile(&our_err, 0.99),
            quantile(&our_err, 0.999),
            quantile(&our_err, 1.0),
            quantile(&fast_err, 0.99),
            quantile(&apart, 1.0),
            within * 100.0
        );
        for q in [0.99, 0.999] {
            let (theirs, ours) = (quantile(&ort_err, q), quantile(&our_err, q));
            assert!(
                theirs <= 2.0 * ours + 1e-4,
                "{name}, {what}: ONNX Runtime is {theirs:.2e} px from the f64 answer at the {q} quantile, ours \
                 accurate f32 {ours:.2e}"
            );
        }
        assert_eq!(report["metadata"]["network"], model);
        assert_eq!(report["metadata"]["preset"], preset.name);
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// Each network at small (maxdisp 64: PCW-Net needs a multiple of 32) and official (192).
fn both(model: &str, official_size: (usize, usize)) {
    check(model, Preset::SMALL, 64, (64, 128));
    check(model, Preset::OFFICIAL, 192, official_size);
}

#[test]
fn gwcnet_g_at_small_and_official() {
    both("gwcnet-g", (64, 128));
}

#[test]
fn gwcnet_gc_at_small_and_official() {
    both("gwcnet-gc", (64, 128));
}

#[test]
fn gwcnet_gc_th_at_small_and_official() {
    both("gwcnet-gc-th", (64, 128));
}

#[test]
fn scve_at_small_and_official() {
    both("scve", (64, 128));
}

/// Official PSMNet's 64x64 pool needs 256x256 views.
#[test]
fn psmnet_at_small_and_official() {
    both("psmnet", (256, 256));
}

#[test]
fn psmnet_th_at_small_and_official() {
    both("psmnet-th", (256, 256));
}

/// Official MSNet2D's volume of 48 disparities at 1/4 needs views 192 wide or more.
#[test]
fn msnet2d_at_small_and_official() {
    both("msnet2d", (64, 256));
}

#[test]
fn msnet2d_th_at_small_and_official() {
    both("msnet2d-th", (64, 256));
}

#[test]
fn pcwnet_at_small_and_official() {
    both("pcwnet", (64, 128));
}

#[test]
fn pcwnet_th_at_small_and_official() {
    both("pcwnet-th", (64, 128));
}
