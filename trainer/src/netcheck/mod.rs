//! `scve gradcheck`: finite differences of a whole network's training loss against
//! backprop, in f64, on sampled elements of every parameter tensor.
//!
//! **Estimate.** Each sampled element is perturbed by `+-h` and `+-h/2` (`h` = 1e-4) and
//! the two central differences `D(h)`, `D(h/2)` are combined by Richardson extrapolation,
//! `n = (4 D(h/2) - D(h)) / 3`, whose truncation error is `O(h^4)`. The loss itself is
//! rounded to about `eps_f64 |L|`, so `n` cannot resolve differences below the *noise
//! floor* `3 NOISE_ULPS eps_f64 |L| / h` (the `3 / h` is the Richardson combination's gain
//! on rounding noise). The large step keeps that floor near 1e-10, so most sampled elements
//! are decided by the relative rule; the extrapolation keeps the truncation error below it.
//!
//! **Decision** of an element with backprop gradient `a` and scale `s = max(|a|, |n|)`:
//! - *relative rule* when `1e-5 s` exceeds the floor: passes iff `|a - n| <= 1e-5 s`;
//! - *floor* when `s` exceeds the floor but `1e-5 s` does not: passes iff `|a - n| <= floor`
//!   (a zeroed or sign-flipped gradient of this size still fails);
//! - *undecided* when both `|a|` and `|n|` are below the floor: the difference cannot tell
//!   this gradient from zero. Counted, never a pass or a miss.
//!
//! **Kinks.** Every evaluation records its piecewise ops' regions ([`autograd::kinks`]: a
//! ReLU's input signs, a top-k set, ...); an evaluation whose record differs from the base
//! point's crossed a kink, named by the first op that changed. A changed top-k set is no
//! kink but a jump (top-k regression renormalises over the set it selects), which no
//! difference quotient spans: a step that changes one is retried smaller, and an element
//! whose smallest step still changes one is redrawn (counted). When one side crossed, the
//! estimate comes from the other side alone (one-sided Richardson, all its points in the
//! base point's smooth piece, so a miss there is a real miss). A miss is retried with a
//! 10x smaller step, down to 1e-6 (and further, to 1e-8 at most, for a gradient large enough
//! that the relative rule can still decide it there). An element both of whose
//! gradients lie below the first step's floor is retried with 10x larger steps, up to
//! 1e-2, while they cross no kink and their two central differences agree (counted as
//! widened). A miss that remains is allowed only when both sides
//! crossed a kink; each is listed, at most 1% of the decided checks. Any other miss fails
//! the check.
//!
//! **Coverage.** Candidates are drawn at random from each tensor and tried largest
//! backprop gradient first (then the rest of the tensor in the same order), until `per_tensor` (at least 3, or the tensor's size) decided
//! checks that are not kink misses; a tensor that cannot get them fails, named, unless
//! every tried candidate is undecided and its whole backprop gradient is zero up to
//! rounding (`ZERO_ULPS` ulps of the network's largest gradient): zero by construction,
//! e.g. a parameter the loss does not reach, or a bias feeding a shift-invariant softmax;
//! such tensors are listed. The superpixel labels are computed once from the unperturbed
//! Q and held fixed.

mod report;

use std::collections::HashMap;

use autograd::kinks::{first_change, KinkEntry};
use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Graph, ParamStore};
use losses::HeadConfig;
use models::{Ctx, Kind, Network, Preset};
use rand::seq::index::sample;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Multiple of `eps_f64 |L|` taken as one evaluation's rounding error.
pub const NOISE_ULPS: f64 = 4.0;
/// The relative tolerance.
pub const REL_TOL: f64 = 1e-5;
/// At most this share of the decided checks may miss, and only at detected kinks.
pub const KINK_SHARE: f64 = 0.01;
/// A tensor whose largest backprop |gradient| is below this many ulps of the network's
/// largest is zero by construction (when no candidate is decided either).
pub const ZERO_ULPS: f64 = 64.0;
/// The smallest step ever taken: `orig + h` rounds to within `eps |orig|` of itself, a
/// relative error of the step below 1e-7 for parameters up to 4 in size.
pub const STEP_LIMIT: f64 = 1e-8;
/// The largest step an element too flat for the first step's floor is widened to.
pub const MAX_STEP: f64 = 1e-2;
/// Candidates drawn per wanted check.
const POOL_FACTOR: usize = 8;

