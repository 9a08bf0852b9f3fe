//! The commands that run a checkpoint on pictures: `eval` (metrics over a dataset),
//! `infer` (one pair), `predict` (a list, in submission formats) and `inspect` (one pixel's
//! distributions).

use std::path::PathBuf;

use clap::Args;
use trainer::eval::{EvalData, Report};

use super::parse_size;

#[derive(Args)]
pub struct EvalArgs {
    /// The checkpoint: ours, or a PyTorch .ckpt/.tar (then --model and --maxdisp). Default:
    /// the shipped pretrained model (weights/scve-pretrain.safetensors).
    #[arg(long, visible_alias = "loadckpt")]
    weights: Option<PathBuf>,
    /// Dataset: synthetic (the fixed validation split), sceneflow, kitti, middlebury.
    #[arg(long, default_value = "synthetic")]
    dataset: String,
    /// Folder the list's paths are relative to.
    #[arg(long)]
    datapath: Option<PathBuf>,
    /// List file (`left right disp` per line).
    #[arg(long)]
    testlist: Option<PathBuf>,
    /// Synthetic pairs to evaluate (default: the checkpoint's run's --synthetic-test, else
    /// 32, the default run's split).
    #[arg(long)]
    synthetic_test: Option<usize>,
    /// Size of the synthetic pairs, HxW (default: the checkpoint's run's --crop, else
    /// 64x128).
    #[arg(long, value_parser = parse_size)]
    size: Option<(usize, usize)>,
    /// Style of the synthetic pairs, natural or classic (default: the checkpoint's run's
    /// --synth-style, else natural).
    #[arg(long)]
    synth_style: Option<trainer::data::synthetic::Style>,
    /// Override the checkpoint's model.
    #[arg(long)]
    model: Option<models::Kind>,
    /// Override the checkpoint's maxdisp.
    #[arg(long)]
    maxdisp: Option<usize>,
    /// Images per forward pass (consecutive images of one size).
    #[arg(long, alias = "test_batch_size", default_value_t = 1)]
    test_batch_size: usize,
    /// Print one JSON object (means and per-image metrics).
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct InferArgs {
    /// The checkpoint: ours, or a PyTorch .ckpt/.tar (then --model and --maxdisp). Default:
    /// the shipped pretrained model (weights/scve-pretrain.safetensors).
    #[arg(long, visible_alias = "loadckpt")]
    weights: Option<PathBuf>,
    /// Left view (PNG, JPEG, WebP or BMP).
    left: PathBuf,
    /// Right view.
    right: PathBuf,
    /// The output, by its extension: .png (the disparity colour-mapped from 0 to its 99th
    /// percentile, with a colour bar in px) or .pfm (the raw disparity in px).
    #[arg(short, long)]
    out: PathBuf,
    /// The superpixel boundaries of the network's Q over the left view (PNG; scve and the
    /// -th networks).
    #[arg(long, value_name = "OUT.png")]
    superpixels: Option<PathBuf>,
    /// The head's confidence of the final stage, by extension: .png (grey, white =
    /// confident) or .pfm (values in [0, 1]; scve and the -th networks).
    #[arg(long, value_name = "OUT")]
    confidence: Option<PathBuf>,
    /// Also the raw disparity as PFM.
    #[arg(long)]
    pfm: Option<PathBuf>,
    /// Override the checkpoint's model.
    #[arg(long)]
    model: Option<models::Kind>,
    /// Override the checkpoint's maxdisp.
    #[arg(long)]
    maxdisp: Option<usize>,
}

#[derive(Args)]
pub struct PredictArgs {
    /// The checkpoint: ours, or a PyTorch .ckpt/.tar (then --model and --maxdisp). Default:
    /// the shipped pretrained model (weights/scve-pretrain.safetensors).
    #[arg(long, visible_alias = "loadckpt")]
    weights: Option<PathBuf>,
    /// Dataset of the list: sceneflow, kitti, middlebury (only names the layout).
    #[arg(long)]
    dataset: Option<String>,
    /// Folder the list's paths are relative to.
    #[arg(long)]
    datapath: Option<PathBuf>,
    /// List file: `left right` or `left right disp` per line.
    #[arg(long)]
    testlist: Option<PathBuf>,
    /// One pair instead of a list: LEFT RIGHT.
    #[arg(num_args = 2, value_names = ["LEFT", "RIGHT"], conflicts_with = "testlist")]
    pair: Vec<PathBuf>,
    /// Output folder: disp_0/ (kitti), pfm/, color/.
    #[arg(long)]
    out: PathBuf,
    /// Formats to write, comma-separated: kitti, pfm, color.
    #[arg(long, value_delimiter = ',', default_value = "kitti,pfm,color")]
    format: Vec<crate::predict::Format>,
    /// Override the checkpoint's model (required for a PyTorch checkpoint).
    #[arg(long)]
    model: Option<models::Kind>,
    /// Override the checkpoint's maxdisp (required for a PyTorch checkpoint).
    #[arg(long)]
    maxdisp: Option<usize>,
}

#[derive(Args)]
pub struct InspectArgs {
    /// The checkpoint (ours, or PyTorch's with --model and --maxdisp).
    #[arg(long, visible_alias = "loadckpt")]
    weights: PathBuf,
    /// A second checkpoint whose curves are overlaid (e.g. GwcNet against SCVE).
    #[arg(long)]
    compare: Option<PathBuf>,
    /// Left view.
    left: PathBuf,
    /// Right view.
    right: PathBuf,
    /// Ground-truth disparity (PFM): the true value, the Laplace target, valid pixels.
    #[arg(long)]
    gt: Option<PathBuf>,
    /// The pixel X,Y (default, with --gt: the first model's worst pixel on a ground-truth
    /// discontinuity).
    #[arg(long)]
    pixel: Option<String>,
    /// Square cells of this size when no model has a superpixel branch.
    #[arg(long, default_value_t = 16)]
    cell: usize,
    /// The PNG to write.
    #[arg(short, long)]
    out: PathBuf,
    /// Also the numbers as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Override the checkpoint's model (required for a PyTorch checkpoint).
    #[arg(long)]
    model: Option<models::Kind>,
    /// Override the checkpoint's maxdisp (required for a PyTorch checkpoint).
    #[arg(long)]
    maxdisp: Option<usize>,
}

/// `--weights`, else the shipped pretrained model, saying so.
fn weights_or_shipped(weights: &Option<PathBuf>) -> Result<PathBuf, String> {
    if let Some(w) = weights {
        return Ok(w.clone());
    }
    let p = trainer::checkpoint::shipped_weights()?;
    eprintln!(
        "no --weights: using the shipped pretrained model {} (see docs/results.md, \"The pretrained model\")",
        p.display()
    );
    Ok(p)
}

pub fn run_eval(a: EvalArgs, quiet: bool) -> Result<(), String> {
    let weights = weights_or_shipped(&a.weights)?;
    let (net, mut store, meta) = trainer::checkpoint::load_network(&weights, a.model, a.maxdisp)?;
    let dataset = Some(a.dataset.parse().map_err(|e| format!("--dataset: {e}"))?);
    let data = EvalData {
        dataset,
        datapath: a.datapath,
        testlist: a.testlist,
        size: a.size,
        count: a.synthetic_test,
        style: a.synth_style,
    };
    let (ds, split) = data.dataset(&meta)?;
    if let Some(s) = split {
        eprintln!(
            "synthetic validation split: {} pairs of {}x{}, {} style",
            s.count,
            s.size.0,
            s.size.1,
            s.style.name()
        );
    }
    // rows are printed as each image finishes (the table) or collected (--json)
    let bar = crate::progress::bar(ds.len(), "eval", quiet);
    let row = |name: &str, m: &Option<losses::Metrics>| metrics_row(name, 40, m);
    if !a.json {
        crate::progress::say(
            &bar,
            format!("{:<40} {:>8} {:>7} {:>7} {:>7} {:>7} {:>7}", "image", "epe", "bad1", "bad2", "bad3", "d1", "see"),
        );
    }
    let per = trainer::step::evaluate(&net, &mut store, &ds, meta.maxdisp, a.test_batch_size, |_, name, m| {
        if !a.json {
            crate::progress::say(&bar, row(name, m));
        }
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    let report = Report::new(per);
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report.json()).expect("serialisable"));
    } else {
        println!("{}", row("mean", &report.mean));
    }
    Ok(())
}

