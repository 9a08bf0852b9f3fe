//! safetensors files: f32, f64 and i64 tensors plus a string metadata map. Writes are
//! atomic (a temporary file beside the target, then a rename), so a crash never leaves a
//! half-written checkpoint under the real name.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use ndarray::{ArrayD, IxDyn};
use safetensors::tensor::{Dtype, SafeTensors, View};

use crate::{DType, Float};

/// Errors of file I/O; each names the file (and key) at fault.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a valid safetensors file: {msg}")]
    Format { path: PathBuf, msg: String },
    #[error("{path}: tensor '{key}': {msg}")]
    Tensor { path: PathBuf, key: String, msg: String },
    #[error("{path}: {msg}")]
    Keys { path: PathBuf, msg: String },
}

/// One tensor as stored in a file.
#[derive(Clone, Debug, PartialEq)]
pub enum TensorData {
    F32(ArrayD<f32>),
    F64(ArrayD<f64>),
    I64(ArrayD<i64>),
}

impl TensorData {
    /// Shape of the tensor.
    pub fn shape(&self) -> &[usize] {
        match self {
            TensorData::F32(a) => a.shape(),
            TensorData::F64(a) => a.shape(),
            TensorData::I64(a) => a.shape(),
        }
    }

    /// Name of the stored dtype, as safetensors spells it.
    pub fn dtype_name(&self) -> &'static str {
        match self {
            TensorData::F32(_) => "F32",
            TensorData::F64(_) => "F64",
            TensorData::I64(_) => "I64",
        }
    }

    /// A float tensor converted to `T` (f32 <-> f64); `None` for integer tensors.
    pub fn to_float<T: Float>(&self) -> Option<ArrayD<T>> {
        match self {
            TensorData::F32(a) => Some(a.mapv(|v| T::from_f64(v as f64))),
            TensorData::F64(a) => Some(a.mapv(T::from_f64)),
            TensorData::I64(_) => None,
        }
    }

    /// An integer tensor; `None` for float tensors.
    pub fn as_i64(&self) -> Option<&ArrayD<i64>> {
        match self {
            TensorData::I64(a) => Some(a),
            _ => None,
        }
    }

    /// Wraps a float array in the variant of its element type.
    pub fn from_float<T: Float>(a: &ArrayD<T>) -> TensorData {
        match T::DTYPE {
            DType::F32 => TensorData::F32(a.mapv(|v| v.as_f64() as f32)),
            DType::F64 => TensorData::F64(a.mapv(|v| v.as_f64())),
        }
    }

    fn bytes(&self) -> Vec<u8> {
        fn le<A: Copy, const N: usize>(a: &ArrayD<A>, f: impl Fn(A) -> [u8; N]) -> Vec<u8> {
            let mut out = Vec::with_capacity(a.len() * N);
            for &v in a.iter() {
                out.extend_from_slice(&f(v));
            }
            out
        }
        match self {
            TensorData::F32(a) => le(a, f32::to_le_bytes),
            TensorData::F64(a) => le(a, f64::to_le_bytes),
            TensorData::I64(a) => le(a, i64::to_le_bytes),
        }
    }
}

/// The contents of a safetensors file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TensorFile {
    pub tensors: BTreeMap<String, TensorData>,
    pub metadata: BTreeMap<String, String>,
}

struct Raw {
    dtype: Dtype,
    shape: Vec<usize>,
    data: Vec<u8>,
}

impl View for &Raw {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.data)
    }
    fn data_len(&self) -> usize {
        self.data.len()
    }
}

fn decode<A, const N: usize>(bytes: &[u8], f: impl Fn([u8; N]) -> A) -> Vec<A> {
    bytes.chunks_exact(N).map(|c| f(c.try_into().expect("chunk of N bytes"))).collect()
}

impl TensorFile {
    /// Reads a safetensors file (F32, F64 and I64 tensors).
    pub fn read(path: impl AsRef<Path>) -> Result<TensorFile, IoError> {
        let path = path.as_ref();
        let bytes = fs::read(path).map_err(|source| IoError::Io { path: path.into(), source })?;
        Self::from_bytes(&bytes, path)
    }

