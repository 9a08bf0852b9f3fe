//! Training: resume is exact (two epochs in one run equal one epoch plus --resume, bit for
//! bit), a non-finite loss stops with the step number and keeps the last good checkpoint,
//! and metrics.jsonl holds the train and val lines.

use std::path::{Path, PathBuf};

use autograd::TensorFile;
use trainer::config::{TrainConfig, TrainOptions};
use trainer::run::run;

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
    // with the command line's observer of the validations, which draws plots/
    let cfg = TrainConfig::resolve(opts(&a, 2)).unwrap();
    run(&cfg, false, |e| scve::train_plots::observe(&cfg, 2, e)).unwrap();
    run(&TrainConfig::resolve(opts(&b, 1)).unwrap(), false, |_| Ok(())).unwrap();
    let mut resumed = false;
    run(&TrainConfig::resolve(opts(&b, 2)).unwrap(), true, |e| {
        resumed |= matches!(e, trainer::run::Event::Resumed { .. });
        Ok(())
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
    // the curves, and a composite panel per epoch for each of the 2 pairs asked for
    assert_eq!(trainer::data::image_io::read_rgb(&a.join("plots/curves.png")).unwrap().dim(), (3, 840, 1100));
    for epoch in 0..=2 {
        for pair in 0..2 {
            let p = a.join(format!("plots/epoch_{epoch:03}/pair_{pair:03}.png"));
            let img = trainer::data::image_io::read_rgb(&p).unwrap_or_else(|e| panic!("{e}"));
            // five tiles of the 32x64 crop, each enlarged 8 times (512 px wide)
            assert!(img.dim().2 >= 512 && img.dim().1 >= 5 * 256, "{}: {:?}", p.display(), img.dim());
        }
    }
    assert!(!a.join("plots/epoch_000/pair_002.png").exists(), "2 panels asked for");
}

#[test]
fn a_non_finite_loss_stops_training_and_keeps_the_last_good_checkpoint() {
    let d = dir("nan");
    run(&TrainConfig::resolve(opts(&d, 1)).unwrap(), false, |_| Ok(())).unwrap();
    let good = std::fs::read(d.join("checkpoint_000001.safetensors")).unwrap();
    let mut o = opts(&d, 2);
    o.lr = Some(1e38);
    let err = run(&TrainConfig::resolve(o).unwrap(), true, |_| Ok(())).err().expect("must stop");
    assert!(err.contains("step") && err.contains("checkpoint_000001"), "{err}");
    assert_eq!(
        std::fs::read(d.join("checkpoint_000001.safetensors")).unwrap(),
        good,
        "the good checkpoint is untouched"
    );
    assert!(!d.join("checkpoint_000002.safetensors").exists());
}

/// The last validation EPE of a finished run, from its log.
fn last_val_epe(out: &Path) -> f64 {
    let log = std::fs::read_to_string(out.join("metrics.jsonl")).unwrap();
    let vals: Vec<serde_json::Value> = log
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|l| l["split"] == "val")
        .collect();
    vals.last().unwrap()["epe"].as_f64().unwrap()
}

/// The first training step's loss and parameter gradients with `kernels`, in `T`.
fn first_step<T: autograd::Float>(
    kernels: models::Kernels,
) -> (f64, std::collections::BTreeMap<String, autograd::ndarray::ArrayD<T>>) {
    use autograd::Graph;
    use models::{Ctx, Kind, Network, Preset};
    let ds = trainer::data::dataset::Dataset::synthetic(trainer::data::synthetic::SynthConfig::new(32, 64, 16), 2, 3);
    let batch = trainer::data::loader::train_batches(ds, 2, (32, 64), (0, 0), 0).next().unwrap().unwrap();
    let (net, mut store) = Network::new::<T>(Kind::Scve, &Preset::TINY, 16, 4);
    let head = losses::HeadConfig { kernels, ..losses::HeadConfig::scve(16) };
    let g = Graph::<T>::new();
    let t = |a: autograd::ndarray::ArrayD<f32>| a.mapv(|v| T::from_f64(v as f64));
    let (l, r) = (g.constant(t(batch.left.into_dyn())), g.constant(t(batch.right.into_dyn())));
    let dgt = t(batch.disp.into_dyn());
    let mut c = Ctx::new(&g, &mut store, true).with_kernels(kernels);
    let out = net.forward(&mut c, &l, &r);
    let parts = trainer::step::network_loss(&head, &out, &l, &dgt, None);
    let grads = parts.total.backward();
    let named = c.params.iter().map(|(k, v)| (k.clone(), grads.get_or_zeros(v))).collect();
    (parts.total.item().as_f64(), named)
}

