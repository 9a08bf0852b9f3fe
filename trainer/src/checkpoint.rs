//! Checkpoints: one safetensors file holding the model state under its PyTorch key names
//! (so `load_state_dict` takes it as is), the optimiser state under keys that begin with
//! `optimizer.`, and a metadata map (model, preset, maxdisp, epoch, step, the run's config
//! as JSON). Written atomically. Also the conversion of published PyTorch checkpoints.

use std::collections::BTreeMap;
use std::path::Path;

use autograd::{Float, LoadMode, LoadReport, ParamStore, TensorData, TensorFile};
use models::{Kind, Network, Preset};

use crate::optim::Optimizer;
use crate::torch::{strip_prefix, TorchCheckpoint};

/// What a checkpoint says about itself.
#[derive(Clone, Debug, PartialEq)]
pub struct Meta {
    pub model: Kind,
    pub preset: String,
    pub maxdisp: usize,
    pub epoch: usize,
    pub step: usize,
    /// The run's configuration as JSON (empty for converted files).
    pub config: String,
    /// PCW-Net's activation where it is not the published default (Mish).
    pub act: Option<String>,
}

impl Meta {
    pub fn to_map(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("format".into(), "scve/1".into()),
            ("model".into(), self.model.to_string()),
            ("preset".into(), self.preset.clone()),
            ("maxdisp".into(), self.maxdisp.to_string()),
            ("epoch".into(), self.epoch.to_string()),
            ("step".into(), self.step.to_string()),
            ("config".into(), self.config.clone()),
        ])
        .into_iter()
        .chain(self.act.clone().map(|a| ("act".to_string(), a)))
        .collect()
    }

    /// The metadata of a network built at `preset` outside a training run (a converted
    /// file): epoch and step 0, no configuration.
    pub fn converted(model: Kind, preset: &Preset, maxdisp: usize) -> Meta {
        Meta {
            model,
            preset: preset.name.to_string(),
            maxdisp,
            epoch: 0,
            step: 0,
            config: String::new(),
            act: preset.act.map(|a| a.name().to_string()),
        }
    }

    /// The preset this file's network was built at: its sizes and activation.
    pub fn preset(&self) -> Result<Preset, String> {
        let mut p: Preset = self.preset.parse()?;
        if let Some(a) = &self.act {
            p.act = Some(a.parse().map_err(|e| format!("metadata act: {e}"))?);
        }
        Ok(p)
    }

    /// Reads the metadata of a checkpoint file; `None` where a key is absent (a plain
    /// state dict), an error where one is malformed.
    pub fn from_map(m: &BTreeMap<String, String>) -> Result<Option<Meta>, String> {
        let (Some(model), Some(maxdisp)) = (m.get("model"), m.get("maxdisp")) else { return Ok(None) };
        let num =
            |k: &str| m.get(k).map_or(Ok(0), |v| v.parse::<usize>().map_err(|e| format!("metadata {k} '{v}': {e}")));
        Ok(Some(Meta {
            model: model.parse()?,
            preset: m.get("preset").cloned().unwrap_or_else(|| "official".into()),
            maxdisp: maxdisp.parse().map_err(|e| format!("metadata maxdisp '{maxdisp}': {e}"))?,
            epoch: num("epoch")?,
            step: num("step")?,
            config: m.get("config").cloned().unwrap_or_default(),
            act: m.get("act").cloned(),
        }))
    }
}

/// Writes the model state, the optimiser state (if any) and `meta` to `path` atomically.
pub fn save<T: Float>(
    path: &Path,
    store: &ParamStore<T>,
    opt: Option<&dyn Optimizer<T>>,
    meta: &Meta,
) -> Result<(), String> {
    let mut tensors = store.to_tensors("");
    if let Some(opt) = opt {
        tensors.extend(opt.to_tensors());
    }
    TensorFile { tensors, metadata: meta.to_map() }.write(path).map_err(|e| e.to_string())
}

/// The model tensors of a file (everything but `optimizer.*`).
pub fn model_tensors(file: &TensorFile) -> BTreeMap<String, TensorData> {
    file.tensors.iter().filter(|(k, _)| !k.starts_with("optimizer.")).map(|(k, v)| (k.clone(), v.clone())).collect()
}

/// Writes a model-only copy of checkpoint `src` to `out` (atomically): the model tensors
/// and the metadata, no optimiser state (a third of the size, for shipping a model).
/// Returns the tensors kept and dropped.
pub fn strip_optimizer(src: &Path, out: &Path) -> Result<(usize, usize), String> {
    let file = TensorFile::read(src).map_err(|e| e.to_string())?;
    Meta::from_map(&file.metadata)
        .map_err(|e| format!("{}: {e}", src.display()))?
        .ok_or_else(|| format!("{}: not one of our checkpoints (no model metadata)", src.display()))?;
    let tensors = model_tensors(&file);
    check_finite(&tensors, src)?;
    let kept = tensors.len();
    let dropped = file.tensors.len() - kept;
    TensorFile { tensors, metadata: file.metadata }.write(out).map_err(|e| e.to_string())?;
    Ok((kept, dropped))
}

