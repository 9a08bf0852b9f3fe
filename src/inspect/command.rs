//! The `scve inspect` command: load the models, pick the pixel, write the chart and the
//! numbers.

use std::path::PathBuf;

use models::Kind;
use trainer::data::image_io::read_rgb;

use crate::inspect;

/// What to inspect: the models (checkpoint, model and maxdisp overrides for PyTorch's),
/// the views, the ground truth, the pixel (default with a ground truth: the first model's
/// worst on a discontinuity), the square cell size when no model has superpixels, and
/// where to write the chart (PNG) and the numbers (JSON).
pub struct Request {
    pub models: Vec<(PathBuf, Option<Kind>, Option<usize>)>,
    pub left: PathBuf,
    pub right: PathBuf,
    pub gt: Option<PathBuf>,
    pub pixel: Option<(usize, usize)>,
    pub cell: usize,
    pub out: PathBuf,
    pub json: Option<PathBuf>,
}

/// The legend's name of each checkpoint: the run, not the file. A training run's
/// `DIR/checkpoint_000008.safetensors` reads `DIR, epoch 8`; another file its stem. Names
/// that still coincide are replaced by the whole paths.
pub fn run_labels(paths: &[PathBuf]) -> Vec<String> {
    let label = |p: &PathBuf| {
        let stem = p.file_stem().map_or_else(String::new, |s| s.to_string_lossy().to_string());
        let run = p.parent().and_then(|d| d.file_name()).map(|d| d.to_string_lossy().to_string());
        match (stem.strip_prefix("checkpoint_").and_then(|n| n.parse::<usize>().ok()), run) {
            (Some(epoch), Some(run)) => format!("{run}, epoch {epoch}"),
            _ => stem,
        }
    };
    let labels: Vec<String> = paths.iter().map(label).collect();
    let unique = labels.iter().enumerate().all(|(i, l)| !labels[..i].contains(l));
    if unique {
        labels
    } else {
        paths.iter().map(|p| p.display().to_string()).collect()
    }
}

/// Runs the inspection of `req`, saying what it picked and wrote.
pub fn run(req: &Request) -> Result<(), String> {
    let (l, r) = (read_rgb(&req.left).map_err(|e| e.to_string())?, read_rgb(&req.right).map_err(|e| e.to_string())?);
    if l.dim() != r.dim() {
        return Err(format!("{} is {:?} but {} is {:?}", req.left.display(), l.dim(), req.right.display(), r.dim()));
    }
    let (h, w) = (l.dim().1, l.dim().2);
    let mut views = Vec::new();
    for (path, model, maxdisp) in &req.models {
        let (net, mut store, meta) = trainer::checkpoint::load_network(path, *model, *maxdisp)?;
        let cell = trainer::step::default_head(meta.model, meta.maxdisp).cell;
        views.push(inspect::view(&net, &mut store, path, meta.maxdisp, &l, &r, cell)?);
    }
    let gt = match &req.gt {
        Some(p) => {
            let d = trainer::data::pfm::read_pfm(p).map_err(|e| e.to_string())?;
            if d.dim() != (1, h, w) {
                return Err(format!("{}: {:?}, but the views are {h}x{w}", p.display(), d.dim()));
            }
            Some(d.index_axis(autograd::ndarray::Axis(0), 0).mapv(|v| if v.is_finite() && v > 0.0 { v } else { 0.0 }))
        }
        None => None,
    };
    let pixel = match (req.pixel, &gt) {
        (Some((x, y)), _) => {
            if x >= w || y >= h {
                return Err(format!("--pixel {x},{y}: outside the {w}x{h} views"));
            }
            (x, y)
        }
        (None, Some(g)) => {
            let p = inspect::worst_edge_pixel(&views[0].disp, g, views[0].maxdisp)
                .ok_or("no valid ground-truth pixel lies on a discontinuity; pass --pixel X,Y")?;
            println!(
                "picked pixel {},{}: the largest error of the first model on a ground-truth discontinuity",
                p.0, p.1
            );
            p
        }
        (None, None) => return Err("give --pixel X,Y, or --gt to pick the worst pixel on a discontinuity".into()),
    };
    let (labels, from) = match views.iter().find_map(|v| v.labels.clone().map(|l| (l, v.weights.display().to_string())))
    {
        Some((l, from)) => (l, format!("superpixels of {from}")),
        None => (inspect::square_labels(h, w, req.cell), format!("square cells of {} px", req.cell)),
    };
    let label = labels[[pixel.1, pixel.0]];
    let valid = gt.as_ref().map(|g| g.mapv(|v| v > 0.0));
    let true_d = gt.as_ref().map(|g| f64::from(g[[pixel.1, pixel.0]])).filter(|v| *v > 0.0);
    let mut curves = Vec::new();
    let mut targets = Vec::new();
    let mut models_json = Vec::new();
    let names = run_labels(&views.iter().map(|v| v.weights.clone()).collect::<Vec<_>>());
    for (v, name) in views.iter().zip(names) {
        let prob: Vec<f64> = (0..v.prob.dim().0).map(|d| v.prob[[d, pixel.1, pixel.0]]).collect();
        let sp = inspect::superpixel_prob(&v.prob, &labels, label, valid.as_ref());
        let target = match (true_d, &v.conf) {
            (Some(d), Some(c)) => Some(inspect::laplace_target(d, c[[pixel.1, pixel.0]], v.maxdisp)),
            _ => None,
        };
        models_json.push(serde_json::json!({
            "label": name,
            "weights": v.weights.display().to_string(),
            "disp": v.disp[[pixel.1, pixel.0]],
            "prob": prob,
            "superpixel_prob": sp,
            "laplace_target": target,
        }));
        if let Some(t) = target {
            targets.push((name.clone(), t));
        }
        curves.push((name, prob, sp));
    }
    println!("labels from {from}; pixel {},{} in superpixel {label}", pixel.0, pixel.1);
    let img = inspect::chart(&l, &labels, pixel, &curves, true_d, &targets)?;
    trainer::data::image_io::write_rgb(&req.out, &img).map_err(|e| e.to_string())?;
    println!("wrote {}", req.out.display());
    if let Some(p) = &req.json {
        let v = serde_json::json!({"pixel": [pixel.0, pixel.1], "superpixel": label, "gt": true_d, "labels_from": from,
            "models": models_json});
        autograd::io::write_atomic(p, serde_json::to_string_pretty(&v).expect("serialisable").as_bytes())
            .map_err(|e| e.to_string())?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn legends_name_the_run_and_epoch() {
        let p = |s: &str| PathBuf::from(s);
        assert_eq!(
            run_labels(&[
                p("runs/scve-small/checkpoint_000008.safetensors"),
                p("runs/gwc/checkpoint_000001.safetensors")
            ]),
            ["scve-small, epoch 8", "gwc, epoch 1"]
        );
        assert_eq!(run_labels(&[p("weights/scve-pretrain.safetensors")]), ["scve-pretrain"]);
        // the same run and epoch in two places: the paths tell them apart
        assert_eq!(
            run_labels(&[p("a/run/checkpoint_000002.safetensors"), p("b/run/checkpoint_000002.safetensors")]),
            ["a/run/checkpoint_000002.safetensors", "b/run/checkpoint_000002.safetensors"]
        );
    }
}