/// Compares two runs' first steps: the loss, and each gradient to `rtol` of its largest
/// element, or of 1% of the largest gradient element of the whole network where that is
/// larger (a tensor whose gradient cancels to ~0, such as a bias before a batch-norm-free
/// sum over every pixel, keeps only the rounding noise of its summands).
fn same_step<T: autograd::Float>(rtol: f64) {
    let (lf, gf) = first_step::<T>(models::Kernels::Fused);
    let (lr, gr) = first_step::<T>(models::Kernels::Reference);
    approx::assert_relative_eq!(lf, lr, max_relative = rtol);
    let global = gf.values().flat_map(|a| a.iter()).fold(0.0f64, |m, v| m.max(v.as_f64().abs()));
    for (name, a) in &gf {
        let b = &gr[name];
        let scale = a.iter().fold(0.0f64, |m, v| m.max(v.as_f64().abs())).max(1e-2 * global);
        let worst = a.iter().zip(b).fold(0.0f64, |m, (x, y)| m.max((x.as_f64() - y.as_f64()).abs()));
        assert!(worst <= rtol * scale, "{name}: max |diff| {worst:e} against max |grad| {scale:e}");
    }
}

/// `--reference-ops`: the first step's loss and every gradient equal the fused kernels' to a
/// relative 1e-5 in f32 (the training type; 1e-10 in f64), and a tiny run ends within a
/// relative 1e-3 of the fused run's validation EPE.
#[test]
fn reference_ops_train_like_the_fused_kernels() {
    same_step::<f32>(1e-5);
    same_step::<f64>(1e-10);
    // two steps: Adam's first updates are about lr * sign(g), so a gradient that cancels to
    // rounding noise (above) moves its parameter by +-lr either way, and runs drift apart
    // by about 1e-3 in EPE per step after the second
    let tiny = |out: &Path| TrainOptions { synthetic_train: Some(4), ..opts(out, 1) };
    let (a, b) = (dir("fused"), dir("reference"));
    run(&TrainConfig::resolve(tiny(&a)).unwrap(), false, |_| Ok(())).unwrap();
    let mut o = tiny(&b);
    o.reference_ops = true;
    let cfg = TrainConfig::resolve(o).unwrap();
    run(&cfg, false, |_| Ok(())).unwrap();
    assert!(std::fs::read_to_string(b.join("config.toml")).unwrap().contains("reference_ops = true"));
    let (ea, eb) = (last_val_epe(&a), last_val_epe(&b));
    // validation EPE, fused against --reference-ops: the drift is relative to the EPE
    // (about 4e-4 of it on the natural data, whose EPE here is near 4)
    approx::assert_relative_eq!(ea, eb, max_relative = 1e-3);
}

/// The worked example: `--term smoothness=0.1` trains, logs `loss_smoothness`, and is
/// recorded in config.toml; the paper's terms keep their keys.
#[test]
fn a_new_term_trains_and_is_logged() {
    let d = dir("smooth");
    let mut o = opts(&d, 1);
    o.term = vec!["smoothness=0.1".into()];
    let cfg = TrainConfig::resolve(o).unwrap();
    assert_eq!(cfg.head.weight("smoothness"), 0.1);
    run(&cfg, false, |_| Ok(())).unwrap();
    let log = std::fs::read_to_string(d.join("metrics.jsonl")).unwrap();
    let train: serde_json::Value =
        serde_json::from_str(log.lines().find(|l| l.contains("\"train\"")).unwrap()).unwrap();
    assert!(train["loss_smoothness"].as_f64().unwrap() > 0.0, "{train}");
    for key in ["loss_regression", "loss_ce", "loss_nll", "loss_recon"] {
        assert!(train[key].as_f64().unwrap() > 0.0, "{key}: {train}");
    }
    let toml = std::fs::read_to_string(d.join("config.toml")).unwrap();
    assert!(toml.contains("\"smoothness=0.1\"") && toml.contains("\"ce=1:kind=sce\""), "{toml}");
}

