//! `scve parity`: runs the PyTorch reference cases of a parity file and compares outputs,
//! input gradients, parameter gradients and buffers.
//!
//! In f64 each case's own `rtol`/`atol` apply; with `--dtype f32` the f32 rule of the
//! parity README: every element within `1e-4 * max|want| + 1e-6`.

mod attrs;
mod model_cases;
mod op_cases;
pub mod torch_f32;
pub mod weights_rule;

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use autograd::parity::{compare, Case, ParityFile};
use autograd::{Float, Graph, IoError, TensorData};

use attrs::Attrs;
use op_cases::{eval_op, Inputs, Out};

/// Arithmetic precision of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Precision {
    F64,
    F32,
}

/// Verdict of one case.
#[derive(Clone, Debug, PartialEq)]
pub enum Status {
    Pass,
    Fail(String),
    Skip(String),
}

/// One case's result: its worst errors over every compared tensor, and each tensor's error
/// by its rule's measure ([`Rule::measure`]).
#[derive(Clone, Debug)]
pub struct CaseResult {
    pub name: String,
    pub status: Status,
    pub max_abs: f64,
    pub max_rel: f64,
    /// `("output y" | "grad x" | "buffer k", error)` in the order compared.
    pub errors: Vec<(String, f64)>,
}

impl fmt::Display for CaseResult {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let verdict = match &self.status {
            Status::Pass => "PASS".to_string(),
            Status::Fail(why) => format!("FAIL {why}"),
            Status::Skip(why) => format!("SKIP {why}"),
        };
        write!(f, "{:<44} max_abs {:>9.2e}  max_rel {:>9.2e}  {verdict}", self.name, self.max_abs, self.max_rel)
    }
}

/// Totals of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Summary {
    pub passed: usize,
    pub failed: usize,
    pub skipped: usize,
}

impl Summary {
    /// Counts the verdicts of `results`.
    pub fn of(results: &[CaseResult]) -> Summary {
        let mut s = Summary::default();
        for r in results {
            match r.status {
                Status::Pass => s.passed += 1,
                Status::Fail(_) => s.failed += 1,
                Status::Skip(_) => s.skipped += 1,
            }
        }
        s
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} passed, {} failed, {} skipped", self.passed, self.failed, self.skipped)
    }
}

/// How a compared tensor passes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rule {
    /// Every element within `atol + rtol * max|want|`.
    All { rtol: f64, atol: f64 },
    /// At least `frac` of the elements within `atol + rtol * max|want|` (network outputs in
    /// f32, where top-k may swap two near-equal logits).
    Most { rtol: f64, atol: f64, frac: f64 },
    /// `||got - want|| / ||want|| <= tol` (parameter gradients of a network in f32).
    RelL2(f64),
}

impl Rule {
    /// The one number by which a tensor's error is reported and set beside PyTorch's own f32
    /// error (`tools/torch_f32.py` computes the same): `max |got - want| / max |want|` for
    /// [`Rule::All`]; the 99.9th percentile of `|got - want| / max |want|` (the sorted
    /// errors' element `ceil(0.999 n) - 1`) for [`Rule::Most`]; the relative L2 error for
    /// [`Rule::RelL2`]. Each divides by 1 instead where the reference is all zeros; a NaN
    /// error measures infinite.
    pub fn measure(self, got: &[f64], want: &[f64]) -> f64 {
        let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let per = |x: f64| if scale > 0.0 { x / scale } else { x };
        let nan_inf = |e: f64| if e.is_nan() { f64::INFINITY } else { e };
        match self {
            Rule::All { .. } => per(got.iter().zip(want).map(|(g, w)| nan_inf((g - w).abs())).fold(0.0, f64::max)),
            Rule::Most { .. } => {
                if want.is_empty() {
                    return 0.0;
                }
                let mut e: Vec<f64> = got.iter().zip(want).map(|(g, w)| nan_inf((g - w).abs())).collect();
                e.sort_by(f64::total_cmp);
                per(e[((0.999 * e.len() as f64).ceil() as usize).max(1) - 1])
            }
            Rule::RelL2(_) => {
                let num = got.iter().zip(want).map(|(g, w)| (g - w).powi(2)).sum::<f64>().sqrt();
                let den = want.iter().map(|w| w * w).sum::<f64>().sqrt();
                nan_inf(if den > 0.0 { num / den } else { num })
            }
        }
    }
}

