//! `scve inspect`: the disparity distributions at one pixel (the paper's Figure 1 (c), (d)).
//!
//! For the pixel: the softmax of the final stage's logits over the disparities, and the
//! pooled distribution of its superpixel `S`, the geometric mean of the pixels'
//! distributions (Eq. 2/3), `P_S(d) = exp(mean_{i in S} ln P_i(d))`, over the valid pixels
//! of `S` when a ground truth is given, unnormalised as in the paper. With a ground truth:
//! the true disparity and, for a model with confidence heads, its Laplace target at that
//! pixel (`sigma = 3 (1 - conf) + 0.5`).

pub mod command;

use std::path::{Path, PathBuf};

use autograd::ndarray::{s, Array2, Array3, Axis};
use autograd::{Graph, ParamStore};
use models::{Ctx, Network};

use trainer::data::dataset::{normalise, pad_to};

/// One model's view of a pair: its disparity, final-stage probabilities `[D, H, W]`,
/// superpixel labels and confidences where it has the head (all unpadded).
pub struct ModelView {
    pub weights: PathBuf,
    pub disp: Array2<f32>,
    pub prob: Array3<f64>,
    pub labels: Option<Array2<i64>>,
    pub conf: Option<Array2<f64>>,
    pub maxdisp: usize,
}

/// Runs `net` (evaluation mode) on normalised views `l, r [3, H, W]` in [0, 1].
pub fn view(
    net: &Network,
    store: &mut ParamStore<f32>,
    weights: &Path,
    maxdisp: usize,
    l: &Array3<f32>,
    r: &Array3<f32>,
    cell: usize,
) -> Result<ModelView, String> {
    view_keeping(net, store, (weights, maxdisp), (l, r), cell, true)
}

/// [`view`], keeping the probability volume only where `keep_prob` (else `prob` is empty):
/// `scve infer --confidence` needs the disparity, labels and confidence alone, not a
/// `[D, H, W]` f64 copy.
pub fn view_keeping(
    net: &Network,
    store: &mut ParamStore<f32>,
    (weights, maxdisp): (&Path, usize),
    (l, r): (&Array3<f32>, &Array3<f32>),
    cell: usize,
    keep_prob: bool,
) -> Result<ModelView, String> {
    // the padding goes on top and on the right: crops take rows from `top`, columns from 0
    let (lp, top, _) = pad_to(&normalise(l), net.pad_rule());
    let (rp, _, _) = pad_to(&normalise(r), net.pad_rule());
    let (h, w) = (lp.dim().1, lp.dim().2);
    net.check_input(1, h, w, false).map_err(|e| format!("{} (padded to {h}x{w}): {e}", weights.display()))?;
    let g = Graph::<f32>::inference();
    let (lv, rv) = (g.constant(lp.insert_axis(Axis(0)).into_dyn()), g.constant(rp.insert_axis(Axis(0)).into_dyn()));
    let mut c = Ctx::new(&g, store, false);
    let out = net.forward(&mut c, &lv, &rv);
    let (oh, ow) = (l.dim().1, l.dim().2);
    let crop2 = |a: autograd::ndarray::ArrayView2<'_, f32>| a.slice(s![top..top + oh, ..ow]).to_owned();
    let disp = crop2(out.disp[0].value().index_axis(Axis(0), 0).into_dimensionality().expect("[H, W]"));
    let logits = out.logits.last().expect("a stage");
    // the head's confidence takes the softmax volume too: computed once
    let (prob_var, conf_logit) = match net.head() {
        Some(head) => {
            let (p, logit) = head.confidence_logit(&mut c, head.stages() - 1, logits);
            (p, Some(logit))
        }
        None => (logits.softmax(1), None),
    };
    let prob: Array3<f64> = if keep_prob {
        let prob = prob_var.value().index_axis(Axis(0), 0);
        prob.slice(s![.., top..top + oh, ..ow]).mapv(f64::from).into_dimensionality().expect("[D, H, W]")
    } else {
        Array3::zeros((0, 0, 0))
    };
    let labels = out.q.as_ref().map(|q| {
        let l = ops::spixel_labels(q.value(), cell).index_axis(Axis(0), 0).to_owned();
        l.into_dimensionality::<autograd::ndarray::Ix2>().expect("[H, W]").slice(s![top..top + oh, ..ow]).to_owned()
    });
    let conf = conf_logit
        .map(|logit| logit.sigmoid().value().index_axis(Axis(0), 0).slice(s![top..top + oh, ..ow]).mapv(f64::from));
    Ok(ModelView { weights: weights.to_path_buf(), disp, prob, labels, conf, maxdisp })
}

