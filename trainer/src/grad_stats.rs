//! Per-term gradient statistics (`scve train --grad-stats N`): how each loss term pulls on
//! the parameters it shares with the regression term.
//!
//! On a statistics step, before the update and on the same batch, each term of nonzero
//! weight gets a forward and a backward of its own contribution alone (`weight * term`,
//! so that norms compare what each term adds to the total gradient), on a copy of the
//! parameters and buffers (batch norm's running statistics of the real step stay as they
//! are). For each term `t` and the regression term's gradient `r`, over the parameter
//! elements both reach (for `regression` itself, every element it reaches):
//!
//! - `norm`: `||g_t||_2`;
//! - `cos`: `<g_t, r> / (||g_t|| ||r||)`;
//! - `disagree`: the fraction of those elements, of nonzero gradient in both, where the
//!   signs of `g_t` and `r` differ;
//!
//! for all shared parameters and per group: `feature` (the feature extractor),
//! `aggregation` (cost aggregation, excitation, classifiers), `superpixel` (the superpixel
//! branch) and `head` (the confidence heads). A term that shares nothing with the regression
//! term in a group has no row for it. Cost: one extra forward and backward per term on
//! those steps (an SCVE step with its four terms takes about five times as long).

use std::collections::HashMap;

use autograd::ndarray::ArrayD;
use autograd::{Float, Graph, ParamStore};
use losses::HeadConfig;
use models::{Ctx, StereoModel};
use serde_json::{json, Value};

use super::step::to_t;
use crate::data::loader::Batch;

/// One row: a term's statistics over one group of shared parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct GradRow {
    pub term: &'static str,
    pub group: &'static str,
    pub norm: f64,
    pub cos: f64,
    pub disagree: f64,
    /// Shared parameter elements compared.
    pub elements: usize,
}

impl GradRow {
    /// The row as `metrics.jsonl` has it (`split: "grad"`).
    pub fn json(&self, epoch: usize, step: usize) -> Value {
        json!({"split": "grad", "epoch": epoch, "step": step, "term": self.term, "group": self.group,
            "norm": self.norm, "cos": self.cos, "disagree": self.disagree, "elements": self.elements})
    }
}

/// The group of a parameter, by its (official) name.
pub fn group(name: &str) -> &'static str {
    match name.split('.').next().unwrap_or("") {
        "feature_extraction" => "feature",
        "branch" => "superpixel",
        "conf" => "head",
        _ => "aggregation",
    }
}

/// The groups in the order rows are written.
pub const GROUPS: [&str; 5] = ["all", "feature", "aggregation", "superpixel", "head"];

/// The gradient of each term of nonzero weight alone (`weight * term`), by parameter name.
fn term_gradients<T: Float, M: StereoModel>(
    net: &M,
    store: &ParamStore<T>,
    head: &HeadConfig,
    batch: &Batch,
) -> Vec<(&'static str, HashMap<String, ArrayD<T>>)> {
    let active: Vec<(&'static str, f64)> = head.weights.iter().copied().filter(|(_, w)| *w != 0.0).collect();
    active
        .iter()
        .map(|&(term, w)| {
            let mut alone = head.clone();
            for (n, _) in &active {
                alone.set_weight(n, if *n == term { w } else { 0.0 }).expect("a registered term");
            }
            let mut copy = store.clone();
            let g = Graph::<T>::new();
            let (left, right) = (g.constant(to_t(&batch.left)), g.constant(to_t(&batch.right)));
            let dgt: ArrayD<T> = to_t(&batch.disp);
            let (total, leaves) = {
                let mut c = Ctx::new(&g, &mut copy, true).with_kernels(head.kernels);
                let out = net.forward(&mut c, &left, &right);
                (losses::total_loss(&alone, &out, None, &left, &dgt).total, c.params)
            };
            (term, total.backward().into_named(&leaves))
        })
        .collect()
}

/// Statistics of `g` against `r` over the elements of the parameters both have (where
/// `keep(name)`), `None` when they share none.
pub fn compare<T: Float>(
    term: &'static str,
    group: &'static str,
    g: &HashMap<String, ArrayD<T>>,
    r: &HashMap<String, ArrayD<T>>,
    keep: impl Fn(&str) -> bool,
) -> Option<GradRow> {
    let mut names: Vec<&String> = g.keys().filter(|k| r.contains_key(*k) && keep(k)).collect();
    // a fixed order: the same sums, so the same bits, in every run
    names.sort();
    if names.is_empty() {
        return None;
    }
    let (mut gg, mut rr, mut gr, mut both, mut differ, mut elements) = (0.0, 0.0, 0.0, 0usize, 0usize, 0usize);
    for n in names {
        for (a, b) in g[n].iter().zip(r[n].iter()) {
            let (a, b) = (a.as_f64(), b.as_f64());
            gg += a * a;
            rr += b * b;
            gr += a * b;
            elements += 1;
            if a != 0.0 && b != 0.0 {
                both += 1;
                differ += ((a > 0.0) != (b > 0.0)) as usize;
            }
        }
    }
    let cos = if gg > 0.0 && rr > 0.0 { gr / (gg.sqrt() * rr.sqrt()) } else { 0.0 };
    Some(GradRow { term, group, norm: gg.sqrt(), cos, disagree: differ as f64 / both.max(1) as f64, elements })
}

/// Every row of one statistics step: per term of nonzero weight (registry order) and
/// group. Without a regression term (weight 0) there is nothing to compare with: no rows.
pub fn grad_stats<T: Float, M: StereoModel>(
    net: &M,
    store: &ParamStore<T>,
    head: &HeadConfig,
    batch: &Batch,
) -> Vec<GradRow> {
    let grads = term_gradients(net, store, head, batch);
    let Some((_, r)) = grads.iter().find(|(t, _)| *t == "regression") else { return Vec::new() };
    let mut rows = Vec::new();
    for (term, g) in &grads {
        for grp in GROUPS {
            let keep = |n: &str| grp == "all" || group(n) == grp;
            rows.extend(compare(term, grp, g, r, keep));
        }
    }
    rows
}
