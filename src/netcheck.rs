//! `scve gradcheck`: finite differences of a whole network's training loss against
//! backprop, in f64, on sampled elements of every parameter tensor.
//!
//! Rule (DESIGN.md "Checking a whole network"): each sampled element is perturbed by
//! `+-eps` (1e-6); it passes when `|a - n| <= 1e-5 max(|a|, |n|, 1e-6)`. Up to 1% of the
//! elements may miss through a kink the perturbation crosses (ReLU, LeakyReLU, SmoothL1),
//! none by a relative error above 1e-2. The superpixel labels are computed once and held
//! fixed; an element whose perturbation changes a top-k selection is redrawn (and counted).
//!
//! One addition: the central difference cannot resolve a gradient more finely than the
//! rounding of the loss itself, about `eps_f64 |L| / eps` (`~1e-9` for a loss of 4), so an
//! element also passes when `|a - n|` is below [`NOISE_ULPS`] times that floor. Without
//! it, parameters deep in the network whose gradient is ~1e-5 fail on rounding alone.

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Graph, ParamStore};
use losses::HeadConfig;
use models::{Ctx, Kind, Network, Preset};
use rand::seq::index::sample;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Multiple of `eps_f64 |L| / eps` below which a difference is rounding noise.
pub const NOISE_ULPS: f64 = 4.0;

/// Settings of a whole-network check.
#[derive(Clone, Debug)]
pub struct NetCheckConfig {
    pub kind: Kind,
    pub preset: Preset,
    pub seed: u64,
    /// Elements sampled per parameter tensor (at least 3).
    pub per_tensor: usize,
    pub height: usize,
    pub width: usize,
    pub maxdisp: usize,
    pub eps: f64,
    /// Scales the backprop gradient of one tensor before comparing: a deliberately wrong
    /// gradient, to show that the check catches it.
    pub corrupt: Option<(String, f64)>,
}

impl NetCheckConfig {
    /// The defaults for a preset: maxdisp 16, 3 elements a tensor, and square images of the
    /// smallest size from 32 up on which no pool degenerates: half of it must be a valid
    /// input, so PSMNet's largest pyramid pool yields 2x2 values (64x64 for the tiny preset).
    pub fn new(kind: Kind, preset: Preset, seed: u64) -> Self {
        let (net, _) = Network::new::<f32>(kind, &preset, 16, seed);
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
            maxdisp: 16,
            eps: 1e-6,
            corrupt: None,
        }
    }
}

/// One parameter tensor's outcome.
#[derive(Clone, Debug)]
pub struct TensorCheck {
    pub name: String,
    pub checked: usize,
    /// Largest relative error `|a - n| / max(|a|, |n|, 1e-6)`.
    pub worst: f64,
    /// Elements outside 1e-5.
    pub misses: usize,
    /// Elements redrawn because their perturbation changed a top-k selection.
    pub redrawn: usize,
    /// Elements whose difference was below the noise floor (passed).
    pub below_floor: usize,
}

/// The whole outcome.
#[derive(Clone, Debug)]
pub struct NetCheckReport {
    pub tensors: Vec<TensorCheck>,
    /// The loss at the base point.
    pub loss: f64,
    /// Absolute differences below this are rounding noise of the central difference.
    pub noise_floor: f64,
}

impl NetCheckReport {
    pub fn checked(&self) -> usize {
        self.tensors.iter().map(|t| t.checked).sum()
    }
    pub fn misses(&self) -> usize {
        self.tensors.iter().map(|t| t.misses).sum()
    }
    pub fn redrawn(&self) -> usize {
        self.tensors.iter().map(|t| t.redrawn).sum()
    }
    pub fn below_floor(&self) -> usize {
        self.tensors.iter().map(|t| t.below_floor).sum()
    }
    pub fn worst(&self) -> f64 {
        self.tensors.iter().map(|t| t.worst).fold(0.0, f64::max)
    }
    /// At most 1% misses, none above 1e-2.
    pub fn passed(&self) -> bool {
        self.misses() as f64 <= 0.01 * self.checked() as f64 && self.worst() <= 1e-2
    }
}

/// The check's fixed data: a random normalised pair, a ground truth with invalid and
/// out-of-range pixels, and (after the first forward) the labels and top-k selections.
struct Problem {
    left: ArrayD<f64>,
    right: ArrayD<f64>,
    dgt: ArrayD<f64>,
    head: HeadConfig,
    labels: Option<ArrayD<i64>>,
    top_k: usize,
}

