//! The `scve` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use scve::parity::{self, Precision, Summary};

// Large tensors are allocated and freed every step; mimalloc reuses their pages instead of
// returning them to the kernel, which spares page faults and TLB shootdowns.
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(name = "scve", version, about = "Superpixel Cost Volume Excitation for stereo matching: networks, \
training head and tape autodiff in Rust", long_about = None)]
struct Cli {
    /// Worker threads for rayon and GEMM (0: one per core; default: RAYON_NUM_THREADS,
    /// else 0). Same count and seed give bit-identical results.
    #[arg(long, global = true)]
    threads: Option<usize>,
    /// No progress bars.
    #[arg(short, long, global = true)]
    quiet: bool,
    /// f32 convolutions: fast (Winograd F(4x4, 3x3) in 2-D; f32 error 2-7x PyTorch's direct
    /// convolution's) or accurate (F(2x2, 3x3) only; within 2x of PyTorch's, 10-20% slower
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
    Train(TrainArgs),
    /// Evaluate a checkpoint on a dataset: metrics per image and their mean.
    Eval(EvalArgs),
    /// Predict the disparity of one stereo pair (views of any size: PNG, JPEG, WebP, BMP).
    Infer(InferArgs),
    /// Predict every pair of a test list (or one pair): KITTI submission PNGs, PFM, colour.
    Predict(PredictArgs),
    /// Write GwcNet's train/test list files from a dataset folder laid out as downloaded.
    Lists(ListsArgs),
    /// Overlay the training curves of run folders (loss on a log scale, EPE) in one PNG.
    Plot(PlotArgs),
    /// The disparity distributions at one pixel and over its superpixel (Figure 1 (c), (d)).
    Inspect(InspectArgs),
    /// The paper's ablation on the synthetic data: every row x seed a training run, then
    /// results.json, table.md and ablation.png in --out.
    Ablate(AblateArgs),
    /// Convert a published PyTorch checkpoint (torch.save, zip or legacy) to safetensors.
    Convert(ConvertArgs),
    /// Write a model-only copy of one of our checkpoints (no optimiser state).
    Strip(StripArgs),
    /// Parameter count and the FLOPs of a training step of a network.
    Info(InfoArgs),
    /// Run PyTorch reference cases from a parity JSON file and compare.
    Parity(ParityArgs),
    /// Finite-difference check (f64) of a whole network's training-loss gradients.
    Gradcheck(GradcheckArgs),
    /// Write a synthetic stereo dataset in Scene Flow layout (PNG, PFM, list file).
    Synth(SynthArgs),
    /// Time a benchmark suite.
    Bench(BenchArgs),
    /// Fit a small MLP with the autograd and Adam, printing the loss as it falls.
    Demo(DemoArgs),
}

#[derive(Args)]
struct ParityArgs {
    /// The parity file (e.g. ../shared/parity/ops.json); its tensor file lies beside it.
    file: PathBuf,
    /// Arithmetic precision: f64 uses each case's tolerance, f32 the f32 rule.
    #[arg(long, value_enum, default_value = "f64")]
    dtype: Precision,
    /// Only the cases whose name contains this text.
    #[arg(long)]
    filter: Option<String>,
    /// With --dtype f32: a report of tools/torch_f32.py on the same file (PyTorch's own f32
    /// errors); every tensor's error is printed beside PyTorch's, and the run fails where a
    /// case's worst value or gradient error exceeds twice PyTorch's (plus a floor of 5e-7).
    #[arg(long)]
    torch_f32: Option<PathBuf>,
}

#[derive(Args)]
struct TrainArgs {
    /// A TOML file with any of the options below (keys as the flags, '-' written '_');
    /// flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Continue from the newest checkpoint in --out (same options).
    #[arg(long)]
    resume: bool,
    /// At the end, print per op name the time of a training step (forward, backward,
    /// calls, share of the step) and the time outside ops.
    #[arg(long)]
    profile: bool,
    #[command(flatten)]
    options: scve::train::config::TrainOptions,
}