/// A deliberate error in one tensor's backprop gradient, to show that the check catches it.
#[derive(Clone, Debug)]
pub struct Corruption {
    /// The parameter whose gradient is changed.
    pub tensor: String,
    /// The backprop gradient is multiplied by this (`-1` a sign flip, `0` a zeroed
    /// gradient, `1.02` a 2% error).
    pub factor: f64,
}

/// Settings of a whole-network check.
#[derive(Clone, Debug)]
pub struct NetCheckConfig {
    pub kind: Kind,
    pub preset: Preset,
    pub seed: u64,
    /// Decided checks wanted per parameter tensor (at least 3, at most the tensor's size).
    pub per_tensor: usize,
    pub height: usize,
    pub width: usize,
    pub maxdisp: usize,
    /// The larger Richardson step `h` tried first.
    pub step: f64,
    /// The smallest step a kink makes the check retry with (a large gradient may go below
    /// it, see the module doc).
    pub min_step: f64,
    pub corrupt: Option<Corruption>,
    /// Check only these tensors (all when empty).
    pub only: Vec<String>,
    /// Print every evaluation of every element to stderr (step, estimate, decision, the
    /// kink or top-k change it met): what a miss or a redraw came from.
    pub trace: bool,
}

impl NetCheckConfig {
    /// The defaults for a preset: the smallest maxdisp (16; PCW-Net 32), 3 checks a tensor, and square images of the
    /// smallest size from 32 up on which no pool degenerates: half of it must be a valid
    /// input, so PSMNet's largest pyramid pool yields 2x2 values (64x64 for the tiny preset).
    pub fn new(kind: Kind, preset: Preset, seed: u64) -> Self {
        let maxdisp = kind.min_maxdisp();
        let (net, _) = Network::new::<f32>(kind, &preset, maxdisp, seed);
        let mut size = 32;
        while net.check_input(1, size / 2, size / 2, false).is_err() && size < 4096 {
            size *= 2;
        }
        NetCheckConfig {
            kind,
            preset,
            seed,
            per_tensor: 3,
            height: size,
            width: size,
            maxdisp,
            step: 1e-4,
            min_step: 1e-6,
            corrupt: None,
            only: Vec::new(),
            trace: false,
        }
    }
}

/// How one element was decided.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decision {
    Relative,
    Floor,
    Undecided,
}

/// A miss at a detected kink.
#[derive(Clone, Debug)]
pub struct KinkMiss {
    pub tensor: String,
    pub index: usize,
    /// The first piecewise op whose regions changed, and its position in the record.
    pub op: &'static str,
    pub position: usize,
    pub analytic: f64,
    pub numeric: f64,
}

/// One parameter tensor's outcome.
#[derive(Clone, Debug, Default)]
pub struct TensorCheck {
    pub name: String,
    /// Decided checks wanted (3, or the tensor's size when smaller).
    pub wanted: usize,
    pub relative: usize,
    pub floor: usize,
    pub undecided: usize,
    /// Decided elements that passed although a kink was crossed.
    pub kinked_passes: usize,
    /// Retries with a smaller step after a miss.
    pub retried: usize,
    /// Elements estimated from one side, the other having crossed a kink.
    pub one_sided: usize,
    /// Elements redrawn because even the smallest step changed a top-k selection.
    pub redrawn: usize,
    /// Elements undecided at the first step and decided at a wider one.
    pub widened: usize,
    /// Decided misses away from any detected kink: each fails the check.
    pub misses: usize,
    pub kink_misses: Vec<KinkMiss>,
    /// Largest `|a - n| / max(|a|, |n|)` over the decided elements that are not kink misses.
    pub worst: f64,
    /// The backprop gradient is zero up to rounding everywhere and no candidate was decided.
    pub zero_by_construction: bool,
    /// The tensor's largest backprop |gradient|.
    pub max_abs: f64,
}

