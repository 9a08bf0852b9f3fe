//! The tools a stereo researcher expects: views in every common image format, `scve
//! predict` over two-column lists, PyTorch checkpoints read directly, GwcNet's flag
//! spellings, `--save-freq`/`--summary-freq`, and `scve lists` on a folder tree.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use approx::assert_abs_diff_eq;
use trainer::data::image_io::read_rgb;

fn scve(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_scve")).args(args).output().expect("run scve")
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("scve-tools-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn ok(out: &Output) -> String {
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    text
}

/// A quiet tiny-preset training run (maxdisp 16, 32x64 crops) into `out`.
fn tiny_train(out: &Path, extra: &[&str]) {
    let mut args = vec!["train", "--preset", "tiny", "--maxdisp", "16", "--crop", "32x64", "-q", "--logdir"];
    args.push(out.to_str().unwrap());
    args.extend(extra);
    ok(&scve(&args));
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).to_string()
}

/// Grey is replicated, alpha dropped, 8-bit divided by 255 and 16-bit by 65535; JPEG,
/// WebP and BMP read too.
#[test]
fn views_in_every_format_become_rgb_in_0_1() {
    let d = dir("formats");
    let (w, h) = (6u32, 4u32);
    let rgb8 = image::RgbImage::from_fn(w, h, |x, y| image::Rgb([(x * 40) as u8, (y * 60) as u8, 200]));
    let want = |x: usize, y: usize| [x as f32 * 40.0 / 255.0, y as f32 * 60.0 / 255.0, 200.0 / 255.0];
    let check = |p: &Path, exact: bool| {
        let img = read_rgb(p).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(img.dim(), (3, h as usize, w as usize), "{}", p.display());
        let eps = if exact { 1e-6 } else { 0.08 };
        for y in 0..h as usize {
            for x in 0..w as usize {
                for c in 0..3 {
                    assert_abs_diff_eq!(img[[c, y, x]], want(x, y)[c], epsilon = eps);
                }
            }
        }
    };
    for (name, exact) in [("v.png", true), ("v.bmp", true), ("v.webp", true), ("v.jpg", false)] {
        let p = d.join(name);
        rgb8.save(&p).unwrap();
        check(&p, exact);
    }
    // RGBA: alpha dropped
    let p = d.join("rgba.png");
    image::DynamicImage::ImageRgb8(rgb8.clone()).to_rgba8().save(&p).unwrap();
    check(&p, true);
    // 16-bit RGB: divided by 65535
    let p = d.join("rgb16.png");
    image::DynamicImage::ImageRgb8(rgb8.clone()).to_rgb16().save(&p).unwrap();
    check(&p, true);
    // grey (8 and 16 bit): replicated over the channels
    let grey = image::GrayImage::from_fn(w, h, |x, _| image::Luma([(x * 50) as u8]));
    let p = d.join("grey.png");
    grey.save(&p).unwrap();
    let g16 = image::ImageBuffer::<image::Luma<u16>, _>::from_fn(w, h, |x, _| image::Luma([(x * 13107) as u16]));
    let p16 = d.join("grey16.png");
    g16.save(&p16).unwrap();
    let (a, b) = (read_rgb(&p).unwrap(), read_rgb(&p16).unwrap());
    for x in 0..w as usize {
        for c in 0..3 {
            assert_abs_diff_eq!(a[[c, 0, x]], x as f32 * 50.0 / 255.0, epsilon = 1e-6);
            assert_abs_diff_eq!(b[[c, 0, x]], x as f32 * 13107.0 / 65535.0, epsilon = 1e-6);
        }
    }
    // not an image: an error naming the file
    let p = d.join("not.png");
    std::fs::write(&p, b"hello").unwrap();
    assert!(read_rgb(&p).unwrap_err().to_string().contains("not.png"));
}

