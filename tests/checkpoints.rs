//! Checkpoints: the published PyTorch files (zip and legacy torch.save formats) convert to
//! exactly the reference tensors; bad files get clear errors; our checkpoints round-trip
//! with optimiser state and metadata; a GwcNet-GC checkpoint fine-tunes into SCVE only
//! with fresh keys allowed, and the fresh keys are listed.

mod common;

use std::path::PathBuf;

use autograd::{TensorData, TensorFile};
use models::{Kind, Network, Preset};
use trainer::checkpoint::{convert, load_weights, save, Meta};
use trainer::optim::{Adam, Optimizer};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("scve-ckpt-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
fn published_checkpoints_convert_to_the_reference_tensors() {
    let Some(list) = common::shared_file("parity/checkpoints.json") else { return };
    let spec: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&list).unwrap()).unwrap();
    let dir = list.parent().unwrap();
    for c in spec["checkpoints"].as_array().unwrap() {
        let src = dir.join(c["file"].as_str().unwrap());
        let out = tmp(&format!("{}.safetensors", c["file"].as_str().unwrap()));
        let done = convert(&src, &out, Kind::SpixelNet, 0, c["state_key"].as_str()).unwrap();
        assert_eq!(done.format, c["format"].as_str().unwrap());
        assert_eq!(done.stripped_prefix, !c["prefix"].as_str().unwrap().is_empty());
        let got = TensorFile::read(&out).unwrap();
        let want = TensorFile::read(dir.join(c["equals"].as_str().unwrap())).unwrap();
        assert_eq!(got.tensors.len(), want.tensors.len());
        for (k, w) in &want.tensors {
            assert_eq!(got.tensors.get(k), Some(w), "{k} differs after converting {}", src.display());
        }
        assert_eq!(got.metadata.get("model").map(String::as_str), Some("spixelnet"));
    }
}

#[test]
fn truncated_and_foreign_files_get_clear_errors() {
    let Some(src) = common::shared_file("parity/SpixelNet_bsd_ckpt.tar") else { return };
    let bytes = std::fs::read(&src).unwrap();
    let cut = tmp("cut.tar");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = convert(&cut, &tmp("cut.out"), Kind::SpixelNet, 0, None).err().unwrap();
    assert!(e.contains("cut.tar") && e.contains("truncated"), "{e}");
    let zip = common::shared_file("parity/checkpoint_000015.ckpt").unwrap();
    let zbytes = std::fs::read(zip).unwrap();
    let zcut = tmp("cut.ckpt");
    std::fs::write(&zcut, &zbytes[..zbytes.len() / 3]).unwrap();
    let e = convert(&zcut, &tmp("zcut.out"), Kind::SpixelNet, 0, None).err().unwrap();
    assert!(e.contains("cut.ckpt"), "{e}");
    let foreign = tmp("notes.txt");
    std::fs::write(&foreign, b"just some text, not a checkpoint").unwrap();
    let e = convert(&foreign, &tmp("f.out"), Kind::SpixelNet, 0, None).err().unwrap();
    assert!(e.contains("notes.txt") && e.contains("not a PyTorch checkpoint"), "{e}");
    // a real checkpoint of another network: the key mismatch is named
    let e = convert(&src, &tmp("wrong.out"), Kind::GwcNetGc, 48, None).err().unwrap();
    assert!(e.contains("do not match gwcnet-gc") && e.contains("missing"), "{e}");
}

