//! Charts with `plotters` and the DejaVu Sans font shipped in `assets/fonts` (Bitstream
//! Vera licence, beside it): the training curves of one run or several (`scve plot`), and
//! disparity and error images with their colour bars.
//!
//! Curves are read from `metrics.jsonl` itself, so a plot always matches the log, also
//! after kills and resumes. The loss is drawn on a log scale against epochs (a step at
//! `step / steps per epoch`), the EPE in px against epochs (validation solid with markers,
//! training mean per epoch dashed), every series named in the legend.

use std::path::Path;
use std::sync::Once;

use autograd::ndarray::Array3;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::colormap::{Colormap, ERROR_BINS};

const FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");
/// The font family the charts use (DejaVu Sans, registered on first use).
pub const FAMILY: &str = "sans-serif";

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // the font is a constant of this crate; a failure here is a broken build
        if plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_err() {
            panic!("assets/fonts/DejaVuSans.ttf is not a readable font");
        }
    });
}

/// One run's curves, in epochs.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunCurves {
    /// The legend name.
    pub name: String,
    /// (epoch, training loss) per logged step.
    pub loss: Vec<(f64, f64)>,
    /// (epoch, validation EPE).
    pub val_epe: Vec<(f64, f64)>,
    /// (epoch, mean training EPE over the epoch's logged steps).
    pub train_epe: Vec<(f64, f64)>,
    /// Every loss term's (epoch, value before its weight) per logged step, by term name.
    pub terms: Vec<(String, Vec<(f64, f64)>)>,
    /// (epoch, learning rate) per logged step.
    pub lr: Vec<(f64, f64)>,
    /// (epoch, validation bad-3 in %).
    pub val_bad3: Vec<(f64, f64)>,
    /// (epoch, mean training bad-3 over the epoch's logged steps).
    pub train_bad3: Vec<(f64, f64)>,
}

impl RunCurves {
    /// The curves of a run folder's `metrics.jsonl` (a missing or partly torn log gives
    /// what it holds); an error names a file that cannot be read.
    pub fn from_log(log: &Path, name: &str) -> Result<RunCurves, String> {
        let text = match std::fs::read(log) {
            Ok(b) => String::from_utf8_lossy(&b).to_string(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(format!("{}: {e}", log.display())),
        };
        let rows: Vec<serde_json::Value> = text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect();
        let train: Vec<&serde_json::Value> = rows.iter().filter(|v| v["split"] == "train").collect();
        // steps per epoch: the last step logged in epoch 1 (each epoch's last step is logged)
        let per_epoch = train
            .iter()
            .filter(|v| v["epoch"].as_u64() == Some(1))
            .filter_map(|v| v["step"].as_f64())
            .fold(0.0, f64::max)
            .max(1.0);
        let mut c = RunCurves { name: name.to_string(), ..Default::default() };
        // per-epoch means of the training rows' metrics
        let mean_by_epoch = |key: &str| -> Vec<(f64, f64)> {
            let mut by: std::collections::BTreeMap<u64, (f64, usize)> = Default::default();
            for v in &train {
                if let (Some(e), Some(x)) = (v["epoch"].as_u64(), v[key].as_f64()) {
                    let slot = by.entry(e).or_default();
                    *slot = (slot.0 + x, slot.1 + 1);
                }
            }
            by.into_iter().map(|(e, (s, n))| (e as f64, s / n as f64)).collect()
        };
        let mut terms: std::collections::BTreeMap<String, Vec<(f64, f64)>> = Default::default();
        for v in &train {
            let at = v["step"].as_f64().unwrap_or(0.0) / per_epoch;
            if let Some(l) = v["loss"].as_f64() {
                c.loss.push((at, l));
            }
            if let Some(lr) = v["lr"].as_f64() {
                c.lr.push((at, lr));
            }
            for (k, x) in v.as_object().into_iter().flatten() {
                if let (Some(term), Some(x)) = (k.strip_prefix("loss_"), x.as_f64()) {
                    terms.entry(term.to_string()).or_default().push((at, x));
                }
            }
        }
        c.terms = terms.into_iter().collect();
        c.train_epe = mean_by_epoch("epe");
        c.train_bad3 = mean_by_epoch("bad3");
        let val = |key: &str| -> Vec<(f64, f64)> {
            rows.iter()
                .filter(|v| v["split"] == "val")
                .filter_map(|v| Some((v["epoch"].as_f64()?, v[key].as_f64()?)))
                .collect()
        };
        c.val_epe = val("epe");
        c.val_bad3 = val("bad3");
        Ok(c)
    }
}

/// Renders `draw` on a white `w x h` canvas; returns `[3, H, W]` in [0, 1].
pub fn render(
    w: usize,
    h: usize,
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), String>,
) -> Result<Array3<f32>, String> {
    register_font();
    let mut buf = vec![255u8; w * h * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w as u32, h as u32)).into_drawing_area();
        draw(&root)?;
        root.present().map_err(|e| format!("plot: {e}"))?;
    }
    Ok(Array3::from_shape_fn((3, h, w), |(c, y, x)| buf[(y * w + x) * 3 + c] as f32 / 255.0))
}

