//! `scve inspect` on tiny models and a synthetic pair: the pixel distribution sums to 1,
//! the superpixel distribution is the geometric mean of its pixels' (recomputed here), and
//! the picked pixel lies on a ground-truth discontinuity.

use std::path::{Path, PathBuf};
use std::process::Command;

fn scve(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_scve")).args(args).output().expect("run scve")
}

fn ok(out: std::process::Output) -> String {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).to_string()
}

fn tiny(d: &Path, model: &str) -> PathBuf {
    let out = d.join(model);
    ok(scve(&[
        "train",
        "--model",
        model,
        "--preset",
        "tiny",
        "--maxdisp",
        "16",
        "--crop",
        "32x64",
        "--synthetic_train",
        "4",
        "--synthetic_test",
        "1",
        "--epochs",
        "1",
        "-q",
        "--out",
        out.to_str().unwrap(),
    ]));
    out.join("checkpoint_000001.safetensors")
}

#[test]
fn distributions_at_the_worst_boundary_pixel() {
    let d = std::env::temp_dir().join(format!("scve-inspect-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let (scve_ck, gwc_ck) = (tiny(&d, "scve"), tiny(&d, "gwcnet-gc"));
    ok(scve(&[
        "synth",
        "--out",
        d.join("data").to_str().unwrap(),
        "--count",
        "1",
        "--size",
        "48x64",
        "--maxdisp",
        "16",
    ]));
    let (left, right, gt) =
        (d.join("data/left/000000.png"), d.join("data/right/000000.png"), d.join("data/disp/000000.pfm"));
    let (png, json) = (d.join("inspect.png"), d.join("inspect.json"));
    let text = ok(scve(&[
        "inspect",
        "--weights",
        scve_ck.to_str().unwrap(),
        "--compare",
        gwc_ck.to_str().unwrap(),
        left.to_str().unwrap(),
        right.to_str().unwrap(),
        "--gt",
        gt.to_str().unwrap(),
        "-o",
        png.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]));
    assert!(text.contains("picked pixel") && png.is_file(), "{text}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let (x, y) = (v["pixel"][0].as_u64().unwrap() as usize, v["pixel"][1].as_u64().unwrap() as usize);
    assert!(v["labels_from"].as_str().unwrap().contains("superpixels of"), "{v}");
    let models = v["models"].as_array().unwrap();
    assert_eq!(models.len(), 2);
    // the legend names the runs, not two files both called checkpoint_000001
    assert_eq!(
        (models[0]["label"].as_str(), models[1]["label"].as_str()),
        (Some("scve, epoch 1"), Some("gwcnet-gc, epoch 1"))
    );
    for m in models {
        let p: Vec<f64> = m["prob"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert_eq!(p.len(), 16);
        approx::assert_abs_diff_eq!(p.iter().sum::<f64>(), 1.0, epsilon = 1e-5);
    }
    assert!(models[0]["laplace_target"].is_array() && models[1]["laplace_target"].is_null(), "GwcNet has no conf head");

    // the picked pixel: on a discontinuity, and the first model's largest error there
    let g = trainer::data::pfm::read_pfm(&gt).unwrap();
    let (h, w) = (g.dim().1, g.dim().2);
    let gv: Vec<f64> = g.iter().map(|&v| f64::from(v)).collect();
    assert!(losses::on_discontinuity(&gv, h, w, y, x));

    // the superpixel distribution, recomputed from the model's volume
    let (net, mut store, meta) = trainer::checkpoint::load_network(&scve_ck, None, None).unwrap();
    let (l, r) =
        (trainer::data::image_io::read_rgb(&left).unwrap(), trainer::data::image_io::read_rgb(&right).unwrap());
    let cell = trainer::step::default_head(meta.model, meta.maxdisp).cell;
    let view = scve::inspect::view(&net, &mut store, &scve_ck, meta.maxdisp, &l, &r, cell).unwrap();
    let labels = view.labels.as_ref().unwrap();
    let label = labels[[y, x]];
    assert_eq!(v["superpixel"].as_i64(), Some(label));
    let members: Vec<(usize, usize)> = labels
        .indexed_iter()
        .filter(|&((yy, xx), &l)| l == label && g[[0, yy, xx]] > 0.0 && g[[0, yy, xx]].is_finite())
        .map(|(p, _)| p)
        .collect();
    assert!(!members.is_empty());
    let sp = models[0]["superpixel_prob"].as_array().unwrap();
    for dd in 0..16 {
        let want =
            (members.iter().map(|&(yy, xx)| view.prob[[dd, yy, xx]].ln()).sum::<f64>() / members.len() as f64).exp();
        approx::assert_relative_eq!(sp[dd].as_f64().unwrap(), want, max_relative = 1e-9);
    }
    let picked =
        scve::inspect::worst_edge_pixel(&view.disp, &g.index_axis(autograd::ndarray::Axis(0), 0).to_owned(), 16);
    assert_eq!(picked, Some((x, y)));
}