impl TensorCheck {
    /// Decided checks that count towards coverage (kink misses do not).
    pub fn decided(&self) -> usize {
        self.relative + self.floor - self.kink_misses.len()
    }
    /// Enough decided checks, or a gradient that is zero by construction.
    pub fn covered(&self) -> bool {
        self.zero_by_construction || self.decided() >= self.wanted
    }
}

/// The whole outcome.
#[derive(Clone, Debug)]
pub struct NetCheckReport {
    pub tensors: Vec<TensorCheck>,
    /// The loss at the base point.
    pub loss: f64,
    /// Absolute differences below this are rounding noise of the estimate.
    pub noise_floor: f64,
}

impl NetCheckReport {
    fn sum(&self, f: impl Fn(&TensorCheck) -> usize) -> usize {
        self.tensors.iter().map(f).sum()
    }
    pub fn relative(&self) -> usize {
        self.sum(|t| t.relative)
    }
    pub fn floor(&self) -> usize {
        self.sum(|t| t.floor)
    }
    pub fn undecided(&self) -> usize {
        self.sum(|t| t.undecided)
    }
    pub fn decided(&self) -> usize {
        self.relative() + self.floor()
    }
    pub fn misses(&self) -> usize {
        self.sum(|t| t.misses)
    }
    pub fn kink_misses(&self) -> Vec<&KinkMiss> {
        self.tensors.iter().flat_map(|t| &t.kink_misses).collect()
    }
    /// Kink misses allowed: 1% of the decided checks.
    pub fn allowed_kink_misses(&self) -> usize {
        (KINK_SHARE * self.decided() as f64).floor() as usize
    }
    pub fn uncovered(&self) -> Vec<&TensorCheck> {
        self.tensors.iter().filter(|t| !t.covered()).collect()
    }
    pub fn zero_by_construction(&self) -> Vec<&TensorCheck> {
        self.tensors.iter().filter(|t| t.zero_by_construction).collect()
    }
    pub fn one_sided(&self) -> usize {
        self.sum(|t| t.one_sided)
    }
    pub fn retried(&self) -> usize {
        self.sum(|t| t.retried)
    }
    pub fn redrawn(&self) -> usize {
        self.sum(|t| t.redrawn)
    }
    pub fn widened(&self) -> usize {
        self.sum(|t| t.widened)
    }
    pub fn worst(&self) -> f64 {
        self.tensors.iter().map(|t| t.worst).fold(0.0, f64::max)
    }
    /// No miss away from a kink, kink misses within 1%, every tensor covered.
    pub fn passed(&self) -> bool {
        self.misses() == 0 && self.kink_misses().len() <= self.allowed_kink_misses() && self.uncovered().is_empty()
    }
}

/// The check's fixed data: a random normalised pair, a ground truth with invalid and
/// out-of-range pixels, and (after the first forward) the superpixel labels.
struct Problem {
    left: ArrayD<f64>,
    right: ArrayD<f64>,
    dgt: ArrayD<f64>,
    head: HeadConfig,
    labels: Option<ArrayD<i64>>,
}

/// The loss on `graph` (with its kink record when the graph records them), and Q.
fn evaluate(
    net: &Network,
    store: &mut ParamStore<f64>,
    pb: &Problem,
    graph: &Graph<f64>,
) -> (autograd::Var<f64>, Option<ArrayD<f64>>, HashMap<String, autograd::Var<f64>>) {
    let mut c = Ctx::new(graph, store, true);
    let leaves = c.params.clone();
    let (l, r) = (graph.constant(pb.left.clone()), graph.constant(pb.right.clone()));
    let out = net.forward(&mut c, &l, &r);
    let q = out.q.as_ref().map(|q| q.value().clone());
    let loss = crate::step::network_loss(&pb.head, &out, &l, &pb.dgt, pb.labels.as_ref()).total;
    (loss, q, leaves)
}

/// The loss and kink record of a forward-only evaluation.
fn value(net: &Network, store: &mut ParamStore<f64>, pb: &Problem) -> (f64, Vec<KinkEntry>) {
    let g = Graph::inference();
    g.record_kinks();
    let (loss, _, _) = evaluate(net, store, pb, &g);
    (loss.item(), g.kink_record())
}

