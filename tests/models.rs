//! The networks: parameter counts of the official presets (DESIGN.md), strict loading of
//! the reference weights under PyTorch's key names, and every preset running.

mod common;

use autograd::{Graph, LoadMode, TensorFile};
use models::{Ctx, Kind, Network, Preset};

fn count(kind: Kind, maxdisp: usize) -> usize {
    Network::new::<f32>(kind, &Preset::OFFICIAL, maxdisp, 0).1.num_parameters()
}

#[test]
fn official_parameter_counts_match_the_published_networks() {
    assert_eq!(count(Kind::GwcNetGc, 192), 6_909_728);
    assert_eq!(count(Kind::GwcNetG, 192), 6_518_560);
    assert_eq!(count(Kind::SpixelNet, 192), 2_287_956);
    assert_eq!(count(Kind::Scve, 48), 9_309_508);
    assert_eq!(count(Kind::Scve, 192), 9_620_980);
    assert_eq!(count(Kind::GwcNetGcTh, 48), 9_218_564);
    assert_eq!(count(Kind::GwcNetGcTh, 192), 9_530_036);
    assert_eq!(count(Kind::PsmNet, 192), 5_224_768);
    assert_eq!(count(Kind::PsmNetTh, 192), 7_761_988);
    assert_eq!(count(Kind::PsmNetTh, 48), 7_528_384);
}

#[test]
fn reference_weights_load_strictly() {
    for (kind, file, maxdisp) in [
        (Kind::GwcNetGc, "parity/gwcnet-gc.safetensors", 48),
        (Kind::SpixelNet, "parity/spixelnet.safetensors", 48),
        (Kind::Scve, "parity/scve.safetensors", 48),
        (Kind::PsmNet, "parity/psmnet.safetensors", 32),
        (Kind::PsmNetTh, "parity/psmnet-th.safetensors", 32),
    ] {
        let Some(path) = common::shared_file(file) else { return };
        let (_, mut store) = Network::new::<f64>(kind, &Preset::OFFICIAL, maxdisp, 0);
        let file = TensorFile::read(&path).unwrap();
        let report = store.load_tensors(&file.tensors, LoadMode::Strict, &path).unwrap_or_else(|e| panic!("{e}"));
        assert!(report.is_exact());
    }
}

#[test]
fn every_kind_and_small_preset_runs_train_and_eval() {
    for &kind in Kind::ALL {
        for preset in [&Preset::TINY, &Preset::SMALL] {
            let (net, mut store) = Network::new::<f32>(kind, preset, 32, 1);
            // the smallest of these sizes the network takes (PSMNet's pyramid needs more)
            let (h, w) = [(32, 48), (64, 64)]
                .into_iter()
                .find(|&(h, w)| net.check_input(2, h, w, true).is_ok())
                .unwrap_or_else(|| panic!("{kind} {preset}: no test size fits"));
            let stages = if kind == Kind::SpixelNet { 0 } else { net.stage_weights().len() };
            let x = common::rand_arr(1, &[2, 3, h, w]).mapv(|v| v as f32);
            for train in [true, false] {
                let g = Graph::new();
                let mut c = Ctx::new(&g, &mut store, train);
                let l = g.constant(x.clone());
                if kind == Kind::SpixelNet {
                    assert_eq!(net.spixel_q(&mut c, &l).shape(), [2, 9, h, w]);
                    continue;
                }
                let out = net.forward(&mut c, &l, &l);
                assert_eq!(out.disp.len(), if train { stages } else { 1 });
                assert_eq!(out.weights.len(), out.disp.len());
                assert_eq!(out.disp[0].shape(), [2, h, w]);
                assert!(out.disp[0].value().iter().all(|v| v.is_finite()));
            }
        }
    }
}