fn err(e: impl std::fmt::Display) -> String {
    format!("plot: {e}")
}

/// The series legend of `chart`, top right, at font size `size`.
pub fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    size: u32,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FAMILY, size))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(err)
}

/// Range of `vals` padded by 5% (and never empty).
fn span(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) =
        vals.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |a, v| (a.0.min(v), a.1.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = 0.05 * (hi - lo).max(1e-9);
    (lo - pad, hi + pad)
}

/// The largest EPE the axis shows, and how many values lie above it: all of them, unless
/// some exceed 5 times the median (an untrained PCW-Net's refinement validates thousands
/// of px off, which would flatten every other point onto the axis); those stay off it.
fn epe_top(v: &[f64]) -> (f64, usize) {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return (f64::INFINITY, 0);
    }
    s.sort_by(f64::total_cmp);
    let bound = 5.0 * s[s.len() / 2];
    let top = s.iter().copied().filter(|x| *x <= bound).fold(f64::NEG_INFINITY, f64::max);
    (top, s.iter().filter(|x| **x > top).count())
}

/// Round ticks of a log axis over `[10^lo, 10^hi]`: 1, 2 and 5 times the powers of ten
/// inside it; only the powers of ten where those would be more than 8, and 1-9 times them
/// where those would be fewer than 3 (a span under a factor of 5).
pub fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let inside = |mults: &[f64]| -> Vec<f64> {
        let mut out = Vec::new();
        for k in (lo.floor() as i32 - 1)..=(hi.ceil() as i32 + 1) {
            for m in mults {
                let v = m * 10f64.powi(k);
                if v.log10() >= lo && v.log10() <= hi {
                    out.push(v);
                }
            }
        }
        out
    };
    let ticks = inside(&[1.0, 2.0, 5.0]);
    if ticks.len() > 8 {
        inside(&[1.0])
    } else if ticks.len() < 3 {
        inside(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0])
    } else {
        ticks
    }
}

