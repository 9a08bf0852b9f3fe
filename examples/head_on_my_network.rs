//! The superpixel training head on a network defined here: a small cost-volume network
//! implements `models::CostNet` (its cost logits per stage, its own stage weights, an
//! optional excitation of each stage), gets the head with SGCE, and trains a few steps on
//! synthetic pairs through the ordinary training step, printing each loss term.
//!
//! ```text
//! cargo run --release --example head_on_my_network
//! ```

use scve::autograd::store::join;
use scve::autograd::{Float, ParamStore, Var};
use scve::losses::HeadConfig;
use scve::models::init::{rng, Init};
use scve::models::layers::{Conv, ConvSpec};
use scve::models::stereo::upsample_logits;
use scve::models::{CostNet, Ctx, Excite, Preset, TrainingHead, WithHead};
use scve::trainer::data::dataset::Dataset;
use scve::trainer::data::loader::train_batches;
use scve::trainer::data::synthetic::SynthConfig;
use scve::trainer::optim::Adam;
use scve::trainer::step::train_step;

/// Stride-4 features shared by both views, a concatenation volume over maxdisp/4
/// disparities, two 3-D convolutions (the two stages) and a one-channel classifier on each.
struct MyNet {
    maxdisp: usize,
    features: Conv,
    stages: [Conv; 2],
    classifiers: [Conv; 2],
}

impl MyNet {
    fn new<T: Float>(store: &mut ParamStore<T>, rng: &mut rand_chacha::ChaCha8Rng, maxdisp: usize) -> Self {
        let mut conv = |name: &str, spec: ConvSpec| Conv::new(store, rng, &join("mynet", name), spec);
        let i = Init::Official;
        MyNet {
            maxdisp,
            features: conv("features", ConvSpec::new(2, 3, 8, 5, 4, 2, i).with_bias()),
            stages: [
                conv("stage0", ConvSpec::new(3, 16, 8, 3, 1, 1, i)),
                conv("stage1", ConvSpec::new(3, 8, 8, 3, 1, 1, i)),
            ],
            classifiers: [
                conv("classif0", ConvSpec::new(3, 8, 1, 3, 1, 1, i)),
                conv("classif1", ConvSpec::new(3, 8, 1, 3, 1, 1, i)),
            ],
        }
    }
}

impl CostNet for MyNet {
    fn maxdisp(&self) -> usize {
        self.maxdisp
    }

    /// The coarse stage weighs 0.5 in the loss, the fine one 1.
    fn stage_weights(&self) -> Vec<f64> {
        vec![0.5, 1.0]
    }

    /// Channels of each stage's volume, which SGCE excites.
    fn stage_channels(&self) -> usize {
        8
    }

    /// Full-resolution cost logits `[B, maxdisp, H, W]`: both stages in train mode, the
    /// last in eval; each stage through `excite` (the head's SGCE) where given.
    fn logits<T: Float>(
        &self,
        c: &mut Ctx<'_, T>,
        left: &Var<T>,
        right: &Var<T>,
        excite: Option<&Excite<'_, T>>,
    ) -> Vec<Var<T>> {
        let (h, w) = (left.shape()[2], left.shape()[3]);
        let (fl, fr) = (self.features.forward(c, left).relu(), self.features.forward(c, right).relu());
        let volume = scve::ops::concat_volume(&fl, &fr, self.maxdisp / 4);
        let s0 = self.stages[0].forward(c, &volume).relu();
        let s1 = self.stages[1].forward(c, &s0).relu();
        let stages = [s0, s1];
        let wanted = if c.train { 0..2 } else { 1..2 };
        wanted
            .map(|i| {
                let s = scve::models::stereo::excited(excite, c, i, &stages[i]);
                upsample_logits(&self.classifiers[i].forward(c, &s), self.maxdisp, h, w)
            })
            .collect()
    }
}

/// Public so that tests/examples.rs can run it.
pub fn main() -> Result<(), String> {
    let (h, w, maxdisp) = (64, 128, 32);
    let mut store = ParamStore::<f32>::new();
    let mut r = rng(1);
    let net = MyNet::new(&mut store, &mut r, maxdisp);
    let own = store.num_parameters();
    // the head knows the network only through CostNet: one confidence and one attention
    // head per stage, the superpixel branch, SGCE (true)
    let head = TrainingHead::new(&mut store, &mut r, &Preset::TINY, &net, true);
    let model = WithHead { net, head };
    println!("{own} parameters of the network, {} of the head", store.num_parameters() - own);
    let data = Dataset::synthetic(SynthConfig::new(h, w, maxdisp), 16, 5);
    // the paper's loss: regression, superpixel cross-entropy, confidence NLL, reconstruction
    let cfg = HeadConfig::scve(maxdisp);
    let mut opt = Adam::new(1e-3);
    for epoch in 0..2 {
        for batch in train_batches(data.clone(), 4, (h, w), (1, 1), epoch) {
            let batch = batch.map_err(|e| e.to_string())?;
            let stats = train_step(&model, &mut store, &mut opt, &cfg, &batch)?;
            let on = |name: &str| cfg.weights.iter().any(|(n, w)| *n == name && *w != 0.0);
            let terms: Vec<String> =
                stats.terms.iter().filter(|(n, _)| on(n)).map(|(n, v)| format!("{n} {v:.3}")).collect();
            println!("epoch {epoch}: loss {:.3} ({})", stats.loss, terms.join(", "));
        }
    }
    Ok(())
}
