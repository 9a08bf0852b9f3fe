//! Reading PyTorch checkpoints without Python: `torch.save`'s zip format (PyTorch >= 1.6)
//! and its legacy format (a sequence of pickles followed by raw storages), as the
//! published GwcNet, SpixelFCN and SCVE code wrote them.

pub mod pickle;
pub mod save;

use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::path::Path;

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::TensorData;
use pickle::{TensorRef, Value};

/// A loaded checkpoint: its top-level object and the raw bytes of every storage by key.
pub struct TorchCheckpoint {
    pub root: Value,
    storages: HashMap<String, Vec<u8>>,
    /// "zip" or "legacy".
    pub format: &'static str,
}

/// Magic number that opens a legacy checkpoint (`0x1950a86a20f9469cfc6c`), little endian.
const LEGACY_MAGIC: [u8; 10] = [0x6c, 0xfc, 0x9c, 0x46, 0xf9, 0x20, 0x6a, 0xa8, 0x50, 0x19];

fn err(path: &Path, msg: impl std::fmt::Display) -> String {
    format!("{}: {msg}", path.display())
}

impl TorchCheckpoint {
    /// Reads either format; errors name the file and what is wrong with it.
    pub fn read(path: &Path) -> Result<TorchCheckpoint, String> {
        let bytes = std::fs::read(path).map_err(|e| err(path, e))?;
        if bytes.starts_with(b"PK\x03\x04") {
            Self::read_zip(path, &bytes)
        } else if bytes.len() > 2 && bytes[0] == 0x80 {
            Self::read_legacy(path, &bytes)
        } else {
            Err(err(path, "not a PyTorch checkpoint (neither a torch.save zip archive nor a legacy pickle)"))
        }
    }

    fn read_zip(path: &Path, bytes: &[u8]) -> Result<TorchCheckpoint, String> {
        let mut zip =
            zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(|e| err(path, format!("zip archive: {e}")))?;
        let names: Vec<String> = zip.file_names().map(str::to_string).collect();
        let pkl = names
            .iter()
            .find(|n| n.ends_with("/data.pkl") || *n == "data.pkl")
            .ok_or_else(|| err(path, "zip archive without data.pkl: not a torch.save file"))?;
        let prefix = pkl.trim_end_matches("data.pkl").to_string();
        let mut read = |name: &str| -> Result<Vec<u8>, String> {
            let mut f = zip.by_name(name).map_err(|e| err(path, format!("{name}: {e}")))?;
            let mut v = Vec::new();
            f.read_to_end(&mut v).map_err(|e| err(path, format!("{name}: {e}")))?;
            Ok(v)
        };
        let data = read(pkl)?;
        if let Ok(order) = read(&format!("{prefix}byteorder")) {
            if order != b"little" {
                return Err(err(path, format!("byte order '{}' is not supported", String::from_utf8_lossy(&order))));
            }
        }
        let mut pos = 0;
        let root = pickle::load(&data, &mut pos).map_err(|e| err(path, format!("data.pkl: {e}")))?;
        let mut storages = HashMap::new();
        for name in &names {
            if let Some(key) = name.strip_prefix(&format!("{prefix}data/")) {
                storages.insert(key.to_string(), read(name)?);
            }
        }
        Ok(TorchCheckpoint { root, storages, format: "zip" })
    }

    fn read_legacy(path: &Path, bytes: &[u8]) -> Result<TorchCheckpoint, String> {
        let mut pos = 0;
        let next =
            |what: &str, pos: &mut usize| pickle::load(bytes, pos).map_err(|e| err(path, format!("{what}: {e}")));
        match next("magic number", &mut pos)? {
            Value::Bytes(b) if b == LEGACY_MAGIC => {}
            _ => return Err(err(path, "a pickle, but not a PyTorch checkpoint (wrong magic number)")),
        }
        let protocol = next("protocol version", &mut pos)?;
        if protocol != Value::Int(1001) {
            return Err(err(path, format!("legacy protocol {protocol:?} (1001 expected)")));
        }
        next("system info", &mut pos)?;
        let root = next("checkpoint", &mut pos)?;
        let keys = match next("storage keys", &mut pos)? {
            Value::List(k) => k,
            other => return Err(err(path, format!("storage key list is {other:?}"))),
        };
        // element sizes, from the storages the checkpoint references
        let mut kinds = HashMap::new();
        collect_storages(&root, &mut kinds);
        let mut storages = HashMap::new();
        for k in keys {
            let Value::Str(key) = k else { return Err(err(path, "storage key is not a string")) };
            let kind = kinds.get(&key).ok_or_else(|| err(path, format!("storage {key} is not referenced")))?;
            let size = element_size(kind).ok_or_else(|| err(path, format!("storage type {kind} is not supported")))?;
            let head = bytes.get(pos..pos + 8).ok_or_else(|| err(path, format!("truncated before storage {key}")))?;
            let numel = u64::from_le_bytes(head.try_into().expect("8 bytes")) as usize;
            pos += 8;
            let len = numel.checked_mul(size).ok_or_else(|| err(path, "storage size overflows"))?;
            let data = bytes
                .get(pos..pos + len)
                .ok_or_else(|| err(path, format!("truncated inside storage {key} ({numel} elements)")))?;
            storages.insert(key, data.to_vec());
            pos += len;
        }
        Ok(TorchCheckpoint { root, storages, format: "legacy" })
    }