/// A tiny SCVE checkpoint and a synthetic folder with a three- and a two-column list.
fn fixture() -> (PathBuf, PathBuf) {
    let d = dir("predict");
    tiny_train(
        &d.join("run"),
        &["--synthetic_train", "4", "--synthetic_test", "2", "--epochs", "1", "--batch_size", "2"],
    );
    ok(&scve(&[
        "synth",
        "--out",
        d.join("data").to_str().unwrap(),
        "--count",
        "3",
        "--size",
        "48x80",
        "--maxdisp",
        "16",
    ]));
    let list = std::fs::read_to_string(d.join("data/list.txt")).unwrap();
    let two: Vec<String> = list.lines().map(|l| l.split_whitespace().take(2).collect::<Vec<_>>().join(" ")).collect();
    std::fs::write(d.join("data/two.txt"), two.join("\n") + "\n").unwrap();
    (d.join("run/checkpoint_000001.safetensors"), d)
}

#[test]
fn predict_writes_kitti_pfm_and_colour_for_a_two_column_list() {
    let (ckpt, d) = fixture();
    let (data, out) = (d.join("data"), d.join("pred"));
    let text = ok(&scve(&[
        "predict",
        "--loadckpt",
        ckpt.to_str().unwrap(),
        "--datapath",
        data.to_str().unwrap(),
        "--testlist",
        data.join("two.txt").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "-q",
    ]));
    assert!(text.contains("3 pairs") && text.contains("ms per pair"), "{text}");
    for name in ["000000", "000001", "000002"] {
        let kitti = trainer::data::image_io::read_disparity_u16(&out.join(format!("disp_0/{name}.png"))).unwrap();
        let pfm = trainer::data::pfm::read_pfm(&out.join(format!("pfm/{name}.pfm"))).unwrap();
        assert_eq!(kitti.dim(), (48, 80));
        // uint16 of disparity x 256: within half a step of the PFM's float
        for ((y, x), &k) in kitti.indexed_iter() {
            assert_abs_diff_eq!(k, pfm[[0, y, x]].max(0.0), epsilon = 0.5 / 256.0 + 1e-6);
        }
        // the colour map with its bar in px (130 px wide, at least 200 tall)
        assert_eq!(read_rgb(&out.join(format!("color/{name}.png"))).unwrap().dim(), (3, 200, 80 + 130));
    }
    // eval on the same two-column list says the ground truth is missing, naming the list
    let e = scve(&[
        "eval",
        "--weights",
        ckpt.to_str().unwrap(),
        "--dataset",
        "sceneflow",
        "--datapath",
        data.to_str().unwrap(),
        "--testlist",
        data.join("two.txt").to_str().unwrap(),
    ]);
    assert!(!e.status.success() && stderr(&e).contains("two.txt") && stderr(&e).contains("ground truth is missing"));
    // training lists still need three columns
    let t = scve(&[
        "train",
        "--dataset",
        "sceneflow",
        "--preset",
        "tiny",
        "--maxdisp",
        "16",
        "--datapath",
        data.to_str().unwrap(),
        "--trainlist",
        data.join("two.txt").to_str().unwrap(),
        "--testlist",
        data.join("list.txt").to_str().unwrap(),
        "--out",
        d.join("bad").to_str().unwrap(),
    ]);
    assert!(!t.status.success() && stderr(&t).contains("two.txt"), "{}", stderr(&t));
    // and eval streams one row per image, then the mean (batched validation agrees)
    let rows = |batch: &str| {
        let text = ok(&scve(&[
            "eval",
            "--weights",
            ckpt.to_str().unwrap(),
            "--dataset",
            "sceneflow",
            "--datapath",
            data.to_str().unwrap(),
            "--testlist",
            data.join("list.txt").to_str().unwrap(),
            "--test_batch_size",
            batch,
            "-q",
        ]));
        text.lines().filter(|l| l.contains("left/") || l.starts_with("mean")).map(str::to_string).collect::<Vec<_>>()
    };
    let (one, three) = (rows("1"), rows("3"));
    assert_eq!(one.len(), 4, "{one:?}");
    let mean = |r: &[String]| r[3].split_whitespace().nth(1).unwrap().parse::<f64>().unwrap();
    assert_abs_diff_eq!(mean(&one), mean(&three), epsilon = 1e-3);
}

