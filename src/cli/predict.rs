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
    /// the shipped pretrained model (built into the binary).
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

/// The outputs of `infer` and `predict`, the same in both (see [`crate::outputs`]).
#[derive(Args)]
pub struct OutputArgs {
    /// Where the disparity goes. One pair: a file, by its extension: .png (a colour map
    /// with a colour bar in px, auto-ranged to the prediction), .pfm or .npy (the raw
    /// disparity in px). A set of pairs, or a name without an extension: a folder with one
    /// sub-folder per --format (disp_0/, pfm/, color/, npy/).
    #[arg(short, long, value_name = "OUT")]
    out: PathBuf,
    /// The formats of a folder of outputs, comma-separated: kitti (uint16 PNG, d x 256),
    /// pfm, color, npy [default: kitti,pfm,color].
    #[arg(long, value_delimiter = ',')]
    format: Option<Vec<crate::outputs::Format>>,
    /// With one -o OUT.png: KITTI's uint16 PNG (d x 256) instead of a colour map.
    #[arg(long)]
    kitti: bool,
    /// The colour map of .png and color outputs: turbo, inferno or kitti (the KITTI
    /// devkit's).
    #[arg(long, default_value = "turbo")]
    colormap: crate::colormap::Colormap,
    /// The colour scale in px, MIN:MAX (default: each prediction's 1st to 99th percentile).
    #[arg(long, value_parser = crate::outputs::parse_range, value_name = "MIN:MAX")]
    range: Option<(f32, f32)>,
    /// The head's confidence of the final stage (scve and the -th networks). One pair: by
    /// extension, .png (a colour map stretched to its 1st-99th percentile, with a bar, in
    /// --colormap) or .pfm (the raw values in [0, 1]); a set: a folder of PNGs.
    #[arg(long, value_name = "OUT")]
    confidence: Option<PathBuf>,
    /// The superpixel boundaries of the network's Q over the left view (scve and the -th
    /// networks). One pair: a .png; a set: a folder of PNGs.
    #[arg(long, value_name = "OUT")]
    superpixels: Option<PathBuf>,
    /// Focal length in pixels of the views as given: with --baseline, also writes depth
    /// (f B / d, PFM; 0 where there is no disparity) and a coloured point cloud (binary
    /// PLY): OUT.depth.pfm and OUT.ply beside one file, depth/ and ply/ in a folder.
    #[arg(long, value_name = "PX")]
    focal: Option<f32>,
    /// Distance between the two cameras (metres: depth in metres), with --focal.
    #[arg(long, value_name = "M")]
    baseline: Option<f32>,
    /// Run the network at this size, HxW (as every size in scve): the views are resized
    /// (bilinear) and the results brought back to the views' size, disparities scaled by
    /// the ratio of the widths.
    #[arg(long, value_parser = parse_run_size, value_name = "HxW")]
    size: Option<(usize, usize)>,
}

/// `--size HxW`, both positive.
fn parse_run_size(s: &str) -> Result<(usize, usize), String> {
    let (h, w) = parse_size(s)?;
    if h == 0 || w == 0 {
        return Err(format!("'{s}': both sides must be at least 1 px"));
    }
    Ok((h, w))
}

impl OutputArgs {
    fn request(&self, pfm: Option<PathBuf>) -> Result<crate::outputs::Request, String> {
        Ok(crate::outputs::Request {
            out: self.out.clone(),
            formats: self.format.clone(),
            kitti: self.kitti,
            picture: crate::outputs::Picture { map: self.colormap, range: self.range },
            confidence: self.confidence.clone(),
            superpixels: self.superpixels.clone(),
            camera: crate::depth::Camera::from_flags(self.focal, self.baseline)?,
            pfm,
        })
    }
}

