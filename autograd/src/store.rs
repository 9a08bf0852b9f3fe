//! The named parameter and buffer store. Names are hierarchical and dotted exactly as
//! PyTorch's `state_dict` keys (`feature_extraction.firstconv.0.0.weight`), so checkpoints
//! move between this project and PyTorch unchanged.
//!
//! Values live outside the tape behind `Rc`: a training step hands them to a fresh graph
//! as leaves without copying, and an optimiser update after the graph is gone mutates them
//! in place (`Rc::make_mut` copies only while a graph still shares a value).

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::path::Path;
use std::rc::Rc;

use ndarray::ArrayD;

use crate::io::{IoError, TensorData, TensorFile};
use crate::{Float, Graph, Var};

/// Joins a scope and a name with a dot (`join("layer1.0", "conv1")`); an empty scope
/// gives the name itself.
pub fn join(scope: &str, name: &str) -> String {
    if scope.is_empty() {
        name.to_string()
    } else {
        format!("{scope}.{name}")
    }
}

/// What a store entry is.
#[derive(Clone, Debug)]
pub enum Slot<T> {
    /// Trained by the optimiser; enters each step as a gradient leaf.
    Param(Rc<ArrayD<T>>),
    /// Float state that is not trained (batch-norm running statistics).
    Buffer(ArrayD<T>),
    /// Integer state (batch-norm `num_batches_tracked`).
    IntBuffer(ArrayD<i64>),
}

impl<T: Float> Slot<T> {
    fn shape(&self) -> &[usize] {
        match self {
            Slot::Param(a) => a.shape(),
            Slot::Buffer(a) => a.shape(),
            Slot::IntBuffer(a) => a.shape(),
        }
    }
}

/// How strictly [`ParamStore::load_tensors`] matches keys.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LoadMode {
    /// Every key must be present, known and of the right shape and kind (the default).
    Strict,
    /// Load what matches; report the rest.
    Partial,
}

/// What a load matched and what it did not, by key.
#[derive(Clone, Debug, Default)]
pub struct LoadReport {
    pub loaded: Vec<String>,
    /// In the store, not in the file (left as they were).
    pub missing: Vec<String>,
    /// In the file, not in the store (ignored).
    pub unexpected: Vec<String>,
    /// In both, with a different shape or kind: (key, store's, file's).
    pub mismatched: Vec<(String, String, String)>,
}

impl LoadReport {
    /// True when every key matched.
    pub fn is_exact(&self) -> bool {
        self.missing.is_empty() && self.unexpected.is_empty() && self.mismatched.is_empty()
    }
}

impl fmt::Display for LoadReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fn list(f: &mut fmt::Formatter<'_>, what: &str, keys: &[String]) -> fmt::Result {
            if keys.is_empty() {
                return Ok(());
            }
            const SHOW: usize = 12;
            write!(f, "\n  {} {what}: {}", keys.len(), keys.iter().take(SHOW).cloned().collect::<Vec<_>>().join(", "))?;
            if keys.len() > SHOW {
                write!(f, ", ... ({} more)", keys.len() - SHOW)?;
            }
            Ok(())
        }
        write!(f, "{} loaded", self.loaded.len())?;
        list(f, "missing", &self.missing)?;
        list(f, "unexpected", &self.unexpected)?;
        let mm: Vec<String> = self.mismatched.iter().map(|(k, a, b)| format!("{k} (model {a}, file {b})")).collect();
        list(f, "mismatched", &mm)
    }
}

/// Named parameters and buffers of a model.
#[derive(Clone, Debug, Default)]
pub struct ParamStore<T> {
    entries: BTreeMap<String, Slot<T>>,
}

fn describe(shape: &[usize], kind: &str) -> String {
    format!("{kind} {shape:?}")
}

impl<T: Float> ParamStore<T> {
    /// An empty store.
    pub fn new() -> Self {
        ParamStore { entries: BTreeMap::new() }
    }

    fn insert(&mut self, name: String, slot: Slot<T>) {
        let prev = self.entries.insert(name.clone(), slot);
        assert!(prev.is_none(), "parameter store: '{name}' registered twice");
    }

    /// Registers a trainable parameter; panics if the name is taken.
    pub fn add_param(&mut self, name: impl Into<String>, value: ArrayD<T>) {
        self.insert(name.into(), Slot::Param(Rc::new(value)));
    }

    /// Registers a float buffer.
    pub fn add_buffer(&mut self, name: impl Into<String>, value: ArrayD<T>) {
        self.insert(name.into(), Slot::Buffer(value));
    }

    /// Registers an integer buffer.
    pub fn add_int_buffer(&mut self, name: impl Into<String>, value: ArrayD<i64>) {
        self.insert(name.into(), Slot::IntBuffer(value));
    }

    /// All entries in key order.
    pub fn entries(&self) -> impl Iterator<Item = (&String, &Slot<T>)> {
        self.entries.iter()
    }

    /// Whether `name` is registered.
    pub fn contains(&self, name: &str) -> bool {
        self.entries.contains_key(name)
    }

    /// Names of the trainable parameters, in key order.
    pub fn param_names(&self) -> Vec<String> {
        self.entries.iter().filter(|(_, s)| matches!(s, Slot::Param(_))).map(|(k, _)| k.clone()).collect()
    }