#[test]
fn our_checkpoint_round_trips_with_optimizer_state_and_metadata() {
    let (_, mut store) = Network::new::<f32>(Kind::Scve, &Preset::TINY, 32, 3);
    let mut opt = Adam::new(1e-3);
    let grads = store.param_names().into_iter().map(|n| {
        let g = store.param(&n).mapv(|v| v * 0.5 + 0.1);
        (n, g)
    });
    let grads = grads.collect();
    opt.update(&mut store, &grads);
    let meta = Meta {
        model: Kind::Scve,
        preset: "tiny".into(),
        maxdisp: 32,
        epoch: 2,
        step: 17,
        config: "{\"lr\":0.001}".into(),
        act: None,
    };
    let path = tmp("run.safetensors");
    save(&path, &store, Some(&opt as &dyn Optimizer<f32>), &meta).unwrap();
    let file = TensorFile::read(&path).unwrap();
    assert_eq!(Meta::from_map(&file.metadata).unwrap(), Some(meta));
    assert!(file.tensors.keys().any(|k| k.starts_with("optimizer.exp_avg.")));
    let (_, mut fresh) = Network::new::<f32>(Kind::Scve, &Preset::TINY, 32, 9);
    load_weights(&mut fresh, &path, false).unwrap();
    for n in store.param_names() {
        assert_eq!(fresh.param(&n), store.param(&n));
    }
    let mut opt2 = Adam::<f32>::new(1e-3);
    opt2.load_tensors(&file.tensors).unwrap();
    assert_eq!(opt2.step, 1);
    assert_eq!(opt2.to_tensors(), opt.to_tensors());
}

#[test]
fn gwcnet_gc_weights_fine_tune_into_scve_only_with_fresh_keys_allowed() {
    let Some(path) = common::shared_file("parity/gwcnet-gc.safetensors") else { return };
    let (_, mut store) = Network::new::<f32>(Kind::Scve, &Preset::OFFICIAL, 48, 0);
    let strict = load_weights(&mut store, &path, false).err().unwrap();
    assert!(strict.contains("missing"), "{strict}");
    let report = load_weights(&mut store, &path, true).unwrap();
    assert_eq!(report.loaded.len(), 533);
    assert!(report
        .missing
        .iter()
        .all(|k| k.starts_with("branch.") || k.starts_with("attention.") || k.starts_with("conf.")));
    assert!(report.missing.iter().any(|k| k.starts_with("attention.")));
    let want = TensorFile::read(&path).unwrap();
    let TensorData::F32(w) = &want.tensors["dres0.0.0.weight"] else { panic!("F32 weights") };
    assert_eq!(store.param("dres0.0.0.weight"), w);
}

/// A checkpoint as the published PSMNet code saved it (PyTorch 0.4: legacy format,
/// `{'epoch', 'state_dict', 'train_loss'}`, DataParallel's `module.` keys, no
/// `num_batches_tracked`), here of the tiny preset: it converts, the missing counts become 0,
/// and every tensor equals the source weights.
#[test]
fn published_psmnet_checkpoints_convert_with_zero_batch_counts() {
    let fixtures = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let out = tmp("psmnet_tiny.safetensors");
    let done = convert(&fixtures.join("psmnet_tiny_legacy.tar"), &out, Kind::PsmNet, 16, None).unwrap();
    assert_eq!((done.format, done.stripped_prefix, done.preset.name), ("legacy", true, "tiny"));
    let got = TensorFile::read(&out).unwrap();
    let want = TensorFile::read(fixtures.join("psmnet_tiny.safetensors")).unwrap();
    let counts = want.tensors.keys().filter(|k| k.ends_with("num_batches_tracked")).count();
    assert_eq!(done.filled_batch_counts, counts);
    assert!(counts > 40);
    assert_eq!(got.tensors, want.tensors);
    let (net, _, meta) = trainer::checkpoint::load_network(&out, None, None).unwrap();
    assert_eq!((net.kind(), meta.maxdisp, meta.preset.as_str()), (Kind::PsmNet, 16, "tiny"));
}

