//! Typed access to a parity case's `attrs`, with errors naming the case and attribute.

use std::cell::RefCell;
use std::collections::BTreeSet;

use serde_json::{Map, Value};

/// A case's attributes; it remembers which were read, so that an attribute the runner does
/// not know is an error instead of being ignored.
pub struct Attrs<'a> {
    pub case: &'a str,
    pub map: &'a Map<String, Value>,
    used: RefCell<BTreeSet<String>>,
}

impl<'a> Attrs<'a> {
    pub fn new(case: &'a str, map: &'a Map<String, Value>) -> Self {
        Attrs { case, map, used: RefCell::new(BTreeSet::new()) }
    }

    fn get(&self, key: &str) -> Result<&Value, String> {
        self.used.borrow_mut().insert(key.to_string());
        self.map.get(key).ok_or_else(|| format!("case {}: attribute '{key}' missing", self.case))
    }

    /// An error naming the attributes no part of the case read.
    pub fn check_all_used(&self) -> Result<(), String> {
        let used = self.used.borrow();
        let unknown: Vec<&str> = self.map.keys().map(String::as_str).filter(|k| !used.contains(*k)).collect();
        if unknown.is_empty() {
            Ok(())
        } else {
            Err(format!("case {}: unknown attribute(s) {}", self.case, unknown.join(", ")))
        }
    }

    /// A string attribute.
    pub fn word(&self, key: &str) -> Result<&str, String> {
        self.get(key)?.as_str().ok_or_else(|| self.bad(key, "a string"))
    }

    fn bad(&self, key: &str, want: &str) -> String {
        format!("case {}: attribute '{key}' is not {want}", self.case)
    }

    /// A float attribute.
    pub fn f64(&self, key: &str) -> Result<f64, String> {
        self.get(key)?.as_f64().ok_or_else(|| self.bad(key, "a number"))
    }

    /// A signed integer attribute.
    pub fn i64(&self, key: &str) -> Result<i64, String> {
        self.get(key)?.as_i64().ok_or_else(|| self.bad(key, "an integer"))
    }

    /// A non-negative integer attribute.
    pub fn usize(&self, key: &str) -> Result<usize, String> {
        self.get(key)?.as_u64().map(|v| v as usize).ok_or_else(|| self.bad(key, "a non-negative integer"))
    }

    /// Whether the case has attribute `key` (reading nothing).
    pub fn has(&self, key: &str) -> bool {
        self.map.contains_key(key)
    }

    /// An attribute as JSON, for structured ones.
    pub fn json(&self, key: &str) -> Result<&Value, String> {
        self.get(key)
    }

    /// A non-negative integer attribute that may be absent (then `default`).
    pub fn usize_or(&self, key: &str, default: usize) -> Result<usize, String> {
        if self.map.contains_key(key) {
            self.usize(key)
        } else {
            Ok(default)
        }
    }

    /// A boolean attribute.
    pub fn bool(&self, key: &str) -> Result<bool, String> {
        self.get(key)?.as_bool().ok_or_else(|| self.bad(key, "a boolean"))
    }

    /// A list of non-negative integers.
    pub fn usizes(&self, key: &str) -> Result<Vec<usize>, String> {
        let v = self.get(key)?.as_array().ok_or_else(|| self.bad(key, "a list"))?;
        v.iter().map(|x| x.as_u64().map(|u| u as usize).ok_or_else(|| self.bad(key, "a list of integers"))).collect()
    }

    /// An axis attribute, negative counting from the end as in PyTorch.
    pub fn axis(&self, key: &str, ndim: usize) -> Result<usize, String> {
        let a = self.i64(key)?;
        let n = ndim as i64;
        if a < -n || a >= n {
            return Err(format!("case {}: axis {a} out of range for {ndim} axes", self.case));
        }
        Ok(if a < 0 { (a + n) as usize } else { a as usize })
    }
}
