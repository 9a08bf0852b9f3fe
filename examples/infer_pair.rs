//! The disparity of one stereo pair through the shipped pretrained SCVE model, written as a
//! colour map: the library calls behind `scve infer`.
//!
//! ```text
//! cargo run --release --example infer_pair -- LEFT RIGHT OUT.png
//! cargo run --release --example infer_pair            # a synthetic pair, written to runs/
//! ```

use std::path::PathBuf;

use scve::trainer::data::image_io::write_rgb;
use scve::trainer::data::synthetic::{generate, SynthConfig};

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (left, right, out) = match args.as_slice() {
        [l, r, o] => (PathBuf::from(l), PathBuf::from(r), PathBuf::from(o)),
        [] => {
            // no pair given: make one, as `scve synth` does
            let dir = PathBuf::from("runs/example-pair");
            std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            let pair = generate(&SynthConfig::new(128, 256, 64), 7);
            let (l, r) = (dir.join("left.png"), dir.join("right.png"));
            write_rgb(&l, &pair.left).map_err(|e| e.to_string())?;
            write_rgb(&r, &pair.right).map_err(|e| e.to_string())?;
            (l, r, dir.join("disparity.png"))
        }
        _ => return Err("usage: infer_pair [LEFT RIGHT OUT.png]".into()),
    };
    // the checkpoint says which network, preset and maxdisp it holds
    let weights = scve::shipped::weights()?;
    let (net, mut store, meta) = scve::trainer::checkpoint::load_network(&weights, None, None)?;
    let disp = scve::predict::disparity(&net, &mut store, &left, &right)?;
    let (h, w) = disp.dim();
    let max = disp.iter().fold(0f32, |m, &v| m.max(v));
    // turbo from the prediction's 1st to 99th percentile, with a colour bar in px (as `scve infer`)
    let img = scve::outputs::colour_picture(&disp, scve::outputs::Picture::default())?;
    write_rgb(&out, &img).map_err(|e| e.to_string())?;
    println!(
        "{} ({}x{}, {} maxdisp {}): disparities up to {max:.1} px -> {}",
        left.display(),
        h,
        w,
        meta.model,
        meta.maxdisp,
        out.display()
    );
    Ok(())
}
