//! The gradient statistics of runs trained with `--grad-stats N` (`split: "grad"` rows of
//! their `metrics.jsonl`, see `train/grad_stats.rs`), drawn by `scve plot` beside the
//! curves: one panel per statistic (norm on a log scale, cosine with the regression term's
//! gradient, sign disagreement), a line per run and term, over all shared parameters.

use std::path::Path;

use autograd::ndarray::Array3;
use plotters::prelude::*;

use crate::plot::{legend, render, FAMILY};

/// One line: a run's term, `(epoch, norm, cos, disagree)` per statistics step.
#[derive(Clone, Debug, PartialEq)]
pub struct GradSeries {
    pub name: String,
    pub points: Vec<(f64, f64, f64, f64)>,
}

/// The series of one run's log (group "all"), a line per term in the log's order; empty
/// for a run without statistics.
pub fn from_log(log: &Path, run: &str) -> Result<Vec<GradSeries>, String> {
    let text = std::fs::read_to_string(log).map_err(|e| format!("{}: {e}", log.display()))?;
    let rows: Vec<serde_json::Value> = text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect();
    // steps per epoch, as for the loss curve: the last training step logged in epoch 1
    let per_epoch = rows
        .iter()
        .filter(|v| v["split"] == "train" && v["epoch"].as_u64() == Some(1))
        .filter_map(|v| v["step"].as_f64())
        .fold(0.0, f64::max)
        .max(1.0);
    let mut out: Vec<GradSeries> = Vec::new();
    for v in rows.iter().filter(|v| v["split"] == "grad" && v["group"] == "all") {
        let (Some(term), Some(step)) = (v["term"].as_str(), v["step"].as_f64()) else { continue };
        let p = (
            step / per_epoch,
            v["norm"].as_f64().unwrap_or(f64::NAN),
            v["cos"].as_f64().unwrap_or(f64::NAN),
            v["disagree"].as_f64().unwrap_or(f64::NAN),
        );
        let name = format!("{run} {term}");
        match out.iter_mut().find(|s| s.name == name) {
            Some(s) => s.points.push(p),
            None => out.push(GradSeries { name, points: vec![p] }),
        }
    }
    Ok(out)
}

/// The three panels side by side.
pub fn chart(series: &[GradSeries]) -> Result<Array3<f32>, String> {
    let err = |e: String| e;
    render(1500, 430, |root| {
        root.fill(&WHITE).map_err(|e| format!("plot: {e}"))?;
        let panels = root.split_evenly((1, 3));
        let x1 = series.iter().flat_map(|s| s.points.iter().map(|p| p.0)).fold(0.0, f64::max).max(1e-3);
        let stat: [(&str, &str, fn(&(f64, f64, f64, f64)) -> f64); 3] = [
            ("gradient norm (log10)", "log10 ||g_term||", |p| p.1.max(1e-30).log10()),
            ("cosine with the regression gradient", "cos", |p| p.2),
            ("sign disagreement with regression", "fraction of elements", |p| p.3),
        ];
        for (panel, (title, ydesc, f)) in panels.iter().zip(stat) {
            let vals: Vec<f64> = series.iter().flat_map(|s| s.points.iter().map(f)).filter(|v| v.is_finite()).collect();
            let (lo, hi) = vals.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, &v| (a.0.min(v), a.1.max(v)));
            let (lo, hi) = if lo.is_finite() {
                (lo - 0.05 * (hi - lo).max(0.1), hi + 0.05 * (hi - lo).max(0.1))
            } else {
                (0.0, 1.0)
            };
            let mut c = ChartBuilder::on(panel)
                .caption(title, (FAMILY, 18))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..x1, lo..hi)
                .map_err(|e| format!("plot: {e}"))?;
            c.configure_mesh()
                .x_desc("epoch")
                .y_desc(ydesc)
                .label_style((FAMILY, 13))
                .axis_desc_style((FAMILY, 15))
                .draw()
                .map_err(|e| format!("plot: {e}"))?;
            for (i, s) in series.iter().enumerate() {
                let col = Palette99::pick(i).to_rgba();
                c.draw_series(LineSeries::new(s.points.iter().map(|p| (p.0, f(p))), col.stroke_width(2)))
                    .map_err(|e| format!("plot: {e}"))?
                    .label(s.name.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
            }
            legend(&mut c, 12).map_err(err)?;
        }
        Ok(())
    })
}
