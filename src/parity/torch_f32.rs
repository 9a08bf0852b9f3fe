//! Our f32 error beside PyTorch's own f32 error on the same cases: the rule that our f32
//! error is never much worse than PyTorch's.
//!
//! `tools/torch_f32.py FILE.json --out REPORT.json` runs every case of a parity file again
//! in PyTorch float32 and records each compared tensor's error against the stored float64
//! values, by the measure of [`super::Rule::measure`]. [`versus`] sets our errors of an f32
//! run beside those, tensor by tensor; [`by_case`] takes the rule's verdict per case: the
//! largest error of its values (outputs, losses, buffers) and of its gradients, ours
//! against PyTorch's, each passing when `ours <= FACTOR * theirs + FLOOR`. The verdict is
//! per case, not per tensor, because one tensor's f32 error is itself a draw: where
//! PyTorch's rounding happens to cancel on one of seventy tensors, nothing is wrong with
//! ours, while a defect (a biased sum, a worse kernel) raises the case's worst error.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use serde_json::Value;

use super::CaseResult;

/// How much worse than PyTorch's f32 error ours may be.
pub const FACTOR: f64 = 2.0;

/// Errors below this (relative to the tensor's largest value, about four f32 roundings)
/// pass whatever PyTorch's: where PyTorch's arithmetic happens to be exact on a case (a
/// pooling of powers of two, a sum of a few terms), one rounding of ours is no defect.
pub const FLOOR: f64 = 5e-7;

/// A report of `tools/torch_f32.py`: per case, per tensor (`output y`, `grad x`,
/// `buffer k`), PyTorch's f32 error.
#[derive(Clone, Debug)]
pub struct TorchF32 {
    /// The PyTorch version that measured it.
    pub torch: String,
    pub cases: BTreeMap<String, BTreeMap<String, f64>>,
}

impl TorchF32 {
    /// Reads a report; errors name the file and the entry at fault.
    pub fn read(path: &Path) -> Result<TorchF32, String> {
        let at = |msg: String| format!("{}: {msg}", path.display());
        let text = std::fs::read_to_string(path).map_err(|e| at(e.to_string()))?;
        let v: Value = serde_json::from_str(&text).map_err(|e| at(format!("not JSON: {e}")))?;
        if v.get("format").and_then(Value::as_str) != Some("torch-f32/1") {
            return Err(at("not a torch-f32/1 report (tools/torch_f32.py writes them)".into()));
        }
        let torch = v.get("torch").and_then(Value::as_str).unwrap_or("?").to_string();
        let mut cases = BTreeMap::new();
        for (name, tensors) in
            v.get("cases").and_then(Value::as_object).ok_or_else(|| at("no 'cases' object".into()))?
        {
            let mut errs = BTreeMap::new();
            for (tensor, e) in tensors.as_object().ok_or_else(|| at(format!("case {name}: not an object")))? {
                // one measure per tensor: {"max" | "q999" | "l2": value}
                let value = e
                    .as_object()
                    .filter(|o| o.len() == 1)
                    .and_then(|o| o.values().next())
                    .and_then(Value::as_f64)
                    .filter(|x| x.is_finite() && *x >= 0.0)
                    .ok_or_else(|| at(format!("case {name}, {tensor}: expected {{measure: error}}, got {e}")))?;
                errs.insert(tensor.clone(), value);
            }
            cases.insert(name.clone(), errs);
        }
        Ok(TorchF32 { torch, cases })
    }
}

/// One tensor's errors side by side.
#[derive(Clone, Debug, PartialEq)]
pub struct Versus {
    pub case: String,
    pub tensor: String,
    pub ours: f64,
    pub theirs: f64,
}

/// Our error within [`FACTOR`] times PyTorch's, or below [`FLOOR`].
fn within(ours: f64, theirs: f64) -> bool {
    ours <= FACTOR * theirs + FLOOR
}

fn ratio(ours: f64, theirs: f64) -> String {
    if theirs > 0.0 {
        format!("{:>8.2}x", ours / theirs)
    } else {
        "        -".into()
    }
}

impl fmt::Display for Versus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = format!("{} {}", self.case, self.tensor);
        write!(f, "{what:<72} ours {:>9.2e}  torch {:>9.2e} {}", self.ours, self.theirs, ratio(self.ours, self.theirs))
    }
}

/// A case's worst error of one kind (`values` or `gradients`), ours and PyTorch's.
#[derive(Clone, Debug, PartialEq)]
pub struct CaseVersus {
    pub case: String,
    pub kind: &'static str,
    pub ours: f64,
    pub theirs: f64,
    /// The tensor of our worst error.
    pub worst: String,
}

impl CaseVersus {
    /// Our worst error within [`FACTOR`] times PyTorch's, or below [`FLOOR`].
    pub fn ok(&self) -> bool {
        within(self.ours, self.theirs)
    }
}

impl fmt::Display for CaseVersus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let verdict = if self.ok() { "ok" } else { "WORSE" };
        let what = format!("{} {} (worst: {})", self.case, self.kind, self.worst);
        write!(
            f,
            "{what:<72} ours {:>9.2e}  torch {:>9.2e} {}  {verdict}",
            self.ours,
            self.theirs,
            ratio(self.ours, self.theirs)
        )
    }
}

/// The per-case verdicts of [`versus`]'s rows, in their order.
pub fn by_case(rows: &[Versus]) -> Vec<CaseVersus> {
    let mut out: Vec<CaseVersus> = Vec::new();
    for v in rows {
        let kind = if v.tensor.starts_with("grad ") { "gradients" } else { "values" };
        match out.iter_mut().find(|c| c.case == v.case && c.kind == kind) {
            Some(c) => {
                if v.ours > c.ours {
                    (c.ours, c.worst) = (v.ours, v.tensor.clone());
                }
                c.theirs = c.theirs.max(v.theirs);
            }
            None => out.push(CaseVersus {
                case: v.case.clone(),
                kind,
                ours: v.ours,
                theirs: v.theirs,
                worst: v.tensor.clone(),
            }),
        }
    }
    out
}

/// Our f32 `results` beside `report`, tensor by tensor. Every tensor we compared must be in
/// the report (a report of another file, or an older one, is an error naming the case).
pub fn versus(results: &[CaseResult], report: &TorchF32) -> Result<Vec<Versus>, String> {
    let mut out = Vec::new();
    for r in results {
        let theirs =
            report.cases.get(&r.name).ok_or_else(|| format!("case {} is not in the PyTorch report", r.name))?;
        for (tensor, ours) in &r.errors {
            let t =
                theirs.get(tensor).ok_or_else(|| format!("case {}: {tensor} is not in the PyTorch report", r.name))?;
            out.push(Versus { case: r.name.clone(), tensor: tensor.clone(), ours: *ours, theirs: *t });
        }
    }
    Ok(out)
}