/// An error naming the first tensor (by key order) holding a NaN or an infinity: weights
/// like that would only show up later as a non-finite loss.
pub fn check_finite(tensors: &BTreeMap<String, TensorData>, path: &Path) -> Result<(), String> {
    for (k, t) in tensors {
        let bad = match t {
            TensorData::F32(a) => a.iter().position(|v| !v.is_finite()),
            TensorData::F64(a) => a.iter().position(|v| !v.is_finite()),
            TensorData::I64(_) => None,
        };
        if let Some(i) = bad {
            return Err(format!("{}: tensor '{k}' holds a non-finite value (element {i})", path.display()));
        }
    }
    Ok(())
}

/// The model tensors of any checkpoint file and what it says about itself: ours
/// (safetensors, with metadata), or a published PyTorch one (`torch.save` zip or legacy;
/// `{'model': ..}`, `{'state_dict': ..}` or a bare state dict, `module.` stripped),
/// converted in memory, which says nothing (`None`). Non-finite values are an error naming
/// the tensor.
pub fn read_any(path: &Path) -> Result<(BTreeMap<String, TensorData>, Option<Meta>), String> {
    let mut head = [0u8; 9];
    let (n, len) = std::fs::File::open(path)
        .and_then(|mut f| Ok((std::io::Read::read(&mut f, &mut head)?, f.metadata()?.len())))
        .map_err(|e| format!("{}: {e}", path.display()))?;
    // safetensors: an 8-byte little-endian header length that fits the file, then the
    // header's JSON. Checked first: the length's low bytes may be anything, "PK" or 0x80
    // too.
    let header = u64::from_le_bytes(head[..8].try_into().expect("8 bytes"));
    let safetensors = n == 9 && head[8] == b'{' && header.checked_add(8).is_some_and(|end| end <= len);
    // a zip archive ("PK\x03\x04") or a pickle (protocol opcode 0x80) is PyTorch's
    if !safetensors && n >= 2 && (&head[..2] == b"PK" || head[0] == 0x80) {
        let (tensors, _) = torch_state_dict(path, None)?;
        check_finite(&tensors, path)?;
        return Ok((tensors, None));
    }
    let file = TensorFile::read(path).map_err(|e| e.to_string())?;
    let meta = Meta::from_map(&file.metadata).map_err(|e| format!("{}: {e}", path.display()))?;
    let tensors = model_tensors(&file);
    check_finite(&file.tensors, path)?;
    Ok((tensors, meta))
}

