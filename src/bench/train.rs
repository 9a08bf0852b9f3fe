//! The `train` suite: one Adam step of the official networks (batch 1, 128x256, maxdisp
//! 192, the full training loss) and their evaluation forwards to the disparity map, in f32; and one step of the
//! main job (`scve train` with its defaults: SCVE small, batch 4, 64x128, maxdisp 64).
//! The `psmnet` suite: the same for official PSMNet-TH at 256x512 (its pyramid pooling
//! needs a 1/4 map of at least 64x64, and batch norm two values behind the 64x64 pool).
//! The `table3` suite: MobileStereoNet-2D-TH and PCW-Net-TH at 128x256.

use models::{Kind, Network, Preset};

use super::{measure, Measurement};
use trainer::data::dataset::Dataset;
use trainer::data::loader::{eval_batch, train_batches};
use trainer::data::synthetic::SynthConfig;
use trainer::optim::Adam;
use trainer::step::{predict, train_step};

const H: usize = 128;
const W: usize = 256;
const MAXDISP: usize = 192;

/// One Adam step of `kind` at `preset`, on a batch of `batch` synthetic crops of `h x w`.
fn step_workload(
    name: &str,
    kind: Kind,
    preset: &Preset,
    batch: usize,
    (h, w): (usize, usize),
    maxdisp: usize,
) -> Option<Measurement> {
    if !super::wanted(name) {
        return None;
    }
    let (net, mut store) = Network::new::<f32>(kind, preset, maxdisp, 0);
    let mut opt = Adam::new(1e-3);
    let ds = Dataset::synthetic(SynthConfig::new(h, w, maxdisp), batch, 5);
    let batch = train_batches(ds, batch, (h, w), (0, 0), 0).next().expect("one batch").expect("synthetic data");
    let head = trainer::step::default_head(kind, maxdisp);
    measure(name, None, || {
        train_step(&net, &mut store, &mut opt, &head, &batch).expect("finite step");
    })
}

/// One evaluation forward (to the disparity map) of `kind` at the official preset.
fn infer_workload(name: &str, kind: Kind, (h, w): (usize, usize), maxdisp: usize) -> Option<Measurement> {
    if !super::wanted(name) {
        return None;
    }
    let (net, mut store) = Network::new::<f32>(kind, &Preset::OFFICIAL, maxdisp, 0);
    let ds = Dataset::synthetic(SynthConfig::new(h, w, maxdisp), 1, 5);
    let batch = eval_batch(&ds, 0, net.pad_rule()).expect("synthetic data");
    measure(name, None, || {
        std::hint::black_box(predict(&net, &mut store, &batch));
    })
}

pub fn suite() -> Vec<Measurement> {
    let official = |name, kind| step_workload(name, kind, &Preset::OFFICIAL, 1, (H, W), MAXDISP);
    [
        official("train_step_gwcnet_gc", Kind::GwcNetGc),
        official("train_step_scve", Kind::Scve),
        infer_workload("infer_gwcnet_gc", Kind::GwcNetGc, (H, W), MAXDISP),
        infer_workload("infer_scve", Kind::Scve, (H, W), MAXDISP),
        step_workload("train_step_main_job", Kind::Scve, &Preset::SMALL, 4, (64, 128), 64),
    ]
    .into_iter()
    .flatten()
    .collect()
}

/// PSMNet-TH, official, maxdisp 192, 256x512, batch 1.
pub fn psmnet_suite() -> Vec<Measurement> {
    let size = (256, 512);
    [
        step_workload("train_step_psmnet_th", Kind::PsmNetTh, &Preset::OFFICIAL, 1, size, MAXDISP),
        infer_workload("infer_psmnet_th", Kind::PsmNetTh, size, MAXDISP),
    ]
    .into_iter()
    .flatten()
    .collect()
}

/// The other networks of the paper's Table 3 with the training head: official, maxdisp 192,
/// 128x256, batch 1 (`torch_bench.py table3`'s workloads).
pub fn table3_suite() -> Vec<Measurement> {
    let official = |name, kind| step_workload(name, kind, &Preset::OFFICIAL, 1, (H, W), MAXDISP);
    [
        official("train_step_msnet2d_th", Kind::MsNet2DTh),
        infer_workload("infer_msnet2d_th", Kind::MsNet2DTh, (H, W), MAXDISP),
        official("train_step_pcwnet_th", Kind::PcwNetTh),
        infer_workload("infer_pcwnet_th", Kind::PcwNetTh, (H, W), MAXDISP),
    ]
    .into_iter()
    .flatten()
    .collect()
}