#[derive(Args)]
pub struct InferArgs {
    /// The checkpoint: ours, or a PyTorch .ckpt/.tar (then --model and --maxdisp). Default:
    /// the shipped pretrained model.
    #[arg(long, visible_alias = "loadckpt")]
    weights: Option<PathBuf>,
    /// Left view (PNG, JPEG, WebP or BMP), a folder of them, or a quoted glob pattern
    /// ('scenes/*/im0.png').
    left: PathBuf,
    /// Right view; for a folder, a folder holding the same file names; for a pattern, a
    /// pattern matching as many views (paired in sorted order).
    right: PathBuf,
    #[command(flatten)]
    outputs: OutputArgs,
    /// Also the raw disparity as PFM (one pair).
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
    /// the shipped pretrained model.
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
    #[command(flatten)]
    outputs: OutputArgs,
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
pub(crate) fn weights_or_shipped(weights: &Option<PathBuf>) -> Result<PathBuf, String> {
    if let Some(w) = weights {
        return Ok(w.clone());
    }
    let p = crate::shipped::weights()?;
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

/// Runs a checkpoint over `entries` and writes what `outputs` asks for, with one progress
/// bar: the common body of `infer` and `predict`.
fn run_pairs(
    command: &str,
    weights: &Option<PathBuf>,
    (model, maxdisp): (Option<models::Kind>, Option<usize>),
    (entries, root): (&[trainer::data::dataset::Entry], &std::path::Path),
    outputs: &crate::outputs::Outputs,
    size: Option<(usize, usize)>,
    quiet: bool,
) -> Result<(), String> {
    let weights = weights_or_shipped(weights)?;
    let (net, mut store, meta) = trainer::checkpoint::load_network(&weights, model, maxdisp)?;
    // what the network cannot give is an error before any work
    if outputs.wants_labels() && !meta.model.has_superpixels() {
        return Err(format!("--superpixels: {} has no superpixel branch (scve and the -th networks do)", meta.model));
    }
    if outputs.wants_confidence() && net.head().is_none() {
        return Err(format!("--confidence: {} has no confidence head (scve and the -th networks do)", meta.model));
    }
    let cell =
        if meta.model.has_superpixels() { trainer::step::default_head(meta.model, meta.maxdisp).cell } else { 0 };
    let mut m = crate::predict::Model { net: &net, store: &mut store, weights: &weights, maxdisp: meta.maxdisp, cell };
    let names = crate::predict::output_names(entries, root);
    let bar = crate::progress::bar(entries.len(), command, quiet);
    let t = std::time::Instant::now();
    let all = crate::predict::run(&mut m, entries, &names, outputs, size, |_, p| {
        if entries.len() > 1 {
            crate::progress::say(
                &bar,
                format!("{:<40} {}x{}  {:>8.1} ms", p.name, p.size.0, p.size.1, p.seconds * 1e3),
            );
        }
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    let at = size.map_or(String::new(), |(h, w)| format!(", run at {h}x{w}"));
    let to = match &outputs.target {
        crate::outputs::Target::File { path, .. } => path.display().to_string(),
        crate::outputs::Target::Folder { dir, .. } => format!("{}/", dir.display()),
    };
    if let [p] = all.as_slice() {
        println!(
            "{} ({}x{}, {} maxdisp {}{at}) in {:.1} ms -> {to}",
            entries[0].left.display(),
            p.size.0,
            p.size.1,
            meta.model,
            meta.maxdisp,
            p.seconds * 1e3
        );
    } else {
        let mean = all.iter().map(|p| p.seconds).sum::<f64>() / all.len().max(1) as f64;
        println!(
            "{} pairs ({} maxdisp {}{at}) in {:.1} s, {:.1} ms per pair -> {to}",
            all.len(),
            meta.model,
            meta.maxdisp,
            t.elapsed().as_secs_f64(),
            mean * 1e3,
        );
    }
    Ok(())
}

pub fn run_infer(a: InferArgs, quiet: bool) -> Result<(), String> {
    let pairs = crate::pairs::expand(&a.left, &a.right)?;
    let outputs = a.outputs.request(a.pfm)?.plan(pairs.single, pairs.entries.len())?;
    run_pairs("infer", &a.weights, (a.model, a.maxdisp), (&pairs.entries, &pairs.root), &outputs, a.outputs.size, quiet)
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
    let (entries, root, single) = match (&a.testlist, a.pair.as_slice()) {
        (Some(list), []) => {
            let root = a.datapath.clone().unwrap_or_default();
            (read_list(list, &root).map_err(|e| e.to_string())?, root, false)
        }
        (None, [l, r]) => {
            if a.datapath.is_some() {
                return Err("--datapath: the folder of a --testlist's paths; LEFT RIGHT are paths themselves".into());
            }
            (vec![Entry { left: l.clone(), right: r.clone(), disp: None }], PathBuf::new(), true)
        }
        _ => return Err("give --testlist (with --datapath) or the two views LEFT RIGHT".into()),
    };
    let outputs = a.outputs.request(None)?.plan(single, entries.len())?;
    run_pairs("predict", &a.weights, (a.model, a.maxdisp), (&entries, &root), &outputs, a.outputs.size, quiet)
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