/// A tick's label: no more digits than it has (`200`, `5`, `0.02`).
fn tick_label(v: f64) -> String {
    if v >= 1.0 {
        format!("{v:.0}")
    } else {
        let digits = (-v.log10()).ceil().max(1.0) as usize;
        format!("{v:.digits$}")
    }
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// A run's metric against epochs: its name, validation and training points.
type Series<'a> = (String, &'a [(f64, f64)], &'a [(f64, f64)]);

/// One line of a chart: its legend label, points, colour, width and whether dashed.
struct Line {
    label: String,
    points: Vec<(f64, f64)>,
    colour: RGBAColor,
    width: u32,
    dashed: bool,
    markers: bool,
}

/// A chart of `lines` against epochs on `area` with a log y axis (round ticks drawn by
/// hand: plotters would space them evenly in log10, at values like 79.43 and 63.10, and
/// label only decades).
fn log_chart(area: &Area<'_>, caption: &str, y_desc: &str, lines: &[Line]) -> Result<(), String> {
    let (x0, x1) = span(lines.iter().flat_map(|l| l.points.iter().map(|p| p.0)));
    let x0 = x0.max(0.0);
    let positive = |l: &Line| -> Vec<(f64, f64)> {
        l.points.iter().filter(|p| p.1 > 0.0 && p.1.is_finite()).map(|p| (p.0, p.1.log10())).collect()
    };
    let (lo, hi) = lines
        .iter()
        .flat_map(|l| positive(l).into_iter().map(|p| p.1))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |a, v| (a.0.min(v), a.1.max(v)));
    let (lo, hi) = if lo.is_finite() { (lo - 0.05, hi + 0.05) } else { (-1.0, 1.0) };
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FAMILY, 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, lo..hi)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("epoch")
        .y_desc(y_desc)
        .y_labels(0)
        .disable_y_mesh()
        .label_style((FAMILY, 13))
        .axis_desc_style((FAMILY, 15))
        .draw()
        .map_err(err)?;
    let (ox, oy) = area.get_base_pixel();
    let style = (FAMILY, 13).into_font().color(&BLACK).pos(Pos::new(HPos::Right, VPos::Center));
    for t in log_ticks(lo, hi) {
        let y = t.log10();
        chart.draw_series(LineSeries::new([(x0, y), (x1, y)], RGBColor(210, 210, 210).stroke_width(1))).map_err(err)?;
        // right-aligned just left of the axis, at the tick's height
        let (px, py) = chart.backend_coord(&(x0, y));
        area.draw(&Text::new(tick_label(t), (px - ox - 5, py - oy), style.clone())).map_err(err)?;
    }
    for l in lines {
        draw_line(&mut chart, l, positive(l))?;
    }
    legend(&mut chart, 12)
}

fn draw_line<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    l: &Line,
    points: Vec<(f64, f64)>,
) -> Result<(), String> {
    let (col, width) = (l.colour, l.width);
    let style = col.stroke_width(width);
    let drawn = if l.dashed {
        chart.draw_series(DashedLineSeries::new(points.clone(), 6, 4, style)).map_err(err)?
    } else {
        chart.draw_series(LineSeries::new(points.clone(), style)).map_err(err)?
    };
    drawn
        .label(l.label.clone())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(width.max(2))));
    if l.markers {
        chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, col.filled()))).map_err(err)?;
    }
    Ok(())
}

/// A chart of a metric against epochs with a linear y axis from 0: validation solid with
/// markers, training dashed, per run. Values above 5 times the median stay off the axis
/// and are counted in the caption.
fn metric_chart(area: &Area<'_>, what: &str, unit: &str, series: &[Series<'_>]) -> Result<(), String> {
    let all: Vec<f64> = series.iter().flat_map(|s| s.1.iter().chain(s.2).map(|p| p.1)).collect();
    let (x0, x1) = span(series.iter().flat_map(|s| s.1.iter().chain(s.2).map(|p| p.0)));
    let (top, above) = epe_top(&all);
    let (e0, e1) = span(all.iter().copied().filter(|v| *v <= top));
    let caption = match above {
        0 => what.to_string(),
        n => format!("{what} ({n} above the axis, up to {:.0} {unit})", all.iter().fold(0f64, |m, v| m.max(*v))),
    };
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FAMILY, 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x0.max(0.0)..x1, e0.max(0.0)..e1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("epoch")
        .y_desc(format!("{what} ({unit})"))
        .label_style((FAMILY, 13))
        .axis_desc_style((FAMILY, 15))
        .draw()
        .map_err(err)?;
    for (i, (name, val, train)) in series.iter().enumerate() {
        let col = Palette99::pick(i).to_rgba();
        let keep = |p: &[(f64, f64)]| p.iter().copied().filter(|p| p.1 <= top).collect::<Vec<_>>();
        let v = Line {
            label: format!("{name} validation"),
            points: vec![],
            colour: col,
            width: 2,
            dashed: false,
            markers: true,
        };
        draw_line(&mut chart, &v, keep(val))?;
        let t = Line {
            label: format!("{name} training"),
            points: vec![],
            colour: col.mix(0.55),
            width: 2,
            dashed: true,
            markers: false,
        };
        draw_line(&mut chart, &t, keep(train))?;
    }
    legend(&mut chart, 12)
}

