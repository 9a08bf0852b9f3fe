//! One training step and one evaluation pass, shared by `scve train`, `scve eval` and the
//! benchmarks.

use std::collections::HashMap;

use autograd::ndarray::{ArrayD, Axis};
use autograd::{Float, Graph, ParamStore};
use losses::{HeadConfig, Metrics};
use models::{Ctx, Kind, Network, StereoModel, StereoOutputs};

use crate::data::dataset::{unpad, Dataset};
use crate::data::loader::Batch;
use crate::optim::Optimizer;

/// What one step measured.
#[derive(Clone, Debug)]
pub struct StepStats {
    pub loss: f64,
    /// Every registered loss term's value (before its weight), 0 where its weight is 0.
    pub terms: Vec<(&'static str, f64)>,
    /// Metrics of the final stage on the batch's valid pixels (`None` without one).
    pub metrics: Option<Metrics>,
}

/// A batch array in the run's element type (one copy).
pub(crate) fn to_t<T: Float, D: autograd::ndarray::Dimension>(a: &autograd::ndarray::Array<f32, D>) -> ArrayD<T> {
    a.mapv(|v| T::from_f64(v as f64)).into_dyn()
}

/// The loss a network trains with by default: Eq. 8 with the paper's switches for networks
/// with the training head, the regression loss alone for the others.
pub fn default_head(kind: Kind, maxdisp: usize) -> HeadConfig {
    if kind.has_superpixels() {
        HeadConfig::scve(maxdisp)
    } else {
        HeadConfig::regression_only(maxdisp)
    }
}

/// Eq. 8 on a network's outputs (`labels`: superpixel labels to hold fixed, else from q).
pub fn network_loss<T: Float>(
    head: &HeadConfig,
    out: &StereoOutputs<T>,
    left: &autograd::Var<T>,
    dgt: &ArrayD<T>,
    labels: Option<&ArrayD<i64>>,
) -> losses::LossParts<T> {
    losses::total_loss(head, out, labels, left, dgt)
}

/// Forward, Eq. 8, backward and one update of `opt`. A non-finite loss returns an error and
/// leaves the parameters untouched.
pub fn train_step<T: Float, M: StereoModel>(
    net: &M,
    store: &mut ParamStore<T>,
    opt: &mut dyn Optimizer<T>,
    head: &HeadConfig,
    batch: &Batch,
) -> Result<StepStats, String> {
    let g = Graph::<T>::new();
    let (left, right) = (g.constant(to_t(&batch.left)), g.constant(to_t(&batch.right)));
    let dgt: ArrayD<T> = to_t(&batch.disp);
    let (parts, leaves, last) = {
        let mut c = Ctx::new(&g, store, true).with_kernels(head.kernels);
        // the batch conversion and the parameter leaves are not the first op's time
        autograd::profile::mark();
        let out = net.forward(&mut c, &left, &right);
        let last = out.last_disp().shared();
        (network_loss(head, &out, &left, &dgt, None), c.params, last)
    };
    let stats = StepStats {
        loss: parts.total.item().as_f64(),
        terms: parts.values(),
        metrics: losses::metrics(&last, &dgt, head.maxdisp),
    };
    if !stats.loss.is_finite() {
        let terms: Vec<String> = stats.terms.iter().map(|(n, v)| format!("{n} {v}")).collect();
        return Err(format!("the loss is {} ({})", stats.loss, terms.join(", ")));
    }
    let grads = parts.total.backward();
    drop(parts);
    let by_name: HashMap<String, ArrayD<T>> = grads.into_named(&leaves);
    drop(leaves);
    // a non-finite gradient would poison the weights: stop before the update, naming it
    let mut bad: Vec<&String> =
        by_name.iter().filter(|(_, g)| g.iter().any(|v| !v.is_finite())).map(|(k, _)| k).collect();
    if !bad.is_empty() {
        bad.sort();
        return Err(format!(
            "the loss is {} but {} gradients are not finite (first: {})",
            stats.loss,
            bad.len(),
            bad[0]
        ));
    }
    opt.update(store, &by_name);
    Ok(stats)
}

/// The network's disparity `[H, W]` for one evaluation batch (padded input), cropped back.
pub fn predict<T: Float>(net: &Network, store: &mut ParamStore<T>, batch: &Batch) -> ArrayD<f32> {
    predict_with_labels(net, store, batch, 0).0
}

/// [`predict`], plus the superpixel labels `[H, W]` (of the padded image, cropped back)
/// for networks with a superpixel branch, at cell size `cell` (0: none wanted).
pub fn predict_with_labels<T: Float>(
    net: &Network,
    store: &mut ParamStore<T>,
    batch: &Batch,
    cell: usize,
) -> (ArrayD<f32>, Option<autograd::ndarray::Array2<i64>>) {
    let g = Graph::<T>::inference();
    let (left, right) = (g.constant(to_t(&batch.left)), g.constant(to_t(&batch.right)));
    let mut c = Ctx::new(&g, store, false);
    autograd::profile::mark();
    let out = net.forward(&mut c, &left, &right);
    let d = out.disp[0].value().index_axis(Axis(0), 0).mapv(|v| v.as_f64() as f32);
    let d = d.into_dimensionality::<autograd::ndarray::Ix2>().expect("[H, W]");
    let (top, right_pad) = batch.pad;
    let labels = out.q.filter(|_| cell > 0).map(|q| {
        let l = ops::spixel_labels(q.value(), cell).index_axis(Axis(0), 0).to_owned();
        let l = l.into_dimensionality::<autograd::ndarray::Ix2>().expect("[H, W]");
        let (h, w) = l.dim();
        l.slice(autograd::ndarray::s![top..h, 0..w - right_pad]).to_owned()
    });
    (unpad(&d, top, right_pad).into_dyn(), labels)
}

/// Per-image metrics over a dataset (image name, metrics or `None` without valid pixels),
/// `batch` images a forward pass (consecutive images of one size; 1 is GwcNet's default);
/// `each` sees every image's result as it is made (index, name, metrics).
pub fn evaluate<T: Float>(
    net: &Network,
    store: &mut ParamStore<T>,
    ds: &Dataset,
    maxdisp: usize,
    batch: usize,
    mut each: impl FnMut(usize, &str, &Option<Metrics>),
) -> Result<Vec<(String, Option<Metrics>)>, String> {
    let mut out = Vec::with_capacity(ds.len());
    let mut i = 0;
    while i < ds.len() {
        let b = crate::data::loader::eval_batch_of(ds, i, batch.max(1), net.pad_rule()).map_err(|e| e.to_string())?;
        let (n, h, w) = (b.names.len(), b.left.dim().2, b.left.dim().3);
        net.check_input(n, h, w, false).map_err(|e| format!("{} (padded to {h}x{w}): {e}", b.names[0]))?;
        for (k, pred) in predict_all(net, store, &b).into_iter().enumerate() {
            let gt = b.disp.index_axis(Axis(0), k).to_owned().into_dyn();
            let m = losses::metrics(&pred, &gt, maxdisp);
            each(i + k, &b.names[k], &m);
            out.push((b.names[k].clone(), m));
        }
        i += n;
    }
    Ok(out)
}

/// The disparity of every image of an evaluation batch, padding removed (`[H, W]` each).
pub fn predict_all<T: Float>(net: &Network, store: &mut ParamStore<T>, batch: &Batch) -> Vec<ArrayD<f32>> {
    let g = Graph::<T>::inference();
    let (left, right) = (g.constant(to_t(&batch.left)), g.constant(to_t(&batch.right)));
    let mut c = Ctx::new(&g, store, false);
    autograd::profile::mark();
    let out = net.forward(&mut c, &left, &right);
    let (top, right_pad) = batch.pad;
    (0..batch.names.len())
        .map(|k| {
            let d = out.disp[0].value().index_axis(Axis(0), k).mapv(|v| v.as_f64() as f32);
            let d = d.into_dimensionality::<autograd::ndarray::Ix2>().expect("[H, W]");
            unpad(&d, top, right_pad).into_dyn()
        })
        .collect()
}