#[derive(Args)]
struct EvalArgs {
    /// The checkpoint: ours, or a PyTorch .ckpt/.tar (then --model and --maxdisp). Default:
    /// the shipped pretrained model (weights/scve-pretrain.safetensors).
    #[arg(long, visible_alias = "loadckpt")]
    weights: Option<PathBuf>,
    /// Dataset: synthetic (the fixed validation split), sceneflow, kitti, middlebury.
    #[arg(long, default_value = "synthetic")]
    dataset: String,
    /// Folder the list's paths are relative to.
    #[arg(long)]
    datapath: Option<PathBuf>,
    /// List file (`left right disp` per line).
    #[arg(long)]
    testlist: Option<PathBuf>,
    /// Synthetic pairs to evaluate (default: the checkpoint's run's --synthetic-test, else
    /// 32, the default run's split).
    #[arg(long)]
    synthetic_test: Option<usize>,
    /// Size of the synthetic pairs, HxW (default: the checkpoint's run's --crop, else
    /// 64x128).
    #[arg(long, value_parser = parse_size)]
    size: Option<(usize, usize)>,
    /// Style of the synthetic pairs, natural or classic (default: the checkpoint's run's
    /// --synth-style, else natural).
    #[arg(long, value_enum)]
    synth_style: Option<scve::data::synthetic::Style>,
    /// Override the checkpoint's model.
    #[arg(long)]
    model: Option<models::Kind>,
    /// Override the checkpoint's maxdisp.
    #[arg(long)]
    maxdisp: Option<usize>,
    /// Images per forward pass (consecutive images of one size).
    #[arg(long, alias = "test_batch_size", default_value_t = 1)]
    test_batch_size: usize,
    /// Print one JSON object (means and per-image metrics).
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct InferArgs {
    /// The checkpoint: ours, or a PyTorch .ckpt/.tar (then --model and --maxdisp). Default:
    /// the shipped pretrained model (weights/scve-pretrain.safetensors).
    #[arg(long, visible_alias = "loadckpt")]
    weights: Option<PathBuf>,
    /// Left view (PNG, JPEG, WebP or BMP).
    left: PathBuf,
    /// Right view.
    right: PathBuf,
    /// Colour-mapped disparity (PNG).
    #[arg(short, long)]
    out: PathBuf,
    /// Also the raw disparity as PFM.
    #[arg(long)]
    pfm: Option<PathBuf>,
    /// Override the checkpoint's model.
    #[arg(long)]
    model: Option<models::Kind>,
    /// Override the checkpoint's maxdisp.
    #[arg(long)]
    maxdisp: Option<usize>,
}

#[derive(Args)]
struct PredictArgs {
    /// The checkpoint: ours, or a PyTorch .ckpt/.tar (then --model and --maxdisp). Default:
    /// the shipped pretrained model (weights/scve-pretrain.safetensors).
    #[arg(long, visible_alias = "loadckpt")]
    weights: Option<PathBuf>,
    /// Dataset of the list: sceneflow, kitti, middlebury (only names the layout).
    #[arg(long)]
    dataset: Option<String>,
    /// Folder the list's paths are relative to.
    #[arg(long)]
    datapath: Option<PathBuf>,
    /// List file: `left right` or `left right disp` per line.
    #[arg(long)]
    testlist: Option<PathBuf>,
    /// One pair instead of a list: LEFT RIGHT.
    #[arg(num_args = 2, value_names = ["LEFT", "RIGHT"], conflicts_with = "testlist")]
    pair: Vec<PathBuf>,
    /// Output folder: disp_0/ (kitti), pfm/, color/.
    #[arg(long)]
    out: PathBuf,
    /// Formats to write, comma-separated: kitti, pfm, color.
    #[arg(long, value_delimiter = ',', default_value = "kitti,pfm,color")]
    format: Vec<scve::predict::Format>,
    /// Override the checkpoint's model (required for a PyTorch checkpoint).
    #[arg(long)]
    model: Option<models::Kind>,
    /// Override the checkpoint's maxdisp (required for a PyTorch checkpoint).
    #[arg(long)]
    maxdisp: Option<usize>,
}

#[derive(Args)]
struct InspectArgs {
    /// The checkpoint (ours, or PyTorch's with --model and --maxdisp).
    #[arg(long, visible_alias = "loadckpt")]
    weights: PathBuf,
    /// A second checkpoint whose curves are overlaid (e.g. GwcNet against SCVE).
    #[arg(long)]
    compare: Option<PathBuf>,
    /// Left view.
    left: PathBuf,
    /// Right view.
    right: PathBuf,
    /// Ground-truth disparity (PFM): the true value, the Laplace target, valid pixels.
    #[arg(long)]
    gt: Option<PathBuf>,
    /// The pixel X,Y (default, with --gt: the first model's worst pixel on a ground-truth
    /// discontinuity).
    #[arg(long)]
    pixel: Option<String>,
    /// Square cells of this size when no model has a superpixel branch.
    #[arg(long, default_value_t = 16)]
    cell: usize,
    /// The PNG to write.
    #[arg(short, long)]
    out: PathBuf,
    /// Also the numbers as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Override the checkpoint's model (required for a PyTorch checkpoint).
    #[arg(long)]
    model: Option<models::Kind>,
    /// Override the checkpoint's maxdisp (required for a PyTorch checkpoint).
    #[arg(long)]
    maxdisp: Option<usize>,
}

#[derive(Args)]
struct AblateArgs {
    #[arg(long, help = format!("Rows, comma-separated (default: the paper's six): {}", scve::ablate::row_names()))]
    rows: Option<String>,
    /// Seeds per row (1, 2, ...; 3 by default). A seed moves initialisation and data
    /// order; every run has the same crops (--crop-seed, 1 by default).
    #[arg(long, default_value_t = 3)]
    seeds: usize,
    /// Cross a training option with the rows and seeds, OPTION=V1,V2,... (repeatable; e.g.
    /// epochs=8,24, lambda=0.1,0.3,1, term=ce:0.1,0.3,1; lrepochs and scale-aug, whose
    /// values hold commas, take semicolons between values: "lrepochs=6,7:2;18,21:2"). Each point runs in DIR/POINT/ROW/seed-S; a loss weight applies only
    /// to the rows with that term.
    #[arg(long, value_name = "OPTION=V1,V2")]
    grid: Vec<String>,
    /// The shared budget (--out is the ablation's folder; --model, --ce, --recon, --term,
    /// --lambda, --mu and --seed belong to the rows and are errors here).
    #[command(flatten)]
    options: scve::train::config::TrainOptions,
}

#[derive(Args)]
struct PlotArgs {
    /// Run folders (each with its metrics.jsonl); the legend names them.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// The PNG to write.
    #[arg(short, long)]
    out: PathBuf,
}

#[derive(Args)]
struct ListsArgs {
    /// The dataset's layout: sceneflow, kitti2012, kitti2015.
    #[arg(long)]
    layout: scve::data::lists::Layout,
    /// The dataset folder (the lists' paths are relative to it).
    #[arg(long)]
    datapath: PathBuf,
    /// Scene Flow's render pass: finalpass or cleanpass.
    #[arg(long, default_value = "finalpass")]
    pass: String,
    /// Where to write the list files.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args)]
struct StripArgs {
    /// A checkpoint written by `scve train`.
    ckpt: PathBuf,
    /// Where to write the model-only copy (safetensors, the same metadata).
    out: PathBuf,
}

#[derive(Args)]
struct ConvertArgs {
    /// The PyTorch checkpoint (e.g. checkpoint_000015.ckpt, SpixelNet_bsd_ckpt.tar).
    ckpt: PathBuf,
    /// Where to write the safetensors file.
    out: PathBuf,
    // the network the checkpoint holds
    #[arg(long, help = format!("Network the checkpoint holds: {}", models::Kind::names()))]
    model: models::Kind,
    /// Maximum disparity the network was built for (required except for spixelnet).
    #[arg(long)]
    maxdisp: Option<usize>,
    /// Entry of the checkpoint that holds the state dict (default: 'model', else
    /// 'state_dict', else the checkpoint itself).
    #[arg(long)]
    key: Option<String>,
}

#[derive(Args)]
struct SynthArgs {
    /// Output folder (created if missing); optional with --stats.
    #[arg(long, required_unless_present = "stats")]
    out: Option<PathBuf>,
    /// Number of pairs.
    #[arg(long, default_value_t = 100)]
    count: usize,
    /// Image size HxW.
    #[arg(long, default_value = "256x512", value_parser = parse_size)]
    size: (usize, usize),
    /// Disparities stay below this.
    #[arg(long, default_value_t = 64)]
    maxdisp: usize,
    /// Seed of the dataset (pair i uses a seed derived from it).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The look: natural (dead leaves, fine detail, curved surfaces, camera effects) or
    /// classic (the earlier smooth textures on planes).
    #[arg(long, value_enum, default_value = "natural")]
    style: scve::data::synthetic::Style,
    /// Every surface of one texture family (natural style): leaves, noise, repetitive,
    /// text, textureless. Default: a mix.
    #[arg(long, value_enum)]
    texture: Option<scve::data::synthetic::Family>,
    /// How much the two views' cameras differ: none, mild (half), default, strong (double).
    #[arg(long, value_enum, default_value = "default")]
    photometric: scve::data::synthetic::Condition,
    /// Same as --photometric none.
    #[arg(long)]
    clean: bool,
    /// Print the data's character: the median photometric error at the ground truth and
    /// at +-1, +-2 px, and the left views' spectral slope (writes files only with --out).
    #[arg(long)]
    stats: bool,
}

#[derive(Args)]
struct InfoArgs {
    #[arg(long, help = format!("Network: {}", models::Kind::names()))]
    model: models::Kind,
    /// Preset: official, small or tiny.
    #[arg(long, default_value = "official")]
    preset: models::Preset,
    /// Maximum disparity (a multiple of 16).
    #[arg(long, default_value_t = 192)]
    maxdisp: usize,
    /// Image size of the training step, HxW (multiples of 16).
    #[arg(long, default_value = "256x512", value_parser = parse_size)]
    size: (usize, usize),
}

/// Parses `HxW`.
fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (h, w) = s.split_once('x').ok_or_else(|| format!("'{s}' is not HxW (e.g. 256x512)"))?;
    let p = |v: &str| v.trim().parse::<usize>().map_err(|_| format!("'{s}' is not HxW (e.g. 256x512)"));
    Ok((p(h)?, p(w)?))
}

#[derive(Args)]
struct GradcheckArgs {
    #[arg(long, help = format!("Network: {}", models::Kind::stereo_names()))]
    model: models::Kind,
    /// Preset: tiny, small or official.
    #[arg(long, default_value = "tiny")]
    preset: models::Preset,
    /// Seed of the weights, inputs and sampled elements.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Decided checks wanted per parameter tensor (at least 3, or the tensor's size).
    #[arg(long, default_value_t = 3)]
    per_tensor: usize,
}

#[derive(Args)]
struct BenchArgs {
    /// The suite to run: matmul, conv, stereo, data, train or psmnet.
    suite: String,
    /// Print one JSON array of {"name", "ms", "gflops", "peak_rss_mb", "runs"}.
    #[arg(long)]
    json: bool,
    /// Only the workloads whose name contains this text.
    #[arg(long)]
    filter: Option<String>,
    /// Also print, per workload, the time of each op name (forward, backward, calls, share
    /// of the run) and the time outside ops (to stderr with --json).
    #[arg(long)]
    profile: bool,
}

#[derive(Args)]
struct DemoArgs {
    /// Training steps.
    #[arg(long, default_value_t = 600)]
    steps: usize,
    /// Seed of the initial weights.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// The loss terms, their defaults and equations, for `scve train --help`.
fn terms_help() -> String {
    let mut s = String::from(
        "Loss terms (--term NAME=WEIGHT[:KEY=VALUE...]; the total is the weighted sum, Eq. 8 with the defaults; \
         the defaults shown are for networks with the training head, the others default to regression alone):\n",
    );
    for t in losses::registry::<f32>() {
        s += &format!("  {:<12} {:<5} {}\n", t.name(), t.default_weight(), t.help());
        for o in t.options() {
            let mut takes = o.words.join("|");
            if o.number {
                takes += "|NUMBER";
            }
            s += &format!("  {:<18} {}:{}={takes} (default {}): {}\n", "", t.name(), o.key, o.default, o.help);
        }
    }
    s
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

/// The allocator's memory settings: freed pages stay mapped (a training step frees and
/// reallocates the same large tensors, and returning them to the kernel would make it
/// zero them again on every touch), and pages are the small ones.
fn allocator_settings() {
    // `mi_option_purge_delay` in mimalloc v2's option enum (libmimalloc-sys names only some).
    const PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;
    // SAFETY: options may be set at any time; -1 disables purging.
    unsafe { libmimalloc_sys::mi_option_set(PURGE_DELAY, -1) };
    // No transparent huge pages (mimalloc asks for them on its arenas). With them, the
    // kernel keeps faulting fresh 2 MB pages in steady state, each zeroed whole: the
    // inference bench spent about 4 s of system time in 7 s, against 0.5 s with 4 KB pages
    // (which fault only once, as the process grows). SCVE_THP=1 keeps them, to compare.
    #[cfg(target_os = "linux")]
    if std::env::var_os("SCVE_THP").is_none_or(|v| v != "1") {
        // SAFETY: PR_SET_THP_DISABLE takes no pointers; it only sets a flag of this process
        unsafe { libc::prctl(libc::PR_SET_THP_DISABLE, 1, 0, 0, 0) };
    }
}

fn main() -> ExitCode {
    allocator_settings();
    // `scve train --help` lists the loss terms from the registry
    let cmd = <Cli as clap::CommandFactory>::command().mut_subcommand("train", |c| c.after_help(terms_help()));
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
    scve::threads::set_threads(threads);
    ops::conv::set_accuracy(match cli.conv {
        ConvAccuracy::Fast => ops::conv::Accuracy::Fast,
        ConvAccuracy::Accurate => ops::conv::Accuracy::Accurate,
    });
    let quiet = cli.quiet;
    match cli.command {
        Command::Train(a) => run_train(a, quiet),
        Command::Eval(a) => report(run_eval(a, quiet)),
        Command::Infer(a) => report(run_infer(a)),
        Command::Predict(a) => report(run_predict(a, quiet)),
        Command::Lists(a) => report(run_lists(a)),
        Command::Ablate(a) => report(run_ablate(a, quiet)),
        Command::Inspect(a) => report(run_inspect(a)),
        Command::Plot(a) => {
            report(scve::plot::plot_runs(&a.runs, &a.out).map(|()| println!("wrote {}", a.out.display())))
        }
        Command::Convert(a) => run_convert(a, quiet),
        Command::Strip(a) => match scve::checkpoint::strip_optimizer(&a.ckpt, &a.out) {
            Ok((kept, dropped)) => {
                println!("wrote {} ({kept} model tensors; {dropped} optimiser tensors left out)", a.out.display());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("scve strip: {e}");
                ExitCode::from(1)
            }
        },
        Command::Info(a) => run_info(a),
        Command::Gradcheck(a) => run_gradcheck(a),
        Command::Synth(a) => run_synth(a, quiet),
        Command::Parity(a) => run_parity(a),
        Command::Bench(a) => run_bench(a),
        Command::Demo(a) => run_demo(a),
    }
}

fn run_parity(a: ParityArgs) -> ExitCode {
    let report = match &a.torch_f32 {
        Some(_) if a.dtype != Precision::F32 => {
            eprintln!("scve parity: --torch-f32 compares f32 errors; add --dtype f32");
            return ExitCode::from(2);
        }
        Some(p) => match parity::torch_f32::TorchF32::read(p) {
            Ok(r) => Some(r),
            Err(e) => {
                eprintln!("scve parity: --torch-f32 {e}");
                return ExitCode::from(2);
            }
        },
        None => None,
    };
    let results = match parity::run_file_with(&a.file, a.dtype, a.filter.as_deref(), |r| println!("{r}")) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("scve parity: {e}");
            return ExitCode::from(2);
        }
    };
    let s = Summary::of(&results);
    println!("{s}");
    let mut worse = 0;
    if let Some(report) = &report {
        match parity::torch_f32::versus(&results, report) {
            Ok(rows) => {
                println!("f32 error against PyTorch {}'s own f32 error on the same cases, per tensor:", report.torch);
                for v in &rows {
                    println!("{v}");
                }
                let cases = parity::torch_f32::by_case(&rows);
                println!("per case, the worst of its values and of its gradients:");
                for c in &cases {
                    println!("{c}");
                }
                worse = cases.iter().filter(|c| !c.ok()).count();
                println!("{} of {} within 2x of PyTorch's f32 error", cases.len() - worse, cases.len());
            }
            Err(e) => {
                eprintln!("scve parity: --torch-f32: {e}");
                return ExitCode::from(2);
            }
        }
    }
    // a skipped case proves nothing: it fails the run as a failed one does
    if s.failed > 0 || s.skipped > 0 || worse > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}

fn run_bench(a: BenchArgs) -> ExitCode {
    match scve::bench::run_suite(&a.suite, a.filter.as_deref(), a.profile) {
        Ok(ms) if a.json => {
            println!("{}", serde_json::to_string_pretty(&ms).expect("serialisable"));
            eprint!("{}", scve::bench::profiles(&ms));
            ExitCode::SUCCESS
        }
        Ok(ms) => {
            print!("{}{}", scve::bench::table(&ms), scve::bench::profiles(&ms));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("scve bench: {e}");
            ExitCode::from(2)
        }
    }
}

fn run_demo(a: DemoArgs) -> ExitCode {
    println!("fitting y = sin(3x) + 0.3x with an MLP 1-32-32-1 (tanh), Adam lr 1e-2, {} steps", a.steps);
    println!("{:>6}  {:>12}", "step", "mse");
    let every = (a.steps / 12).max(1);
    let losses = scve::demo::run(a.steps, a.seed, |i, l| {
        if i % every == 0 {
            println!("{i:>6}  {l:>12.6}");
        }
    });
    let (first, last) = (losses.first().copied().unwrap_or(0.0), losses.last().copied().unwrap_or(0.0));
    println!("loss {first:.6} -> {last:.6} ({:.1}x lower)", first / last.max(1e-30));
    ExitCode::SUCCESS
}

fn run_gradcheck(a: GradcheckArgs) -> ExitCode {
    use scve::netcheck::{run, NetCheckConfig};
    if !a.model.is_stereo() {
        eprintln!("scve gradcheck: --model {} has no training loss; choose a stereo network", a.model);
        return ExitCode::from(2);
    }
    let mut cfg = NetCheckConfig::new(a.model, a.preset, a.seed);
    cfg.per_tensor = a.per_tensor.max(3);
    println!(
        "gradcheck {} ({} preset), {}x{}, maxdisp {}, {} decided checks per tensor, Richardson steps {:e} and {:e}",
        cfg.kind,
        cfg.preset,
        cfg.height,
        cfg.width,
        cfg.maxdisp,
        cfg.per_tensor,
        cfg.step,
        cfg.step / 2.0
    );
    let report = run(&cfg, |t| {
        let flag = match () {
            _ if t.misses > 0 => "  <- MISS",
            _ if t.zero_by_construction => "  (zero by construction)",
            _ if !t.covered() => "  <- too few decided checks",
            _ if !t.kink_misses.is_empty() => "  (miss at a kink)",
            _ => "",
        };
        println!(
            "{:<56} {} rel + {} floor of {}, {} undecided, max |grad| {:8.1e}, worst rel {:8.1e}{flag}",
            t.name, t.relative, t.floor, t.wanted, t.undecided, t.max_abs, t.worst
        );
    });
    for k in report.kink_misses() {
        println!(
            "kink miss: {}[{}] backprop {:.6e}, estimate {:.6e}; both sides of the step crossed kinks, first of {} (piecewise op #{})",
            k.tensor, k.index, k.analytic, k.numeric, k.op, k.position
        );
    }
    let zero: Vec<&str> = report.zero_by_construction().iter().map(|t| t.name.as_str()).collect();
    if !zero.is_empty() {
        println!("zero by construction ({}): {}", zero.len(), zero.join(", "));
    }
    for t in report.uncovered() {
        println!("too few decided checks: {} ({} of {} wanted)", t.name, t.decided(), t.wanted);
    }
    let verdict = if report.passed() { "PASS" } else { "FAIL" };
    println!(
        "{verdict}: loss {:.6}, {} tensors, {} decided checks ({} by the relative rule 1e-5, {} by the noise floor {:.1e}), {} undecided (both gradients below the floor), {} misses away from kinks (allowed 0), {} at kinks (allowed {}; {} estimates one-sided beside a kink, {} retries with a smaller step), {} tensors short of decided checks, worst rel {:.2e}",
        report.loss,
        report.tensors.len(),
        report.decided(),
        report.relative(),
        report.floor(),
        report.noise_floor,
        report.undecided(),
        report.misses(),
        report.kink_misses().len(),
        report.allowed_kink_misses(),
        report.one_sided(),
        report.retried(),
        report.uncovered().len(),
        report.worst()
    );
    if report.passed() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

fn run_convert(a: ConvertArgs, quiet: bool) -> ExitCode {
    let maxdisp = match (a.model.is_stereo(), a.maxdisp) {
        (true, None) => {
            eprintln!("scve convert: --maxdisp is required for {}", a.model);
            return ExitCode::from(2);
        }
        (_, m) => m.unwrap_or(0),
    };
    let spinner = if quiet { indicatif::ProgressBar::hidden() } else { indicatif::ProgressBar::new_spinner() };
    spinner.set_message(format!("converting {}", a.ckpt.display()));
    spinner.enable_steady_tick(std::time::Duration::from_millis(120));
    let converted = scve::checkpoint::convert(&a.ckpt, &a.out, a.model, maxdisp, a.key.as_deref());
    spinner.finish_and_clear();
    match converted {
        Ok(c) => {
            if c.filled_batch_counts > 0 {
                println!(
                    "notice: {} batch norms had no num_batches_tracked (a checkpoint of PyTorch before 0.4.1); set to 0",
                    c.filled_batch_counts
                );
            }
            println!(
                "{}: {} format, {} tensors{}, {} preset -> {}",
                a.ckpt.display(),
                c.format,
                c.tensors,
                if c.stripped_prefix { " ('module.' stripped)" } else { "" },
                c.preset,
                a.out.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("scve convert: {e}");
            ExitCode::from(1)
        }
    }
}

fn run_info(a: InfoArgs) -> ExitCode {
    let (h, w) = a.size;
    if a.model.is_stereo() && a.maxdisp % 16 != 0 || h % 16 != 0 || w % 16 != 0 || h == 0 || w == 0 {
        eprintln!("scve info: --maxdisp ({}) and --size ({h}x{w}) must be multiples of 16", a.maxdisp);
        return ExitCode::from(2);
    }
    let i = match scve::info::measure(a.model, &a.preset, a.maxdisp, h, w, 1) {
        Ok(i) => i,
        Err(e) => {
            eprintln!("scve info: --size {h}x{w}: {e}");
            return ExitCode::from(2);
        }
    };
    let g = |m: u64| 2.0 * m as f64 / 1e9;
    println!("model {} ({} preset), maxdisp {}", a.model, a.preset, a.maxdisp);
    println!("parameters: {} ({} buffers)", group_digits(i.parameters), i.buffers);
    println!(
        "training step at {h}x{w}, batch 1: {:.1} GFLOP forward + {:.1} GFLOP backward = {:.1} GFLOP (convolutions)",
        g(i.forward_macs),
        g(i.backward_macs),
        i.step_flops() / 1e9
    );
    ExitCode::SUCCESS
}

/// 9309508 -> "9,309,508".
fn group_digits(n: usize) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, ch) in s.chars().enumerate() {
        if i > 0 && (s.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(ch);
    }
    out
}

fn run_synth(a: SynthArgs, quiet: bool) -> ExitCode {
    use scve::data::synthetic::{Condition, Style, SynthConfig};
    let (h, w) = a.size;
    if h == 0 || w == 0 || a.maxdisp < 4 {
        eprintln!("scve synth: --size must be positive and --maxdisp at least 4");
        return ExitCode::from(2);
    }
    if a.texture.is_some() && a.style == Style::Classic {
        eprintln!("scve synth: --texture picks a natural-style family; --style classic has its own mix");
        return ExitCode::from(2);
    }
    let mut cfg = SynthConfig::of_style(a.style, h, w, a.maxdisp);
    cfg.family = a.texture;
    cfg = cfg.with_condition(if a.clean { Condition::None } else { a.photometric });
    let t = std::time::Instant::now();
    if let Some(out) = &a.out {
        let bar = scve::progress::bar(a.count, "synth", quiet);
        let written = scve::data::synth_cmd::write_dataset(out, a.count, &cfg, a.seed, || bar.inc(1));
        bar.finish_and_clear();
        match written {
            Ok(list) => println!(
                "wrote {} pairs of {h}x{w} (maxdisp {}, {} style) in {:.1} s; list: {}",
                a.count,
                a.maxdisp,
                a.style.name(),
                t.elapsed().as_secs_f64(),
                list.display()
            ),
            Err(e) => {
                eprintln!("scve synth: {e}");
                return ExitCode::from(1);
            }
        }
    }
    if a.stats {
        let s = scve::data::synth_cmd::stats(a.count, &cfg, a.seed);
        print!("{}", scve::data::synth_cmd::stats_report(&s, a.count, &cfg));
    }
    ExitCode::SUCCESS
}

fn run_train(a: TrainArgs, quiet: bool) -> ExitCode {
    use scve::train::{config::TrainConfig, config::TrainOptions, Event};
    let from_file = match &a.config {
        Some(p) => match TrainOptions::read_toml(p) {
            Ok(o) => o,
            Err(e) => {
                eprintln!("scve train: --config {e}");
                return ExitCode::from(2);
            }
        },
        None => TrainOptions::default(),
    };
    let cfg = match a.options.over(from_file).and_then(TrainConfig::resolve) {
        Ok(c) => c,
        Err(e) => {
            match &a.config {
                Some(p) => eprintln!("scve train: {e} (options from the flags and --config {})", p.display()),
                None => eprintln!("scve train: {e}"),
            }
            return ExitCode::from(2);
        }
    };
    if let Some(name) = &cfg.options.recipe {
        let flags = scve::train::config::recipe_flags(name).expect("resolved");
        println!("recipe {name}: {} (flags given beside it take precedence)", flags.join(" "));
    }
    let aug = &cfg.augment;
    if !aug.is_none() {
        let scale = aug.scale.map_or("none".to_string(), |(lo, hi)| format!("{lo}-{hi}"));
        println!("augmentation: colour jitter {} per view, scale {scale}", aug.jitter);
    }
    let terms: Vec<String> =
        cfg.head.weights.iter().filter(|(_, w)| *w != 0.0).map(|(n, w)| format!("{n} {w}")).collect();
    println!(
        "training {} ({} preset), maxdisp {}, {} data, crop {}x{}, batch {}, {} epochs, lr {} ({:?}), loss: {} (ce {}, recon {}{}) -> {}",
        cfg.model, cfg.preset, cfg.head.maxdisp, cfg.dataset, cfg.crop.0, cfg.crop.1, cfg.batch_size, cfg.epochs, cfg.lr,
        cfg.schedule.milestones, terms.join(" + "), cfg.head.option("ce", "kind"), cfg.head.option("recon", "feature"),
        if cfg.head.kernels.is_reference() { ", reference ops" } else { "" }, cfg.out.display()
    );
    let bar = scve::progress::bar(0, "epoch", quiet);
    let estimated = std::cell::Cell::new(false);
    let say = |msg: String| scve::progress::say(&bar, msg);
    let table = |epoch: usize, m: &Option<losses::Metrics>| metrics_row(&format!("{epoch:>5}"), 5, m);
    if a.profile {
        autograd::profile::start();
        autograd::profile::set_running(false);
    }
    let result = scve::train::run(&cfg, a.resume, |e| match e {
        Event::Resumed { from, epoch } => println!("resumed from {} (after epoch {epoch})", from.display()),
        Event::FreshKeys(keys) => println!("initialised fresh ({}): {}", keys.len(), keys.join(", ")),
        Event::Step { epoch, step, of, loss, terms, epe, pairs_per_s } => {
            if step == 1 {
                bar.reset();
                bar.set_length(of as u64);
                bar.set_prefix(format!("epoch {epoch}"));
            }
            bar.set_position(step as u64);
            if step == 3.min(of) && !estimated.replace(true) {
                say(format!(
                    "estimated {:.0} s of training per epoch ({of} steps of {} pairs at {pairs_per_s:.2} pairs/s), plus validation",
                    of as f64 * cfg.batch_size as f64 / pairs_per_s.max(1e-9),
                    cfg.batch_size
                ));
            }
            let parts: Vec<String> = terms.iter().map(|(n, v)| format!("{n} {v:.3}")).collect();
            bar.set_message(format!("loss {loss:.4} ({})  epe {epe:.3}  {pairs_per_s:.1} pairs/s", parts.join(" ")));
        }
        Event::Validating { epoch, done, of } => {
            if done == 1 {
                bar.reset();
                bar.set_length(of as u64);
                bar.set_prefix(format!("val {epoch}"));
                bar.set_message("");
            }
            bar.set_position(done as u64);
        }
        Event::Validation { epoch, mean } => say(format!("val   {}", table(epoch, mean))),
        Event::Checkpoint(p) => say(format!("saved {}", p.display())),
        Event::EpochDone { epoch, seconds, data_wait } => {
            say(format!("epoch {epoch} took {seconds:.1} s (waited {data_wait:.2} s for data)"))
        }
    });
    bar.finish_and_clear();
    match result {
        Ok(out) => {
            println!("validation (mean over images):\nepoch       epe    bad1    bad2    bad3      d1     see");
            for (epoch, m) in &out.validation {
                println!("{}", table(*epoch, m));
            }
            if let Some(p) = out.last_checkpoint {
                println!("last checkpoint: {}", p.display());
            }
            if let Some(p) = autograd::profile::stop().filter(|_| a.profile) {
                println!("\nprofile of the training step (mean of {} steps)", out.steps);
                print!("{}", p.table(std::time::Duration::from_secs_f64(out.step_seconds), out.steps, "step"));
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("scve train: {e}");
            ExitCode::from(1)
        }
    }
}

/// `--weights`, else the shipped pretrained model, saying so.
fn weights_or_shipped(weights: &Option<PathBuf>) -> Result<PathBuf, String> {
    if let Some(w) = weights {
        return Ok(w.clone());
    }
    let p = scve::checkpoint::shipped_weights()?;
    eprintln!(
        "no --weights: using the shipped pretrained model {} (see README, \"The pretrained model\")",
        p.display()
    );
    Ok(p)
}

fn run_eval(a: EvalArgs, quiet: bool) -> Result<(), String> {
    use scve::data::dataset::{Dataset, DatasetKind};
    let weights = weights_or_shipped(&a.weights)?;
    let (net, mut store, meta) = scve::checkpoint::load_network(&weights, a.model, a.maxdisp)?;
    let kind: DatasetKind = a.dataset.parse().map_err(|e| format!("--dataset: {e}"))?;
    if kind == DatasetKind::Synthetic {
        // a list on synthetic data would be ignored: say so rather than score other pairs
        if let Some(flag) = [(a.datapath.is_some(), "--datapath"), (a.testlist.is_some(), "--testlist")]
            .into_iter()
            .find_map(|(set, f)| set.then_some(f))
        {
            return Err(format!(
                "{flag} needs --dataset sceneflow, kitti or middlebury (the layout of the list); without it eval \
                 scores the synthetic validation split"
            ));
        }
    }
    let ds = if kind == DatasetKind::Synthetic {
        // by default the validation split of the run that wrote the checkpoint, else that
        // of a default run (both through the training configuration's own defaults)
        use scve::train::config::{TrainConfig, TrainOptions};
        let run = TrainConfig::resolve(TrainOptions::from_meta(&meta))
            .or_else(|_| TrainConfig::resolve(TrainOptions::default()))
            .expect("the default training options resolve");
        let size = a.size.unwrap_or(run.crop);
        let count = a.synthetic_test.unwrap_or(run.synthetic_test);
        let style = a.synth_style.unwrap_or(run.synth_style);
        eprintln!("synthetic validation split: {count} pairs of {}x{}, {} style", size.0, size.1, style.name());
        let cfg = scve::data::synthetic::SynthConfig::of_style(style, size.0, size.1, meta.maxdisp);
        Dataset::synthetic(cfg, count, scve::train::SYNTH_VAL_SEED)
    } else {
        let (Some(root), Some(list)) = (&a.datapath, &a.testlist) else {
            return Err(format!("--dataset {kind} needs --datapath and --testlist"));
        };
        Dataset::files(kind, root, list).map_err(|e| e.to_string())?
    };
    // rows are printed as each image finishes (the table) or collected (--json)
    let bar = scve::progress::bar(ds.len(), "eval", quiet);
    let row = |name: &str, m: &Option<losses::Metrics>| metrics_row(name, 40, m);
    if !a.json {
        scve::progress::say(
            &bar,
            format!("{:<40} {:>8} {:>7} {:>7} {:>7} {:>7} {:>7}", "image", "epe", "bad1", "bad2", "bad3", "d1", "see"),
        );
    }
    let per = scve::train::step::evaluate(&net, &mut store, &ds, meta.maxdisp, a.test_batch_size, |_, name, m| {
        if !a.json {
            scve::progress::say(&bar, row(name, m));
        }
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    let ms: Vec<_> = per.iter().map(|(_, m)| *m).collect();
    let mean = losses::mean_over_images(&ms);
    let fields = |m: &Option<losses::Metrics>| match m {
        Some(m) => {
            serde_json::json!({"epe": m.epe, "bad1": m.bad1, "bad2": m.bad2, "bad3": m.bad3, "d1": m.d1, "see": m.see})
        }
        None => serde_json::json!({"epe": null, "bad1": null, "bad2": null, "bad3": null, "d1": null, "see": null}),
    };
    if a.json {
        let mut out = fields(&mean);
        out["images"] = serde_json::Value::Array(
            per.iter()
                .map(|(name, m)| {
                    let mut v = fields(m);
                    v["left"] = serde_json::json!(name);
                    v
                })
                .collect(),
        );
        println!("{}", serde_json::to_string_pretty(&out).expect("serialisable"));
        return Ok(());
    }
    println!("{}", row("mean", &mean));
    Ok(())
}

fn run_infer(a: InferArgs) -> Result<(), String> {
    use scve::data::{colormap, image_io, pfm};
    let weights = weights_or_shipped(&a.weights)?;
    let (net, mut store, meta) = scve::checkpoint::load_network(&weights, a.model, a.maxdisp)?;
    let d = scve::predict::disparity(&net, &mut store, &a.left, &a.right)?;
    image_io::write_rgb(&a.out, &colormap::disparity_colours(&d, meta.maxdisp as f32)).map_err(|e| e.to_string())?;
    if let Some(p) = &a.pfm {
        pfm::write_pfm(p, &d.clone().into_dyn()).map_err(|e| e.to_string())?;
    }
    println!(
        "{} ({}x{}, {} maxdisp {}) -> {}",
        a.left.display(),
        d.dim().0,
        d.dim().1,
        meta.model,
        meta.maxdisp,
        a.out.display()
    );
    Ok(())
}

fn run_inspect(a: InspectArgs) -> Result<(), String> {
    use scve::data::image_io::read_rgb;
    use scve::inspect;
    let (l, r) = (read_rgb(&a.left).map_err(|e| e.to_string())?, read_rgb(&a.right).map_err(|e| e.to_string())?);
    if l.dim() != r.dim() {
        return Err(format!("{} is {:?} but {} is {:?}", a.left.display(), l.dim(), a.right.display(), r.dim()));
    }
    let (h, w) = (l.dim().1, l.dim().2);
    let mut views = Vec::new();
    for (i, path) in std::iter::once(&a.weights).chain(a.compare.as_ref()).enumerate() {
        // the overrides describe the first checkpoint only
        let (model, maxdisp) = if i == 0 { (a.model, a.maxdisp) } else { (None, None) };
        let (net, mut store, meta) = scve::checkpoint::load_network(path, model, maxdisp)?;
        let cell = scve::train::step::default_head(meta.model, meta.maxdisp).cell;
        views.push(inspect::view(&net, &mut store, path, meta.maxdisp, &l, &r, cell)?);
    }
    let gt = match &a.gt {
        Some(p) => {
            let d = scve::data::pfm::read_pfm(p).map_err(|e| e.to_string())?;
            if d.dim() != (1, h, w) {
                return Err(format!("{}: {:?}, but the views are {h}x{w}", p.display(), d.dim()));
            }
            Some(d.index_axis(autograd::ndarray::Axis(0), 0).mapv(|v| if v.is_finite() && v > 0.0 { v } else { 0.0 }))
        }
        None => None,
    };
    let pixel = match (&a.pixel, &gt) {
        (Some(p), _) => {
            let bad = || format!("--pixel {p}: expected X,Y inside {w}x{h}");
            let (x, y) = p.split_once(',').ok_or_else(bad)?;
            let (x, y) = (x.trim().parse::<usize>().map_err(|_| bad())?, y.trim().parse::<usize>().map_err(|_| bad())?);
            if x >= w || y >= h {
                return Err(bad());
            }
            (x, y)
        }
        (None, Some(g)) => {
            let p = inspect::worst_edge_pixel(&views[0].disp, g, views[0].maxdisp)
                .ok_or("no valid ground-truth pixel lies on a discontinuity; pass --pixel X,Y")?;
            println!(
                "picked pixel {},{}: the largest error of the first model on a ground-truth discontinuity",
                p.0, p.1
            );
            p
        }
        (None, None) => return Err("give --pixel X,Y, or --gt to pick the worst pixel on a discontinuity".into()),
    };
    let (labels, from) = match views.iter().find_map(|v| v.labels.clone().map(|l| (l, v.weights.display().to_string())))
    {
        Some((l, from)) => (l, format!("superpixels of {from}")),
        None => (inspect::square_labels(h, w, a.cell), format!("square cells of {} px", a.cell)),
    };
    let label = labels[[pixel.1, pixel.0]];
    let valid = gt.as_ref().map(|g| g.mapv(|v| v > 0.0));
    let true_d = gt.as_ref().map(|g| f64::from(g[[pixel.1, pixel.0]])).filter(|v| *v > 0.0);
    let mut curves = Vec::new();
    let mut targets = Vec::new();
    let mut models_json = Vec::new();
    for v in &views {
        let name = v.weights.file_stem().map_or_else(String::new, |s| s.to_string_lossy().to_string());
        let prob: Vec<f64> = (0..v.prob.dim().0).map(|d| v.prob[[d, pixel.1, pixel.0]]).collect();
        let sp = inspect::superpixel_prob(&v.prob, &labels, label, valid.as_ref());
        let target = match (true_d, &v.conf) {
            (Some(d), Some(c)) => Some(inspect::laplace_target(d, c[[pixel.1, pixel.0]], v.maxdisp)),
            _ => None,
        };
        models_json.push(serde_json::json!({
            "weights": v.weights.display().to_string(),
            "disp": v.disp[[pixel.1, pixel.0]],
            "prob": prob,
            "superpixel_prob": sp,
            "laplace_target": target,
        }));
        if let Some(t) = target {
            targets.push((name.clone(), t));
        }
        curves.push((name, prob, sp));
    }
    println!("labels from {from}; pixel {},{} in superpixel {label}", pixel.0, pixel.1);
    let img = inspect::chart(&l, &labels, pixel, &curves, true_d, &targets)?;
    scve::data::image_io::write_rgb(&a.out, &img).map_err(|e| e.to_string())?;
    println!("wrote {}", a.out.display());
    if let Some(p) = &a.json {
        let v = serde_json::json!({"pixel": [pixel.0, pixel.1], "superpixel": label, "gt": true_d, "labels_from": from,
            "models": models_json});
        autograd::io::write_atomic(p, serde_json::to_string_pretty(&v).expect("serialisable").as_bytes())
            .map_err(|e| e.to_string())?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

fn run_ablate(a: AblateArgs, quiet: bool) -> Result<(), String> {
    use scve::train::Event;
    let rows = scve::ablate::pick_rows(a.rows.as_deref())?;
    let (base, out) = scve::ablate::budget(a.options)?;
    let axes = a.grid.iter().map(|g| scve::ablate::grid::Axis::parse(g)).collect::<Result<Vec<_>, _>>()?;
    let points = scve::ablate::grid::points(&axes).len();
    let bar = scve::progress::bar(rows.len() * points * a.seeds, "ablate", quiet);
    let t = std::time::Instant::now();
    let results = scve::ablate::run(&base, &rows, &axes, a.seeds, &out, &mut |i, _, name, e| {
        bar.set_position(i as u64);
        match e {
            Event::Step { epoch, step, of, loss, .. } => {
                bar.set_message(format!("{}: epoch {epoch} step {step}/{of} loss {loss:.3}", name))
            }
            Event::Validation { epoch, mean: Some(m) } => {
                scve::progress::say(&bar, format!("{name}: epoch {epoch} validation EPE {:.3}", m.epe))
            }
            _ => {}
        }
    })?;
    bar.finish_and_clear();
    print!("{}", scve::ablate::table_md(&results));
    println!("{} runs in {:.0} s -> {}", rows.len() * points * a.seeds, t.elapsed().as_secs_f64(), out.display());
    Ok(())
}

fn run_lists(a: ListsArgs) -> Result<(), String> {
    let lists = scve::data::lists::make_lists(a.layout, &a.datapath, &a.pass)?;
    for (path, n) in scve::data::lists::write_lists(&lists, &a.out)? {
        println!("{}: {n} pairs", path.display());
    }
    for l in lists.iter().filter(|l| l.lines.is_empty()) {
        println!("{}: no pairs found, not written", l.name);
    }
    Ok(())
}

fn run_predict(a: PredictArgs, quiet: bool) -> Result<(), String> {
    use scve::data::dataset::{read_list, DatasetKind, Entry};
    if let Some(d) = &a.dataset {
        let kind: DatasetKind = d.parse().map_err(|e| format!("--dataset: {e}"))?;
        if kind == DatasetKind::Synthetic {
            return Err("--dataset synthetic has no files to predict; write some with scve synth".into());
        }
    }
    let (entries, root) = match (&a.testlist, a.pair.as_slice()) {
        (Some(list), []) => {
            let root = a.datapath.clone().unwrap_or_default();
            (read_list(list, &root).map_err(|e| e.to_string())?, root)
        }
        (None, [l, r]) => (vec![Entry { left: l.clone(), right: r.clone(), disp: None }], PathBuf::new()),
        _ => return Err("give --testlist (with --datapath) or the two views LEFT RIGHT".into()),
    };
    if a.format.is_empty() {
        return Err("--format names no output (kitti, pfm, color)".into());
    }
    let weights = weights_or_shipped(&a.weights)?;
    let (net, mut store, meta) = scve::checkpoint::load_network(&weights, a.model, a.maxdisp)?;
    let names = scve::predict::output_names(&entries, &root);
    let bar = scve::progress::bar(entries.len(), "predict", quiet);
    let t = std::time::Instant::now();
    let all = scve::predict::run(&net, &mut store, meta.maxdisp, &entries, &names, &a.out, &a.format, |_, p| {
        scve::progress::say(&bar, format!("{:<40} {}x{}  {:>8.1} ms", p.name, p.size.0, p.size.1, p.seconds * 1e3));
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    let mean = all.iter().map(|p| p.seconds).sum::<f64>() / all.len().max(1) as f64;
    println!(
        "{} pairs ({} maxdisp {}) in {:.1} s, {:.1} ms per pair -> {}",
        all.len(),
        meta.model,
        meta.maxdisp,
        t.elapsed().as_secs_f64(),
        mean * 1e3,
        a.out.display()
    );
    Ok(())
}

/// One table row: a label padded to `width`, then EPE, bad-1/2/3, D1 and SEE.
fn metrics_row(label: &str, width: usize, m: &Option<losses::Metrics>) -> String {
    match m {
        Some(m) => format!(
            "{label:<width$}  {:>8.3} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7}",
            m.epe,
            m.bad1,
            m.bad2,
            m.bad3,
            m.d1,
            m.see.map_or("-".into(), |v| format!("{v:.3}"))
        ),
        None => format!("{label:<width$}  (no valid pixel)"),
    }
}