/// The curves of `runs` in a 2x2 grid against epochs: the training loss (log scale; for
/// one run, every term too, before its weight), the EPE and bad-3 (validation and
/// training), and the learning rate (log scale).
pub fn curves_chart(runs: &[RunCurves]) -> Result<Array3<f32>, String> {
    render(1100, 840, |root| {
        root.fill(&WHITE).map_err(err)?;
        let areas = root.split_evenly((2, 2));
        let run_colour = |i: usize| Palette99::pick(i).to_rgba();
        let mut loss: Vec<Line> = runs
            .iter()
            .enumerate()
            .map(|(i, r)| Line {
                label: if runs.len() == 1 { "loss (weighted sum)".into() } else { r.name.clone() },
                points: r.loss.clone(),
                colour: run_colour(i),
                width: 2,
                dashed: false,
                markers: false,
            })
            .collect();
        if let [r] = runs {
            // the terms in colours of their own, after the run's
            for (k, (term, pts)) in r.terms.iter().enumerate() {
                let colour = Palette99::pick(k + 1).to_rgba();
                loss.push(Line {
                    label: term.clone(),
                    points: pts.clone(),
                    colour,
                    width: 1,
                    dashed: false,
                    markers: false,
                });
            }
        }
        let caption = if runs.len() == 1 { "training loss and its terms" } else { "training loss" };
        log_chart(&areas[0], caption, "loss (log scale)", &loss)?;
        let epe: Vec<_> = runs.iter().map(|r| (r.name.clone(), &r.val_epe[..], &r.train_epe[..])).collect();
        metric_chart(&areas[1], "end-point error", "px", &epe)?;
        let bad3: Vec<_> = runs.iter().map(|r| (r.name.clone(), &r.val_bad3[..], &r.train_bad3[..])).collect();
        metric_chart(&areas[2], "bad-3", "%", &bad3)?;
        let lr: Vec<Line> = runs
            .iter()
            .enumerate()
            .map(|(i, r)| Line {
                label: r.name.clone(),
                points: r.lr.clone(),
                colour: run_colour(i),
                width: 2,
                dashed: false,
                markers: false,
            })
            .collect();
        log_chart(&areas[3], "learning rate", "lr (log scale)", &lr)
    })
}

/// What a colour bar explains.
#[derive(Clone, Copy, Debug)]
pub enum Bar {
    /// Disparities from `min` to `max` px in colour map `map`.
    Disparity { min: f32, max: f32, map: Colormap },
    /// The head's confidence from `min` to `max` (within [0, 1]) in colour map `map`.
    Confidence { min: f32, max: f32, map: Colormap },
    /// The KITTI error bins (in px where the 3 px rule applies, d >= 60 px).
    Error,
}

