//! The one place where the paper's switches and `--term` entries become term weights and
//! options.
//!
//! - `--term NAME=WEIGHT[:KEY=VALUE...]` or `--term NAME:KEY=VALUE[:...]`: a term's weight
//!   and options (`--term recon=0.1:feature=color`, `--term ce:kind=pixel`).
//! - The shorthands: `--ce sce|pixel|none` (the `ce` term's `kind`; none switches off `ce`
//!   and `nll`), `--lambda L` (the weight of `ce` and `nll`), `--recon disp|color|none` (the
//!   `recon` term's `feature`; none switches it off), `--mu M` (the weight of `recon`),
//!   `--pos-weight P` (the `recon` term's `pos`).
//!
//! Shorthands expand first, then each `--term`; a `--term` that contradicts a shorthand
//! (another weight or another option value) is an error naming both.

use crate::config::HeadConfig;
use crate::registry::find;

/// The paper's switches, as given.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Shorthands {
    pub ce: Option<String>,
    pub recon: Option<String>,
    pub lambda: Option<f64>,
    pub mu: Option<f64>,
    pub pos_weight: Option<f64>,
}

/// A parsed `--term`: the term, its weight if given, its options if given.
#[derive(Clone, Debug, PartialEq)]
pub struct TermArg {
    pub name: &'static str,
    pub weight: Option<f64>,
    pub options: Vec<(&'static str, String)>,
}

impl TermArg {
    /// `NAME=WEIGHT[:KEY=VALUE...]` or `NAME:KEY=VALUE[:...]`, checked against the term's
    /// declared options; errors quote the entry.
    pub fn parse(t: &str) -> Result<TermArg, String> {
        let usage =
            || format!("--term {t}: expected NAME=WEIGHT[:KEY=VALUE...] or NAME:KEY=VALUE, e.g. smoothness=0.1");
        let mut parts = t.split(':');
        let head = parts.next().unwrap_or_default();
        let (name, weight) = match head.split_once('=') {
            Some((n, w)) => (n, Some(w)),
            None => (head, None),
        };
        let term = find(name.trim()).map_err(|e| format!("--term {t}: {e}"))?;
        let weight = match weight {
            Some(w) => {
                let v: f64 = w.trim().parse().map_err(|_| format!("--term {t}: '{w}' is not a number"))?;
                if !v.is_finite() || v < 0.0 {
                    return Err(format!("--term {t}: the weight must be a finite number >= 0"));
                }
                Some(v)
            }
            None => None,
        };
        let mut options = Vec::new();
        for kv in parts {
            let (k, v) = kv.split_once('=').ok_or_else(usage)?;
            let (k, v) = (k.trim(), v.trim());
            let Some(spec) = term.options().iter().find(|o| o.key == k) else {
                let keys: Vec<&str> = term.options().iter().map(|o| o.key).collect();
                let known = if keys.is_empty() { "none".to_string() } else { keys.join(", ") };
                return Err(format!(
                    "--term {t}: loss term {} has no option '{k}' (its options: {known})",
                    term.name()
                ));
            };
            spec.check(term.name(), v).map_err(|e| format!("--term {t}: {e}"))?;
            options.push((spec.key, v.to_string()));
        }
        if weight.is_none() && options.is_empty() {
            return Err(usage());
        }
        Ok(TermArg { name: term.name(), weight, options })
    }

    /// The entry as `--term` takes it.
    pub fn to_arg(&self) -> String {
        let mut s = self.name.to_string();
        if let Some(w) = self.weight {
            s += &format!("={w}");
        }
        for (k, v) in &self.options {
            s += &format!(":{k}={v}");
        }
        s
    }
}

/// Term weights and options as set, in the order they were set.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Settings {
    pub weights: Vec<(&'static str, f64)>,
    /// `(term, key, value)`.
    pub options: Vec<(&'static str, &'static str, String)>,
}

impl Settings {
    /// Sets these on `head`.
    pub fn apply(&self, head: &mut HeadConfig) -> Result<(), String> {
        for &(t, w) in &self.weights {
            head.set_weight(t, w)?;
        }
        for (t, k, v) in &self.options {
            head.set_option(t, k, v)?;
        }
        Ok(())
    }