/// A PyTorch checkpoint works in eval directly; without --model/--maxdisp the error names
/// both; the result equals that of its `scve convert` output.
#[test]
fn pytorch_checkpoints_load_directly() {
    let d = dir("torch");
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/psmnet_tiny_zip.ckpt");
    ok(&scve(&[
        "synth",
        "--out",
        d.join("data").to_str().unwrap(),
        "--count",
        "2",
        "--size",
        "64x64",
        "--maxdisp",
        "16",
    ]));
    let data = d.join("data");
    let list = data.join("list.txt");
    let eval = |w: &Path, extra: &[&str]| {
        let mut args = vec!["eval", "--weights", w.to_str().unwrap(), "--dataset", "sceneflow", "--json"];
        args.extend(["--datapath", data.to_str().unwrap(), "--testlist", list.to_str().unwrap()]);
        args.extend(extra);
        scve(&args)
    };
    let e = eval(&fixture, &[]);
    assert!(!e.status.success() && stderr(&e).contains("--model and --maxdisp"), "{}", stderr(&e));
    let direct: serde_json::Value =
        serde_json::from_str(&ok(&eval(&fixture, &["--model", "psmnet", "--maxdisp", "16"]))).unwrap();
    let conv = d.join("conv.safetensors");
    ok(&scve(&[
        "convert",
        fixture.to_str().unwrap(),
        conv.to_str().unwrap(),
        "--model",
        "psmnet",
        "--maxdisp",
        "16",
        "-q",
    ]));
    let converted: serde_json::Value = serde_json::from_str(&ok(&eval(&conv, &[]))).unwrap();
    assert_eq!(direct["epe"], converted["epe"]);
}

#[test]
fn save_and_summary_frequencies() {
    let d = dir("freq");
    tiny_train(
        &d,
        &[
            "--synthetic_train",
            "6",
            "--synthetic_test",
            "1",
            "--epochs",
            "3",
            "--batch_size",
            "2",
            "--save_freq",
            "2",
            "--summary_freq",
            "2",
        ],
    );
    let ckpts: Vec<bool> = (1..=3).map(|e| d.join(format!("checkpoint_{e:06}.safetensors")).exists()).collect();
    assert_eq!(ckpts, [false, true, true], "every 2nd epoch and the last");
    let log = std::fs::read_to_string(d.join("metrics.jsonl")).unwrap();
    let steps: Vec<u64> = log
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v["split"] == "train")
        .map(|v| v["step"].as_u64().unwrap())
        .collect();
    // 3 steps an epoch: every 2nd step and each epoch's last
    assert_eq!(steps, [2, 3, 4, 6, 8, 9]);
}

#[test]
fn lists_from_a_downloaded_layout() {
    let d = dir("lists");
    let touch = |rel: &str| {
        let p = d.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, b"x").unwrap();
    };
    for split in ["TRAIN/A/0000", "TEST/A/0001", "35mm_focallength/scene_forwards/fast"] {
        for side in ["left", "right"] {
            touch(&format!("frames_finalpass/{split}/{side}/0006.png"));
        }
        touch(&format!("disparity/{split}/left/0006.pfm"));
    }
    touch("frames_finalpass/TRAIN/A/0000/left/0007.png"); // no right view: skipped
    for i in 0..6 {
        for sub in ["image_2", "image_3", "disp_occ_0"] {
            touch(&format!("training/{sub}/{i:06}_10.png"));
        }
        touch(&format!("training/image_2/{i:06}_11.png"));
    }
    for sub in ["image_2", "image_3"] {
        touch(&format!("testing/{sub}/000000_10.png"));
    }
    let out = d.join("lists");
    for layout in ["sceneflow", "kitti2015"] {
        ok(&scve(&["lists", "--layout", layout, "--datapath", d.to_str().unwrap(), "--out", out.to_str().unwrap()]));
    }
    let read = |n: &str| std::fs::read_to_string(out.join(n)).unwrap();
    assert_eq!(
        read("sceneflow_finalpass_test.txt"),
        "frames_finalpass/TEST/A/0001/left/0006.png frames_finalpass/TEST/A/0001/right/0006.png disparity/TEST/A/0001/left/0006.pfm\n"
    );
    assert_eq!(read("sceneflow_finalpass_train.txt").lines().count(), 2);
    assert_eq!(read("kitti15_train.txt").lines().count(), 4);
    assert_eq!(read("kitti15_val.txt").lines().count(), 2);
    assert_eq!(read("kitti15_test.txt"), "testing/image_2/000000_10.png testing/image_3/000000_10.png\n");
    // the lists read back as datasets
    let entries = trainer::data::dataset::read_list(&out.join("kitti15_val.txt"), &d).unwrap();
    assert_eq!(entries[0].disp.as_deref(), Some(d.join("training/disp_occ_0/000000_10.png").as_path()));
}