/// Square cells of `cell` px: the labels when no model has a superpixel branch.
pub fn square_labels(h: usize, w: usize, cell: usize) -> Array2<i64> {
    let per_row = w.div_ceil(cell);
    Array2::from_shape_fn((h, w), |(y, x)| ((y / cell) * per_row + x / cell) as i64)
}

/// The pooled distribution of superpixel `label` (Eq. 2/3): per disparity, the geometric
/// mean of `prob [D, H, W]` over its pixels (those with `valid` only, when given).
pub fn superpixel_prob(prob: &Array3<f64>, labels: &Array2<i64>, label: i64, valid: Option<&Array2<bool>>) -> Vec<f64> {
    let pixels: Vec<(usize, usize)> =
        labels.indexed_iter().filter(|&(p, &l)| l == label && valid.is_none_or(|v| v[p])).map(|(p, _)| p).collect();
    (0..prob.dim().0)
        .map(|d| {
            if pixels.is_empty() {
                return f64::NAN;
            }
            let mean_log = pixels.iter().map(|&(y, x)| prob[[d, y, x]].max(f64::MIN_POSITIVE).ln()).sum::<f64>()
                / pixels.len() as f64;
            mean_log.exp()
        })
        .collect()
}

/// The pixel `(x, y)` with the largest error of `disp` among valid ground-truth pixels on
/// a discontinuity (SEE's definition); `None` when there is none.
pub fn worst_edge_pixel(disp: &Array2<f32>, gt: &Array2<f32>, maxdisp: usize) -> Option<(usize, usize)> {
    let (h, w) = gt.dim();
    let g: Vec<f64> = gt.iter().map(|&v| f64::from(v)).collect();
    let mut best: Option<((usize, usize), f64)> = None;
    for y in 0..h {
        for x in 0..w {
            let gv = g[y * w + x];
            if !(gv > 0.0 && gv < maxdisp as f64) || !losses::on_discontinuity(&g, h, w, y, x) {
                continue;
            }
            let e = (f64::from(disp[[y, x]]) - gv).abs();
            if best.is_none_or(|b| e > b.1) {
                best = Some(((x, y), e));
            }
        }
    }
    best.map(|b| b.0)
}

/// The Laplace target of ground truth `gt` at confidence `conf` over `maxdisp` disparities.
pub fn laplace_target(gt: f64, conf: f64, maxdisp: usize) -> Vec<f64> {
    let g = Graph::<f64>::inference();
    let d = g.constant(autograd::ndarray::ArrayD::from_elem(autograd::ndarray::IxDyn(&[1, 1, 1]), gt));
    let sigma = g
        .constant(autograd::ndarray::ArrayD::from_elem(autograd::ndarray::IxDyn(&[1, 1, 1]), 3.0 * (1.0 - conf) + 0.5));
    ops::laplace_gt(&d, &sigma, maxdisp).value().iter().copied().collect()
}

