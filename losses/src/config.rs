//! The training head's settings as plain data: every term's weight and every term's options
//! (the `ce` term's cross-entropy, the `recon` term's feature and position weight, ...).
//! Each term declares its options in its own file ([`TermOption`], through
//! [`crate::terms::Term::options`]); this file knows no term by name, so that every term
//! file can read it and nothing here reads back.

use models::Kernels;

/// One option of a loss term: `--term NAME:KEY=VALUE`.
#[derive(Debug, PartialEq)]
pub struct TermOption {
    pub key: &'static str,
    /// Its value unless set.
    pub default: &'static str,
    /// The words it takes.
    pub words: &'static [&'static str],
    /// Whether it also takes a finite number >= 0.
    pub number: bool,
    /// One line for `--help`.
    pub help: &'static str,
}

impl TermOption {
    /// `value` when this option takes it, else an error naming the option and what it takes.
    pub fn check(&self, term: &str, value: &str) -> Result<(), String> {
        if self.words.contains(&value) || self.number && value.parse::<f64>().is_ok_and(|v| v.is_finite() && v >= 0.0) {
            return Ok(());
        }
        let mut takes: Vec<String> = self.words.iter().map(|w| w.to_string()).collect();
        if self.number {
            takes.push("a number >= 0".into());
        }
        Err(format!("loss term {term}: option {}='{value}' is not one of: {}", self.key, takes.join(", ")))
    }
}

/// A term's option and its value.
#[derive(Clone, Debug, PartialEq)]
pub struct OptionValue {
    pub term: &'static str,
    pub spec: &'static TermOption,
    pub value: String,
}

/// Settings of the training head: the weight of every registered term and the value of
/// every option of every term, in registry order ([`HeadConfig::defaults`] fills both).
#[derive(Clone, Debug, PartialEq)]
pub struct HeadConfig {
    pub maxdisp: usize,
    /// Superpixel cell size (16 in the paper).
    pub cell: usize,
    /// `(term, weight)` for every registered term.
    pub weights: Vec<(&'static str, f64)>,
    /// Every registered term's options.
    pub options: Vec<OptionValue>,
    /// Fused kernels or their tape-op references.
    pub kernels: Kernels,
}

impl HeadConfig {
    /// The weight of a registered term.
    pub fn weight(&self, term: &str) -> f64 {
        self.weights.iter().find(|(n, _)| *n == term).unwrap_or_else(|| panic!("HeadConfig: no loss term '{term}'")).1
    }

    /// Sets a term's weight; an error names an unknown term.
    pub fn set_weight(&mut self, term: &str, w: f64) -> Result<(), String> {
        let known = self.names();
        let slot = self.weights.iter_mut().find(|(n, _)| *n == term);
        let slot = slot.ok_or_else(|| format!("unknown loss term '{term}' (known: {})", known.join(", ")))?;
        slot.1 = w;
        Ok(())
    }

    /// The value of a term's option (a term reads its own options by the keys it declares).
    pub fn option(&self, term: &str, key: &str) -> &str {
        let o = self.options.iter().find(|o| o.term == term && o.spec.key == key);
        &o.unwrap_or_else(|| panic!("HeadConfig: loss term {term} has no option '{key}'")).value
    }

    /// Sets a term's option; an error names an unknown term or option, or a value the
    /// option does not take.
    pub fn set_option(&mut self, term: &str, key: &str, value: &str) -> Result<(), String> {
        if !self.weights.iter().any(|(n, _)| *n == term) {
            return Err(format!("unknown loss term '{term}' (known: {})", self.names().join(", ")));
        }
        let keys: Vec<&str> = self.options.iter().filter(|o| o.term == term).map(|o| o.spec.key).collect();
        let Some(o) = self.options.iter_mut().find(|o| o.term == term && o.spec.key == key) else {
            let known = if keys.is_empty() { "none".to_string() } else { keys.join(", ") };
            return Err(format!("loss term {term} has no option '{key}' (its options: {known})"));
        };
        o.spec.check(term, value)?;
        o.value = value.to_string();
        Ok(())
    }

    /// The terms, in order.
    fn names(&self) -> Vec<&'static str> {
        self.weights.iter().map(|(n, _)| *n).collect()
    }
}
