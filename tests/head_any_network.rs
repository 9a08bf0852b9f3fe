//! The training head attaches to any cost-volume network: a toy network defined here, with
//! two stages of its own weights (0.3, 1.0), carries the head (with SGCE) and trains two
//! steps through the ordinary training step. The head learns nothing of the network but
//! the `CostNet` interface.

use autograd::store::join;
use autograd::{Float, Graph, ParamStore, Var};
use losses::HeadConfig;
use models::init::Init;
use models::layers::{Conv, ConvSpec};
use models::stereo::upsample_logits;
use models::{CostNet, Ctx, Excite, Preset, StereoModel, TrainingHead, WithHead};
use rand_chacha::ChaCha8Rng;
use trainer::data::dataset::Dataset;
use trainer::data::loader::train_batches;
use trainer::data::synthetic::SynthConfig;
use trainer::optim::Adam;
use trainer::step::train_step;

const WEIGHTS: [f64; 2] = [0.3, 1.0];

/// Stride-4 features, a concatenation volume, two 3-D convolutions (the two stages) and a
/// one-channel head on each.
struct Toy {
    maxdisp: usize,
    feat: Conv,
    agg: [Conv; 2],
    heads: [Conv; 2],
}

impl Toy {
    fn new<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, maxdisp: usize) -> Self {
        let conv = |store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, name: &str, s: ConvSpec| {
            Conv::new(store, rng, &join("toy", name), s)
        };
        let i = Init::Official;
        Toy {
            maxdisp,
            feat: conv(store, rng, "feat", ConvSpec::new(2, 3, 4, 5, 4, 2, i).with_bias()),
            agg: [
                conv(store, rng, "agg0", ConvSpec::new(3, 8, 6, 3, 1, 1, i)),
                conv(store, rng, "agg1", ConvSpec::new(3, 6, 6, 3, 1, 1, i)),
            ],
            heads: [
                conv(store, rng, "head0", ConvSpec::new(3, 6, 1, 3, 1, 1, i)),
                conv(store, rng, "head1", ConvSpec::new(3, 6, 1, 3, 1, 1, i)),
            ],
        }
    }
}

impl CostNet for Toy {
    fn maxdisp(&self) -> usize {
        self.maxdisp
    }
    fn stage_weights(&self) -> Vec<f64> {
        WEIGHTS.to_vec()
    }
    fn stage_channels(&self) -> usize {
        6
    }
    fn logits<T: Float>(
        &self,
        c: &mut Ctx<'_, T>,
        left: &Var<T>,
        right: &Var<T>,
        excite: Option<&Excite<'_, T>>,
    ) -> Vec<Var<T>> {
        let (h, w) = (left.shape()[2], left.shape()[3]);
        let (fl, fr) = (self.feat.forward(c, left).relu(), self.feat.forward(c, right).relu());
        let vol = ops::concat_volume(&fl, &fr, self.maxdisp / 4);
        let s0 = self.agg[0].forward(c, &vol).relu();
        let s1 = self.agg[1].forward(c, &s0).relu();
        let which = if c.train { 0..2 } else { 1..2 };
        let stages = [s0, s1];
        which
            .map(|i| {
                let s = excite.map_or_else(|| stages[i].clone(), |e| e(c, i, &stages[i]));
                upsample_logits(&self.heads[i].forward(c, &s), self.maxdisp, h, w)
            })
            .collect()
    }
}

#[test]
fn the_head_trains_on_a_network_it_does_not_know() {
    let (h, w, maxdisp) = (32, 64, 16);
    let mut store = ParamStore::<f32>::new();
    let mut rng = models::init::rng(3);
    let toy = Toy::new(&mut store, &mut rng, maxdisp);
    let head = TrainingHead::new(&mut store, &mut rng, &Preset::TINY, &toy, true);
    let model = WithHead { net: toy, head };
    // one confidence and one attention head per stage of the toy, no more
    let names = store.param_names();
    for prefix in ["conf.0.", "conf.1.", "attention.0.", "attention.1.", "branch.spixel.", "branch.smooth."] {
        assert!(names.iter().any(|n| n.starts_with(prefix)), "no {prefix}* parameter");
    }
    assert!(!names.iter().any(|n| n.starts_with("conf.2.") || n.starts_with("attention.2.")));

    // the outputs carry the toy's stages and weights, and the loss uses them
    let ds = Dataset::synthetic(SynthConfig::new(h, w, maxdisp), 4, 11);
    let batches: Vec<_> = train_batches(ds, 2, (h, w), (0, 0), 0).map(|b| b.unwrap()).collect();
    // the same network in f64 (the model holds no tensors: a second store of the same seed)
    let g = Graph::<f64>::new();
    let mut store64 = ParamStore::<f64>::new();
    let mut rng64 = models::init::rng(3);
    let toy64 = Toy::new(&mut store64, &mut rng64, maxdisp);
    let _ = TrainingHead::new(&mut store64, &mut rng64, &Preset::TINY, &toy64, true);
    {
        let b = &batches[0];
        let (l, r) = (g.constant(b.left.mapv(f64::from).into_dyn()), g.constant(b.right.mapv(f64::from).into_dyn()));
        let dgt = b.disp.mapv(f64::from).into_dyn();
        let mut c = Ctx::new(&g, &mut store64, true);
        let out = model.forward(&mut c, &l, &r);
        assert_eq!(out.weights, WEIGHTS);
        assert_eq!((out.disp.len(), out.prob.len(), out.conf.len()), (2, 2, 2));
        let parts = losses::total_loss(&HeadConfig::scve(maxdisp), &out, None, &l, &dgt);
        let mask = losses::valid_mask(&dgt, maxdisp);
        let d = g.constant(&dgt * &mask);
        let by_hand: f64 =
            out.disp.iter().zip(WEIGHTS).map(|(p, wt)| wt * losses::smooth_l1(p, &d, &mask).item()).sum();
        // regression uses the toy's weights
        approx::assert_relative_eq!(parts.get("regression").unwrap().item(), by_hand, max_relative = 1e-12);
        assert!(parts.get("ce").unwrap().item() > 0.0 && parts.get("recon").unwrap().item() > 0.0);
    }

    // two ordinary training steps
    let before = store.clone();
    let mut opt = Adam::new(1e-3);
    for b in &batches {
        let stats = train_step(&model, &mut store, &mut opt, &HeadConfig::scve(maxdisp), b).expect("a finite step");
        let ce = stats.terms.iter().find(|(n, _)| *n == "ce").unwrap().1;
        assert!(stats.loss.is_finite() && ce > 0.0, "{stats:?}");
    }
    for name in ["toy.feat.weight", "toy.head0.weight", "conf.1.conf_net.2.weight", "attention.0.feat_att.1.weight"] {
        assert_ne!(before.param(name), store.param(name), "{name} did not train");
    }
}
