//! The subset of Python's pickle that `torch.save` uses for state dicts (protocols 2-4):
//! dicts, lists, tuples, strings, numbers, globals, `REDUCE`/`BUILD`, and persistent ids
//! for tensor storages. Objects are not executed: the few callables a state dict needs
//! (`_rebuild_tensor_v2`, `_rebuild_parameter`, `OrderedDict`) are recognised by name,
//! anything else stays an opaque [`Value::Call`].

use std::collections::HashMap;

/// A storage a tensor points into, named by its key in the checkpoint.
#[derive(Clone, Debug, PartialEq)]
pub struct StorageRef {
    /// e.g. `FloatStorage`, `LongStorage`.
    pub kind: String,
    pub key: String,
    pub numel: usize,
}

/// A tensor: a strided view of a storage.
#[derive(Clone, Debug, PartialEq)]
pub struct TensorRef {
    pub storage: StorageRef,
    pub offset: usize,
    pub shape: Vec<usize>,
    pub stride: Vec<usize>,
}

/// An unpickled value.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Bytes(Vec<u8>),
    Tuple(Vec<Value>),
    List(Vec<Value>),
    Dict(Vec<(Value, Value)>),
    Global(String, String),
    Storage(StorageRef),
    Tensor(TensorRef),
    /// A call not interpreted: `callable(args)`.
    Call(Box<Value>, Box<Value>),
    Mark,
}

impl Value {
    /// The entry of a dict with a string key.
    pub fn get(&self, key: &str) -> Option<&Value> {
        match self {
            Value::Dict(items) => items.iter().find(|(k, _)| matches!(k, Value::Str(s) if s == key)).map(|(_, v)| v),
            _ => None,
        }
    }

    fn as_usize(&self) -> Option<usize> {
        match self {
            Value::Int(i) if *i >= 0 => Some(*i as usize),
            _ => None,
        }
    }

    fn usizes(&self) -> Option<Vec<usize>> {
        match self {
            Value::Tuple(v) | Value::List(v) => v.iter().map(Value::as_usize).collect(),
            _ => None,
        }
    }
}

/// Reads one pickle from `data` starting at `*pos`; leaves `*pos` after its STOP.
pub fn load(data: &[u8], pos: &mut usize) -> Result<Value, String> {
    Unpickler { data, pos: *pos, stack: Vec::new(), memo: HashMap::new() }.run().map(|(v, p)| {
        *pos = p;
        v
    })
}

struct Unpickler<'a> {
    data: &'a [u8],
    pos: usize,
    stack: Vec<Value>,
    memo: HashMap<u32, Value>,
}

