//! Which implementation of the training head's fused ops a forward pass runs: the fused
//! kernels (hand-written backward, fast) or their references, built from tape ops alone
//! (backward by the autograd, slow, easy to change). Every fused op `f` of the head has its
//! reference `f_reference` beside it, and a proptest holds the two equal in value and
//! gradient.

use std::fmt;
use std::str::FromStr;

/// Fused kernels or tape-op references.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Kernels {
    #[default]
    Fused,
    Reference,
}

impl Kernels {
    /// `fused` or `reference`, by this choice: the one place that switches between a fused
    /// op and its reference (name the type, `let f: fn(..) -> _ = k.pick(op, op_reference)`,
    /// for two functions to meet as one pointer).
    pub fn pick<F>(self, fused: F, reference: F) -> F {
        match self {
            Kernels::Fused => fused,
            Kernels::Reference => reference,
        }
    }

    pub fn is_reference(self) -> bool {
        self == Kernels::Reference
    }
}

impl FromStr for Kernels {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "fused" => Ok(Kernels::Fused),
            "reference" => Ok(Kernels::Reference),
            other => Err(format!("'{other}' is not one of: fused, reference")),
        }
    }
}

impl fmt::Display for Kernels {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(if self.is_reference() { "reference" } else { "fused" })
    }
}
