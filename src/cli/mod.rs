//! The `scve` command line: the flags of every command, mapped onto the library crates.
//! One file per group of commands; `main` parses, sets the thread count and the
//! convolutions' accuracy, and dispatches.

mod export;
mod predict;
mod tools;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "scve", version, about = "Superpixel Cost Volume Excitation for stereo matching: networks, \
training head and tape autodiff in Rust", long_about = None)]
pub struct Cli {
    /// Worker threads for rayon and GEMM (0: one per core; default: RAYON_NUM_THREADS,
    /// else 0). Same count and seed give bit-identical results.
    #[arg(long, global = true)]
    threads: Option<usize>,
    /// No progress bars.
    #[arg(short, long, global = true)]
    quiet: bool,
    /// f32 convolutions: fast (Winograd F(4x4, 3x3) in 2-D; f32 error 2-7x PyTorch's direct
    /// convolution's) or accurate (F(2x2, 3x3) only; within 2x of PyTorch's, 13-21% slower
    /// to train). Both are deterministic; f64 is unaffected.
    #[arg(long, global = true, value_enum, default_value = "fast")]
    conv: ConvAccuracy,
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum ConvAccuracy {
    Fast,
    Accurate,
}

#[derive(Subcommand)]
enum Command {
    /// Train a network (defaults: SCVE, small preset, maxdisp 64, built-in synthetic data).
    Train(train::TrainArgs),
    /// Evaluate a checkpoint on a dataset: metrics per image and their mean.
    Eval(predict::EvalArgs),
    /// Predict the disparity of one stereo pair (views of any size: PNG, JPEG, WebP, BMP).
    Infer(predict::InferArgs),
    /// Predict every pair of a test list (or one pair): KITTI submission PNGs, PFM, colour.
    Predict(predict::PredictArgs),
    /// Write GwcNet's train/test list files from a dataset folder laid out as downloaded.
    Lists(tools::ListsArgs),
    /// Overlay the training curves of run folders (loss on a log scale, EPE) in one PNG.
    Plot(tools::PlotArgs),
    /// The disparity distributions at one pixel and over its superpixel (Figure 1 (c), (d)).
    Inspect(predict::InspectArgs),
    /// The paper's ablation on the synthetic data: every row x seed a training run, then
    /// results.json, table.md and ablation.png in --out.
    Ablate(train::AblateArgs),
    /// Convert a published PyTorch checkpoint (torch.save, zip or legacy) to safetensors, or
    /// ours to PyTorch's (--to torch).
    Convert(tools::ConvertArgs),
    /// Export a checkpoint's inference graph as ONNX (opset 17, batch 1, a fixed size).
    Export(export::ExportArgs),
    /// Write a model-only copy of one of our checkpoints (no optimiser state).
    Strip(tools::StripArgs),
    /// Parameter count and the FLOPs of a training step of a network.
    Info(tools::InfoArgs),
    /// Run PyTorch reference cases from a parity JSON file and compare.
    Parity(tools::ParityArgs),
    /// Finite-difference check (f64) of a whole network's training-loss gradients.
    Gradcheck(tools::GradcheckArgs),
    /// Write a synthetic stereo dataset in Scene Flow layout (PNG, PFM, list file).
    Synth(tools::SynthArgs),
    /// Time a benchmark suite.
    Bench(tools::BenchArgs),
    /// Fit a small MLP with the autograd and Adam, printing the loss as it falls.
    Demo(tools::DemoArgs),
}

/// Parses `HxW`.
pub(crate) fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (h, w) = s.split_once('x').ok_or_else(|| format!("'{s}' is not HxW (e.g. 256x512)"))?;
    let p = |v: &str| v.trim().parse::<usize>().map_err(|_| format!("'{s}' is not HxW (e.g. 256x512)"));
    Ok((p(h)?, p(w)?))
}

/// Prints an error of a command and turns it into exit code 1.
fn report(r: Result<(), String>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("scve: {e}");
            ExitCode::from(1)
        }
    }
}

/// Parses the command line and runs the command.
pub fn main() -> ExitCode {
    // `scve train --help` lists the loss terms from the registry
    let cmd = <Cli as clap::CommandFactory>::command().mut_subcommand("train", |c| c.after_help(train::terms_help()));
    let cli = <Cli as clap::FromArgMatches>::from_arg_matches(&cmd.get_matches()).unwrap_or_else(|e| e.exit());
    let threads = match cli.threads {
        Some(n) => n,
        None => match std::env::var("RAYON_NUM_THREADS") {
            Ok(v) => match v.trim().parse::<usize>() {
                Ok(n) => n,
                Err(_) => {
                    eprintln!("scve: RAYON_NUM_THREADS='{v}' is not a thread count");
                    return ExitCode::from(2);
                }
            },
            Err(_) => 0,
        },
    };
    crate::threads::set_threads(threads);
    ops::conv::set_accuracy(match cli.conv {
        ConvAccuracy::Fast => ops::conv::Accuracy::Fast,
        ConvAccuracy::Accurate => ops::conv::Accuracy::Accurate,
    });
    let quiet = cli.quiet;
    match cli.command {
        Command::Train(a) => train::run_train(a, quiet),
        Command::Eval(a) => report(predict::run_eval(a, quiet)),
        Command::Infer(a) => report(predict::run_infer(a, quiet)),
        Command::Predict(a) => report(predict::run_predict(a, quiet)),
        Command::Lists(a) => report(tools::run_lists(a)),
        Command::Ablate(a) => report(train::run_ablate(a, quiet)),
        Command::Inspect(a) => report(predict::run_inspect(a)),
        Command::Plot(a) => report(tools::run_plot(a)),
        Command::Convert(a) => tools::run_convert(a, quiet),
        Command::Export(a) => report(export::run_export(a)),
        Command::Strip(a) => tools::run_strip(a),
        Command::Info(a) => tools::run_info(a),
        Command::Gradcheck(a) => tools::run_gradcheck(a),
        Command::Synth(a) => tools::run_synth(a, quiet),
        Command::Parity(a) => tools::run_parity(a),
        Command::Bench(a) => tools::run_bench(a),
        Command::Demo(a) => tools::run_demo(a),
    }
}