    /// One `--term` entry per term set here, weight and options together, in registry order.
    pub fn to_args(&self) -> Vec<String> {
        let mut out = Vec::new();
        for name in crate::registry::names() {
            let weight = self.weights.iter().rev().find(|(n, _)| *n == name).map(|&(_, w)| w);
            let options: Vec<(&'static str, String)> =
                self.options.iter().filter(|(n, _, _)| *n == name).map(|(_, k, v)| (*k, v.clone())).collect();
            if weight.is_some() || !options.is_empty() {
                out.push(TermArg { name, weight, options }.to_arg());
            }
        }
        out
    }
}

/// Which term option a shorthand sets.
const CE_KIND: (&str, &str) = ("ce", "kind");
const RECON_FEATURE: (&str, &str) = ("recon", "feature");
const RECON_POS: (&str, &str) = ("recon", "pos");

/// The shorthands, then every `--term` entry, as weights and options. `variant_defaults`:
/// whether a variant alone (`--ce pixel`) asks for its terms at their default weight (as
/// a run does; a merge of two sets of options does not, so that the variant does not
/// override the other side's weights).
pub fn expand(sh: &Shorthands, terms: &[String], variant_defaults: bool) -> Result<Settings, String> {
    // (term, weight, the shorthand that implies it); NaN: a variant alone, no weight of its own
    let mut implied: Vec<(&'static str, f64, String)> = Vec::new();
    let mut options: Vec<(&'static str, &'static str, String, String)> = Vec::new();
    let variant = |v: &str, (t, k): (&'static str, &'static str), flag: &str| -> Result<_, String> {
        let spec = find(t)?.options().iter().find(|o| o.key == k).expect("the shorthand's option is declared");
        spec.check(t, v).map_err(|_| format!("--{flag}: '{v}' is not one of: {}, none", spec.words.join(", ")))?;
        Ok((t, k, v.to_string(), format!("--{flag} {v}")))
    };
    match (sh.ce.as_deref(), sh.lambda) {
        (Some("none"), _) => implied.extend(["ce", "nll"].map(|t| (t, 0.0, "--ce none".to_string()))),
        (_, Some(l)) => implied.extend(["ce", "nll"].map(|t| (t, l, format!("--lambda {l}")))),
        (Some(ce), None) => implied.extend(["ce", "nll"].map(|t| (t, f64::NAN, format!("--ce {ce}")))),
        (None, None) => {}
    }
    if let Some(ce) = sh.ce.as_deref().filter(|v| *v != "none") {
        options.push(variant(ce, CE_KIND, "ce")?);
    }
    match (sh.recon.as_deref(), sh.mu) {
        (Some("none"), _) => implied.push(("recon", 0.0, "--recon none".to_string())),
        (_, Some(m)) => implied.push(("recon", m, format!("--mu {m}"))),
        (Some(r), None) => implied.push(("recon", f64::NAN, format!("--recon {r}"))),
        (None, None) => {}
    }
    if let Some(recon) = sh.recon.as_deref().filter(|v| *v != "none") {
        options.push(variant(recon, RECON_FEATURE, "recon")?);
    }
    if let Some(p) = sh.pos_weight {
        if !(p.is_finite() && p >= 0.0) {
            return Err(format!("--pos-weight: {p} is not a finite number >= 0"));
        }
        options.push((RECON_POS.0, RECON_POS.1, p.to_string(), format!("--pos-weight {p}")));
    }
    let default = |t: &str| find(t).expect("a registered term").default_weight();
    let mut out = Settings {
        weights: implied
            .iter()
            .filter(|(_, w, _)| variant_defaults || !w.is_nan())
            .map(|&(t, w, _)| (t, if w.is_nan() { default(t) } else { w }))
            .collect(),
        options: options.iter().map(|(t, k, v, _)| (*t, *k, v.clone())).collect(),
    };
    for t in terms {
        let arg = TermArg::parse(t)?;
        if let Some(w) = arg.weight {
            for (it, iw, flag) in implied.iter().filter(|(it, _, _)| *it == arg.name) {
                // a variant alone (NaN) sets no weight: an explicit one overrides it
                if !iw.is_nan() && *iw != w {
                    return Err(format!("--term {t} contradicts {flag} (which sets {it})"));
                }
            }
            out.weights.retain(|(n, _)| *n != arg.name);
            out.weights.push((arg.name, w));
        }
        for (k, v) in arg.options {
            if let Some((_, _, sv, flag)) = options.iter().find(|(ot, ok, _, _)| *ot == arg.name && *ok == k) {
                if *sv != v {
                    return Err(format!("--term {t} contradicts {flag} (which sets {}:{k}={sv})", arg.name));
                }
            }
            out.options.retain(|(n, ok, _)| !(*n == arg.name && *ok == k));
            out.options.push((arg.name, k, v));
        }
    }
    Ok(out)
}

impl HeadConfig {
    /// The paper's switches: `ce` sce | pixel | none (none: no CE and no NLL), `recon`
    /// disp | color | none, `lambda` (CE and NLL), `mu` (recon).
    pub fn with_switches(mut self, ce: &str, recon: &str, lambda: f64, mu: f64) -> Result<Self, String> {
        let sh = Shorthands {
            ce: Some(ce.to_string()),
            recon: Some(recon.to_string()),
            lambda: (ce != "none").then_some(lambda),
            mu: (recon != "none").then_some(mu),
            pos_weight: None,
        };
        expand(&sh, &[], true)?.apply(&mut self)?;
        Ok(self)
    }
}