/// Curves come from the log (one loss point per logged training row, one EPE point per
/// validation); `scve plot` overlays runs; the colour bar sits beside an untouched image.
#[test]
fn plots_follow_the_log_and_overlay_runs() {
    let d = dir("plots");
    let run = |name: &str, seed: &str| {
        let out = d.join(name);
        tiny_train(
            &out,
            &[
                "--synthetic_train",
                "6",
                "--synthetic_test",
                "1",
                "--epochs",
                "2",
                "--batch_size",
                "2",
                "--summary_freq",
                "2",
                "--seed",
                seed,
            ],
        );
        out
    };
    let (a, b) = (run("a", "1"), run("b", "2"));
    let log = std::fs::read_to_string(a.join("metrics.jsonl")).unwrap();
    let rows = |split: &str| log.lines().filter(|l| l.contains(&format!("\"split\":\"{split}\""))).count();
    let c = scve::plot::RunCurves::from_log(&a.join("metrics.jsonl"), "a").unwrap();
    assert_eq!((c.loss.len(), c.val_epe.len(), c.train_epe.len()), (rows("train"), rows("val"), 2));
    // every term, the learning rate and bad-3 are read too
    assert_eq!((c.lr.len(), c.val_bad3.len(), c.train_bad3.len()), (rows("train"), rows("val"), 2));
    let terms: Vec<&str> = c.terms.iter().map(|t| t.0.as_str()).collect();
    assert_eq!(terms, ["ce", "nll", "recon", "regression", "smoothness"]);
    assert!(c.terms.iter().all(|t| t.1.len() == rows("train")));
    assert!(c.lr.iter().all(|p| p.1 == 1e-3), "{:?}", c.lr);
    // 3 steps an epoch, x in epochs: steps 2, 3, 4, 6
    let xs: Vec<f64> = c.loss.iter().map(|p| p.0).collect();
    assert_eq!(xs, [2.0 / 3.0, 1.0, 4.0 / 3.0, 2.0]);
    assert!(a.join("plots/curves.png").is_file() && a.join("plots/epoch_001/pair_000.png").is_file());

    let png = d.join("both.png");
    ok(&scve(&["plot", a.to_str().unwrap(), b.to_str().unwrap(), "-o", png.to_str().unwrap()]));
    let img = read_rgb(&png).unwrap();
    assert_eq!(img.dim(), (3, 840, 1100));
    assert!(img.iter().any(|&v| v < 0.5), "something is drawn");
    let e = scve(&["plot", d.to_str().unwrap(), "-o", png.to_str().unwrap()]);
    assert!(!e.status.success() && stderr(&e).contains("no metrics.jsonl"), "{}", stderr(&e));

    let small = autograd::ndarray::Array3::from_shape_fn((3, 20, 30), |(c, y, x)| ((c + y + x) % 7) as f32 / 7.0);
    let barred = scve::plot::with_colour_bar(
        &small,
        scve::plot::Bar::Disparity { min: 0.0, max: 48.0, map: scve::colormap::Colormap::Kitti },
    )
    .unwrap();
    assert_eq!(barred.dim(), (3, 200, 160));
    assert_eq!(barred.slice(autograd::ndarray::s![.., ..20, ..30]), small);
}

