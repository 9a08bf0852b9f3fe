//! The `train` suite: one Adam step of the official networks (batch 1, 128x256, maxdisp
//! 192, the full training loss) and one evaluation forward, in f32.

use losses::HeadConfig;
use models::{Kind, Network, Preset};

use super::{measure, Measurement};
use crate::data::dataset::Dataset;
use crate::data::loader::{eval_batch, train_batches};
use crate::data::synthetic::SynthConfig;
use crate::optim::Adam;
use crate::train::step::{predict, train_step};

const H: usize = 128;
const W: usize = 256;
const MAXDISP: usize = 192;

fn step_workload(name: &str, kind: Kind) -> Option<Measurement> {
    if !super::wanted(name) {
        return None;
    }
    let (net, mut store) = Network::new::<f32>(kind, &Preset::OFFICIAL, MAXDISP, 0);
    let mut opt = Adam::new(1e-3);
    let ds = Dataset::synthetic(SynthConfig::new(H, W, MAXDISP), 1, 5);
    let batch = train_batches(ds, 1, (H, W), 0, 0).next().expect("one batch").expect("synthetic data");
    let head = if kind.has_superpixels() { HeadConfig::scve(MAXDISP) } else { HeadConfig::regression_only(MAXDISP) };
    measure(name, None, || {
        train_step(&net, &mut store, &mut opt, &head, &batch).expect("finite step");
    })
}

pub fn suite() -> Vec<Measurement> {
    let infer = || {
        if !super::wanted("infer_gwcnet_gc") {
            return None;
        }
        let (net, mut store) = Network::new::<f32>(Kind::GwcNetGc, &Preset::OFFICIAL, MAXDISP, 0);
        let ds = Dataset::synthetic(SynthConfig::new(H, W, MAXDISP), 1, 5);
        let batch = eval_batch(&ds, 0).expect("synthetic data");
        measure("infer_gwcnet_gc", None, || {
            std::hint::black_box(predict(&net, &mut store, &batch));
        })
    };
    [step_workload("train_step_gwcnet_gc", Kind::GwcNetGc), step_workload("train_step_scve", Kind::Scve), infer()]
        .into_iter()
        .flatten()
        .collect()
}
