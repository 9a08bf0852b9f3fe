//! Writing PyTorch checkpoints without Python: `torch.save`'s zip format (the one PyTorch
//! 1.6 and later write and read), holding a state dict of tensors, bare or in the
//! container the published training scripts save and load (`{'epoch': N, 'model':
//! state_dict}` with DataParallel's `module.` before every key, as GwcNet's, PSMNet's,
//! MobileStereoNet's and PCW-Net's `--loadckpt` expect).
//!
//! The archive: `archive/data.pkl` (a protocol-2 pickle of an `OrderedDict` whose values
//! are `torch._utils._rebuild_tensor_v2(storage, 0, size, stride, False, OrderedDict())`,
//! each storage a persistent id `('storage', torch.FloatStorage, KEY, 'cpu', numel)`),
//! `archive/data/KEY` the storages' little-endian bytes (stored, 64-byte aligned, so
//! `torch.load(mmap=True)` can map them), `archive/byteorder` and `archive/version`.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use autograd::TensorData;

/// What the file holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Container {
    /// The state dict itself (`model.load_state_dict(torch.load(f))` on the bare network).
    StateDict,
    /// `{'epoch': epoch, 'model': state_dict}` with `module.` keys: the training scripts'
    /// checkpoint, for their `--loadckpt` (the network wrapped in `nn.DataParallel`).
    Training { epoch: usize },
}

/// Pickle opcodes (protocol 2), by name.
mod op {
    pub const PROTO: u8 = 0x80;
    pub const GLOBAL: u8 = b'c';
    pub const EMPTY_TUPLE: u8 = b')';
    pub const EMPTY_DICT: u8 = b'}';
    pub const REDUCE: u8 = b'R';
    pub const MARK: u8 = b'(';
    pub const TUPLE: u8 = b't';
    pub const BINUNICODE: u8 = b'X';
    pub const BININT: u8 = b'J';
    pub const LONG1: u8 = 0x8a;
    pub const BINPERSID: u8 = b'Q';
    pub const NEWFALSE: u8 = 0x89;
    pub const SETITEM: u8 = b's';
    pub const SETITEMS: u8 = b'u';
    pub const STOP: u8 = b'.';
}

/// A pickle being written.
struct Pickle(Vec<u8>);

impl Pickle {
    fn global(&mut self, module: &str, name: &str) {
        self.0.push(op::GLOBAL);
        self.0.extend_from_slice(format!("{module}\n{name}\n").as_bytes());
    }

    fn str(&mut self, s: &str) {
        self.0.push(op::BINUNICODE);
        self.0.extend_from_slice(&(s.len() as u32).to_le_bytes());
        self.0.extend_from_slice(s.as_bytes());
    }

    /// An integer: 4 bytes where it fits, else LONG1's little-endian two's complement.
    fn int(&mut self, v: i64) {
        if let Ok(small) = i32::try_from(v) {
            self.0.push(op::BININT);
            self.0.extend_from_slice(&small.to_le_bytes());
        } else {
            self.0.extend_from_slice(&[op::LONG1, 8]);
            self.0.extend_from_slice(&v.to_le_bytes());
        }
    }

    fn ints(&mut self, vs: &[usize]) {
        self.0.push(op::MARK);
        for &v in vs {
            self.int(v as i64);
        }
        self.0.push(op::TUPLE);
    }

    /// `collections.OrderedDict()`.
    fn ordered_dict(&mut self) {
        self.global("collections", "OrderedDict");
        self.0.extend_from_slice(&[op::EMPTY_TUPLE, op::REDUCE]);
    }

    /// A tensor over the whole of storage `key`, contiguous.
    fn tensor(&mut self, key: &str, storage: &str, shape: &[usize]) {
        let numel: usize = shape.iter().product();
        let mut strides = vec![1usize; shape.len()];
        for i in (0..shape.len().saturating_sub(1)).rev() {
            strides[i] = strides[i + 1] * shape[i + 1];
        }
        self.global("torch._utils", "_rebuild_tensor_v2");
        self.0.push(op::MARK);
        // the persistent id of the storage
        self.0.push(op::MARK);
        self.str("storage");
        self.global("torch", storage);
        self.str(key);
        self.str("cpu");
        self.int(numel as i64);
        self.0.extend_from_slice(&[op::TUPLE, op::BINPERSID]);
        self.int(0);
        self.ints(shape);
        self.ints(&strides);
        self.0.push(op::NEWFALSE);
        self.ordered_dict();
        self.0.extend_from_slice(&[op::TUPLE, op::REDUCE]);
    }
}

/// The storage type and little-endian bytes of a tensor.
fn storage(t: &TensorData) -> (&'static str, Vec<u8>) {
    match t {
        TensorData::F32(a) => ("FloatStorage", a.iter().flat_map(|v| v.to_le_bytes()).collect()),
        TensorData::F64(a) => ("DoubleStorage", a.iter().flat_map(|v| v.to_le_bytes()).collect()),
        TensorData::I64(a) => ("LongStorage", a.iter().flat_map(|v| v.to_le_bytes()).collect()),
    }
}

/// The bytes of a `torch.save` archive of `tensors` in `container`.
pub fn archive(tensors: &BTreeMap<String, TensorData>, container: Container) -> Result<Vec<u8>, String> {
    let mut p = Pickle(vec![op::PROTO, 2]);
    let prefix = match container {
        Container::StateDict => "",
        Container::Training { epoch } => {
            p.0.push(op::EMPTY_DICT);
            p.str("epoch");
            p.int(epoch as i64);
            p.0.push(op::SETITEM);
            p.str("model");
            "module."
        }
    };
    p.ordered_dict();
    let mut storages = Vec::with_capacity(tensors.len());
    if !tensors.is_empty() {
        p.0.push(op::MARK);
        for (i, (name, t)) in tensors.iter().enumerate() {
            let (kind, bytes) = storage(t);
            p.str(&format!("{prefix}{name}"));
            p.tensor(&i.to_string(), kind, t.shape());
            storages.push(bytes);
        }
        p.0.push(op::SETITEMS);
    }
    if let Container::Training { .. } = container {
        p.0.push(op::SETITEM);
    }
    p.0.push(op::STOP);

    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let stored = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    let aligned = stored.with_alignment(64);
    let mut put = |name: &str, bytes: &[u8], opts| -> Result<(), String> {
        zip.start_file(format!("archive/{name}"), opts).map_err(|e| format!("{name}: {e}"))?;
        zip.write_all(bytes).map_err(|e| format!("{name}: {e}"))
    };
    put("data.pkl", &p.0, stored)?;
    put("byteorder", b"little", stored)?;
    for (i, bytes) in storages.iter().enumerate() {
        put(&format!("data/{i}"), bytes, aligned)?;
    }
    put("version", b"3\n", stored)?;
    let cursor = zip.finish().map_err(|e| format!("zip archive: {e}"))?;
    Ok(cursor.into_inner())
}

/// Writes `tensors` to `path` as `torch.save` would, atomically.
pub fn save(path: &Path, tensors: &BTreeMap<String, TensorData>, container: Container) -> Result<(), String> {
    let bytes = archive(tensors, container).map_err(|e| format!("{}: {e}", path.display()))?;
    autograd::io::write_atomic(path, &bytes).map_err(|e| e.to_string())
}