/// Whether `path` asks for a PFM (`true`) or a PNG (`false`), by its extension; any other
/// is an error naming `flag` and what each of the two holds.
fn pfm_or_png(path: &std::path::Path, flag: &str, png: &str, pfm: &str) -> Result<bool, String> {
    match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
        Some("png") => Ok(false),
        Some("pfm") => Ok(true),
        _ => Err(format!("{flag} {}: the extension names the output: .png ({png}) or .pfm ({pfm})", path.display())),
    }
}

pub fn run_infer(a: InferArgs) -> Result<(), String> {
    use crate::colormap;
    use trainer::data::{image_io, pfm};
    // each output's kind comes from its extension, checked before any work: a picture
    // written under a name that promises another format would mislead whoever opens it
    let as_pfm = pfm_or_png(&a.out, "-o", "colour map", "the raw disparity")?;
    let conf_as_pfm = match &a.confidence {
        Some(p) => pfm_or_png(p, "--confidence", "grey, white = confident", "the raw confidence in [0, 1]")?,
        None => false,
    };
    if let Some(sp) = &a.superpixels {
        if !sp.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")) {
            return Err(format!("--superpixels {}: the boundaries are a picture: give a .png", sp.display()));
        }
    }
    let weights = weights_or_shipped(&a.weights)?;
    let (net, mut store, meta) = trainer::checkpoint::load_network(&weights, a.model, a.maxdisp)?;
    if a.superpixels.is_some() && !meta.model.has_superpixels() {
        return Err(format!("--superpixels: {} has no superpixel branch (scve and the -th networks do)", meta.model));
    }
    let cell =
        if meta.model.has_superpixels() { trainer::step::default_head(meta.model, meta.maxdisp).cell } else { 0 };
    let (l, r) = (
        image_io::read_rgb(&a.left).map_err(|e| e.to_string())?,
        image_io::read_rgb(&a.right).map_err(|e| e.to_string())?,
    );
    let (d, labels, conf) = if a.confidence.is_some() {
        if net.head().is_none() {
            return Err(format!("--confidence: {} has no confidence head (scve and the -th networks do)", meta.model));
        }
        let v = crate::inspect::view_keeping(&net, &mut store, (&weights, meta.maxdisp), (&l, &r), cell, false)?;
        (v.disp, v.labels, v.conf)
    } else {
        let (d, labels) =
            crate::predict::disparity_and_superpixels(&net, &mut store, &l, &r, (&a.left, &a.right), cell)?;
        (d, labels, None)
    };
    if let (Some(path), Some(conf)) = (&a.confidence, conf) {
        let conf = conf.mapv(|v| v as f32);
        if conf_as_pfm {
            pfm::write_pfm(path, &conf.into_dyn()).map_err(|e| e.to_string())?;
        } else {
            image_io::write_rgb(path, &conf.insert_axis(autograd::ndarray::Axis(0))).map_err(|e| e.to_string())?;
        }
    }
    if as_pfm {
        pfm::write_pfm(&a.out, &d.clone().into_dyn()).map_err(|e| e.to_string())?;
    } else {
        // the colours span the prediction itself (its 99th percentile), with a bar in px
        let top = crate::predict::auto_range(&d);
        let img = crate::plot::with_colour_bar(
            &colormap::disparity_colours(&d, top),
            crate::plot::Bar::Disparity { max: top },
        )?;
        image_io::write_rgb(&a.out, &img).map_err(|e| e.to_string())?;
    }
    if let (Some(sp), Some(labels)) = (&a.superpixels, &labels) {
        image_io::write_rgb(sp, &crate::train_plots::boundaries(&l, labels)).map_err(|e| e.to_string())?;
    }
    if let Some(p) = &a.pfm {
        pfm::write_pfm(p, &d.clone().into_dyn()).map_err(|e| e.to_string())?;
    }
    println!(
        "{} ({}x{}, {} maxdisp {}) -> {}",
        a.left.display(),
        d.dim().0,
        d.dim().1,
        meta.model,
        meta.maxdisp,
        a.out.display()
    );
    Ok(())
}

