//! The tool commands: `parity`, `bench`, `gradcheck`, `info`, `convert`, `strip`, `synth`,
//! `lists`, `plot` and `demo`.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::parity::{self, Precision, Summary};
use clap::Args;

use super::parse_size;

#[derive(Args)]
pub struct ParityArgs {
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
pub struct PlotArgs {
    /// Run folders (each with its metrics.jsonl); the legend names them.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// The PNG to write.
    #[arg(short, long)]
    out: PathBuf,
}

#[derive(Args)]
pub struct ListsArgs {
    /// The dataset's layout: sceneflow, kitti2012, kitti2015.
    #[arg(long)]
    layout: trainer::data::lists::Layout,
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
pub struct StripArgs {
    /// A checkpoint written by `scve train`.
    ckpt: PathBuf,
    /// Where to write the model-only copy (safetensors, the same metadata).
    out: PathBuf,
}

#[derive(Args)]
pub struct ConvertArgs {
    /// The checkpoint: PyTorch's (e.g. checkpoint_000015.ckpt, SpixelNet_bsd_ckpt.tar), or
    /// with --to torch ours.
    ckpt: PathBuf,
    /// Where to write: our safetensors file, or with --to torch PyTorch's (.pth/.ckpt).
    out: PathBuf,
    /// The direction: scve (a PyTorch checkpoint into ours) or torch (ours into one the
    /// published PyTorch code loads strictly: by default the training scripts' container
    /// {'epoch', 'model'} with `module.` keys, for their --loadckpt; --bare for the state
    /// dict alone).
    #[arg(long, default_value = "scve", value_parser = ["scve", "torch"])]
    to: String,
    /// With --to torch: the bare state dict (`model.load_state_dict(torch.load(OUT))` on
    /// the network not wrapped in DataParallel).
    #[arg(long)]
    bare: bool,
    // the network the checkpoint holds
    #[arg(long, help = format!("Network the checkpoint holds (required for a PyTorch checkpoint): {}", models::Kind::names()))]
    model: Option<models::Kind>,
    /// Maximum disparity the network was built for (required except for spixelnet).
    #[arg(long)]
    maxdisp: Option<usize>,
    /// Entry of the checkpoint that holds the state dict (default: 'model', else
    /// 'state_dict', else the checkpoint itself).
    #[arg(long)]
    key: Option<String>,
}

#[derive(Args)]
pub struct SynthArgs {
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
    #[arg(long, default_value = "natural")]
    style: trainer::data::synthetic::Style,
    /// Every surface of one texture family (natural style): leaves, noise, repetitive,
    /// text, textureless. Default: a mix.
    #[arg(long)]
    texture: Option<trainer::data::synthetic::Family>,
    /// How much the two views' cameras differ: none, mild (half), default, strong (double).
    #[arg(long, default_value = "default")]
    photometric: trainer::data::synthetic::Condition,
    /// Same as --photometric none.
    #[arg(long)]
    clean: bool,
    /// Print the data's character: the median photometric error at the ground truth and
    /// at +-1, +-2 px, and the left views' spectral slope (writes files only with --out).
    #[arg(long)]
    stats: bool,
}

#[derive(Args)]
pub struct InfoArgs {
    #[arg(long, help = format!("Network: {}. Without it, every network's parameter count at this preset and maxdisp", models::Kind::names()))]
    model: Option<models::Kind>,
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

#[derive(Args)]
pub struct GradcheckArgs {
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
    /// Input size HxW (default: the network's smallest square input from 32 up whose half is
    /// a valid input too).
    #[arg(long, value_parser = parse_size)]
    size: Option<(usize, usize)>,
    /// Check only this parameter tensor (repeatable; the names of the checkpoint keys, as the
    /// full check prints them).
    #[arg(long = "tensor", value_name = "NAME")]
    tensors: Vec<String>,
    /// Print every evaluation to stderr: each element's step, estimate, decision, and the
    /// kink or top-k change it met.
    #[arg(long)]
    trace: bool,
}

#[derive(Args)]
pub struct BenchArgs {
    /// The suite to run: matmul, conv, stereo, data, train, psmnet or table3.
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
pub struct DemoArgs {
    /// Training steps.
    #[arg(long, default_value_t = 600)]
    steps: usize,
    /// Seed of the initial weights.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run_parity(a: ParityArgs) -> ExitCode {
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

pub fn run_bench(a: BenchArgs) -> ExitCode {
    match crate::bench::run_suite(&a.suite, a.filter.as_deref(), a.profile) {
        Ok(ms) if a.json => {
            println!("{}", serde_json::to_string_pretty(&ms).expect("serialisable"));
            eprint!("{}", crate::bench::profiles(&ms));
            ExitCode::SUCCESS
        }
        Ok(ms) => {
            print!("{}{}", crate::bench::table(&ms), crate::bench::profiles(&ms));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("scve bench: {e}");
            ExitCode::from(2)
        }
    }
}

pub fn run_demo(a: DemoArgs) -> ExitCode {
    println!("fitting y = sin(3x) + 0.3x with an MLP 1-32-32-1 (tanh), Adam lr 1e-2, {} steps", a.steps);
    println!("{:>6}  {:>12}", "step", "mse");
    let every = (a.steps / 12).max(1);
    let losses = crate::demo::run(a.steps, a.seed, |i, l| {
        if i % every == 0 {
            println!("{i:>6}  {l:>12.6}");
        }
    });
    let (first, last) = (losses.first().copied().unwrap_or(0.0), losses.last().copied().unwrap_or(0.0));
    println!("loss {first:.6} -> {last:.6} ({:.1}x lower)", first / last.max(1e-30));
    ExitCode::SUCCESS
}

pub fn run_gradcheck(a: GradcheckArgs) -> ExitCode {
    use trainer::netcheck::{run, NetCheckConfig};
    if !a.model.is_stereo() {
        eprintln!("scve gradcheck: --model {} has no training loss; choose a stereo network", a.model);
        return ExitCode::from(2);
    }
    let mut cfg = NetCheckConfig::new(a.model, a.preset.clone(), a.seed);
    cfg.per_tensor = a.per_tensor.max(3);
    cfg.trace = a.trace;
    if let Some((h, w)) = a.size {
        let (net, _) = models::Network::new::<f32>(a.model, &a.preset, cfg.maxdisp, a.seed);
        if let Err(e) = net.check_input(1, h, w, true) {
            eprintln!("scve gradcheck: --size {h}x{w}: {e}");
            return ExitCode::from(2);
        }
        (cfg.height, cfg.width) = (h, w);
    }
    if !a.tensors.is_empty() {
        let (_, store) = models::Network::new::<f32>(a.model, &a.preset, cfg.maxdisp, a.seed);
        let names = store.param_names();
        if let Some(bad) = a.tensors.iter().find(|t| !names.contains(t)) {
            let near: Vec<&String> =
                names.iter().filter(|n| n.starts_with(bad.split('.').next().unwrap_or(""))).take(8).collect();
            eprintln!(
                "scve gradcheck: --tensor {bad}: {} ({}) has no such parameter; some it has: {near:?}",
                a.model, a.preset
            );
            return ExitCode::from(2);
        }
        cfg.only = a.tensors;
    }
    println!("{}", cfg.header());
    let report = run(&cfg, |t| println!("{}", t.line()));
    for line in report.summary() {
        println!("{line}");
    }
    if report.passed() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

pub fn run_convert(a: ConvertArgs, quiet: bool) -> ExitCode {
    if a.to == "torch" {
        return convert_to_torch(&a);
    }
    if a.bare {
        eprintln!("scve convert: --bare applies to --to torch");
        return ExitCode::from(2);
    }
    let Some(model) = a.model else {
        eprintln!("scve convert: --model is required for a PyTorch checkpoint ({})", models::Kind::names());
        return ExitCode::from(2);
    };
    let maxdisp = match (model.is_stereo(), a.maxdisp) {
        (true, None) => {
            eprintln!("scve convert: --maxdisp is required for {model}");
            return ExitCode::from(2);
        }
        (_, m) => m.unwrap_or(0),
    };
    if let Err(e) = model.check_maxdisp(maxdisp) {
        eprintln!("scve convert: --maxdisp: {e}");
        return ExitCode::from(2);
    }
    let spinner = if quiet { indicatif::ProgressBar::hidden() } else { indicatif::ProgressBar::new_spinner() };
    spinner.set_message(format!("converting {}", a.ckpt.display()));
    spinner.enable_steady_tick(std::time::Duration::from_millis(120));
    let converted = trainer::checkpoint::convert(&a.ckpt, &a.out, model, maxdisp, a.key.as_deref());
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

/// `convert --to torch`: our checkpoint out to PyTorch's; the model and maxdisp come from
/// its metadata, so --model, --maxdisp and --key are refused rather than ignored.
fn convert_to_torch(a: &ConvertArgs) -> ExitCode {
    use trainer::torch::save::Container;
    for (given, flag) in
        [(a.model.is_some(), "--model"), (a.maxdisp.is_some(), "--maxdisp"), (a.key.is_some(), "--key")]
    {
        if given {
            eprintln!("scve convert --to torch: {flag} comes from the checkpoint's metadata; leave it out");
            return ExitCode::from(2);
        }
    }
    let container = if a.bare { Container::StateDict } else { Container::Training { epoch: 0 } };
    match trainer::checkpoint::export_torch(&a.ckpt, &a.out, container) {
        Ok((meta, n)) => {
            let what = if a.bare { "state dict" } else { "{'epoch', 'model'} with module. keys" };
            println!(
                "{}: {} ({} preset, maxdisp {}, epoch {}), {n} tensors -> {} (torch.save zip, {what})",
                a.ckpt.display(),
                meta.model,
                meta.preset,
                meta.maxdisp,
                meta.epoch,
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

pub fn run_info(a: InfoArgs) -> ExitCode {
    let (h, w) = a.size;
    let Some(model) = a.model else {
        println!("{} preset, maxdisp {}", a.preset, a.maxdisp);
        println!("{:<14} {:>12}", "network", "parameters");
        for &kind in models::Kind::ALL {
            if let Err(e) = kind.check_maxdisp(a.maxdisp) {
                println!("{:<14} {:>12}  ({e})", kind.name(), "-");
                continue;
            }
            let (_, store) = models::Network::new::<f32>(kind, &a.preset, a.maxdisp, 0);
            println!("{:<14} {:>12}", kind.name(), group_digits(store.num_parameters()));
        }
        return ExitCode::SUCCESS;
    };
    if let Err(e) = model.check_maxdisp(a.maxdisp) {
        eprintln!("scve info: --maxdisp: {e}");
        return ExitCode::from(2);
    }
    // maxdisp is checked above, by the network's own rule
    if h % 16 != 0 || w % 16 != 0 || h == 0 || w == 0 {
        eprintln!("scve info: --size ({h}x{w}) must be positive multiples of 16");
        return ExitCode::from(2);
    }
    let i = match crate::info::measure(model, &a.preset, a.maxdisp, h, w, 1) {
        Ok(i) => i,
        Err(e) => {
            eprintln!("scve info: --size {h}x{w}: {e}");
            return ExitCode::from(2);
        }
    };
    let g = |m: u64| 2.0 * m as f64 / 1e9;
    println!("model {model} ({} preset), maxdisp {}", a.preset, a.maxdisp);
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

pub fn run_synth(a: SynthArgs, quiet: bool) -> ExitCode {
    use trainer::data::synthetic::{Condition, Style, SynthConfig};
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
        let bar = crate::progress::bar(a.count, "synth", quiet);
        let written = trainer::data::synth_files::write_dataset(out, a.count, &cfg, a.seed, || bar.inc(1));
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
        let s = trainer::data::synth_files::stats(a.count, &cfg, a.seed);
        print!("{}", trainer::data::synth_files::stats_report(&s, a.count, &cfg));
    }
    ExitCode::SUCCESS
}

pub fn run_lists(a: ListsArgs) -> Result<(), String> {
    let lists = trainer::data::lists::make_lists(a.layout, &a.datapath, &a.pass)?;
    for (path, n) in trainer::data::lists::write_lists(&lists, &a.out)? {
        println!("{}: {n} pairs", path.display());
    }
    for l in lists.iter().filter(|l| l.lines.is_empty()) {
        println!("{}: no pairs found, not written", l.name);
    }
    Ok(())
}

pub fn run_strip(a: StripArgs) -> ExitCode {
    match trainer::checkpoint::strip_optimizer(&a.ckpt, &a.out) {
        Ok((kept, dropped)) => {
            println!("wrote {} ({kept} model tensors; {dropped} optimiser tensors left out)", a.out.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("scve strip: {e}");
            ExitCode::from(1)
        }
    }
}

pub fn run_plot(a: PlotArgs) -> Result<(), String> {
    crate::plot::plot_runs(&a.runs, &a.out)?;
    println!("wrote {}", a.out.display());
    Ok(())
}