/// A PyTorch checkpoint's state dict, ready for our stores: `module.` stripped and missing
/// `num_batches_tracked` filled; and what was done (format, stripped, filled).
fn torch_state_dict(
    path: &Path,
    key: Option<&str>,
) -> Result<(BTreeMap<String, TensorData>, (&'static str, bool, usize)), String> {
    let ckpt = TorchCheckpoint::read(path)?;
    let raw = ckpt.state_dict(key).map_err(|e| format!("{}: {e}", path.display()))?;
    let stripped = raw.keys().all(|k| k.starts_with("module."));
    let mut tensors = if stripped { strip_prefix(raw, "module.") } else { raw };
    let filled = fill_batch_counts(&mut tensors);
    Ok((tensors, (ckpt.format, stripped, filled)))
}

/// Loads weights into `store` from any checkpoint ([`read_any`]): strictly, or with
/// `allow_fresh` (fine-tuning one network from another, e.g. SCVE from GwcNet-GC) letting
/// keys the file lacks keep their fresh initialisation; the report lists them. Unexpected
/// or mis-shaped keys are always errors.
pub fn load_weights<T: Float>(store: &mut ParamStore<T>, path: &Path, allow_fresh: bool) -> Result<LoadReport, String> {
    let (tensors, _) = read_any(path)?;
    if !allow_fresh {
        return store.load_tensors(&tensors, LoadMode::Strict, path).map_err(|e| e.to_string());
    }
    let report = store.load_tensors(&tensors, LoadMode::Partial, path).map_err(|e| e.to_string())?;
    if !report.unexpected.is_empty() || !report.mismatched.is_empty() {
        return Err(format!("{}: does not fit the model even with fresh keys allowed: {report}", path.display()));
    }
    Ok(report)
}

/// The preset whose network takes `tensors` strictly, trying official, small and tiny.
pub fn detect_preset(
    kind: Kind,
    maxdisp: usize,
    tensors: &BTreeMap<String, TensorData>,
    source: &Path,
) -> Result<Preset, String> {
    let mut first_err = None;
    for p in Preset::ALL {
        let (_, mut store) = Network::new::<f32>(kind, p, maxdisp, 0);
        match store.load_tensors(tensors, LoadMode::Strict, source) {
            Ok(_) => return Ok(p.clone()),
            Err(e) => {
                first_err.get_or_insert(e.to_string());
            }
        }
    }
    Err(format!(
        "the checkpoint's keys do not match {kind} (maxdisp {maxdisp}) at any preset; against official: {}",
        first_err.unwrap_or_default()
    ))
}

/// What [`convert`] found and wrote.
pub struct Converted {
    pub format: &'static str,
    pub tensors: usize,
    pub preset: Preset,
    pub stripped_prefix: bool,
    /// Batch norms whose missing `num_batches_tracked` was set to 0.
    pub filled_batch_counts: usize,
}

/// Reads a PyTorch checkpoint (zip or legacy; `{'model': ..}`, `{'state_dict': ..}` or a
/// bare state dict, with or without `module.`), checks it against `kind`, and writes our
/// safetensors with the metadata.
pub fn convert(src: &Path, out: &Path, kind: Kind, maxdisp: usize, key: Option<&str>) -> Result<Converted, String> {
    kind.check_maxdisp(maxdisp).map_err(|e| format!("{}: {e}", src.display()))?;
    let (tensors, (format, stripped_prefix, filled_batch_counts)) = torch_state_dict(src, key)?;
    let preset = detect_preset(kind, maxdisp, &tensors, src)?;
    let meta = Meta::converted(kind, &preset, maxdisp);
    let n = tensors.len();
    TensorFile { tensors, metadata: meta.to_map() }.write(out).map_err(|e| e.to_string())?;
    Ok(Converted { format, tensors: n, preset, stripped_prefix, filled_batch_counts })
}

/// Writes the model of our checkpoint `src` as a PyTorch checkpoint `out` (see
/// [`crate::torch::save`]), after loading it into its network (so a file that does not
/// fit its metadata fails before anything is written). Returns its metadata and the
/// number of tensors written.
pub fn export_torch(src: &Path, out: &Path, container: crate::torch::save::Container) -> Result<(Meta, usize), String> {
    let file = TensorFile::read(src).map_err(|e| e.to_string())?;
    let meta = Meta::from_map(&file.metadata).map_err(|e| format!("{}: {e}", src.display()))?.ok_or_else(|| {
        format!("{}: not one of our checkpoints (no model metadata); PyTorch's need no conversion", src.display())
    })?;
    // the network takes every tensor, strictly: the file is what its metadata says
    load_network(src, None, None)?;
    let tensors = model_tensors(&file);
    check_finite(&tensors, src)?;
    let container = match container {
        crate::torch::save::Container::Training { .. } => crate::torch::save::Container::Training { epoch: meta.epoch },
        c => c,
    };
    crate::torch::save::save(out, &tensors, container)?;
    Ok((meta, tensors.len()))
}

/// Adds `num_batches_tracked = 0` beside every batch norm that lacks it (checkpoints written
/// by PyTorch before 0.4.1, such as the published PSMNet ones, have none); returns how many.
/// The count only matters to a batch norm without momentum, which these networks never use.
fn fill_batch_counts(tensors: &mut BTreeMap<String, TensorData>) -> usize {
    let missing: Vec<String> = tensors
        .keys()
        .filter_map(|k| k.strip_suffix(".running_mean"))
        .map(|bn| format!("{bn}.num_batches_tracked"))
        .filter(|k| !tensors.contains_key(k))
        .collect();
    for k in &missing {
        tensors.insert(k.clone(), TensorData::I64(autograd::ndarray::ArrayD::zeros(autograd::ndarray::IxDyn(&[]))));
    }
    missing.len()
}

/// A network built from a checkpoint ([`read_any`]): model, preset and maxdisp from its
/// metadata; `model` and `maxdisp` override them, and are required for a file that does not
/// say (a PyTorch checkpoint, a bare state dict). Weights loaded strictly.
pub fn load_network(
    path: &Path,
    model: Option<Kind>,
    maxdisp: Option<usize>,
) -> Result<(Network, ParamStore<f32>, Meta), String> {
    let (tensors, meta) = read_any(path)?;
    let missing: Vec<&str> = [(model.is_none(), "--model"), (maxdisp.is_none(), "--maxdisp")]
        .into_iter()
        .filter(|&(absent, _)| absent && meta.is_none())
        .map(|(_, flag)| flag)
        .collect();
    if !missing.is_empty() {
        return Err(format!(
            "{}: the file does not say which network it holds or its maximum disparity (a PyTorch checkpoint or \
             a bare state dict); pass {} (networks: {})",
            path.display(),
            missing.join(" and "),
            Kind::names()
        ));
    }
    let kind = model.or(meta.as_ref().map(|m| m.model)).expect("checked");
    let maxdisp = maxdisp.or(meta.as_ref().map(|m| m.maxdisp)).expect("checked");
    kind.check_maxdisp(maxdisp).map_err(|e| format!("{}: {e}", path.display()))?;
    let preset = match meta.as_ref().map(Meta::preset) {
        Some(Ok(p)) if model.is_none() => p,
        _ => detect_preset(kind, maxdisp, &tensors, path)?,
    };
    let (net, mut store) = Network::new::<f32>(kind, &preset, maxdisp, 0);
    store.load_tensors(&tensors, LoadMode::Strict, path).map_err(|e| e.to_string())?;
    // the network as built; the run's place in training where the file records it
    let built = Meta::converted(kind, &preset, maxdisp);
    let meta = match meta {
        Some(m) => Meta { epoch: m.epoch, step: m.step, config: m.config, ..built },
        None => built,
    };
    Ok((net, store, meta))
}
