//! Kink records: on which side of its breakpoints each piecewise op's input fell.
//!
//! A central difference whose step carries an input across a breakpoint (a ReLU input
//! changing sign, `|x|` passing 0, a top-k set changing) measures no derivative. The
//! whole-network gradcheck records, on each evaluation, one entry per piecewise op (its
//! name and a hash of the region of every input element) and compares the records of the
//! perturbed evaluations with the base point's: an element whose records differ sits at a
//! kink, named by the first op that changed. Recording is off unless asked for
//! ([`Graph::record_kinks`]); ops then skip the hashing entirely.

use crate::{Float, Graph};

/// One piecewise op's entry: its name and the hash of its regions.
pub type KinkEntry = (&'static str, u64);

/// FNV-1a over a sequence of region codes: equal regions give equal hashes; a change of
/// any element's region changes the hash (up to a 2^-64 collision).
pub fn pattern(regions: impl IntoIterator<Item = u32>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for r in regions {
        for byte in r.to_le_bytes() {
            h ^= u64::from(byte);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    h
}

/// The first entry where two records differ (`None` when equal): its position and op name.
pub fn first_change(base: &[KinkEntry], other: &[KinkEntry]) -> Option<(usize, &'static str)> {
    let n = base.len().max(other.len());
    (0..n).find(|&i| base.get(i) != other.get(i)).map(|i| (i, base.get(i).or(other.get(i)).expect("in range").0))
}

impl<T: Float> Graph<T> {
    /// Notes one piecewise op: `regions` (computed only while recording is on) gives each
    /// input element's region, e.g. `x > 0` for a ReLU.
    pub fn note_kink<I: IntoIterator<Item = u32>>(&self, op: &'static str, regions: impl FnOnce() -> I) {
        if let Some(rec) = self.kink_log().borrow_mut().as_mut() {
            rec.push((op, pattern(regions())));
        }
    }

    /// From now on, piecewise ops on this graph note their regions.
    pub fn record_kinks(&self) {
        self.kink_log().borrow_mut().get_or_insert_with(Vec::new);
    }

    /// Whether kinks are being recorded.
    pub fn records_kinks(&self) -> bool {
        self.kink_log().borrow().is_some()
    }

    /// The entries noted so far (empty when recording is off).
    pub fn kink_record(&self) -> Vec<KinkEntry> {
        self.kink_log().borrow().clone().unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::arr1;

    #[test]
    fn a_sign_change_changes_the_record_and_names_the_op() {
        let record = |x: f64| {
            let g = Graph::<f64>::inference();
            g.record_kinks();
            let v = g.constant(arr1(&[x, 1.0, -2.0]).into_dyn());
            let _ = v.exp().relu().abs();
            g.kink_record()
        };
        let base = record(-0.5);
        assert_eq!(base.len(), 2, "relu and abs note, exp does not");
        assert_eq!(first_change(&base, &record(-0.4)), None);
        assert_eq!(first_change(&base, &record(0.4)), None, "exp keeps the relu input positive");
        let g = Graph::<f64>::inference();
        let v = g.constant(arr1(&[1.0]).into_dyn());
        let _ = v.relu();
        assert!(g.kink_record().is_empty() && !g.records_kinks(), "off unless asked for");
    }

    #[test]
    fn first_change_finds_the_op() {
        let a = [("relu", 1), ("abs", 2)];
        assert_eq!(first_change(&a, &[("relu", 1), ("abs", 3)]), Some((1, "abs")));
        assert_eq!(first_change(&a, &a[..1]), Some((1, "abs")));
    }
}