/// `img` (`[3, H, W]` in [0, 1]) with a titled colour bar on its right.
pub fn with_colour_bar(img: &Array3<f32>, bar: Bar) -> Result<Array3<f32>, String> {
    let (_, h, w) = img.dim();
    let (bar_w, min_h) = (130usize, 200usize);
    let (cw, ch) = (w + bar_w, h.max(min_h));
    let mut out = render(cw, ch, |root| {
        root.fill(&WHITE).map_err(err)?;
        let area = root.clone().shrink((w as u32 + 10, 10), (bar_w as u32 - 10, ch as u32 - 20));
        let (bx0, bx1, by0, by1) = (0i32, 16i32, 14i32, ch as i32 - 36);
        let title = match bar {
            Bar::Disparity { .. } => "disparity (px)",
            Bar::Confidence { .. } => "confidence",
            Bar::Error => "error (px)",
        };
        area.draw(&Text::new(title, (0, 0), (FAMILY, 12).into_font())).map_err(err)?;
        let rows = (by1 - by0).max(1);
        let label = |y: i32, s: String| Text::new(s, (bx1 + 6, y - 6), (FAMILY, 11).into_font());
        match bar {
            Bar::Disparity { min, max, map } | Bar::Confidence { min, max, map } => {
                // top: max (near, confident), bottom: min (far, unsure)
                for r in 0..rows {
                    let t = 1.0 - r as f32 / (rows - 1).max(1) as f32;
                    let c = map.colour(t).map(|v| (v * 255.0).round() as u8);
                    area.draw(&Rectangle::new(
                        [(bx0, by0 + r), (bx1, by0 + r + 1)],
                        RGBColor(c[0], c[1], c[2]).filled(),
                    ))
                    .map_err(err)?;
                }
                // disparities: whole px where the span allows, else one decimal;
                // confidences: enough decimals to tell the five labels apart
                let digits = match bar {
                    Bar::Disparity { .. } => usize::from(max - min < 8.0),
                    _ => 2 + usize::from(max - min < 0.2) + usize::from(max - min < 0.02),
                };
                for k in 0..=4 {
                    let y = by0 + (rows - 1) * (4 - k) / 4;
                    let v = min + (max - min) * k as f32 / 4.0;
                    area.draw(&label(y, format!("{v:.digits$}"))).map_err(err)?;
                }
            }
            Bar::Error => {
                // one band per bin, small errors at the bottom; labels at the bands' bounds
                let n = ERROR_BINS.len() as i32;
                for (i, (_, c)) in ERROR_BINS.iter().enumerate() {
                    let top = by0 + (rows * (n - 1 - i as i32)) / n;
                    let bottom = by0 + (rows * (n - i as i32)) / n;
                    area.draw(&Rectangle::new([(bx0, top), (bx1, bottom)], RGBColor(c[0], c[1], c[2]).filled()))
                        .map_err(err)?;
                    if i + 1 < ERROR_BINS.len() {
                        area.draw(&label(top, format!("{}", ERROR_BINS[i].0 * 3.0))).map_err(err)?;
                    }
                }
                area.draw(&Text::new("(x 5% of d below 60)", (0, by1 + 6), (FAMILY, 10).into_font())).map_err(err)?;
            }
        }
        Ok(())
    })?;
    out.slice_mut(autograd::ndarray::s![.., ..h, ..w]).assign(img);
    Ok(out)
}

/// Pictures `[3, H, W]` stacked top to bottom on white, each under its title, the whole
/// under `header`: the composite panels of validation pairs.
pub fn column(header: &str, tiles: &[(String, Array3<f32>)]) -> Result<Array3<f32>, String> {
    let (pad, head, title) = (10usize, 36usize, 24usize);
    let w = tiles.iter().map(|t| t.1.dim().2).max().unwrap_or(0) + 2 * pad;
    let mut tops = Vec::with_capacity(tiles.len());
    let mut y = head;
    for (_, img) in tiles {
        tops.push(y + title);
        y += title + img.dim().1 + pad;
    }
    let mut out = render(w, y, |root| {
        root.fill(&WHITE).map_err(err)?;
        root.draw(&Text::new(header.to_string(), (pad as i32, 10), (FAMILY, 18).into_font())).map_err(err)?;
        for ((name, _), top) in tiles.iter().zip(&tops) {
            let at = (pad as i32, (top - title + 4) as i32);
            root.draw(&Text::new(name.clone(), at, (FAMILY, 15).into_font())).map_err(err)?;
        }
        Ok(())
    })?;
    for ((_, img), &top) in tiles.iter().zip(&tops) {
        let (_, h, iw) = img.dim();
        out.slice_mut(autograd::ndarray::s![.., top..top + h, pad..pad + iw]).assign(img);
    }
    Ok(out)
}