    /// Parses safetensors bytes; `path` is only used in error messages.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<TensorFile, IoError> {
        let fmt_err = |e: safetensors::SafeTensorError| IoError::Format { path: path.into(), msg: e.to_string() };
        let (_, meta) = SafeTensors::read_metadata(bytes).map_err(fmt_err)?;
        let st = SafeTensors::deserialize(bytes).map_err(fmt_err)?;
        let mut tensors = BTreeMap::new();
        for (key, view) in st.tensors() {
            let shape = view.shape().to_vec();
            let dim = IxDyn(&shape);
            let tensor_err = |msg: String| IoError::Tensor { path: path.into(), key: key.clone(), msg };
            let data = view.data();
            let t = match view.dtype() {
                Dtype::F32 => TensorData::F32(
                    ArrayD::from_shape_vec(dim, decode(data, f32::from_le_bytes))
                        .map_err(|e| tensor_err(e.to_string()))?,
                ),
                Dtype::F64 => TensorData::F64(
                    ArrayD::from_shape_vec(dim, decode(data, f64::from_le_bytes))
                        .map_err(|e| tensor_err(e.to_string()))?,
                ),
                Dtype::I64 => TensorData::I64(
                    ArrayD::from_shape_vec(dim, decode(data, i64::from_le_bytes))
                        .map_err(|e| tensor_err(e.to_string()))?,
                ),
                other => return Err(tensor_err(format!("dtype {other:?} is not supported (F32, F64, I64 are)"))),
            };
            tensors.insert(key, t);
        }
        let metadata = meta.metadata().clone().unwrap_or_default().into_iter().collect();
        Ok(TensorFile { tensors, metadata })
    }

    /// Serialises to safetensors bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, String> {
        let raws: Vec<(String, Raw)> = self
            .tensors
            .iter()
            .map(|(k, t)| {
                let dtype = match t {
                    TensorData::F32(_) => Dtype::F32,
                    TensorData::F64(_) => Dtype::F64,
                    TensorData::I64(_) => Dtype::I64,
                };
                (k.clone(), Raw { dtype, shape: t.shape().to_vec(), data: t.bytes() })
            })
            .collect();
        let meta: Option<HashMap<String, String>> =
            if self.metadata.is_empty() { None } else { Some(self.metadata.clone().into_iter().collect()) };
        safetensors::serialize(raws.iter().map(|(k, r)| (k.as_str(), r)), meta).map_err(|e| e.to_string())
    }

    /// Writes atomically: a temporary file in the same folder, synced, then renamed.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<(), IoError> {
        let path = path.as_ref();
        let bytes = self.to_bytes().map_err(|msg| IoError::Format { path: path.into(), msg })?;
        write_atomic(path, &bytes)
    }
}

/// Test-only: sleeps the milliseconds the environment variable `var` names, if any, so that
/// a test can kill a process at that point (inside an atomic write, between a checkpoint and
/// its validation). Unset, it costs one environment read.
pub fn test_hold(var: &str) {
    if let Some(ms) = std::env::var(var).ok().and_then(|v| v.parse::<u64>().ok()) {
        std::thread::sleep(std::time::Duration::from_millis(ms));
    }
}

/// Test-only: a write to a path that contains the text of `SCVE_TEST_FAIL_WRITES` fails as
/// on a full disk, so that tests can check what a failed write leaves behind.
fn test_fail_write(path: &Path) -> std::io::Result<()> {
    match std::env::var("SCVE_TEST_FAIL_WRITES") {
        Ok(pat) if !pat.is_empty() && path.to_string_lossy().contains(&pat) => {
            Err(std::io::Error::new(std::io::ErrorKind::StorageFull, "no space left on device (injected)"))
        }
        _ => Ok(()),
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    let io = |source| IoError::Io { path: path.into(), source };
    let name = path.file_name().ok_or_else(|| IoError::Keys { path: path.into(), msg: "not a file path".into() })?;
    let tmp = path.with_file_name(format!(".{}.{}.tmp", name.to_string_lossy(), std::process::id()));
    let result = (|| {
        let mut f = fs::File::create(&tmp)?;
        test_fail_write(path)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        test_hold("SCVE_TEST_HOLD_WRITE_MS");
        fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result.map_err(io)
}