/// The rules of a run: for values (outputs, losses, buffers) and for gradients.
#[derive(Clone, Copy, Debug)]
pub struct Rules {
    pub values: Rule,
    pub grads: Rule,
}

impl Rules {
    /// The rules for `case` at `precision` (README of the parity files).
    pub fn for_case(case: &Case, precision: Precision) -> Rules {
        let own = Rule::All { rtol: case.rtol, atol: case.atol };
        match (precision, case.op == "model") {
            (Precision::F64, _) => Rules { values: own, grads: own },
            (Precision::F32, false) => {
                let r = Rule::All { rtol: 1e-4, atol: 1e-6 };
                Rules { values: r, grads: r }
            }
            (Precision::F32, true) => {
                Rules { values: Rule::Most { rtol: 1e-3, atol: 1e-6, frac: 0.999 }, grads: Rule::RelL2(3e-2) }
            }
        }
    }
}

/// Runs every case of `path` whose name contains `filter`; `on_case` sees each result as
/// it is made (network cases take seconds).
pub fn run_file_with(
    path: &Path,
    precision: Precision,
    filter: Option<&str>,
    mut on_case: impl FnMut(&CaseResult),
) -> Result<Vec<CaseResult>, IoError> {
    let file = ParityFile::read(path)?;
    Ok(file
        .cases
        .iter()
        .filter(|c| filter.is_none_or(|f| c.name.contains(f)))
        .map(|c| {
            let rules = Rules::for_case(c, precision);
            let r = match precision {
                Precision::F64 => run_case::<f64>(&file, c, rules),
                Precision::F32 => run_case::<f32>(&file, c, rules),
            };
            on_case(&r);
            r
        })
        .collect())
}

/// [`run_file_with`] without progress.
pub fn run_file(path: &Path, precision: Precision, filter: Option<&str>) -> Result<Vec<CaseResult>, IoError> {
    run_file_with(path, precision, filter, |_| {})
}

fn run_case<T: Float>(file: &ParityFile, case: &Case, rules: Rules) -> CaseResult {
    let mut result =
        CaseResult { name: case.name.clone(), status: Status::Pass, max_abs: 0.0, max_rel: 0.0, errors: Vec::new() };
    let outcome = if case.outputs.is_empty() && case.grads.is_empty() {
        // nothing to compare: a case that cannot fail is a failed case
        Err(format!("case {}: no outputs and no gradients to compare", case.name))
    } else if case.op == "model" {
        model_cases::run::<T>(file, case, rules, &mut result)
    } else {
        run_op_case::<T>(file, case, rules, &mut result)
    };
    match outcome {
        Ok(Some(())) => {}
        Ok(None) => result.status = Status::Skip(format!("op '{}' is not implemented", case.op)),
        Err(e) => result.status = Status::Fail(e),
    }
    result
}

fn as_f64<T: Float>(v: &autograd::ndarray::ArrayD<T>) -> Vec<f64> {
    v.iter().map(|x| x.as_f64()).collect()
}

