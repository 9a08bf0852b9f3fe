//! The gradient check's report as text (`scve gradcheck`): a line per tensor as it is
//! checked, then the kink misses, what is zero by construction or short of checks, and
//! the verdict.

use super::{NetCheckConfig, NetCheckReport, TensorCheck};

impl NetCheckConfig {
    /// What is checked, and how.
    pub fn header(&self) -> String {
        format!(
            "gradcheck {} ({} preset), {}x{}, maxdisp {}, {} decided checks per tensor, Richardson steps {:e} and {:e}",
            self.kind,
            self.preset,
            self.height,
            self.width,
            self.maxdisp,
            self.per_tensor,
            self.step,
            self.step / 2.0
        )
    }
}

impl TensorCheck {
    /// One tensor's counts, worst relative error and a flag for what needs a look.
    pub fn line(&self) -> String {
        let flag = match () {
            _ if self.misses > 0 => "  <- MISS",
            _ if self.zero_by_construction => "  (zero by construction)",
            _ if !self.covered() => "  <- too few decided checks",
            _ if !self.kink_misses.is_empty() => "  (miss at a kink)",
            _ => "",
        };
        format!(
            "{:<56} {} rel + {} floor of {}, {} undecided, max |grad| {:8.1e}, worst rel {:8.1e}{flag}",
            self.name, self.relative, self.floor, self.wanted, self.undecided, self.max_abs, self.worst
        )
    }
}

impl NetCheckReport {
    /// The lines after the tensors': kink misses, zero and uncovered tensors, the verdict.
    pub fn summary(&self) -> Vec<String> {
        let mut out: Vec<String> = self
            .kink_misses()
            .iter()
            .map(|k| {
                format!(
                    "kink miss: {}[{}] backprop {:.6e}, estimate {:.6e}; both sides of the step crossed kinks, first of \
                     {} (piecewise op #{})",
                    k.tensor, k.index, k.analytic, k.numeric, k.op, k.position
                )
            })
            .collect();
        let zero: Vec<&str> = self.zero_by_construction().iter().map(|t| t.name.as_str()).collect();
        if !zero.is_empty() {
            out.push(format!("zero by construction ({}): {}", zero.len(), zero.join(", ")));
        }
        for t in self.uncovered() {
            out.push(format!("too few decided checks: {} ({} of {} wanted)", t.name, t.decided(), t.wanted));
        }
        let verdict = if self.passed() { "PASS" } else { "FAIL" };
        out.push(format!(
            "{verdict}: loss {:.6}, {} tensors, {} decided checks ({} by the relative rule 1e-5, {} by the noise floor \
             {:.1e}), {} undecided (both gradients below the floor), {} misses away from kinks (allowed 0), {} at \
             kinks (allowed {}; {} estimates one-sided beside a kink, {} retries with a smaller step), {} redrawn \
             for a top-k change, {} decided at a wider step, {} tensors short of decided checks, worst rel {:.2e}",
            self.loss,
            self.tensors.len(),
            self.decided(),
            self.relative(),
            self.floor(),
            self.noise_floor,
            self.undecided(),
            self.misses(),
            self.kink_misses().len(),
            self.allowed_kink_misses(),
            self.one_sided(),
            self.retried(),
            self.redrawn(),
            self.widened(),
            self.uncovered().len(),
            self.worst()
        ));
        out
    }
}
