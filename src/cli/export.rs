//! `scve export`: a checkpoint's inference graph as an ONNX file (see [`crate::export`]).

use std::path::PathBuf;

use clap::Args;

use super::parse_size;

#[derive(Args)]
pub struct ExportArgs {
    /// The checkpoint: ours, or a PyTorch .ckpt/.tar (then --model and --maxdisp). Default:
    /// the shipped pretrained model.
    #[arg(long, visible_alias = "loadckpt")]
    weights: Option<PathBuf>,
    /// Override the checkpoint's model (required for a PyTorch checkpoint).
    #[arg(long)]
    model: Option<models::Kind>,
    /// Override the checkpoint's maxdisp (required for a PyTorch checkpoint).
    #[arg(long)]
    maxdisp: Option<usize>,
    /// The input size the graph is fixed to, HxW (batch 1); it must satisfy the network's
    /// rules (`scve info --model M` says them; a multiple of 16 or 32, wide enough for
    /// maxdisp). Pad or resize views to it.
    #[arg(long, value_parser = parse_size, value_name = "HxW")]
    size: (usize, usize),
    /// The ONNX file to write (replaced atomically).
    #[arg(short, long, value_name = "OUT.onnx")]
    out: PathBuf,
}

pub fn run_export(a: ExportArgs) -> Result<(), String> {
    if !a.out.extension().is_some_and(|e| e.eq_ignore_ascii_case("onnx")) {
        return Err(format!("-o {}: give a .onnx file", a.out.display()));
    }
    let weights = super::predict::weights_or_shipped(&a.weights)?;
    let (net, mut store, meta) = trainer::checkpoint::load_network(&weights, a.model, a.maxdisp)?;
    let (h, w) = a.size;
    let t = std::time::Instant::now();
    let e = crate::export::export(&net, &mut store, (h, w), &crate::export::metadata(&meta, (h, w)))?;
    // the folder only once the graph is made, so that a failed export leaves nothing
    crate::outputs::parent_of(&a.out)?;
    autograd::io::write_atomic(&a.out, &e.bytes).map_err(|e| e.to_string())?;
    println!(
        "{} ({} {} preset, maxdisp {}) at 1x3x{h}x{w}: {} ONNX nodes, {} initializers, {:.1} MB, opset {} in {:.1} s -> {}",
        weights.display(),
        meta.model,
        meta.preset,
        meta.maxdisp,
        e.nodes,
        e.initializers,
        e.bytes.len() as f64 / 1e6,
        crate::export::OPSET,
        t.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}