/// The Table 3 networks' checkpoints as their published training scripts save them
/// (GwcNet's layout: zip format, `{'epoch', 'model', 'optimizer'}`, DataParallel's
/// `module.` keys), of the tiny presets (`tools/table3_checkpoints.py`): each converts to
/// exactly its weights, is read directly as well (`--loadckpt`, `eval --loadckpt`), and as
/// the other network, or with a maxdisp PCW-Net cannot take, fails naming the mismatch.
#[test]
fn published_msnet2d_and_pcwnet_checkpoints_convert_and_load_directly() {
    let fixtures = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    for (name, kind, other) in
        [("msnet2d_tiny", Kind::MsNet2D, Kind::PcwNet), ("pcwnet_tiny", Kind::PcwNet, Kind::MsNet2D)]
    {
        let src = fixtures.join(format!("{name}_zip.ckpt"));
        let out = tmp(&format!("{name}.safetensors"));
        let done = convert(&src, &out, kind, 32, None).unwrap();
        assert_eq!((done.format, done.stripped_prefix, done.preset.name), ("zip", true, "tiny"), "{name}");
        let got = TensorFile::read(&out).unwrap();
        let want = TensorFile::read(fixtures.join(format!("{name}.safetensors"))).unwrap();
        assert_eq!(got.tensors, want.tensors, "{name}");
        let (net, store, meta) = trainer::checkpoint::load_network(&out, None, None).unwrap();
        assert_eq!((net.kind(), meta.maxdisp, meta.preset.as_str()), (kind, 32, "tiny"));
        let (direct, direct_store, _) = trainer::checkpoint::load_network(&src, Some(kind), Some(32)).unwrap();
        assert_eq!(direct.kind(), kind);
        for k in store.param_names() {
            assert_eq!(direct_store.param(&k), store.param(&k), "{name}: {k} read directly");
        }
        let e = convert(&src, &tmp("other.out"), other, 32, None).err().unwrap();
        assert!(e.contains(&format!("do not match {other}")) && e.contains(name), "{e}");
        assert!(!tmp("other.out").exists(), "nothing is written on a failed conversion");
    }
    let src = fixtures.join("pcwnet_tiny_zip.ckpt");
    let e = trainer::checkpoint::load_network(&src, Some(Kind::PcwNet), Some(48)).err().unwrap();
    assert!(e.contains("pcwnet_tiny_zip.ckpt") && e.contains("maxdisp 48") && e.contains("multiple of 32"), "{e}");
    let e = convert(&src, &tmp("pcw48.out"), Kind::PcwNet, 48, None).err().unwrap();
    assert!(e.contains("maxdisp 48") && e.contains("multiple of 32"), "{e}");
}

/// A checkpoint holding a NaN or an infinity does not load; the error names the tensor.
#[test]
fn non_finite_weights_fail_naming_the_tensor() {
    let (_, store) = Network::new::<f32>(Kind::GwcNetGc, &Preset::TINY, 16, 0);
    let meta = Meta {
        model: Kind::GwcNetGc,
        preset: "tiny".into(),
        maxdisp: 16,
        epoch: 1,
        step: 1,
        config: String::new(),
        act: None,
    };
    let path = tmp("nan.safetensors");
    let mut store = store;
    store.param_mut("classif3.2.weight").as_slice_mut().unwrap()[2] = f32::INFINITY;
    save(&path, &store, None, &meta).unwrap();
    let e = trainer::checkpoint::load_network(&path, None, None).err().expect("must fail");
    assert!(e.contains("nan.safetensors") && e.contains("classif3.2.weight") && e.contains("non-finite"), "{e}");
    let (_, mut fresh) = Network::new::<f32>(Kind::GwcNetGc, &Preset::TINY, 16, 0);
    let e = load_weights(&mut fresh, &path, false).err().expect("must fail");
    assert!(e.contains("classif3.2.weight"), "{e}");
}

/// A safetensors file is told from PyTorch's formats by its header, whatever the low
/// bytes of its header length are: a length ending in 0x80 (a pickle's first byte) or
/// 0x4b50 ("PK", a zip's) still reads as safetensors.
#[test]
fn safetensors_with_a_pickle_or_zip_like_header_length_reads() {
    for low in [0x80u64, 0x4b50] {
        let json = r#"{"w":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}}"#;
        // header lengths may be padded with spaces
        let mut n = json.len() as u64;
        while n % if low > 0xff { 0x10000 } else { 0x100 } != low {
            n += 1;
        }
        let mut bytes = n.to_le_bytes().to_vec();
        bytes.extend_from_slice(json.as_bytes());
        bytes.resize(8 + n as usize, b' ');
        bytes.extend_from_slice(&1.5f32.to_le_bytes());
        let path = tmp(&format!("low-{low:x}.safetensors"));
        std::fs::write(&path, bytes).unwrap();
        let (tensors, meta) = trainer::checkpoint::read_any(&path).unwrap();
        assert!(meta.is_none() && tensors.contains_key("w"), "header length {n:#x}");
    }
}
