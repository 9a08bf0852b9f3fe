//! Whole-network parity cases (`"op": "model"`): the official network with the case's
//! weights (loaded strictly), its outputs, the training loss and its parts, parameter
//! gradients, and the batch-norm buffers after a train-mode forward.

use std::collections::BTreeMap;

use autograd::parity::{Case, ParityFile};
use autograd::{Float, Graph, LoadMode, TensorFile};
use losses::HeadConfig;
use models::{Ctx, Kind, Network, Preset};

use super::attrs::Attrs;
use super::{as_f64, check, CaseResult, Rules};

/// The head configuration a case's attributes describe (the paper's switches).
fn head_config(kind: Kind, a: &Attrs<'_>, maxdisp: usize) -> Result<HeadConfig, String> {
    if !kind.has_superpixels() {
        return Ok(trainer::step::default_head(kind, maxdisp));
    }
    let word = |k: &str| a.word(k).map(str::to_string);
    let mut cfg = HeadConfig { cell: a.usize("cell")?, ..HeadConfig::scve(maxdisp) };
    cfg.set_option("recon", "pos", &a.f64("pos_weight")?.to_string())?;
    cfg = cfg.with_switches(&word("ce")?, &word("recon")?, a.f64("lambda")?, a.f64("mu")?)?;
    Ok(cfg)
}

pub fn run<T: Float>(
    file: &ParityFile,
    case: &Case,
    rules: Rules,
    result: &mut CaseResult,
) -> Result<Option<()>, String> {
    let kind: Kind = case.model.as_deref().ok_or("model case without 'model'")?.parse()?;
    let attrs = Attrs::new(&case.name, &case.attrs);
    let train = match attrs.word("mode")? {
        "train" => true,
        "eval" => false,
        other => return Err(format!("case {}: mode '{other}' (train or eval)", case.name)),
    };
    let maxdisp = if kind.is_stereo() { attrs.usize("maxdisp")? } else { 16 };
    let weights = file.dir().join(case.weights.as_deref().ok_or("model case without 'weights'")?);
    let mut tensors = TensorFile::read(&weights).map_err(|e| e.to_string())?;
    let mut preset = Preset::OFFICIAL;
    if attrs.has("act") {
        preset.act = Some(attrs.word("act")?.parse().map_err(|e| format!("case {}: {e}", case.name))?);
    }
    let (net, mut store) = Network::new::<T>(kind, &preset, maxdisp, 0);
    if attrs.has("weights_rule") {
        apply_weights_rule(&attrs, &mut tensors.tensors, &store, &weights.display().to_string())?;
    }
    store.load_tensors(&tensors.tensors, LoadMode::Strict, &weights).map_err(|e| e.to_string())?;
    let mut net = net;
    if let Some(head) = net.head_mut() {
        head.top_k = attrs.usize("top_k")?;
        // the cell is the loss's (head_config); eval cases carry it too, so it is read here
        attrs.usize("cell")?;
    }
    let input = |name: &str| -> Result<_, String> {
        let key = case.inputs.get(name).ok_or_else(|| format!("case {}: input '{name}' missing", case.name))?;
        file.tensor(case, key)?.to_float::<T>().ok_or_else(|| format!("input '{name}' is not float"))
    };
    // eval cases ask no gradients: they run as inference does, on a graph that records
    // nothing (so with batch norm folded into the convolutions)
    let g = if train { Graph::<T>::new() } else { Graph::<T>::inference() };
    let mut outputs = BTreeMap::new();
    let mut ctx = Ctx::new(&g, &mut store, train);
    let leaves = ctx.params.clone();
    let mut total = None;
    if kind == Kind::SpixelNet {
        let image = g.constant(input("image")?);
        outputs.insert("q".to_string(), net.spixel_q(&mut ctx, &image));
    } else {
        let (left, right) = (g.constant(input("left")?), g.constant(input("right")?));
        let out = net.forward(&mut ctx, &left, &right);
        if let Some(init) = &out.init {
            outputs.insert("init".to_string(), init.clone());
        }
        if !train {
            outputs.insert("disp".to_string(), out.disp[0].clone());
        } else {
            for (i, d) in out.disp.iter().enumerate() {
                outputs.insert(format!("disp{i}"), d.clone());
            }
            for (i, c) in out.conf.iter().enumerate() {
                outputs.insert(format!("conf{i}"), c.clone());
            }
            if let Some(q) = &out.q {
                outputs.insert("q".to_string(), q.clone());
            }
            let cfg = head_config(kind, &attrs, maxdisp)?;
            let dgt = input("dgt")?;
            let parts = trainer::step::network_loss(&cfg, &out, &left, &dgt, None);
            outputs.insert("loss".to_string(), parts.total.clone());
            // every term by its name; one not computed (weight 0) is 0, as the reference has it
            for name in losses::registry::names() {
                let v = parts.get(name).cloned().unwrap_or_else(|| g.scalar(T::zero()));
                outputs.insert(format!("loss_{name}"), v);
            }
            total = Some(parts.total);
        }
    }
    drop(ctx);
    for (name, key) in &case.outputs {
        let v = outputs.get(name).ok_or_else(|| format!("output '{name}' not produced"))?;
        check(result, &format!("output {name}"), v.shape(), &as_f64(v.value()), file.tensor(case, key)?, rules.values)?;
    }
    for (name, key) in &case.buffers_after {
        let b = store.buffer(name);
        check(result, &format!("buffer {name}"), b.shape(), &as_f64(b), file.tensor(case, key)?, rules.values)?;
    }
    if !case.grads.is_empty() {
        let total = total.ok_or("gradients asked of a case without a loss")?;
        let grads = total.backward();
        for (name, key) in &case.grads {
            let leaf = leaves.get(name).ok_or_else(|| format!("gradient of unknown parameter '{name}'"))?;
            let gv = grads.get_or_zeros(leaf);
            check(result, &format!("grad {name}"), gv.shape(), &as_f64(&gv), file.tensor(case, key)?, rules.grads)?;
        }
    }
    attrs.check_all_used()?;
    Ok(Some(()))
}

