//! `scve synth`: writes a synthetic dataset in Scene Flow layout: `left/NNNNNN.png`,
//! `right/NNNNNN.png`, `disp/NNNNNN.pfm`, and a GwcNet list file `list.txt` with one
//! `left right disp` line per pair (paths relative to the folder).

use std::path::Path;

use rayon::prelude::*;

use super::synthetic::stats::{summarise, Summary, OFFSETS};
use super::synthetic::{generate, SynthConfig};
use super::{image_io, pfm, DataError};

/// The seed of pair `i` of a dataset seeded with `seed`.
pub fn pair_seed(seed: u64, i: usize) -> u64 {
    seed.wrapping_mul(1_000_003).wrapping_add(i as u64)
}

/// Writes `count` pairs under `out`; returns the list file's path.
/// `done` is called (from the worker threads) as each pair is written.
pub fn write_dataset(
    out: &Path,
    count: usize,
    cfg: &SynthConfig,
    seed: u64,
    done: impl Fn() + Sync,
) -> Result<std::path::PathBuf, DataError> {
    for sub in ["left", "right", "disp"] {
        std::fs::create_dir_all(out.join(sub)).map_err(|e| DataError::io(&out.join(sub), e))?;
    }
    let lines: Vec<String> = (0..count)
        .into_par_iter()
        .map(|i| {
            let pair = generate(cfg, pair_seed(seed, i));
            let name = format!("{i:06}");
            let (l, r, d) = (format!("left/{name}.png"), format!("right/{name}.png"), format!("disp/{name}.pfm"));
            image_io::write_rgb(&out.join(&l), &pair.left)?;
            image_io::write_rgb(&out.join(&r), &pair.right)?;
            pfm::write_pfm(&out.join(&d), &pair.disp.into_dyn())?;
            done();
            Ok(format!("{l} {r} {d}"))
        })
        .collect::<Result<_, DataError>>()?;
    let list = out.join("list.txt");
    autograd::io::write_atomic(&list, (lines.join("\n") + "\n").as_bytes())
        .map_err(|e| DataError::format(&list, e.to_string()))?;
    Ok(list)
}

/// The [`Summary`] of the `count` pairs of a dataset seeded with `seed` (generated in
/// parallel, measured in order).
pub fn stats(count: usize, cfg: &SynthConfig, seed: u64) -> Summary {
    let pairs: Vec<_> = (0..count).into_par_iter().map(|i| generate(cfg, pair_seed(seed, i))).collect();
    summarise(&pairs)
}

/// `scve synth --stats`' report of a [`Summary`].
pub fn stats_report(s: &Summary, count: usize, cfg: &SynthConfig) -> String {
    let texture = cfg.family.map_or("mixed", |f| f.name());
    let mut out = format!(
        "{count} pairs of {}x{} (maxdisp {}, {} style, textures {texture}): {} visible pixels measured\n",
        cfg.height,
        cfg.width,
        cfg.maxdisp,
        cfg.style.name(),
        s.pixels
    );
    out += "median photometric error |L - R(x - d - delta)|, [0, 1] scale:\n";
    for (delta, e) in OFFSETS.iter().zip(&s.median) {
        out += &format!("  delta {delta:+} px: {e:.4}\n");
    }
    out += &format!(
        "ratio at the ground truth to +-1 px: {:.3}, to +-2 px: {:.3} (lower: matches pinned more sharply)\n",
        s.ratio(1),
        s.ratio(2)
    );
    out += &format!(
        "spectral slope of the left views (amplitude, log-log; photographs about -1): {:.3} +- {:.3}\n",
        s.slope.0, s.slope.1
    );
    out
}
