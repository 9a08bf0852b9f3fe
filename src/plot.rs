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

use crate::colormap::{disparity_colour, ERROR_BINS};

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
        let mut by_epoch: std::collections::BTreeMap<u64, (f64, usize)> = Default::default();
        for v in &train {
            let (epoch, step) = (v["epoch"].as_u64().unwrap_or(0), v["step"].as_f64().unwrap_or(0.0));
            if let Some(l) = v["loss"].as_f64() {
                c.loss.push((step / per_epoch, l));
            }
            if let Some(e) = v["epe"].as_f64() {
                let slot = by_epoch.entry(epoch).or_default();
                *slot = (slot.0 + e, slot.1 + 1);
            }
        }
        c.train_epe = by_epoch.into_iter().map(|(e, (s, n))| (e as f64, s / n as f64)).collect();
        c.val_epe = rows
            .iter()
            .filter(|v| v["split"] == "val")
            .filter_map(|v| Some((v["epoch"].as_f64()?, v["epe"].as_f64()?)))
            .collect();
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

/// The curves of `runs` side by side: training loss (log scale) and EPE, against epochs.
pub fn curves_chart(runs: &[RunCurves]) -> Result<Array3<f32>, String> {
    render(1100, 420, |root| {
        root.fill(&WHITE).map_err(err)?;
        let (left, right) = root.split_horizontally(550);
        let (x0, x1) = span(runs.iter().flat_map(|r| r.loss.iter().chain(&r.val_epe).map(|p| p.0)));
        let x0 = x0.max(0.0);
        // loss, log scale: positive values only
        let (lo, hi) = runs
            .iter()
            .flat_map(|r| r.loss.iter().map(|p| p.1))
            .filter(|v| *v > 0.0 && v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |a, v| (a.0.min(v), a.1.max(v)));
        // the axis holds log10(loss), labelled with the loss itself: ticks even when the
        // curve spans less than a decade (plotters' log axis labels decades only)
        let (lo, hi) = if lo.is_finite() { (lo.log10() - 0.05, hi.log10() + 0.05) } else { (-1.0, 1.0) };
        let mut chart = ChartBuilder::on(&left)
            .caption("training loss", (FAMILY, 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, lo..hi)
            .map_err(err)?;
        // round ticks (1, 2, 5 x 10^k) drawn by hand: plotters would space them evenly in
        // log10, at values like 79.43 and 63.10
        chart
            .configure_mesh()
            .x_desc("epoch")
            .y_desc("loss (log scale)")
            .y_labels(0)
            .disable_y_mesh()
            .label_style((FAMILY, 13))
            .axis_desc_style((FAMILY, 15))
            .draw()
            .map_err(err)?;
        let (ox, oy) = left.get_base_pixel();
        let style = (FAMILY, 13).into_font().color(&BLACK).pos(Pos::new(HPos::Right, VPos::Center));
        for t in log_ticks(lo, hi) {
            let y = t.log10();
            chart
                .draw_series(LineSeries::new([(x0, y), (x1, y)], RGBColor(210, 210, 210).stroke_width(1)))
                .map_err(err)?;
            // right-aligned just left of the axis, at the tick's height
            let (px, py) = chart.backend_coord(&(x0, y));
            left.draw(&Text::new(tick_label(t), (px - ox - 5, py - oy), style.clone())).map_err(err)?;
        }
        for (i, r) in runs.iter().enumerate() {
            let col = Palette99::pick(i).to_rgba();
            let pts: Vec<(f64, f64)> =
                r.loss.iter().filter(|p| p.1 > 0.0 && p.1.is_finite()).map(|p| (p.0, p.1.log10())).collect();
            chart
                .draw_series(LineSeries::new(pts, col.stroke_width(1)))
                .map_err(err)?
                .label(r.name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
        }
        legend(&mut chart, 13)?;

        let epes: Vec<f64> = runs.iter().flat_map(|r| r.val_epe.iter().chain(&r.train_epe).map(|p| p.1)).collect();
        let (top, above) = epe_top(&epes);
        let (e0, e1) = span(epes.iter().copied().filter(|v| *v <= top));
        let caption = match above {
            0 => "end-point error".to_string(),
            n => format!(
                "end-point error ({n} above the axis, up to {:.0} px)",
                epes.iter().fold(0f64, |m, v| m.max(*v))
            ),
        };
        let mut chart = ChartBuilder::on(&right)
            .caption(caption, (FAMILY, 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, e0.max(0.0)..e1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("epoch")
            .y_desc("EPE (px)")
            .label_style((FAMILY, 13))
            .axis_desc_style((FAMILY, 15))
            .draw()
            .map_err(err)?;
        for (i, r) in runs.iter().enumerate() {
            let col = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(r.val_epe.iter().copied(), col.stroke_width(2)))
                .map_err(err)?
                .label(format!("{} validation", r.name))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
            chart.draw_series(r.val_epe.iter().map(|&p| Circle::new(p, 3, col.filled()))).map_err(err)?;
            let light = col.mix(0.55);
            chart
                .draw_series(DashedLineSeries::new(r.train_epe.iter().copied(), 6, 4, light.stroke_width(2)))
                .map_err(err)?
                .label(format!("{} training", r.name))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], light.stroke_width(2)));
        }
        legend(&mut chart, 13)
    })
}

/// What a colour bar explains.
#[derive(Clone, Copy, Debug)]
pub enum Bar {
    /// The disparity map from 0 to `max` px.
    Disparity { max: f32 },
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
            Bar::Error => "error (px)",
        };
        area.draw(&Text::new(title, (0, 0), (FAMILY, 12).into_font())).map_err(err)?;
        let rows = (by1 - by0).max(1);
        let label = |y: i32, s: String| Text::new(s, (bx1 + 6, y - 6), (FAMILY, 11).into_font());
        match bar {
            Bar::Disparity { max } => {
                // top: max (near), bottom: 0 (far)
                for r in 0..rows {
                    let t = 1.0 - r as f32 / (rows - 1).max(1) as f32;
                    let c = disparity_colour(t).map(|v| (v * 255.0).round() as u8);
                    area.draw(&Rectangle::new(
                        [(bx0, by0 + r), (bx1, by0 + r + 1)],
                        RGBColor(c[0], c[1], c[2]).filled(),
                    ))
                    .map_err(err)?;
                }
                for k in 0..=4 {
                    let y = by0 + (rows - 1) * (4 - k) / 4;
                    area.draw(&label(y, format!("{:.0}", max * k as f32 / 4.0))).map_err(err)?;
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
