//! How each op of a parity file maps onto this project's ops. An op missing from
//! [`eval_op`] is reported as SKIP by the runner (and the tests fail on it).

use std::collections::BTreeMap;

use autograd::ndarray::ArrayD;
use autograd::{Float, Var};

use super::attrs::Attrs;

/// An op's output: a differentiable tensor or an integer one (labels).
pub enum Out<T: Float> {
    Var(Var<T>),
    Int(ArrayD<i64>),
}

/// Inputs of a case, by the names in its `inputs` map.
pub struct Inputs<T: Float> {
    pub vars: BTreeMap<String, Var<T>>,
    pub ints: BTreeMap<String, ArrayD<i64>>,
    pub case: String,
}

impl<T: Float> Inputs<T> {
    /// A float input by name.
    pub fn var(&self, name: &str) -> Result<&Var<T>, String> {
        self.vars.get(name).ok_or_else(|| format!("case {}: float input '{name}' missing", self.case))
    }

    /// An integer input by name.
    pub fn int(&self, name: &str) -> Result<&ArrayD<i64>, String> {
        self.ints.get(name).ok_or_else(|| format!("case {}: integer input '{name}' missing", self.case))
    }
}

/// Evaluates `op`; `Ok(None)` when the op is not implemented (the runner skips the case).
pub fn eval_op<T: Float>(
    op: &str,
    attrs: &Attrs<'_>,
    inp: &Inputs<T>,
) -> Result<Option<BTreeMap<String, Out<T>>>, String> {
    let one = |name: &str, v: Var<T>| Ok(Some(BTreeMap::from([(name.to_string(), Out::Var(v))])));
    match op {
        "softmax" => {
            let x = inp.var("x")?;
            one("y", x.softmax(attrs.axis("dim", x.ndim())?))
        }
        "log_softmax" => {
            let x = inp.var("x")?;
            one("y", x.log_softmax(attrs.axis("dim", x.ndim())?))
        }
        "leaky_relu" => one("y", inp.var("x")?.leaky_relu(T::from_f64(attrs.f64("slope")?))),
        "sigmoid" => one("y", inp.var("x")?.sigmoid()),
        "relu6" => one("y", inp.var("x")?.relu6()),
        "mish" => one("y", inp.var("x")?.mish()),
        "warp_x" => one("y", ops::warp_x(inp.var("right")?, inp.var("disp")?)),
        "corr_window" => one("y", ops::corr_window(inp.var("left")?, inp.var("right")?, attrs.usize("radius")?)),
        "interlaced_volume" => interlaced_case(attrs, inp),
        "conv2d" | "conv3d" | "conv_transpose2d" | "conv_transpose3d" => one("y", conv_case(op, attrs, inp)?),
        "batch_norm" => {
            let mut rm = inp.var("running_mean")?.value().clone();
            let mut rv = inp.var("running_var")?.value().clone();
            let y = ops::batch_norm(
                inp.var("x")?,
                inp.vars.get("weight"),
                inp.vars.get("bias"),
                &mut rm,
                &mut rv,
                attrs.bool("training")?,
                attrs.f64("momentum")?,
                attrs.f64("eps")?,
            );
            let g = y.graph().clone();
            Ok(Some(BTreeMap::from([
                ("y".to_string(), Out::Var(y)),
                ("running_mean".to_string(), Out::Var(g.constant(rm))),
                ("running_var".to_string(), Out::Var(g.constant(rv))),
            ])))
        }
        "avg_pool2d" => {
            let (k, s) = (attrs.usizes("kernel")?, attrs.usizes("stride")?);
            one("y", ops::avg_pool2d(inp.var("x")?, arr(k, attrs.case, "kernel")?, arr(s, attrs.case, "stride")?))
        }
        "interpolate_bilinear" => {
            let size = arr(attrs.usizes("size")?, attrs.case, "size")?;
            one("y", ops::interpolate_bilinear(inp.var("x")?, size, attrs.bool("align_corners")?))
        }
        "interpolate_trilinear" => {
            let size = arr(attrs.usizes("size")?, attrs.case, "size")?;
            one("y", ops::interpolate_trilinear(inp.var("x")?, size, attrs.bool("align_corners")?))
        }
        "interpolate_nearest" => {
            one("y", ops::interpolate_nearest(inp.var("x")?, arr(attrs.usizes("size")?, attrs.case, "size")?))
        }
        "gwc_volume" => {
            let (l, r) = (inp.var("left")?, inp.var("right")?);
            one("y", ops::gwc_volume(l, r, attrs.usize("maxdisp")?, attrs.usize("groups")?))
        }
        "concat_volume" => one("y", ops::concat_volume(inp.var("left")?, inp.var("right")?, attrs.usize("maxdisp")?)),
        "disparity_regression" => one("disp", ops::disparity_regression(inp.var("prob")?)),
        "topk_regression" => one("disp", ops::topk_regression(inp.var("cost")?, attrs.usize("k")?)),
        "scatter_mean" => {
            let labels = inp.int("labels")?;
            one("y", ops::scatter_mean(inp.var("values")?, labels, attrs.usize("num_segments")?))
        }
        "spixel_poolfeat" => one("y", ops::spixel_poolfeat(inp.var("feat")?, inp.var("q")?, attrs.usize("cell")?)),
        "spixel_upfeat" => one("y", ops::spixel_upfeat(inp.var("feat")?, inp.var("q")?, attrs.usize("cell")?)),
        "spixel_labels" => {
            let labels = ops::spixel_labels(inp.var("q")?.value(), attrs.usize("cell")?);
            Ok(Some(BTreeMap::from([("labels".to_string(), Out::Int(labels))])))
        }
        "laplace_gt" => one("prob", ops::laplace_gt(inp.var("dgt")?, inp.var("sigma")?, attrs.usize("maxdisp")?)),
        "smooth_l1" => {
            let mask = inp.var("mask")?.value();
            one("loss", losses::smooth_l1(inp.var("pred")?, inp.var("target")?, mask).reshape(&[1]))
        }
        "pixel_ce" => {
            let mask = inp.var("mask")?.value();
            one("loss", losses::pixel_ce(inp.var("prob")?, inp.var("gt_prob")?, mask).reshape(&[1]))
        }
        "superpixel_ce" => {
            let (mask, labels) = (inp.var("mask")?.value(), inp.int("labels")?);
            let n = attrs.usize("num_segments")?;
            one("loss", losses::superpixel_ce(inp.var("prob")?, inp.var("gt_prob")?, mask, labels, n).reshape(&[1]))
        }
        "conf_nll" => one("loss", losses::conf_nll(inp.var("conf")?, inp.var("mask")?.value()).reshape(&[1])),
        "recon_loss" => {
            let norm = match attrs.usize("p")? {
                1 => losses::FeatureNorm::L1,
                2 => losses::FeatureNorm::L2,
                other => return Err(format!("case {}: p = {other} (1 or 2)", attrs.case)),
            };
            let (cell, w) = (attrs.usize("cell")?, attrs.f64("pos_weight")?);
            let l = losses::recon_loss(
                inp.var("feat")?,
                inp.var("q")?,
                inp.var("mask")?.value(),
                cell,
                w,
                norm,
                models::Kernels::Fused,
            );
            one("loss", l.reshape(&[1]))
        }
        "metrics" => {
            let (pred, gt) = (inp.var("pred")?, inp.var("gt")?);
            let m = losses::metrics(pred.value(), gt.value(), attrs.usize("maxdisp")?);
            let g = pred.graph();
            let scalar =
                |v: f64| Out::Var(g.constant(ArrayD::from_elem(autograd::ndarray::IxDyn(&[1]), T::from_f64(v))));
            let nan = f64::NAN;
            let m = m.map_or([nan; 6], |m| [m.epe, m.bad1, m.bad2, m.bad3, m.d1, m.see.unwrap_or(nan)]);
            let names = ["epe", "bad1", "bad2", "bad3", "d1", "see"];
            Ok(Some(names.iter().zip(m).map(|(n, v)| (n.to_string(), scalar(v))).collect()))
        }
        _ => Ok(None),
    }
}

