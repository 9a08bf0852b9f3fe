//! The `data` suite: the synthetic generator (natural and classic style) at the training
//! size, pairs generated in parallel over the pool as the loader does.

use rayon::prelude::*;

use trainer::data::synthetic::{generate, SynthConfig};

use super::{measure, Measurement};

/// Pairs per timed run: enough for both threads to stay busy.
const PAIRS: usize = 16;

pub fn suite() -> Vec<Measurement> {
    [
        ("synthetic_pair_256x512", SynthConfig::new(256, 512, 192)),
        ("synthetic_classic_pair_256x512", SynthConfig::classic(256, 512, 192)),
    ]
    .into_iter()
    .filter_map(|(name, cfg)| {
        let mut seed = 0u64;
        measure(name, None, || {
            seed += PAIRS as u64;
            let n: usize = (0..PAIRS).into_par_iter().map(|i| generate(&cfg, seed + i as u64).disp.len()).sum();
            std::hint::black_box(n);
        })
        .map(|mut m| {
            // report per pair
            m.ms /= PAIRS as f64;
            m
        })
    })
    .collect()
}