    /// Total element count of the trainable parameters.
    pub fn num_parameters(&self) -> usize {
        self.entries.values().map(|s| if let Slot::Param(a) = s { a.len() } else { 0 }).sum()
    }

    /// A parameter's value; panics naming the key if absent.
    pub fn param(&self, name: &str) -> &ArrayD<T> {
        match self.entries.get(name) {
            Some(Slot::Param(a)) => a,
            _ => panic!("parameter store: no parameter '{name}'"),
        }
    }

    /// Mutable access to a parameter (copies it if a live graph still shares it).
    pub fn param_mut(&mut self, name: &str) -> &mut ArrayD<T> {
        match self.entries.get_mut(name) {
            Some(Slot::Param(a)) => Rc::make_mut(a),
            _ => panic!("parameter store: no parameter '{name}'"),
        }
    }

    /// A float buffer; panics naming the key if absent.
    pub fn buffer(&self, name: &str) -> &ArrayD<T> {
        match self.entries.get(name) {
            Some(Slot::Buffer(a)) => a,
            _ => panic!("parameter store: no buffer '{name}'"),
        }
    }

    /// Mutable float buffer.
    pub fn buffer_mut(&mut self, name: &str) -> &mut ArrayD<T> {
        match self.entries.get_mut(name) {
            Some(Slot::Buffer(a)) => a,
            _ => panic!("parameter store: no buffer '{name}'"),
        }
    }

    /// Mutable integer buffer.
    pub fn int_buffer_mut(&mut self, name: &str) -> &mut ArrayD<i64> {
        match self.entries.get_mut(name) {
            Some(Slot::IntBuffer(a)) => a,
            _ => panic!("parameter store: no integer buffer '{name}'"),
        }
    }

    /// Every parameter as a gradient leaf on `graph` (shared, not copied), by name.
    pub fn leaves(&self, graph: &Graph<T>) -> HashMap<String, Var<T>> {
        self.entries
            .iter()
            .filter_map(|(k, s)| match s {
                Slot::Param(a) => Some((k.clone(), graph.param_shared(Rc::clone(a)))),
                _ => None,
            })
            .collect()
    }

    /// Every entry as file tensors (floats in `T`'s dtype), optionally under a key prefix.
    pub fn to_tensors(&self, prefix: &str) -> BTreeMap<String, TensorData> {
        self.entries
            .iter()
            .map(|(k, s)| {
                let t = match s {
                    Slot::Param(a) => TensorData::from_float(a.as_ref()),
                    Slot::Buffer(a) => TensorData::from_float(a),
                    Slot::IntBuffer(a) => TensorData::I64(a.clone()),
                };
                (format!("{prefix}{k}"), t)
            })
            .collect()
    }

    /// Loads values by key from `tensors` (floats converted to `T`). In strict mode any
    /// missing, unexpected or mis-shaped key is an error naming them and nothing is changed;
    /// in partial mode the matching keys are loaded and the report lists the rest.
    /// `source` names the file in messages.
    pub fn load_tensors(
        &mut self,
        tensors: &BTreeMap<String, TensorData>,
        mode: LoadMode,
        source: &Path,
    ) -> Result<LoadReport, IoError> {
        let mut report = LoadReport::default();
        let mut updates = Vec::new();
        for (k, slot) in &self.entries {
            let Some(t) = tensors.get(k) else {
                report.missing.push(k.clone());
                continue;
            };
            let kind_ok = matches!((slot, t), (Slot::IntBuffer(_), TensorData::I64(_)))
                || (!matches!(slot, Slot::IntBuffer(_)) && !matches!(t, TensorData::I64(_)));
            if !kind_ok || slot.shape() != t.shape() {
                let kind = if matches!(slot, Slot::IntBuffer(_)) { "I64" } else { "float" };
                report.mismatched.push((k.clone(), describe(slot.shape(), kind), describe(t.shape(), t.dtype_name())));
                continue;
            }
            updates.push(k.clone());
        }
        report.unexpected = tensors.keys().filter(|k| !self.entries.contains_key(*k)).cloned().collect();
        if mode == LoadMode::Strict && !report.is_exact() {
            return Err(IoError::Keys {
                path: source.into(),
                msg: format!("does not match the model (strict load): {report}"),
            });
        }
        for k in updates {
            let t = &tensors[&k];
            match self.entries.get_mut(&k).expect("checked") {
                Slot::Param(a) => *a = Rc::new(t.to_float().expect("float checked")),
                Slot::Buffer(a) => *a = t.to_float().expect("float checked"),
                Slot::IntBuffer(a) => *a = t.as_i64().expect("int checked").clone(),
            }
            report.loaded.push(k);
        }
        Ok(report)
    }

    /// Saves every entry with `metadata` to a safetensors file (atomically).
    pub fn save(&self, path: impl AsRef<Path>, metadata: BTreeMap<String, String>) -> Result<(), IoError> {
        TensorFile { tensors: self.to_tensors(""), metadata }.write(path)
    }

    /// Loads a safetensors file; returns the report and the file's metadata.
    pub fn load(
        &mut self,
        path: impl AsRef<Path>,
        mode: LoadMode,
    ) -> Result<(LoadReport, BTreeMap<String, String>), IoError> {
        let path = path.as_ref();
        let file = TensorFile::read(path)?;
        let report = self.load_tensors(&file.tensors, mode, path)?;
        Ok((report, file.metadata))
    }
}
