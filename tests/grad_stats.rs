//! `scve train --grad-stats N`: per-term gradient statistics against the regression term.

use std::collections::HashMap;

use autograd::ndarray::ArrayD;
use autograd::Graph;
use models::{Ctx, Kind, Network, Preset};
use trainer::config::{TrainConfig, TrainOptions};
use trainer::grad_stats::{compare, grad_stats, GROUPS};

fn batch() -> trainer::data::loader::Batch {
    let ds = trainer::data::dataset::Dataset::synthetic(trainer::data::synthetic::SynthConfig::new(32, 64, 16), 2, 3);
    trainer::data::loader::train_batches(ds, 2, (32, 64), (0, 0), 0).next().unwrap().unwrap()
}

/// With the regression term alone, its statistics are the ordinary gradient's norm (and
/// cosine 1, no disagreement with itself).
#[test]
fn regression_alone_is_the_ordinary_gradient() {
    let b = batch();
    let (net, mut store) = Network::new::<f64>(Kind::GwcNetGc, &Preset::TINY, 16, 4);
    let head = losses::HeadConfig::regression_only(16);
    let rows = grad_stats(&net, &store, &head, &b);
    assert!(rows.iter().all(|r| r.term == "regression"), "{rows:?}");
    let all = rows.iter().find(|r| r.group == "all").expect("an overall row");
    let g = Graph::<f64>::new();
    let t = |a: ArrayD<f32>| a.mapv(|v| v as f64);
    let (l, r) = (g.constant(t(b.left.clone().into_dyn())), g.constant(t(b.right.clone().into_dyn())));
    let dgt = t(b.disp.clone().into_dyn());
    let mut c = Ctx::new(&g, &mut store, true);
    let out = net.forward(&mut c, &l, &r);
    let grads = trainer::step::network_loss(&head, &out, &l, &dgt, None).total.backward();
    let norm = c.params.values().filter_map(|v| grads.get(v)).flat_map(|a| a.iter()).map(|x| x * x).sum::<f64>().sqrt();
    approx::assert_relative_eq!(all.norm, norm, max_relative = 1e-12);
    approx::assert_relative_eq!(all.cos, 1.0, max_relative = 1e-12);
    assert_eq!(all.disagree, 0.0);
    // the groups split the overall row
    let parts: f64 = rows.iter().filter(|r| r.group != "all").map(|r| r.norm * r.norm).sum();
    approx::assert_relative_eq!(parts.sqrt(), norm, max_relative = 1e-12);
}

/// Gradients that are exact multiples have cosine 1 and no sign disagreement; opposite
/// ones cosine -1 and disagree everywhere; parameters only one of them reaches are not
/// compared.
#[test]
fn multiples_have_cosine_one() {
    let r: HashMap<String, ArrayD<f64>> = [
        ("dres0.w".to_string(), ArrayD::from_shape_vec(vec![3], vec![1.0, -2.0, 0.5]).unwrap()),
        ("feature_extraction.w".to_string(), ArrayD::from_shape_vec(vec![2], vec![0.25, 4.0]).unwrap()),
    ]
    .into();
    let mut g: HashMap<String, ArrayD<f64>> = r.iter().map(|(k, v)| (k.clone(), v * 2.5)).collect();
    g.insert("conf.w".into(), ArrayD::from_elem(vec![4], 9.0));
    let row = compare("ce", "all", &g, &r, |_| true).unwrap();
    approx::assert_relative_eq!(row.cos, 1.0, max_relative = 1e-15);
    assert_eq!((row.disagree, row.elements), (0.0, 5));
    let r_norm = r.values().flat_map(|a| a.iter()).map(|x| x * x).sum::<f64>().sqrt();
    approx::assert_relative_eq!(row.norm, 2.5 * r_norm, max_relative = 1e-15);
    let neg: HashMap<String, ArrayD<f64>> = r.iter().map(|(k, v)| (k.clone(), v * -1.0)).collect();
    let row = compare("ce", "all", &neg, &r, |_| true).unwrap();
    approx::assert_relative_eq!(row.cos, -1.0, max_relative = 1e-15);
    assert_eq!(row.disagree, 1.0);
    assert!(compare("ce", "head", &g, &r, |n| trainer::grad_stats::group(n) == "head").is_none());
}

/// A training run with `--grad-stats 2` writes `split: "grad"` rows every second step for
/// every term of nonzero weight (a term at weight 0 is absent), equal in two runs of the
/// same seed, and leaves the training itself as it is without them.
#[test]
fn rows_in_the_log_every_n_steps() {
    let run = |name: &str, stats: Option<usize>| {
        let d = std::env::temp_dir().join(format!("scve-grad-stats-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        let o = TrainOptions {
            preset: Some("tiny".into()),
            maxdisp: Some(16),
            crop: Some("32x64".into()),
            synthetic_train: Some(8),
            synthetic_test: Some(2),
            batch_size: Some(2),
            epochs: Some(1),
            grad_stats: stats,
            term: vec!["nll=0".into()],
            out: Some(d.clone()),
            ..TrainOptions::default()
        };
        trainer::run::run(&TrainConfig::resolve(o).unwrap(), false, |_| Ok(())).unwrap();
        let log = std::fs::read_to_string(d.join("metrics.jsonl")).unwrap();
        log.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()).collect::<Vec<_>>()
    };
    let (a, b, plain) = (run("a", Some(2)), run("b", Some(2)), run("plain", None));
    let grad: Vec<&serde_json::Value> = a.iter().filter(|l| l["split"] == "grad").collect();
    let steps: std::collections::BTreeSet<u64> = grad.iter().map(|l| l["step"].as_u64().unwrap()).collect();
    assert_eq!(steps.into_iter().collect::<Vec<_>>(), [2, 4]);
    let terms: std::collections::BTreeSet<&str> = grad.iter().map(|l| l["term"].as_str().unwrap()).collect();
    assert_eq!(terms.into_iter().collect::<Vec<_>>(), ["ce", "recon", "regression"], "nll at 0 is absent");
    for l in &grad {
        assert!(GROUPS.contains(&l["group"].as_str().unwrap()));
        let cos = l["cos"].as_f64().unwrap();
        assert!((-1.0..=1.0 + 1e-12).contains(&cos) && l["norm"].as_f64().unwrap() >= 0.0, "{l}");
    }
    // the superpixel branch: recon reaches it, and so does regression (through the excitation)
    assert!(grad.iter().any(|l| l["term"] == "recon" && l["group"] == "superpixel"));
    assert_eq!(a, b, "the same seed gives the same rows");
    let without = |v: &[serde_json::Value]| -> Vec<serde_json::Value> {
        v.iter().filter(|l| l["split"] != "grad").cloned().collect()
    };
    assert_eq!(without(&a), without(&plain), "the statistics leave the training as it is");
    // scve plot draws them beside the curves
    let run_a = std::env::temp_dir().join(format!("scve-grad-stats-{}-a", std::process::id()));
    let out = run_a.join("curves.png");
    scve::plot::plot_runs(&[run_a.clone()], &out).unwrap();
    assert!(out.is_file() && scve::plot::grad_path(&out).is_file());
    assert_eq!(scve::plot::grad_path(&out), run_a.join("curves-grad.png"));
}
