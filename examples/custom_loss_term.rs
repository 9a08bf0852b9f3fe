//! A loss term of your own, registered at run time and trained: a gradient-matching term
//! (the disparity's horizontal and vertical differences against the ground truth's),
//!
//! `L_grad = mean_{p, p+x valid} |dx d - dx d_gt| + mean_{p, p+y valid} |dy d - dy d_gt|`,
//!
//! on the final stage's disparity. It is built from tape ops alone, so its gradient comes
//! from the autograd; the example checks it against finite differences in f64 first, then
//! registers the term, names it on the training options as `--term grad_match=0.5` would,
//! and trains SCVE's tiny preset for one epoch of synthetic pairs, printing the term's
//! value at every step. The run's metrics.jsonl logs it as `loss_grad_match`.
//!
//! ```text
//! cargo run --release --example custom_loss_term
//! ```

use scve::autograd::ndarray::{ArrayD, Axis, IxDyn, Slice};
use scve::autograd::{gradcheck, Float, GradcheckConfig, Var};
use scve::losses::{masked_mean, Term, TermInputs};
use scve::trainer::config::{TrainConfig, TrainOptions};
use scve::trainer::run::Event;

/// `L_grad` of `disp [B, H, W]` against `gt [B, H, W]`, over neighbour pairs whose pixels
/// are both valid in `mask [B, H, W]`.
fn gradient_match<T: Float>(disp: &Var<T>, gt: &Var<T>, mask: &ArrayD<T>) -> Var<T> {
    // axis 2 pairs horizontal neighbours, axis 1 vertical ones
    let along = |axis: usize| {
        let n = disp.shape()[axis] - 1;
        let diff = |x: &Var<T>| x.narrow(axis, 1, n) - x.narrow(axis, 0, n);
        let both = &mask.slice_axis(Axis(axis), Slice::from(1..)) * &mask.slice_axis(Axis(axis), Slice::from(..n));
        masked_mean(&(diff(disp) - diff(gt)).abs(), &both)
    };
    along(2) + along(1)
}

struct GradMatch;

impl<T: Float> Term<T> for GradMatch {
    fn name(&self) -> &'static str {
        "grad_match"
    }
    fn help(&self) -> &'static str {
        "mean |dx d - dx d_gt| + mean |dy d - dy d_gt| over valid neighbour pairs, final stage"
    }
    fn needs_head(&self) -> bool {
        false
    }
    fn default_weight(&self) -> f64 {
        // off unless asked for, like the library's smoothness term
        0.0
    }
    fn value(&self, x: &TermInputs<'_, T>) -> Var<T> {
        gradient_match(x.out.last_disp(), x.d, x.mask)
    }
}

static GRAD_MATCH: GradMatch = GradMatch;

/// Public so that tests/examples.rs can run it.
pub fn main() -> Result<(), String> {
    // 1. its gradient against central differences, in f64, with an invalid pixel
    let (b, h, w) = (2, 5, 6);
    let disp = ArrayD::from_shape_fn(IxDyn(&[b, h, w]), |i| ((i[0] * 7 + i[1] * 3 + i[2] * 5) % 11) as f64 * 0.37);
    let gt = ArrayD::from_shape_fn(IxDyn(&[b, h, w]), |i| (i[1] + 2 * i[2]) as f64 * 0.5 + i[0] as f64);
    let mut mask = ArrayD::from_elem(IxDyn(&[b, h, w]), 1.0);
    mask[[0, 2, 3]] = 0.0;
    let report = gradcheck(
        |_, v| gradient_match(&v[0], &v[1], &mask),
        &[disp, gt],
        &GradcheckConfig { eps: 1e-6, ..Default::default() },
    );
    println!("gradcheck of grad_match: {report}");
    if !report.passed() {
        return Err(format!("grad_match's gradient is wrong: {report}"));
    }

    // 2. registered, it is a term like the library's: named by --term, logged, summed
    scve::losses::register(&GRAD_MATCH)?;
    let out = std::env::temp_dir().join(format!("scve-custom-term-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let cfg = TrainConfig::resolve(TrainOptions {
        preset: Some("tiny".into()),
        maxdisp: Some(16),
        crop: Some("32x64".into()),
        synthetic_train: Some(8),
        synthetic_test: Some(2),
        batch_size: Some(2),
        epochs: Some(1),
        term: vec!["grad_match=0.5".into()],
        out: Some(out.clone()),
        ..TrainOptions::default()
    })?;
    println!(
        "training {} ({} preset) with grad_match at weight {}",
        cfg.model,
        cfg.preset.name,
        cfg.head.weight("grad_match")
    );
    scve::trainer::run::run(&cfg, false, |e| {
        if let Event::Step { step, of, stats, .. } = e {
            let term = stats.terms.iter().find(|(n, _)| *n == "grad_match").map_or(f64::NAN, |t| t.1);
            println!("step {step}/{of}: loss {:.3}, grad_match {term:.3}", stats.loss);
        }
        Ok(())
    })?;
    let log = std::fs::read_to_string(out.join("metrics.jsonl")).map_err(|e| e.to_string())?;
    let logged = log.lines().filter(|l| l.contains("\"loss_grad_match\"")).count();
    println!("{logged} rows of {} log loss_grad_match", out.join("metrics.jsonl").display());
    if logged == 0 {
        return Err("metrics.jsonl does not log the registered term".into());
    }
    Ok(())
}