/// The PNG: the left view around the pixel (marked, its superpixel outlined) and the
/// distributions of every model.
pub fn chart(
    left: &Array3<f32>,
    labels: &Array2<i64>,
    pixel: (usize, usize),
    curves: &[(String, Vec<f64>, Vec<f64>)],
    gt: Option<f64>,
    targets: &[(String, Vec<f64>)],
) -> Result<Array3<f32>, String> {
    use plotters::prelude::*;
    let (x0, y0) = pixel;
    let (_, h, w) = left.dim();
    let half = 32usize;
    let (cy0, cx0) = (y0.saturating_sub(half), x0.saturating_sub(half));
    let (cy1, cx1) = ((y0 + half).min(h), (x0 + half).min(w));
    let scale = 5usize;
    let label = labels[[y0, x0]];
    let (img_w, img_h) = ((cx1 - cx0) * scale, (cy1 - cy0) * scale);
    let (cw, ch) = (img_w + 640, img_h.max(360) + 20);
    let mut out = crate::plot::render(cw, ch, |root| {
        let (_, right) = root.split_horizontally(img_w as u32 + 10);
        let dmax = curves.first().map_or(1, |c| c.1.len()) as f64;
        let top = curves
            .iter()
            .flat_map(|c| c.1.iter().chain(&c.2))
            .chain(targets.iter().flat_map(|t| &t.1))
            .filter(|v| v.is_finite())
            .fold(0.0f64, |a, &v| a.max(v))
            .max(1e-6)
            * 1.1;
        let err = |e| format!("plot: {e}");
        let mut chart = ChartBuilder::on(&right)
            .caption(format!("pixel ({x0}, {y0}), superpixel {label}"), (crate::plot::FAMILY, 16))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..dmax - 1.0, 0.0..top)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("disparity (px)")
            .y_desc("probability")
            .label_style((crate::plot::FAMILY, 12))
            .axis_desc_style((crate::plot::FAMILY, 14))
            .draw()
            .map_err(err)?;
        for (i, (name, p, sp)) in curves.iter().enumerate() {
            let col = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(p.iter().enumerate().map(|(d, &v)| (d as f64, v)), col.stroke_width(2)))
                .map_err(err)?
                .label(format!("{name}: pixel"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
            let light = col.mix(0.6);
            chart
                .draw_series(DashedLineSeries::new(
                    sp.iter().enumerate().filter(|(_, v)| v.is_finite()).map(|(d, &v)| (d as f64, v)),
                    5,
                    3,
                    light.stroke_width(2),
                ))
                .map_err(err)?
                .label(format!("{name}: superpixel (geometric mean)"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], light.stroke_width(2)));
        }
        for (name, t) in targets {
            chart
                .draw_series(LineSeries::new(
                    t.iter().enumerate().map(|(d, &v)| (d as f64, v)),
                    BLACK.mix(0.5).stroke_width(1),
                ))
                .map_err(err)?
                .label(format!("{name}: Laplace target"))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.5)));
        }
        if let Some(g) = gt {
            chart
                .draw_series(LineSeries::new([(g, 0.0), (g, top)], RED.stroke_width(2)))
                .map_err(err)?
                .label(format!("ground truth {g:.2}"))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
        }
        crate::plot::legend(&mut chart, 12)
    })?;
    // the crop, scaled up, with the superpixel's boundary in white and the pixel in red
    for y in cy0..cy1 {
        for x in cx0..cx1 {
            let inside = labels[[y, x]] == label;
            let edge = inside
                && [(0isize, 1isize), (1, 0), (0, -1), (-1, 0)].iter().any(|&(dy, dx)| {
                    let (ny, nx) = (y as isize + dy, x as isize + dx);
                    ny < 0
                        || nx < 0
                        || ny >= h as isize
                        || nx >= w as isize
                        || labels[[ny as usize, nx as usize]] != label
                });
            let colour = match () {
                _ if (x, y) == pixel => [1.0, 0.0, 0.0],
                _ if edge => [1.0, 1.0, 1.0],
                _ => [left[[0, y, x]], left[[1, y, x]], left[[2, y, x]]],
            };
            for sy in 0..scale {
                for sx in 0..scale {
                    for (c, v) in colour.iter().enumerate() {
                        out[[c, 10 + (y - cy0) * scale + sy, (x - cx0) * scale + sx]] = *v;
                    }
                }
            }
        }
    }
    Ok(out)
}