/// Terms and the paper's shorthands: weights from either, a contradiction on one command
/// line names both, flags win over a file, old configurations (lambda, mu, ce none) load.
#[test]
fn term_weights_and_shorthands() {
    let weights = |o: TrainOptions| {
        let c = TrainConfig::resolve(o).unwrap();
        ["regression", "ce", "nll", "recon", "smoothness"].map(|t| c.head.weight(t))
    };
    assert_eq!(weights(TrainOptions::default()), [1.0, 1.0, 1.0, 0.1, 0.0]);
    let old = TrainOptions { lambda: Some(2.0), mu: Some(0.5), ..TrainOptions::default() };
    assert_eq!(weights(old), [1.0, 2.0, 2.0, 0.5, 0.0]);
    let none = TrainOptions { ce: Some("none".into()), recon: Some("none".into()), ..TrainOptions::default() };
    assert_eq!(weights(none), [1.0, 0.0, 0.0, 0.0, 0.0]);
    let term = TrainOptions { term: vec!["nll=0.5".into(), "regression=2".into()], ..TrainOptions::default() };
    assert_eq!(weights(term), [2.0, 1.0, 0.5, 0.1, 0.0]);
    // the same command line contradicting itself
    let bad = TrainOptions { lambda: Some(2.0), term: vec!["ce=0.5".into()], ..TrainOptions::default() };
    let e = TrainConfig::resolve(bad).err().unwrap();
    assert!(e.contains("--term ce=0.5") && e.contains("--lambda 2"), "{e}");
    let bad = TrainOptions { ce: Some("none".into()), term: vec!["nll=0.5".into()], ..TrainOptions::default() };
    assert!(TrainConfig::resolve(bad).err().unwrap().contains("--ce none"));
    // a variant alone sets no weight: --ce pixel with ce=0.5 is pixel CE at 0.5
    let pixel = TrainOptions { ce: Some("pixel".into()), term: vec!["ce=0.5".into()], ..TrainOptions::default() };
    assert_eq!(weights(pixel), [1.0, 0.5, 1.0, 0.1, 0.0]);
    // a file that switched CE off, a flag that names a variant: the flag wins
    let file = TrainOptions { ce: Some("none".into()), ..TrainOptions::default() };
    let flags = TrainOptions { ce: Some("pixel".into()), ..TrainOptions::default() };
    let c = TrainConfig::resolve(flags.over(file).unwrap()).unwrap();
    assert_eq!((c.head.weight("ce"), losses::ce::kind(&c.head)), (1.0, losses::CeKind::Pixel));
    let file = TrainOptions { ce: Some("pixel".into()), ..TrainOptions::default() };
    let flags = TrainOptions { ce: Some("none".into()), ..TrainOptions::default() };
    let c = TrainConfig::resolve(flags.over(file).unwrap()).unwrap();
    assert_eq!((c.head.weight("ce"), c.head.weight("nll")), (0.0, 0.0));
    // flags over the file: the flag's --lambda beats the file's ce term
    let file = TrainOptions { term: vec!["ce=0.5".into()], ..TrainOptions::default() };
    let flags = TrainOptions { lambda: Some(3.0), ..TrainOptions::default() };
    assert_eq!(weights(flags.over(file).unwrap()), [1.0, 3.0, 3.0, 0.1, 0.0]);
    // errors name the term
    for (t, want) in [("nope=1", "unknown loss term 'nope'"), ("ce", "NAME=WEIGHT"), ("ce=-1", ">= 0")] {
        let o = TrainOptions { term: vec![t.into()], ..TrainOptions::default() };
        let e = TrainConfig::resolve(o).err().unwrap();
        assert!(e.contains(want), "{t}: {e}");
    }
    let gwc = TrainOptions { model: Some("gwcnet-gc".into()), term: vec!["ce=1".into()], ..TrainOptions::default() };
    assert!(TrainConfig::resolve(gwc).err().unwrap().contains("needs the training head"));
    // a resolved configuration resolves to itself (config.toml and checkpoints round-trip)
    let c =
        TrainConfig::resolve(TrainOptions { term: vec!["smoothness=0.2".into()], ..TrainOptions::default() }).unwrap();
    let again = TrainConfig::resolve(c.options.clone()).unwrap();
    assert_eq!((&c.head.weights, &c.head.options), (&again.head.weights, &again.head.options));
}