impl Unpickler<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], String> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len()).ok_or_else(|| {
            format!("pickle truncated: needs {n} bytes at offset {} of {}", self.pos, self.data.len())
        })?;
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().expect("4 bytes")))
    }
    fn line(&mut self) -> Result<String, String> {
        let start = self.pos;
        let nl = self.data[start..].iter().position(|&b| b == b'\n').ok_or("pickle truncated in a GLOBAL name")?;
        self.pos = start + nl + 1;
        String::from_utf8(self.data[start..start + nl].to_vec()).map_err(|e| e.to_string())
    }
    fn string(&mut self, n: usize) -> Result<Value, String> {
        let b = self.take(n)?.to_vec();
        String::from_utf8(b).map(Value::Str).map_err(|e| format!("pickle string not UTF-8: {e}"))
    }
    fn pop(&mut self) -> Result<Value, String> {
        self.stack.pop().ok_or_else(|| format!("pickle stack empty at offset {}", self.pos))
    }
    fn pop_mark(&mut self) -> Result<Vec<Value>, String> {
        let m = self.stack.iter().rposition(|v| *v == Value::Mark).ok_or("pickle MARK missing")?;
        let items = self.stack.split_off(m + 1);
        self.stack.pop();
        Ok(items)
    }
    fn top(&mut self) -> Result<&mut Value, String> {
        self.stack.last_mut().ok_or_else(|| "pickle stack empty".to_string())
    }

    fn run(mut self) -> Result<(Value, usize), String> {
        loop {
            let at = self.pos;
            let op = self.u8()?;
            match op {
                0x80 => {
                    self.u8()?; // PROTO n
                }
                0x95 => {
                    self.take(8)?; // FRAME size
                }
                b'.' => return Ok((self.pop()?, self.pos)),
                b'}' => self.stack.push(Value::Dict(Vec::new())),
                b']' => self.stack.push(Value::List(Vec::new())),
                b')' => self.stack.push(Value::Tuple(Vec::new())),
                b'(' => self.stack.push(Value::Mark),
                b'N' => self.stack.push(Value::None),
                0x88 => self.stack.push(Value::Bool(true)),
                0x89 => self.stack.push(Value::Bool(false)),
                b'X' => {
                    let n = self.u32()? as usize;
                    let s = self.string(n)?;
                    self.stack.push(s)
                }
                0x8c => {
                    let n = self.u8()? as usize;
                    let s = self.string(n)?;
                    self.stack.push(s)
                }
                b'T' | b'U' => {
                    let n = if op == b'T' { self.u32()? as usize } else { self.u8()? as usize };
                    let s = self.string(n)?;
                    self.stack.push(s)
                }
                b'B' | b'C' => {
                    let n = if op == b'B' { self.u32()? as usize } else { self.u8()? as usize };
                    let b = self.take(n)?.to_vec();
                    self.stack.push(Value::Bytes(b))
                }
                b'K' => {
                    let v = self.u8()? as i64;
                    self.stack.push(Value::Int(v))
                }
                b'M' => {
                    let b = self.take(2)?;
                    let v = u16::from_le_bytes([b[0], b[1]]) as i64;
                    self.stack.push(Value::Int(v))
                }
                b'J' => {
                    let v = self.u32()? as i32 as i64;
                    self.stack.push(Value::Int(v))
                }
                0x8a => {
                    let n = self.u8()? as usize;
                    let b = self.take(n)?.to_vec();
                    if n > 8 {
                        // e.g. the legacy magic number: only compared, kept as bytes
                        self.stack.push(Value::Bytes(b));
                    } else {
                        let mut v: i64 = 0;
                        for (i, &byte) in b.iter().enumerate() {
                            v |= (byte as i64) << (8 * i);
                        }
                        if n > 0 && n < 8 && b[n - 1] & 0x80 != 0 {
                            v -= 1i64 << (8 * n);
                        }
                        self.stack.push(Value::Int(v))
                    }
                }
                b'G' => {
                    let v = f64::from_be_bytes(self.take(8)?.try_into().expect("8 bytes"));
                    self.stack.push(Value::Float(v))
                }
                b't' => {
                    let items = self.pop_mark()?;
                    self.stack.push(Value::Tuple(items))
                }
                0x85..=0x87 => {
                    let n = (op - 0x84) as usize;
                    if self.stack.len() < n {
                        return Err(format!("pickle TUPLE{n} on a short stack at offset {at}"));
                    }
                    let items = self.stack.split_off(self.stack.len() - n);
                    self.stack.push(Value::Tuple(items))
                }
                b'q' => {
                    let k = self.u8()? as u32;
                    let v = self.top()?.clone();
                    self.memo.insert(k, v);
                }
                b'r' => {
                    let k = self.u32()?;
                    let v = self.top()?.clone();
                    self.memo.insert(k, v);
                }
                0x94 => {
                    let k = self.memo.len() as u32;
                    let v = self.top()?.clone();
                    self.memo.insert(k, v);
                }
                b'h' | b'j' => {
                    let k = if op == b'h' { self.u8()? as u32 } else { self.u32()? };
                    let v =
                        self.memo.get(&k).cloned().ok_or_else(|| format!("pickle memo {k} unset at offset {at}"))?;
                    self.stack.push(v)
                }
                b'a' => {
                    let v = self.pop()?;
                    match self.top()? {
                        Value::List(l) => l.push(v),
                        _ => return Err(format!("pickle APPEND to a non-list at offset {at}")),
                    }
                }
                b'e' => {
                    let items = self.pop_mark()?;
                    match self.top()? {
                        Value::List(l) => l.extend(items),
                        _ => return Err(format!("pickle APPENDS to a non-list at offset {at}")),
                    }
                }
                b's' => {
                    let v = self.pop()?;
                    let k = self.pop()?;
                    match self.top()? {
                        Value::Dict(d) => d.push((k, v)),
                        _ => return Err(format!("pickle SETITEM on a non-dict at offset {at}")),
                    }
                }
                b'u' => {
                    let items = self.pop_mark()?;
                    match self.top()? {
                        Value::Dict(d) => {
                            let mut it = items.into_iter();
                            while let (Some(k), Some(v)) = (it.next(), it.next()) {
                                d.push((k, v));
                            }
                        }
                        _ => return Err(format!("pickle SETITEMS on a non-dict at offset {at}")),
                    }
                }
                b'c' => {
                    let module = self.line()?;
                    let name = self.line()?;
                    self.stack.push(Value::Global(module, name))
                }
                0x93 => {
                    let name = self.pop()?;
                    let module = self.pop()?;
                    match (module, name) {
                        (Value::Str(m), Value::Str(n)) => self.stack.push(Value::Global(m, n)),
                        _ => return Err(format!("pickle STACK_GLOBAL without names at offset {at}")),
                    }
                }
                b'Q' => {
                    let pid = self.pop()?;
                    self.stack.push(persistent(pid)?)
                }
                b'R' | 0x81 => {
                    let args = self.pop()?;
                    let func = self.pop()?;
                    self.stack.push(reduce(func, args)?)
                }
                b'b' => {
                    // BUILD sets an object's state; a state dict's containers need none
                    self.pop()?;
                }
                other => return Err(format!("unsupported pickle opcode 0x{other:02x} at offset {at}")),
            }
        }
    }
}