/// Completes a weights file by the case's weights rule ([`super::weights_rule`]), after
/// checking the rule's name and its sample values against our implementation of it.
fn apply_weights_rule<T: Float>(
    attrs: &Attrs<'_>,
    tensors: &mut BTreeMap<String, autograd::TensorData>,
    store: &autograd::ParamStore<T>,
    file: &str,
) -> Result<(), String> {
    use super::weights_rule::{complete, tensor, NAME};
    let rule = attrs.word("weights_rule")?;
    if !rule.starts_with(NAME) {
        return Err(format!(
            "case {}: weights rule '{}' (known: {NAME})",
            attrs.case,
            rule.split('.').next().unwrap_or(rule)
        ));
    }
    let threshold = attrs.usize("weights_rule_threshold")?;
    if attrs.has("weights_rule_samples") {
        let samples = attrs.json("weights_rule_samples")?.as_object().ok_or("weights_rule_samples is not a map")?;
        for (key, s) in samples {
            let shape: Vec<usize> = serde_json::from_value(s["shape"].clone()).map_err(|e| format!("{key}: {e}"))?;
            let index: Vec<usize> = serde_json::from_value(s["index"].clone()).map_err(|e| format!("{key}: {e}"))?;
            let want: Vec<f64> = serde_json::from_value(s["value"].clone()).map_err(|e| format!("{key}: {e}"))?;
            let t = tensor(key, &shape);
            let flat = t.as_slice().expect("standard layout");
            for (&i, &v) in index.iter().zip(&want) {
                // the case writes the float32 value in decimal: compare as float32
                if flat[i] != v as f32 {
                    return Err(format!(
                        "case {}: weights rule sample {key}[{i}] is {} here, {v} in the case",
                        attrs.case, flat[i]
                    ));
                }
            }
        }
    }
    complete(tensors, store, threshold, file)?;
    Ok(())
}