/// Term options: `--term NAME=WEIGHT:KEY=VALUE` and `--term NAME:KEY=VALUE` set what the
/// shorthands set, a contradiction names both, a bad key or value names the term and
/// option, and options merge key by key (flags over a file).
#[test]
fn term_options() {
    use losses::{ce, recon, CeKind, ReconKind};
    let resolve = |term: &[&str]| {
        TrainConfig::resolve(TrainOptions {
            term: term.iter().map(|t| t.to_string()).collect(),
            ..TrainOptions::default()
        })
    };
    let c = resolve(&["recon=0.3:feature=color", "ce:kind=pixel"]).unwrap();
    assert_eq!(
        (c.head.weight("recon"), recon::feature(&c.head), recon::pos_weight(&c.head)),
        (0.3, ReconKind::Color, 5.0)
    );
    assert_eq!((c.head.weight("ce"), ce::kind(&c.head)), (1.0, CeKind::Pixel));
    // the same settings by the shorthands
    let sh = TrainConfig::resolve(TrainOptions {
        recon: Some("color".into()),
        mu: Some(0.3),
        ce: Some("pixel".into()),
        ..TrainOptions::default()
    })
    .unwrap();
    assert_eq!((&sh.head.weights, &sh.head.options), (&c.head.weights, &c.head.options));
    let c = resolve(&["recon:pos=0.25"]).unwrap();
    assert_eq!((recon::feature(&c.head), recon::pos_weight(&c.head)), (ReconKind::Disp, 0.25));
    for (t, want) in [
        (vec!["recon:nope=1"], "loss term recon has no option 'nope' (its options: feature, pos)"),
        (vec!["recon:feature=depth"], "option feature='depth' is not one of: disp, color"),
        (vec!["recon:pos=-1"], "a number >= 0"),
        (vec!["regression:kind=sce"], "loss term regression has no option 'kind' (its options: none)"),
        (vec!["ce:kind"], "NAME=WEIGHT"),
    ] {
        let e = resolve(&t).err().unwrap();
        assert!(e.contains(want), "{t:?}: {e}");
    }
    let bad = TrainOptions { ce: Some("sce".into()), term: vec!["ce:kind=pixel".into()], ..TrainOptions::default() };
    let e = TrainConfig::resolve(bad).err().unwrap();
    assert!(e.contains("--term ce:kind=pixel contradicts --ce sce"), "{e}");
    let bad = TrainOptions { ce: Some("cross".into()), ..TrainOptions::default() };
    assert!(TrainConfig::resolve(bad).err().unwrap().contains("--ce: 'cross' is not one of: sce, pixel, none"));
    // a flag's option over a file's, the file's other settings kept
    let file = TrainOptions { term: vec!["recon=0.2:feature=color:pos=3".into()], ..TrainOptions::default() };
    let flags = TrainOptions { term: vec!["recon:feature=disp".into()], ..TrainOptions::default() };
    let c = TrainConfig::resolve(flags.over(file).unwrap()).unwrap();
    assert_eq!(
        (c.head.weight("recon"), recon::feature(&c.head), recon::pos_weight(&c.head)),
        (0.2, ReconKind::Disp, 3.0)
    );
    // the resolved options carry every term's weight and options, and resolve to themselves
    assert!(c.options.term.contains(&"recon=0.2:feature=disp:pos=3".to_string()), "{:?}", c.options.term);
    let again = TrainConfig::resolve(c.options.clone()).unwrap();
    assert_eq!(again.head, c.head);
}