/// Loss value, and the top-k selections of each stage (empty for soft-argmin networks).
fn evaluate(
    net: &Network,
    store: &mut ParamStore<f64>,
    pb: &Problem,
    graph: &Graph<f64>,
) -> (autograd::Var<f64>, Vec<Vec<u32>>, Option<ArrayD<f64>>, std::collections::HashMap<String, autograd::Var<f64>>) {
    let mut c = Ctx::new(graph, store, true);
    let leaves = c.params.clone();
    let (l, r) = (graph.constant(pb.left.clone()), graph.constant(pb.right.clone()));
    let out = net.forward(&mut c, &l, &r);
    let sel = if net.kind().has_superpixels() {
        out.logits.iter().map(|lg| ops::topk_selection(lg.value(), pb.top_k)).collect()
    } else {
        Vec::new()
    };
    let q = out.q.as_ref().map(|q| q.value().clone());
    let loss = crate::train::step::network_loss(&pb.head, &out, &l, &pb.dgt, pb.labels.as_ref()).total;
    (loss, sel, q, leaves)
}

/// Runs the check; `progress` sees each tensor's result as it is made. The loss and noise
/// floor are in the report.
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
    let head = crate::train::step::default_head(cfg.kind, cfg.maxdisp);
    let mut pb = Problem { left, right, dgt, head, labels: None, top_k: models::head::TOP_K };
    // the base point: backprop gradients, labels and selections
    let g = Graph::new();
    let (loss, base_sel, q, leaves) = evaluate(&net, &mut store, &pb, &g);
    pb.labels = q.map(|q| ops::spixel_labels(&q, pb.head.cell));
    let base_loss = loss.item();
    let noise_floor = NOISE_ULPS * f64::EPSILON * base_loss.abs() / cfg.eps;
    let grads = loss.backward();
    let mut analytic: std::collections::HashMap<String, ArrayD<f64>> =
        leaves.iter().map(|(k, v)| (k.clone(), grads.get_or_zeros(v))).collect();
    if let Some((name, factor)) = &cfg.corrupt {
        let g = analytic.get_mut(name).unwrap_or_else(|| panic!("gradcheck: no parameter '{name}' to corrupt"));
        g.mapv_inplace(|v| v * factor);
    }
    drop((grads, leaves, g));

    let value = |store: &mut ParamStore<f64>, pb: &Problem| {
        let g = Graph::inference();
        let (l, sel, _, _) = evaluate(&net, store, pb, &g);
        (l.item(), sel)
    };
    let mut tensors = Vec::new();
    for name in store.param_names() {
        let n = store.param(&name).len();
        let want = cfg.per_tensor.max(3).min(n);
        let mut pool: Vec<usize> = sample(&mut rng, n, n.min(want * 8)).into_vec();
        let mut t = TensorCheck { name: name.clone(), checked: 0, worst: 0.0, misses: 0, redrawn: 0, below_floor: 0 };
        while t.checked < want {
            let Some(i) = pool.pop() else { break };
            let orig = store.param(&name).as_slice().expect("contiguous")[i];
            store.param_mut(&name).as_slice_mut().expect("contiguous")[i] = orig + cfg.eps;
            let (plus, sel_p) = value(&mut store, &pb);
            store.param_mut(&name).as_slice_mut().expect("contiguous")[i] = orig - cfg.eps;
            let (minus, sel_m) = value(&mut store, &pb);
            store.param_mut(&name).as_slice_mut().expect("contiguous")[i] = orig;
            if sel_p != base_sel || sel_m != base_sel {
                t.redrawn += 1;
                continue;
            }
            let num = (plus - minus) / (2.0 * cfg.eps);
            let a = analytic[&name].as_slice().expect("contiguous")[i];
            let diff = (a - num).abs();
            // below the noise floor the difference says nothing about the gradient
            let rel = if diff <= noise_floor { 0.0 } else { diff / a.abs().max(num.abs()).max(1e-6) };
            t.below_floor += usize::from(diff <= noise_floor);
            t.checked += 1;
            t.worst = t.worst.max(rel);
            if rel > 1e-5 {
                t.misses += 1;
            }
        }
        progress(&t);
        tensors.push(t);
    }
    NetCheckReport { tensors, loss: base_loss, noise_floor }
}
