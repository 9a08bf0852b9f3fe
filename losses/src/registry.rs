//! The registered loss terms, one line each, and the head's settings built from them.
//! Adding a term to the library is one file (its equation, options and [`Term`]
//! implementation) plus one line in [`registry`]; a program built on the library adds
//! its own with [`register`] instead (examples/custom_loss_term.rs). Every list of terms
//! (help texts, statistics, metrics.jsonl, config.toml) iterates over the registry.

use std::any::Any;
use std::sync::RwLock;

use autograd::Float;

use crate::config::{HeadConfig, OptionValue};
use crate::terms::Term;

/// A term registered at run time, in both precisions (the f32 of training and the f64 of
/// the gradient checks), each kept as `&'static dyn Term<T>` behind `Any` so that
/// [`registry`] can hand out the one of its `T`.
struct Registered {
    name: &'static str,
    f32: Box<dyn Any + Send + Sync>,
    f64: Box<dyn Any + Send + Sync>,
}

static REGISTERED: RwLock<Vec<Registered>> = RwLock::new(Vec::new());

/// Adds `term` to the registry after the library's terms, for every later [`registry`],
/// [`find`] and [`HeadConfig::defaults`]: `--term NAME=W` and config files name it, and
/// metrics.jsonl logs it as `loss_NAME`. Register before building any configuration. An
/// error if the name is taken or is not a word of lowercase letters, digits and `_`.
pub fn register<X>(term: &'static X) -> Result<(), String>
where
    X: Term<f32> + Term<f64> + 'static,
{
    let name = <X as Term<f64>>::name(term);
    if name.is_empty() || !name.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_') {
        return Err(format!("loss term '{name}': a name is lowercase letters, digits and '_'"));
    }
    if <X as Term<f32>>::name(term) != name {
        return Err(format!("loss term '{name}': its f32 and f64 implementations give different names"));
    }
    let mut all = REGISTERED.write().unwrap_or_else(|e| e.into_inner());
    if names_in(&all).contains(&name) {
        return Err(format!("loss term '{name}' is already registered"));
    }
    let (a, b): (&'static dyn Term<f32>, &'static dyn Term<f64>) = (term, term);
    all.push(Registered { name, f32: Box::new(a), f64: Box::new(b) });
    Ok(())
}

/// The library's terms, in the order the total sums them.
fn builtin<T: Float>() -> Vec<&'static dyn Term<T>> {
    vec![
        &crate::smooth_l1::Regression,
        &crate::ce::Ce,
        &crate::conf_nll::Nll,
        &crate::recon::Recon,
        &crate::smoothness::Smoothness,
    ]
}

fn names_in(extra: &[Registered]) -> Vec<&'static str> {
    builtin::<f64>().iter().map(|t| t.name()).chain(extra.iter().map(|r| r.name)).collect()
}

/// Every term, in the order the total sums them: the library's, then the registered ones
/// in the order of registration.
pub fn registry<T: Float>() -> Vec<&'static dyn Term<T>> {
    let extra = REGISTERED.read().unwrap_or_else(|e| e.into_inner());
    let mut all = builtin::<T>();
    for r in extra.iter() {
        // T is f32 or f64: one of the two holds a `&'static dyn Term<T>`
        let t = [&r.f32, &r.f64].into_iter().find_map(|b| b.downcast_ref::<&'static dyn Term<T>>().copied());
        all.push(t.unwrap_or_else(|| panic!("loss term '{}' is registered for f32 and f64 only", r.name)));
    }
    all
}

/// A term's weight unless set, for a network with (`with_head`) or without the head.
pub fn default_weight<T: Float>(t: &dyn Term<T>, with_head: bool) -> f64 {
    if t.needs_head() && !with_head {
        0.0
    } else {
        t.default_weight()
    }
}

/// The registered terms' names, in order.
pub fn names() -> Vec<&'static str> {
    names_in(&REGISTERED.read().unwrap_or_else(|e| e.into_inner()))
}

/// A term of the registry by name, or an error listing the known ones.
pub fn find(name: &str) -> Result<&'static dyn Term<f64>, String> {
    registry::<f64>()
        .into_iter()
        .find(|t| t.name() == name)
        .ok_or_else(|| format!("unknown loss term '{name}' (known: {})", names().join(", ")))
}

// The constructors of `HeadConfig` read the registry, so they live here rather than in
// `config.rs`, which every term file reads and which therefore names no term.
impl HeadConfig {
    /// Every term at its default weight and every option at its default: with the head, the
    /// paper's (`L_sce`, disparity reconstruction, lambda 1, mu 0.1, cell 16); without it,
    /// the regression loss alone.
    pub fn defaults(maxdisp: usize, with_head: bool) -> Self {
        let terms = registry::<f64>();
        HeadConfig {
            maxdisp,
            cell: 16,
            weights: terms.iter().map(|&t| (t.name(), default_weight(t, with_head))).collect(),
            options: terms
                .iter()
                .flat_map(|t| {
                    t.options().iter().map(|spec| OptionValue { term: t.name(), spec, value: spec.default.to_string() })
                })
                .collect(),
            kernels: models::Kernels::Fused,
        }
    }

    /// The paper's head (SCVE, GwcNet-GC-TH, PSMNet-TH).
    pub fn scve(maxdisp: usize) -> Self {
        Self::defaults(maxdisp, true)
    }

    /// Regression only (GwcNet-G/GC, PSMNet).
    pub fn regression_only(maxdisp: usize) -> Self {
        Self::defaults(maxdisp, false)
    }
}