/// Compares one tensor by `rule`, folding its errors into `result`; an error for a shape
/// mismatch, a failed case when outside tolerance.
fn check(
    result: &mut CaseResult,
    what: &str,
    shape: &[usize],
    got: &[f64],
    want: &TensorData,
    rule: Rule,
) -> Result<(), String> {
    // a scalar may be stored as [1]
    let same =
        shape == want.shape() || (shape.iter().product::<usize>() == 1 && want.shape().iter().product::<usize>() == 1);
    if !same {
        return Err(format!("{what}: shape {shape:?}, expected {:?}", want.shape()));
    }
    let want: Vec<f64> = match want {
        TensorData::I64(a) => a.iter().map(|&v| v as f64).collect(),
        other => other.to_float::<f64>().expect("float").iter().copied().collect(),
    };
    let (abs, rel, ok, how) = match rule {
        Rule::All { rtol, atol } => {
            let (a, r, ok) = compare(got, &want, rtol, atol);
            (a, r, ok, format!("rtol {rtol:.0e}, atol {atol:.0e}"))
        }
        Rule::Most { rtol, atol, frac } => {
            let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let within = got.iter().zip(&want).filter(|(g, w)| (*g - *w).abs() <= atol + rtol * scale).count();
            let (a, r, _) = compare(got, &want, rtol, atol);
            let share = within as f64 / want.len().max(1) as f64;
            (a, r, share >= frac, format!("{:.3}% within rtol {rtol:.0e}, need {:.1}%", 100.0 * share, 100.0 * frac))
        }
        Rule::RelL2(tol) => {
            let num: f64 = got.iter().zip(&want).map(|(g, w)| (g - w).powi(2)).sum::<f64>().sqrt();
            let den: f64 = want.iter().map(|w| w * w).sum::<f64>().sqrt();
            let rel = if den > 0.0 { num / den } else { num };
            let (a, _, _) = compare(got, &want, 0.0, 0.0);
            (a, rel, rel <= tol, format!("relative L2 {rel:.2e} (limit {tol:.0e})"))
        }
    };
    result.max_abs = result.max_abs.max(abs);
    result.max_rel = result.max_rel.max(rel);
    result.errors.push((what.to_string(), rule.measure(got, &want)));
    if !ok && result.status == Status::Pass {
        result.status = Status::Fail(format!("{what} outside tolerance ({how})"));
    }
    Ok(())
}

fn run_op_case<T: Float>(
    file: &ParityFile,
    case: &Case,
    rules: Rules,
    result: &mut CaseResult,
) -> Result<Option<()>, String> {
    let g = Graph::<T>::new();
    let mut inputs = Inputs { vars: BTreeMap::new(), ints: BTreeMap::new(), case: case.name.clone() };
    for (name, key) in &case.inputs {
        match file.tensor(case, key)? {
            TensorData::I64(a) => {
                inputs.ints.insert(name.clone(), a.clone());
            }
            t => {
                let a = t.to_float::<T>().expect("float");
                let v = if case.grads.contains_key(name) { g.param(a) } else { g.constant(a) };
                inputs.vars.insert(name.clone(), v);
            }
        }
    }
    let attrs = Attrs::new(&case.name, &case.attrs);
    let Some(outputs) = eval_op(&case.op, &attrs, &inputs)? else { return Ok(None) };
    attrs.check_all_used()?;
    for (name, key) in &case.outputs {
        let want = file.tensor(case, key)?;
        match outputs.get(name) {
            Some(Out::Var(v)) => {
                check(result, &format!("output {name}"), v.shape(), &as_f64(v.value()), want, rules.values)?
            }
            Some(Out::Int(a)) => {
                let got: Vec<f64> = a.iter().map(|&v| v as f64).collect();
                check(result, &format!("output {name}"), a.shape(), &got, want, rules.values)?
            }
            None => return Err(format!("output '{name}' not produced")),
        }
    }
    if case.grads.is_empty() {
        return Ok(Some(()));
    }
    // d/d input of sum_outputs <output, g>
    let mut total: Option<autograd::Var<T>> = None;
    for (name, key) in &case.grad_outputs {
        let Some(Out::Var(v)) = outputs.get(name) else { return Err(format!("output '{name}' is not differentiable")) };
        let gw = g.constant(file.tensor(case, key)?.to_float::<T>().ok_or("integer grad_output")?);
        let term = v.mul(&gw).sum_all();
        total = Some(match total {
            None => term,
            Some(t) => t.add(&term),
        });
    }
    let total = total.ok_or("case has grads but no grad_outputs")?;
    let grads = total.backward();
    for (name, key) in &case.grads {
        let v = inputs.var(name)?;
        let got = grads.get_or_zeros(v);
        check(result, &format!("grad {name}"), got.shape(), &as_f64(&got), file.tensor(case, key)?, rules.grads)?;
    }
    Ok(Some(()))
}
