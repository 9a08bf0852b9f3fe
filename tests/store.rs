//! The parameter store and safetensors I/O: round trips, strict and partial loading,
//! and errors that name the key at fault.

mod common;

use std::collections::BTreeMap;

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{LoadMode, ParamStore, TensorData, TensorFile};
use common::rand_arr;

fn model() -> ParamStore<f64> {
    let mut s = ParamStore::new();
    s.add_param("feature_extraction.firstconv.0.0.weight", rand_arr(1, &[4, 3, 3, 3]));
    s.add_buffer("feature_extraction.firstconv.0.1.running_mean", rand_arr(2, &[4]));
    s.add_int_buffer("feature_extraction.firstconv.0.1.num_batches_tracked", ArrayD::from_elem(IxDyn(&[]), 7));
    s
}

fn tmp(name: &str) -> std::path::PathBuf {
    // one folder per file: tests run in parallel and the round trip looks for leftovers
    let d = std::env::temp_dir().join(format!("scve-store-test-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
fn round_trip_keeps_values_kinds_and_metadata() {
    let s = model();
    let path = tmp("rt.safetensors");
    let meta = BTreeMap::from([("model".to_string(), "scve".to_string())]);
    s.save(&path, meta.clone()).unwrap();
    let mut t = model();
    t.param_mut("feature_extraction.firstconv.0.0.weight").fill(0.0);
    let (report, got_meta) = t.load(&path, LoadMode::Strict).unwrap();
    assert!(report.is_exact(), "{report}");
    assert_eq!(got_meta, meta);
    assert_eq!(t.param("feature_extraction.firstconv.0.0.weight"), s.param("feature_extraction.firstconv.0.0.weight"));
    let file = TensorFile::read(&path).unwrap();
    assert!(matches!(file.tensors["feature_extraction.firstconv.0.1.num_batches_tracked"], TensorData::I64(_)));
    assert!(matches!(file.tensors["feature_extraction.firstconv.0.0.weight"], TensorData::F64(_)));
    // no temporary file is left beside the target
    let leftovers: Vec<_> = std::fs::read_dir(path.parent().unwrap())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty());
}

#[test]
fn f32_file_loads_into_f64_store() {
    let mut f = TensorFile::default();
    for (k, t) in model().to_tensors("") {
        let t = match t {
            TensorData::F64(a) => TensorData::F32(a.mapv(|v| v as f32)),
            other => other,
        };
        f.tensors.insert(k, t);
    }
    let path = tmp("f32.safetensors");
    f.write(&path).unwrap();
    let mut s = model();
    s.load(&path, LoadMode::Strict).unwrap();
    let w = s.param("feature_extraction.firstconv.0.0.weight");
    let want = model().param("feature_extraction.firstconv.0.0.weight").mapv(|v| v as f32 as f64);
    assert_eq!(w, &want);
}

#[test]
fn strict_load_names_missing_unexpected_and_misshaped_keys() {
    let mut f = TensorFile::default();
    f.tensors.insert("feature_extraction.firstconv.0.0.weight".into(), TensorData::F64(rand_arr(1, &[4, 3, 5, 5])));
    f.tensors.insert("extra.weight".into(), TensorData::F64(rand_arr(1, &[2])));
    let path = tmp("bad.safetensors");
    f.write(&path).unwrap();
    let mut s = model();
    let before = s.param("feature_extraction.firstconv.0.0.weight").clone();
    let err = s.load(&path, LoadMode::Strict).unwrap_err().to_string();
    assert!(err.contains("bad.safetensors"), "{err}");
    assert!(err.contains("missing: feature_extraction.firstconv.0.1.num_batches_tracked"), "{err}");
    assert!(err.contains("unexpected: extra.weight"), "{err}");
    assert!(
        err.contains("feature_extraction.firstconv.0.0.weight (model float [4, 3, 3, 3], file F64 [4, 3, 5, 5])"),
        "{err}"
    );
    assert_eq!(s.param("feature_extraction.firstconv.0.0.weight"), &before, "a failed strict load changes nothing");

    let (report, _) = s.load(&path, LoadMode::Partial).unwrap();
    assert_eq!(report.loaded.len(), 0);
    assert_eq!(report.missing.len(), 2);
    assert_eq!(report.unexpected, vec!["extra.weight".to_string()]);
    assert_eq!(report.mismatched.len(), 1);
}

#[test]
fn partial_load_loads_the_matching_keys() {
    let src = model();
    let mut f = TensorFile::default();
    let w = src.param("feature_extraction.firstconv.0.0.weight").clone();
    f.tensors.insert("feature_extraction.firstconv.0.0.weight".into(), TensorData::F64(w.clone()));
    let path = tmp("partial.safetensors");
    f.write(&path).unwrap();
    let mut s = ParamStore::<f64>::new();
    s.add_param("feature_extraction.firstconv.0.0.weight", ArrayD::zeros(IxDyn(&[4, 3, 3, 3])));
    s.add_param("fresh.weight", ArrayD::zeros(IxDyn(&[2])));
    let (report, _) = s.load(&path, LoadMode::Partial).unwrap();
    assert_eq!(report.missing, vec!["fresh.weight".to_string()]);
    assert_eq!(s.param("feature_extraction.firstconv.0.0.weight"), &w);
}

#[test]
fn unreadable_files_name_the_file() {
    let path = tmp("garbage.safetensors");
    std::fs::write(&path, b"not a safetensors file at all").unwrap();
    let err = TensorFile::read(&path).unwrap_err().to_string();
    assert!(err.contains("garbage.safetensors") && err.contains("not a valid safetensors"), "{err}");
    let err = TensorFile::read(tmp("absent.safetensors")).unwrap_err().to_string();
    assert!(err.contains("absent.safetensors"), "{err}");
}

#[test]
fn parity_weights_file_reads_with_i64_buffers() {
    let Some(path) = common::shared_file("parity/spixelnet.safetensors") else { return };
    let f = TensorFile::read(path).unwrap();
    assert!(f.tensors.values().any(|t| matches!(t, TensorData::I64(_))));
    assert!(f.tensors.values().any(|t| matches!(t, TensorData::F32(_))));
}