/// Rounding gain of the central Richardson estimate: `|4 D(h/2) - D(h)| / 3` over the
/// four evaluations, `(4 * 2 + 1) / 3` times one evaluation's rounding over `h`.
const CENTRAL_GAIN: f64 = 3.0;
/// The same for the one-sided estimate `(4 f(h/2) - f(h) - 3 f(0)) / h`: `4 + 1 + 3`.
const ONE_SIDED_GAIN: f64 = 8.0;

/// An estimate of one element's derivative.
struct Estimate {
    value: f64,
    /// Its rounding-noise floor.
    floor: f64,
    /// Taken from one side, because the other crossed a kink.
    one_sided: bool,
    /// A kink both sides crossed (the estimate spans it).
    kink: Option<(usize, &'static str)>,
}

/// The derivative from the losses at `+h, -h, +h/2, -h/2` (`f`), the base loss `f0`, and
/// which of those evaluations crossed a kink: the central Richardson estimate when no side
/// crossed; when one side did, the one-sided Richardson estimate of the other,
/// `2 D+(h/2) - D+(h)` with `D+(s) = (f(s) - f0) / s` (error `O(h^2)`), which stays in the
/// base point's smooth piece; when both did, the central estimate, marked as spanning a kink.
fn estimate(f: [f64; 4], crossed: [Option<(usize, &'static str)>; 4], f0: f64, h: f64, rounding: f64) -> Estimate {
    let central = |kink| Estimate {
        value: (4.0 * (f[2] - f[3]) / h - (f[0] - f[1]) / (2.0 * h)) / 3.0,
        floor: CENTRAL_GAIN * rounding / h,
        one_sided: false,
        kink,
    };
    let one_sided = |far: f64, near: f64, sign: f64| Estimate {
        value: sign * (4.0 * near - far - 3.0 * f0) / h,
        floor: ONE_SIDED_GAIN * rounding / h,
        one_sided: true,
        kink: None,
    };
    match (crossed[0].or(crossed[2]), crossed[1].or(crossed[3])) {
        (None, None) => central(None),
        (Some(_), None) => one_sided(f[1], f[3], -1.0),
        (None, Some(_)) => one_sided(f[0], f[2], 1.0),
        (Some(k), Some(_)) => central(Some(k)),
    }
}

/// Whether an evaluation's record changed a top-k selection of the base point's (a jump of
/// the loss, see the module doc).
fn topk_changed(base: &[KinkEntry], other: &[KinkEntry]) -> bool {
    base.len() != other.len() || base.iter().zip(other).any(|(b, o)| b != o && b.0.starts_with("topk"))
}

/// The losses at `orig + step, orig - step, orig + step/2, orig - step/2` of element `i`
/// of parameter `name`, the kink each crossed, and whether any changed a top-k set.
#[allow(clippy::type_complexity)]
fn probe(
    net: &Network,
    store: &mut ParamStore<f64>,
    pb: &Problem,
    base_record: &[KinkEntry],
    (name, i, orig): (&str, usize, f64),
    step: f64,
) -> ([f64; 4], [Option<(usize, &'static str)>; 4], bool) {
    let mut f = [0.0; 4];
    let mut crossed = [None; 4];
    let mut jump = false;
    for (slot, delta) in [step, -step, step / 2.0, -step / 2.0].into_iter().enumerate() {
        set(store, name, i, orig + delta);
        let (v, record) = value(net, store, pb);
        f[slot] = v;
        crossed[slot] = first_change(base_record, &record);
        jump |= topk_changed(base_record, &record);
    }
    (f, crossed, jump)
}

/// Sets element `i` of parameter `name`.
fn set(store: &mut ParamStore<f64>, name: &str, i: usize, v: f64) {
    store.param_mut(name).as_slice_mut().expect("contiguous")[i] = v;
}

/// Decides one element: `a` backprop, `n` the estimate.
pub fn decide(a: f64, n: f64, floor: f64) -> (Decision, bool) {
    let (diff, scale) = ((a - n).abs(), a.abs().max(n.abs()));
    if REL_TOL * scale > floor {
        (Decision::Relative, diff <= REL_TOL * scale)
    } else if scale > floor {
        (Decision::Floor, diff <= floor)
    } else {
        (Decision::Undecided, true)
    }
}

/// Runs the check; `progress` sees each tensor's result as it is made.
pub fn run(cfg: &NetCheckConfig, mut progress: impl FnMut(&TensorCheck)) -> NetCheckReport {
    assert!(cfg.kind.is_stereo(), "gradcheck: {} has no training loss (choose a stereo network)", cfg.kind);
    let (net, mut store) = Network::new::<f64>(cfg.kind, &cfg.preset, cfg.maxdisp, cfg.seed);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5eed);
    let (h, w, d) = (cfg.height, cfg.width, cfg.maxdisp as f64);
    let left = ArrayD::from_shape_fn(IxDyn(&[1, 3, h, w]), |_| rng.random_range(-1.5..1.5));
    let right = ArrayD::from_shape_fn(IxDyn(&[1, 3, h, w]), |_| rng.random_range(-1.5..1.5));
    let dgt = ArrayD::from_shape_fn(IxDyn(&[1, h, w]), |_| match rng.random_range(0..10) {
        0 => 0.0,
        1 => d + 3.0,
        _ => rng.random_range(0.5..d - 0.5),
    });
    let head = crate::step::default_head(cfg.kind, cfg.maxdisp);
    let mut pb = Problem { left, right, dgt, head, labels: None };
    // the base point: backprop gradients and labels, then the base kink record
    let g = Graph::new();
    let (loss, q, leaves) = evaluate(&net, &mut store, &pb, &g);
    pb.labels = q.map(|q| ops::spixel_labels(&q, pb.head.cell));
    let grads = loss.backward();
    let mut analytic: HashMap<String, ArrayD<f64>> =
        leaves.iter().map(|(k, v)| (k.clone(), grads.get_or_zeros(v))).collect();
    if let Some(c) = &cfg.corrupt {
        let g =
            analytic.get_mut(&c.tensor).unwrap_or_else(|| panic!("gradcheck: no parameter '{}' to corrupt", c.tensor));
        g.mapv_inplace(|v| v * c.factor);
    }
    drop((grads, leaves, g));
    let (base_loss, base_record) = value(&net, &mut store, &pb);
    let rounding = NOISE_ULPS * f64::EPSILON * base_loss.abs();
    let noise_floor = CENTRAL_GAIN * rounding / cfg.step;

    // a gradient that is zero in exact arithmetic comes out of backprop as rounding noise of
    // the network's gradients (a bias feeding a shift-invariant softmax: ~1e-17)
    let largest = analytic.values().flat_map(|g| g.iter()).fold(0.0f64, |m, v| m.max(v.abs()));
    let zero_level = ZERO_ULPS * f64::EPSILON * largest;
    let mut tensors = Vec::new();
    for name in store.param_names() {
        if !cfg.only.is_empty() && !cfg.only.contains(&name) {
            continue;
        }
        let grad = analytic[&name].as_slice().expect("contiguous").to_vec();
        let n = grad.len();
        let wanted = cfg.per_tensor.max(3).min(n);
        // random candidates, tried largest backprop gradient first; should they run out
        // (a convolution over a 1x1 volume reaches its centre taps only), the rest of the
        // tensor follows in the same order
        let mut pool: Vec<usize> = sample(&mut rng, n, n).into_vec();
        let first = n.min(wanted * POOL_FACTOR);
        let by_size = |i: &usize, j: &usize| grad[*j].abs().total_cmp(&grad[*i].abs());
        pool[..first].sort_by(by_size);
        pool[first..].sort_by(by_size);
        let max_abs = grad.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut t = TensorCheck { name: name.clone(), wanted, max_abs, ..Default::default() };
        // a gradient that is zero up to rounding is confirmed on the first candidates alone
        let tried = if max_abs <= zero_level { first } else { n };
        for &i in &pool[..tried] {
            if t.decided() >= wanted {
                break;
            }
            let orig = store.param(&name).as_slice().expect("contiguous")[i];
            let a = grad[i];
            // the largest step that decides the element: a miss is retried with a 10x
            // smaller step, down to `min_step`; a large gradient (an early layer, whose
            // every step of 1e-6 may change a top-k set) further, while the relative rule
            // can still decide its central estimate (a one-sided one is then decided by a
            // floor below 3 REL_TOL |a|); never below `STEP_LIMIT`, where the rounding of
            // `orig + step` would blur the step itself
            let smallest = cfg.min_step.min(CENTRAL_GAIN * rounding / (REL_TOL * a.abs())).max(STEP_LIMIT);
            let mut step = cfg.step;
            let trace = |step: f64, est: &Estimate, decision: Decision, pass: bool, kink: &str, jump: bool| {
                if cfg.trace {
                    eprintln!(
                        "{name}[{i}] step {step:.0e}: backprop {a:.9e} estimate {:.9e} ({decision:?}, {}){}{}{}",
                        est.value,
                        if pass { "pass" } else { "miss" },
                        if est.one_sided { ", one-sided" } else { "" },
                        if kink.is_empty() { String::new() } else { format!(", crossed {kink}") },
                        if jump { ", top-k changed" } else { "" },
                    );
                }
            };
            let mut outcome = loop {
                let (f, crossed, jump) = probe(&net, &mut store, &pb, &base_record, (&name, i, orig), step);
                let last = step / 10.0 < smallest * 0.999;
                if jump && last {
                    break None;
                }
                let est = estimate(f, crossed, base_loss, step, rounding);
                let (decision, pass) = decide(a, est.value, est.floor);
                trace(step, &est, decision, pass, crossed.iter().flatten().next().map_or("", |k| k.1), jump);
                if !jump && (pass || last) {
                    break Some((est, decision, pass));
                }
                step /= 10.0;
                t.retried += 1;
            };
            // an element too flat for the first step's floor: larger steps lower the floor,
            // taken while they stay in the base point's smooth piece (no kink, no top-k
            // change) and the two central differences agree to the tolerance (or the
            // floor), so that the truncation error cannot decide it
            if matches!(outcome, Some((_, Decision::Undecided, _))) && step == cfg.step {
                while step * 10.0 <= MAX_STEP * 1.001 {
                    step *= 10.0;
                    let (f, crossed, jump) = probe(&net, &mut store, &pb, &base_record, (&name, i, orig), step);
                    let (wide, narrow) = ((f[0] - f[1]) / (2.0 * step), (f[2] - f[3]) / step);
                    let est = estimate(f, crossed, base_loss, step, rounding);
                    let agree = (wide - narrow).abs() <= (REL_TOL * wide.abs().max(narrow.abs())).max(est.floor);
                    if jump || crossed.iter().any(Option::is_some) || !agree {
                        break;
                    }
                    let (decision, pass) = decide(a, est.value, est.floor);
                    trace(step, &est, decision, pass, "", false);
                    if decision != Decision::Undecided {
                        t.widened += 1;
                        outcome = Some((est, decision, pass));
                        break;
                    }
                }
            }
            set(&mut store, &name, i, orig);
            let Some((est, decision, pass)) = outcome else {
                t.redrawn += 1;
                continue;
            };
            let (num, kink) = (est.value, est.kink);
            t.one_sided += usize::from(est.one_sided);
            match decision {
                Decision::Relative => t.relative += 1,
                Decision::Floor => t.floor += 1,
                Decision::Undecided => t.undecided += 1,
            }
            let rel = (a - num).abs() / a.abs().max(num.abs()).max(f64::MIN_POSITIVE);
            match (decision, pass, kink) {
                (Decision::Undecided, _, _) => {}
                (_, true, k) => {
                    t.kinked_passes += usize::from(k.is_some());
                    if decision == Decision::Relative {
                        t.worst = t.worst.max(rel);
                    }
                }
                (_, false, Some((position, op))) => t.kink_misses.push(KinkMiss {
                    tensor: name.clone(),
                    index: i,
                    op,
                    position,
                    analytic: a,
                    numeric: num,
                }),
                (_, false, None) => {
                    t.misses += 1;
                    t.worst = t.worst.max(rel);
                }
            }
        }
        t.zero_by_construction = t.decided() == 0 && t.kink_misses.is_empty() && max_abs <= zero_level;
        progress(&t);
        tensors.push(t);
    }
    NetCheckReport { tensors, loss: base_loss, noise_floor }
}