    /// The state dict: `root['model']` (GwcNet), `root['state_dict']` (SpixelFCN), or the
    /// root itself; `key` forces one. Keys keep their names (see [`strip_prefix`]).
    pub fn state_dict(&self, key: Option<&str>) -> Result<BTreeMap<String, TensorData>, String> {
        let dict = match key {
            Some(k) => self.root.get(k).ok_or_else(|| format!("checkpoint has no '{k}' entry"))?,
            None => ["model", "state_dict"].iter().find_map(|k| self.root.get(k)).unwrap_or(&self.root),
        };
        let Value::Dict(items) = dict else { return Err("the state dict is not a dict".into()) };
        let mut out = BTreeMap::new();
        for (k, v) in items {
            let (Value::Str(name), Value::Tensor(t)) = (k, v) else { continue };
            out.insert(name.clone(), self.tensor(name, t)?);
        }
        if out.is_empty() {
            return Err("no tensors in the state dict".into());
        }
        Ok(out)
    }

    fn tensor(&self, name: &str, t: &TensorRef) -> Result<TensorData, String> {
        let raw =
            self.storages.get(&t.storage.key).ok_or_else(|| format!("{name}: storage {} missing", t.storage.key))?;
        let size = element_size(&t.storage.kind)
            .ok_or_else(|| format!("{name}: storage type {} is not supported", t.storage.kind))?;
        // a checkpoint's tensors are views no larger than their storages: checked before
        // allocating, so a corrupted shape cannot ask for more memory than the file holds
        let n = t.shape.iter().try_fold(1usize, |acc, &s| acc.checked_mul(s));
        let stored = raw.len() / size;
        let n = match n {
            Some(n) if n <= stored.max(1) && t.stride.len() == t.shape.len() => n,
            _ => {
                return Err(format!(
                    "{name}: shape {:?} (strides {:?}) does not fit its storage of {stored} elements",
                    t.shape, t.stride
                ))
            }
        };
        let past = || format!("{name}: view reaches past its storage");
        let mut idx = Vec::with_capacity(n);
        for flat in 0..n {
            let mut rem = flat;
            let mut at = t.offset;
            for (&s, &st) in t.shape.iter().zip(&t.stride).rev() {
                at = (rem % s).checked_mul(st).and_then(|v| v.checked_add(at)).ok_or_else(past)?;
                rem /= s;
            }
            if at >= stored {
                return Err(past());
            }
            idx.push(at);
        }
        // every element of the view, decoded from its little-endian bytes
        fn read<A, const N: usize>(raw: &[u8], idx: &[usize], shape: &[usize], f: impl Fn([u8; N]) -> A) -> ArrayD<A> {
            let v = idx.iter().map(|&i| f(raw[i * N..(i + 1) * N].try_into().expect("N bytes"))).collect();
            ArrayD::from_shape_vec(IxDyn(shape), v).expect("one element per index")
        }
        let (idx, sh) = (&idx[..], &t.shape[..]);
        Ok(match t.storage.kind.as_str() {
            "FloatStorage" => TensorData::F32(read(raw, idx, sh, f32::from_le_bytes)),
            "DoubleStorage" => TensorData::F64(read(raw, idx, sh, f64::from_le_bytes)),
            "LongStorage" => TensorData::I64(read(raw, idx, sh, i64::from_le_bytes)),
            "IntStorage" => TensorData::I64(read(raw, idx, sh, |b| i32::from_le_bytes(b) as i64)),
            "HalfStorage" => TensorData::F32(read(raw, idx, sh, |b| f16_to_f32(u16::from_le_bytes(b)))),
            "BFloat16Storage" => {
                TensorData::F32(read(raw, idx, sh, |b| f32::from_bits((u16::from_le_bytes(b) as u32) << 16)))
            }
            other => return Err(format!("{name}: storage type {other} is not supported")),
        })
    }
}

/// Removes a key prefix (`module.` of DataParallel) wherever it is present.
pub fn strip_prefix(tensors: BTreeMap<String, TensorData>, prefix: &str) -> BTreeMap<String, TensorData> {
    tensors.into_iter().map(|(k, v)| (k.strip_prefix(prefix).map(str::to_string).unwrap_or(k), v)).collect()
}

fn collect_storages(v: &Value, out: &mut HashMap<String, String>) {
    match v {
        Value::Storage(s) => {
            out.insert(s.key.clone(), s.kind.clone());
        }
        Value::Tensor(t) => {
            out.insert(t.storage.key.clone(), t.storage.kind.clone());
        }
        Value::Tuple(items) | Value::List(items) => items.iter().for_each(|i| collect_storages(i, out)),
        Value::Dict(items) => items.iter().for_each(|(k, v)| {
            collect_storages(k, out);
            collect_storages(v, out)
        }),
        Value::Call(f, a) => {
            collect_storages(f, out);
            collect_storages(a, out)
        }
        _ => {}
    }
}

fn element_size(kind: &str) -> Option<usize> {
    Some(match kind {
        "FloatStorage" | "IntStorage" => 4,
        "DoubleStorage" | "LongStorage" => 8,
        "HalfStorage" | "BFloat16Storage" => 2,
        _ => return None,
    })
}

fn f16_to_f32(h: u16) -> f32 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = ((h >> 10) & 0x1f) as i32;
    let frac = (h & 0x3ff) as f32;
    sign * match exp {
        0 => frac * 2f32.powi(-24),
        31 => {
            if frac == 0.0 {
                f32::INFINITY
            } else {
                f32::NAN
            }
        }
        e => (1.0 + frac / 1024.0) * 2f32.powi(e - 15),
    }
}