/// A run folder's legend name: the folder's, and for an ablation's `ROW/seed-N` the row and
/// the seed (`pcwnet-th seed 2`), which the folder name alone would not tell apart.
pub fn run_name(dir: &Path) -> String {
    let name = dir.file_name().map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().to_string());
    let row = dir.parent().and_then(|p| p.file_name()).map(|p| p.to_string_lossy().to_string());
    match (name.strip_prefix("seed-"), row) {
        (Some(seed), Some(row)) if seed.parse::<u64>().is_ok() => format!("{row} seed {seed}"),
        _ => name,
    }
}

/// The curves of each run folder (named after the folder) in one chart, written to `out`.
pub fn plot_runs(runs: &[std::path::PathBuf], out: &Path) -> Result<(), String> {
    let mut curves = Vec::new();
    for dir in runs {
        let log = dir.join("metrics.jsonl");
        if !log.is_file() {
            return Err(format!("{}: no metrics.jsonl (not a run folder)", dir.display()));
        }
        curves.push(RunCurves::from_log(&log, &run_name(dir))?);
    }
    let img = curves_chart(&curves)?;
    trainer::data::image_io::write_rgb(out, &img).map_err(|e| e.to_string())?;
    // runs with --grad-stats: their statistics beside, OUT-grad.png
    let mut grad = Vec::new();
    for (dir, c) in runs.iter().zip(&curves) {
        grad.extend(crate::grad_plot::from_log(&dir.join("metrics.jsonl"), &c.name)?);
    }
    if !grad.is_empty() {
        let img = crate::grad_plot::chart(&grad)?;
        trainer::data::image_io::write_rgb(&grad_path(out), &img).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// Where `scve plot -o OUT` puts the gradient statistics: `OUT` with `-grad` before its
/// extension.
pub fn grad_path(out: &Path) -> std::path::PathBuf {
    let stem = out.file_stem().map_or_else(|| "plot".into(), |s| s.to_string_lossy().to_string());
    let ext = out.extension().map_or_else(|| "png".into(), |e| e.to_string_lossy().to_string());
    out.with_file_name(format!("{stem}-grad.{ext}"))
}

#[cfg(test)]
mod tests {
    #[test]
    fn log_ticks_are_round() {
        use super::log_ticks;
        let l = |a: f64, b: f64| log_ticks(a.log10(), b.log10());
        assert_eq!(l(17.0, 120.0), [20.0, 50.0, 100.0]);
        assert_eq!(l(0.3, 30.0), [0.5, 1.0, 2.0, 5.0, 10.0, 20.0]);
        assert_eq!(l(1e-3, 1e3), [1e-3, 1e-2, 0.1, 1.0, 10.0, 100.0, 1000.0]);
        assert_eq!(l(31.0, 45.0), [40.0]);
        assert_eq!(super::tick_label(0.02), "0.02");
        assert_eq!(super::tick_label(200.0), "200");
    }

    #[test]
    fn an_outlying_epe_stays_off_the_axis() {
        assert_eq!(super::epe_top(&[6951.0, 22.9, 12.0, 10.0, 9.0]), (22.9, 1));
        assert_eq!(super::epe_top(&[17.3, 10.3, 8.7, 7.3]), (17.3, 0));
    }

    #[test]
    fn ablation_runs_are_named_by_row_and_seed() {
        use std::path::Path;
        assert_eq!(super::run_name(Path::new("runs/table3/pcwnet-th/seed-2")), "pcwnet-th seed 2");
        assert_eq!(super::run_name(Path::new("runs/scve-small")), "scve-small");
    }
}