/// `RAYON_NUM_THREADS` is read when `--threads` is absent (a bad value is an error naming
/// it; `--threads` overrides it).
#[test]
fn rayon_num_threads_is_honoured() {
    let run = |env: &str, args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_scve")).env("RAYON_NUM_THREADS", env).args(args).output().unwrap()
    };
    let info = ["info", "--model", "gwcnet-gc", "--preset", "tiny", "--maxdisp", "16", "--size", "32x64"];
    let bad = run("many", &info);
    assert!(!bad.status.success() && stderr(&bad).contains("RAYON_NUM_THREADS"), "{}", stderr(&bad));
    ok(&run("1", &info));
    let mut with_flag = vec!["--threads", "2"];
    with_flag.extend(info);
    ok(&run("many", &with_flag));
}

/// `convert --to torch`: our checkpoint as `torch.save` would write it, read back by the
/// PyTorch reader as the same tensors: the training scripts' container (`epoch`, `model`
/// with `module.` keys) and the bare state dict; misuse named. (Loading the files into the
/// published networks with PyTorch itself, strictly, is in docs/networks.md.)
#[test]
fn convert_to_torch_writes_what_the_reader_reads_back() {
    let d = dir("to-torch");
    tiny_train(
        &d.join("run"),
        &["--synthetic_train", "4", "--synthetic_test", "1", "--epochs", "1", "--batch_size", "2"],
    );
    let ckpt = d.join("run/checkpoint_000001.safetensors");
    let ours = autograd::TensorFile::read(&ckpt).unwrap();
    let model = trainer::checkpoint::model_tensors(&ours);
    let (ckpt_s, ct, pth) = (ckpt.to_str().unwrap(), d.join("back.ckpt"), d.join("back.pth"));
    let text = ok(&scve(&["convert", "--to", "torch", ckpt_s, ct.to_str().unwrap()]));
    assert!(text.contains("module.") && text.contains("epoch 1"), "{text}");
    ok(&scve(&["convert", "--to", "torch", "--bare", ckpt_s, pth.to_str().unwrap()]));
    let back = trainer::torch::TorchCheckpoint::read(&ct).unwrap();
    assert_eq!(back.format, "zip");
    assert_eq!(back.root.get("epoch"), Some(&trainer::torch::pickle::Value::Int(1)));
    let sd = back.state_dict(None).unwrap();
    assert!(sd.keys().all(|k| k.starts_with("module.")) && sd.len() == model.len());
    assert_eq!(trainer::torch::strip_prefix(sd, "module."), model);
    let bare = trainer::torch::TorchCheckpoint::read(&pth).unwrap().state_dict(None).unwrap();
    assert_eq!(bare, model, "the bare state dict: the same tensors under their own names");
    // and back into ours: the same network, equal weights
    let again = d.join("again.safetensors");
    ok(&scve(&["convert", ct.to_str().unwrap(), again.to_str().unwrap(), "--model", "scve", "--maxdisp", "16"]));
    assert_eq!(trainer::checkpoint::model_tensors(&autograd::TensorFile::read(&again).unwrap()), model);
    // misuse: a PyTorch file is not ours, the metadata is not overridden, --bare needs --to torch
    let e = scve(&["convert", "--to", "torch", ct.to_str().unwrap(), d.join("x.pth").to_str().unwrap()]);
    assert!(!e.status.success() && stderr(&e).contains("back.ckpt"), "{}", stderr(&e));
    let e = scve(&["convert", "--to", "torch", ckpt_s, d.join("x.pth").to_str().unwrap(), "--model", "scve"]);
    assert!(!e.status.success() && stderr(&e).contains("--model"), "{}", stderr(&e));
    let e = scve(&[
        "convert",
        "--bare",
        ct.to_str().unwrap(),
        d.join("x.safetensors").to_str().unwrap(),
        "--model",
        "scve",
    ]);
    assert!(!e.status.success() && stderr(&e).contains("--bare"), "{}", stderr(&e));
    assert!(!d.join("x.pth").exists() && !d.join("x.safetensors").exists(), "nothing written");
}
