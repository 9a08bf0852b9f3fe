//! Reader of the PyTorch parity files (`"format": "parity/1"`): a JSON list of cases and
//! the safetensors file of their tensors. The runner that executes cases lives in the
//! root crate (`scve parity`), where every op is in reach.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::io::{IoError, TensorData, TensorFile};

/// One reference case: an op (or a whole network) with inputs, expected outputs and
/// gradients, each named by a key into the tensor file.
#[derive(Clone, Debug, Deserialize)]
pub struct Case {
    pub name: String,
    pub op: String,
    #[serde(default)]
    pub attrs: serde_json::Map<String, serde_json::Value>,
    pub inputs: BTreeMap<String, String>,
    pub outputs: BTreeMap<String, String>,
    #[serde(default)]
    pub grad_outputs: BTreeMap<String, String>,
    #[serde(default)]
    pub grads: BTreeMap<String, String>,
    #[serde(default)]
    pub buffers_after: BTreeMap<String, String>,
    /// Network cases: the model kind and its weights file (beside the JSON).
    #[serde(default)]
    pub model: Option<String>,
    #[serde(default)]
    pub weights: Option<String>,
    pub rtol: f64,
    pub atol: f64,
}

#[derive(Deserialize)]
struct Header {
    format: String,
    tensors: String,
    cases: Vec<Case>,
}

/// A parity file with its tensors loaded.
#[derive(Debug)]
pub struct ParityFile {
    pub path: PathBuf,
    pub cases: Vec<Case>,
    pub tensors: TensorFile,
}

impl ParityFile {
    /// Reads `FILE.json` and the tensor file it names (relative to the JSON's folder).
    pub fn read(path: impl AsRef<Path>) -> Result<ParityFile, IoError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| IoError::Io { path: path.into(), source })?;
        let header: Header = serde_json::from_str(&text)
            .map_err(|e| IoError::Format { path: path.into(), msg: format!("parity JSON: {e}") })?;
        if header.format != "parity/1" {
            return Err(IoError::Format {
                path: path.into(),
                msg: format!("format '{}' (expected parity/1)", header.format),
            });
        }
        let tensors = TensorFile::read(path.parent().unwrap_or(Path::new(".")).join(&header.tensors))?;
        Ok(ParityFile { path: path.into(), cases: header.cases, tensors })
    }

    /// The folder holding the JSON (where weights files are looked up).
    pub fn dir(&self) -> &Path {
        self.path.parent().unwrap_or(Path::new("."))
    }

    /// A tensor by key, or an error naming the key and the case.
    pub fn tensor(&self, case: &Case, key: &str) -> Result<&TensorData, String> {
        self.tensors
            .tensors
            .get(key)
            .ok_or_else(|| format!("case {}: tensor '{key}' missing from the tensor file", case.name))
    }
}

/// The PyTorch comparison rule: every element within `atol + rtol * max|want|`. Returns
/// (max abs error, max abs error / max|want|, passed).
pub fn compare(got: &[f64], want: &[f64], rtol: f64, atol: f64) -> (f64, f64, bool) {
    assert_eq!(got.len(), want.len());
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut max_err = 0.0f64;
    let mut ok = true;
    for (g, w) in got.iter().zip(want) {
        let e = (g - w).abs();
        // written negated so that a NaN error fails
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !(e <= atol + rtol * scale) {
            ok = false;
        }
        max_err = if e.is_nan() { f64::INFINITY } else { max_err.max(e) };
    }
    let rel = if scale > 0.0 { max_err / scale } else { max_err };
    (max_err, rel, ok)
}