/// A persistent id `('storage', type, key, location, numel, ...)`.
fn persistent(pid: Value) -> Result<Value, String> {
    let Value::Tuple(items) = pid else { return Err("persistent id is not a tuple".into()) };
    match items.as_slice() {
        [Value::Str(tag), Value::Global(_, kind), key, _location, numel, ..] if tag == "storage" => {
            let key = match key {
                Value::Str(s) => s.clone(),
                Value::Int(i) => i.to_string(),
                other => return Err(format!("storage key {other:?}")),
            };
            let numel = numel.as_usize().ok_or("storage size is not an integer")?;
            Ok(Value::Storage(StorageRef { kind: kind.clone(), key, numel }))
        }
        _ => Err(format!("unknown persistent id {items:?}")),
    }
}

fn reduce(func: Value, args: Value) -> Result<Value, String> {
    let Value::Global(module, name) = &func else { return Ok(Value::Call(Box::new(func), Box::new(args))) };
    let argv = match &args {
        Value::Tuple(v) => v.as_slice(),
        _ => &[],
    };
    match (module.as_str(), name.as_str()) {
        ("torch._utils", "_rebuild_tensor_v2") | ("torch._utils", "_rebuild_tensor") => {
            let [Value::Storage(s), offset, shape, stride, ..] = argv else {
                return Err(format!("_rebuild_tensor arguments {argv:?}"));
            };
            Ok(Value::Tensor(TensorRef {
                storage: s.clone(),
                offset: offset.as_usize().ok_or("tensor offset")?,
                shape: shape.usizes().ok_or("tensor shape")?,
                stride: stride.usizes().ok_or("tensor stride")?,
            }))
        }
        ("torch._utils", "_rebuild_parameter") => {
            argv.first().cloned().ok_or_else(|| "_rebuild_parameter without a tensor".into())
        }
        ("collections", "OrderedDict") => Ok(Value::Dict(Vec::new())),
        _ => Ok(Value::Call(Box::new(func), Box::new(args))),
    }
}
