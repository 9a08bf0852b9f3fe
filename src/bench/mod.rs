//! `scve bench SUITE`: times named workloads. Each warms up (0.2 s at least), then at least
//! five timed repetitions (more while under a second in total); the median is reported,
//! with GFLOP/s where the work is known and the peak resident memory of the workload.

mod conv;
mod data;
mod matmul;
mod stereo;
mod train;

use std::time::Instant;

use serde::Serialize;

/// One timed workload.
#[derive(Clone, Debug, Serialize)]
pub struct Measurement {
    pub name: String,
    /// Median wall time of one run.
    pub ms: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gflops: Option<f64>,
    /// Peak resident set during the workload (Linux; absent elsewhere).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peak_rss_mb: Option<f64>,
    /// Timed repetitions.
    pub runs: usize,
    /// With `--profile`: the per-op profile of the timed runs and their total wall time.
    #[serde(skip)]
    pub profile: Option<(autograd::profile::Profile, std::time::Duration)>,
}

/// Resets the kernel's peak-RSS mark so that the next reading covers one workload.
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// Peak resident set size (VmHWM) in MiB, where /proc tells it.
pub fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

thread_local! {
    static FILTER: std::cell::RefCell<Option<String>> = const { std::cell::RefCell::new(None) };
    static PROFILE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Whether a workload passes the `--filter` of this run.
pub fn wanted(name: &str) -> bool {
    FILTER.with(|f| f.borrow().as_deref().is_none_or(|s| name.contains(s)))
}

/// Times `run` (warm-up, then >= 5 repetitions); `flop` is the work of one run. `None`
/// when the workload is filtered out.
pub fn measure(name: &str, flop: Option<f64>, mut run: impl FnMut()) -> Option<Measurement> {
    if !wanted(name) {
        return None;
    }
    reset_peak_rss();
    // Warm up caches, pages and worker threads: at least one run and 0.2 s.
    let warm = Instant::now();
    run();
    while warm.elapsed().as_secs_f64() < 0.2 {
        run();
    }
    let profiling = PROFILE.with(|p| p.get());
    if profiling {
        autograd::profile::start();
    }
    let mut times = Vec::new();
    let start = Instant::now();
    while times.len() < 5 || (start.elapsed().as_secs_f64() < 1.0 && times.len() < 50) {
        let t = Instant::now();
        autograd::profile::mark();
        run();
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let profile = autograd::profile::stop()
        .filter(|_| profiling)
        .map(|p| (p, std::time::Duration::from_secs_f64(times.iter().sum::<f64>() / 1e3)));
    times.sort_by(f64::total_cmp);
    let ms = times[times.len() / 2];
    Some(Measurement {
        name: name.to_string(),
        ms,
        gflops: flop.map(|f| f / (ms * 1e-3) / 1e9),
        peak_rss_mb: peak_rss_mb(),
        runs: times.len(),
        profile,
    })
}

/// The suites `scve bench` knows.
pub const SUITES: &[&str] = &["matmul", "conv", "stereo", "data", "train", "psmnet", "table3"];

/// Runs a suite by name, only the workloads whose name contains `filter` if given; with
/// `profile`, each measurement carries the per-op profile of its timed runs.
pub fn run_suite(suite: &str, filter: Option<&str>, profile: bool) -> Result<Vec<Measurement>, String> {
    FILTER.with(|f| *f.borrow_mut() = filter.map(str::to_string));
    PROFILE.with(|p| p.set(profile));
    match suite {
        "matmul" => Ok(matmul::suite()),
        "conv" => Ok(conv::suite()),
        "stereo" => Ok(stereo::suite()),
        "data" => Ok(data::suite()),
        "train" => Ok(train::suite()),
        "psmnet" => Ok(train::psmnet_suite()),
        "table3" => Ok(train::table3_suite()),
        other => Err(format!("unknown bench suite '{other}' (known: {})", SUITES.join(", "))),
    }
}

/// A plain table of measurements.
pub fn table(ms: &[Measurement]) -> String {
    let mut s = format!("{:<32} {:>10} {:>9} {:>12} {:>5}\n", "workload", "ms", "GFLOP/s", "peak RSS MB", "runs");
    for m in ms {
        let opt = |v: Option<f64>, p: usize| v.map_or("-".to_string(), |x| format!("{x:.p$}"));
        s += &format!(
            "{:<32} {:>10.3} {:>9} {:>12} {:>5}\n",
            m.name,
            m.ms,
            opt(m.gflops, 1),
            opt(m.peak_rss_mb, 1),
            m.runs
        );
    }
    s
}

/// The per-op profiles of measurements that have one, each under its workload's name.
pub fn profiles(ms: &[Measurement]) -> String {
    let mut s = String::new();
    for m in ms {
        if let Some((p, total)) = &m.profile {
            s += &format!("\nprofile of {} (per run, mean of {} runs)\n", m.name, m.runs);
            s += &p.table(*total, m.runs, "run");
        }
    }
    s
}