fn arr<const N: usize>(v: Vec<usize>, case: &str, what: &str) -> Result<[usize; N], String> {
    v.try_into().map_err(|v: Vec<usize>| format!("case {case}: {what} has {} values, expected {N}", v.len()))
}

/// The interlaced volume with the sweep's matching network: a 3-D convolution whose kernel
/// and stride span the `2C` interlaced channels as depth, train-mode batch norm, ReLU.
fn interlaced_case<T: Float>(attrs: &Attrs<'_>, inp: &Inputs<T>) -> Result<Option<BTreeMap<String, Out<T>>>, String> {
    let (left, w) = (inp.var("left")?, inp.var("w")?);
    let depth = 2 * left.shape()[1];
    let (momentum, eps) = (attrs.f64("momentum")?, attrs.f64("eps")?);
    let mut rm = inp.var("running_mean")?.value().clone();
    let mut rv = inp.var("running_var")?.value().clone();
    let (weight, bias) = (inp.var("weight")?, inp.var("bias")?);
    let y = ops::interlaced_volume(left, inp.var("right")?, attrs.usize("num_disp")?, |pair| {
        let y = ops::conv3d(&pair.unsqueeze(1), w, None, [depth, 1, 1], [0, 1, 1], [1, 1, 1]).squeeze(2);
        ops::batch_norm(&y, Some(weight), Some(bias), &mut rm, &mut rv, true, momentum, eps).relu()
    })
    .map_err(|e| format!("case {}: {e}", attrs.case))?;
    let g = y.graph().clone();
    Ok(Some(BTreeMap::from([
        ("y".to_string(), Out::Var(y)),
        ("running_mean".to_string(), Out::Var(g.constant(rm))),
        ("running_var".to_string(), Out::Var(g.constant(rv))),
    ])))
}

fn conv_case<T: Float>(op: &str, attrs: &Attrs<'_>, inp: &Inputs<T>) -> Result<Var<T>, String> {
    let (x, w, b) = (inp.var("x")?, inp.var("w")?, inp.vars.get("b"));
    let c = attrs.case;
    let s = attrs.usizes("stride")?;
    let p = attrs.usizes("padding")?;
    Ok(match op {
        "conv2d" => ops::conv2d_grouped(
            x,
            w,
            b,
            arr(s, c, "stride")?,
            arr(p, c, "padding")?,
            arr(attrs.usizes("dilation")?, c, "dilation")?,
            attrs.usize_or("groups", 1)?,
        ),
        "conv3d" => ops::conv3d(
            x,
            w,
            b,
            arr(s, c, "stride")?,
            arr(p, c, "padding")?,
            arr(attrs.usizes("dilation")?, c, "dilation")?,
        ),
        "conv_transpose2d" => ops::conv_transpose2d(
            x,
            w,
            b,
            arr(s, c, "stride")?,
            arr(p, c, "padding")?,
            arr(attrs.usizes("output_padding")?, c, "output_padding")?,
            [1, 1],
        ),
        _ => ops::conv_transpose3d(
            x,
            w,
            b,
            arr(s, c, "stride")?,
            arr(p, c, "padding")?,
            arr(attrs.usizes("output_padding")?, c, "output_padding")?,
            [1, 1, 1],
        ),
    })
}
