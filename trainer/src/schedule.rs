//! GwcNet's learning-rate schedule syntax: `"10,12,14,16:2"` divides the rate by 2 at each
//! listed epoch (an epoch counts from 0; the rate of epoch `e` is divided once for each
//! milestone `<= e`).

/// Milestones and the divisor.
#[derive(Clone, Debug, PartialEq)]
pub struct LrSchedule {
    pub milestones: Vec<usize>,
    pub divisor: f64,
}

impl LrSchedule {
    /// Parses `"E1,E2,...:D"`; an empty string means a constant rate.
    pub fn parse(s: &str) -> Result<LrSchedule, String> {
        let s = s.trim();
        if s.is_empty() {
            return Ok(LrSchedule { milestones: Vec::new(), divisor: 1.0 });
        }
        let (list, div) = s
            .split_once(':')
            .ok_or_else(|| format!("--lrepochs '{s}': expected 'E1,E2,...:DIVISOR', e.g. '10,12,14,16:2'"))?;
        let divisor: f64 =
            div.trim().parse().map_err(|_| format!("--lrepochs '{s}': divisor '{div}' is not a number"))?;
        if divisor <= 0.0 {
            return Err(format!("--lrepochs '{s}': the divisor must be positive"));
        }
        let milestones = list
            .split(',')
            .filter(|e| !e.trim().is_empty())
            .map(|e| {
                e.trim().parse::<usize>().map_err(|_| format!("--lrepochs '{s}': epoch '{e}' is not a whole number"))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(LrSchedule { milestones, divisor })
    }

    /// The rate of `epoch` from the base rate.
    pub fn lr(&self, base: f64, epoch: usize) -> f64 {
        let n = self.milestones.iter().filter(|&&m| m <= epoch).count();
        base / self.divisor.powi(n as i32)
    }
}