pub fn run_inspect(a: InspectArgs) -> Result<(), String> {
    let pixel = match &a.pixel {
        None => None,
        Some(p) => {
            let bad = || format!("--pixel {p}: expected X,Y (two pixel coordinates)");
            let (x, y) = p.split_once(',').ok_or_else(bad)?;
            Some((x.trim().parse::<usize>().map_err(|_| bad())?, y.trim().parse::<usize>().map_err(|_| bad())?))
        }
    };
    // the overrides describe the first checkpoint only
    let mut models = vec![(a.weights, a.model, a.maxdisp)];
    models.extend(a.compare.map(|c| (c, None, None)));
    crate::inspect::command::run(&crate::inspect::command::Request {
        models,
        left: a.left,
        right: a.right,
        gt: a.gt,
        pixel,
        cell: a.cell,
        out: a.out,
        json: a.json,
    })
}

pub fn run_predict(a: PredictArgs, quiet: bool) -> Result<(), String> {
    use trainer::data::dataset::{read_list, DatasetKind, Entry};
    if let Some(d) = &a.dataset {
        let kind: DatasetKind = d.parse().map_err(|e| format!("--dataset: {e}"))?;
        if kind == DatasetKind::Synthetic {
            return Err("--dataset synthetic has no files to predict; write some with scve synth".into());
        }
    }
    let (entries, root) = match (&a.testlist, a.pair.as_slice()) {
        (Some(list), []) => {
            let root = a.datapath.clone().unwrap_or_default();
            (read_list(list, &root).map_err(|e| e.to_string())?, root)
        }
        (None, [l, r]) => (vec![Entry { left: l.clone(), right: r.clone(), disp: None }], PathBuf::new()),
        _ => return Err("give --testlist (with --datapath) or the two views LEFT RIGHT".into()),
    };
    if a.format.is_empty() {
        return Err("--format names no output (kitti, pfm, color)".into());
    }
    let weights = weights_or_shipped(&a.weights)?;
    let (net, mut store, meta) = trainer::checkpoint::load_network(&weights, a.model, a.maxdisp)?;
    let names = crate::predict::output_names(&entries, &root);
    let bar = crate::progress::bar(entries.len(), "predict", quiet);
    let t = std::time::Instant::now();
    let all = crate::predict::run(&net, &mut store, meta.maxdisp, &entries, &names, &a.out, &a.format, |_, p| {
        crate::progress::say(&bar, format!("{:<40} {}x{}  {:>8.1} ms", p.name, p.size.0, p.size.1, p.seconds * 1e3));
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    let mean = all.iter().map(|p| p.seconds).sum::<f64>() / all.len().max(1) as f64;
    println!(
        "{} pairs ({} maxdisp {}) in {:.1} s, {:.1} ms per pair -> {}",
        all.len(),
        meta.model,
        meta.maxdisp,
        t.elapsed().as_secs_f64(),
        mean * 1e3,
        a.out.display()
    );
    Ok(())
}

/// One table row: a label padded to `width`, then EPE, bad-1/2/3, D1 and SEE.
pub fn metrics_row(label: &str, width: usize, m: &Option<losses::Metrics>) -> String {
    match m {
        Some(m) => format!(
            "{label:<width$}  {:>8.3} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7}",
            m.epe,
            m.bad1,
            m.bad2,
            m.bad3,
            m.d1,
            m.see.map_or("-".into(), |v| format!("{v:.3}"))
        ),
        None => format!("{label:<width$}  (no valid pixel)"),
    }
}
