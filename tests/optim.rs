//! The optimisers behind `trainer::optim::Optimizer`: SGD against its closed form (with and
//! without momentum), Adam against its recurrence, state round trips, each refusing the
//! other's state, the names `--optimizer` takes, and a whole SGD run that resumes bit for bit.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{ParamStore, TensorFile};
use trainer::config::{TrainConfig, TrainOptions};
use trainer::optim::{Adam, Choice, Optimizer, Sgd};

fn store(p: &[f64]) -> ParamStore<f64> {
    let mut s = ParamStore::new();
    s.add_param("w", ArrayD::from_shape_vec(IxDyn(&[p.len()]), p.to_vec()).unwrap());
    s.add_param("untouched", ArrayD::from_elem(IxDyn(&[2]), 7.0));
    s
}

fn grads(g: &[f64]) -> HashMap<String, ArrayD<f64>> {
    HashMap::from([("w".to_string(), ArrayD::from_shape_vec(IxDyn(&[g.len()]), g.to_vec()).unwrap())])
}

/// The gradients of the steps below: they change sign and size so that a wrong buffer shows.
const G: [[f64; 2]; 4] = [[1.0, -2.0], [0.5, 3.0], [-1.5, 0.25], [2.0, -1.0]];

#[test]
fn sgd_with_momentum_follows_its_closed_form() {
    for mu in [0.0, 0.9, 0.5] {
        let (lr, p0) = (0.1, [1.0, -1.0]);
        let mut s = store(&p0);
        let mut opt = Sgd::<f64>::new(lr, mu);
        for g in &G {
            opt.update(&mut s, &grads(g));
        }
        // b_t = sum_{k<=t} mu^(t-k) g_k; p_T = p_0 - lr sum_t b_t
        for i in 0..2 {
            let mut p = p0[i];
            for t in 0..G.len() {
                let b: f64 = (0..=t).map(|k| mu.powi((t - k) as i32) * G[k][i]).sum();
                p -= lr * b;
            }
            let got = s.param("w")[i];
            assert!((got - p).abs() < 1e-12, "mu {mu}, element {i}: {got} against {p}");
        }
        assert_eq!(s.param("untouched").as_slice().unwrap(), &[7.0, 7.0], "no gradient, no update");
        assert_eq!(opt.step, 4);
        // plain SGD keeps no buffers; momentum keeps one per updated parameter
        let bufs = opt.to_tensors().keys().filter(|k| k.starts_with("optimizer.momentum_buffer.")).count();
        assert_eq!(bufs, if mu == 0.0 { 0 } else { 1 }, "mu {mu}");
    }
}

#[test]
fn adam_follows_its_recurrence() {
    let (lr, p0) = (0.01, [0.3, -0.7]);
    let mut s = store(&p0);
    let mut opt = Adam::<f64>::new(lr);
    for g in &G {
        opt.update(&mut s, &grads(g));
    }
    for i in 0..2 {
        let (mut p, mut m, mut v) = (p0[i], 0.0, 0.0);
        for (t, g) in G.iter().enumerate() {
            let t = (t + 1) as i32;
            m = 0.9 * m + 0.1 * g[i];
            v = 0.999 * v + 0.001 * g[i] * g[i];
            let (mh, vh) = (m / (1.0 - 0.9f64.powi(t)), v / (1.0 - 0.999f64.powi(t)));
            p -= lr * mh / (vh.sqrt() + 1e-8);
        }
        let got = s.param("w")[i];
        assert!((got - p).abs() < 1e-12, "element {i}: {got} against {p}");
    }
}

/// Two steps, a save and a load into a fresh optimiser, two more steps: the same parameters
/// as four steps in one go, bit for bit.
fn round_trip(make: impl Fn() -> Box<dyn Optimizer<f64>>) {
    let mut whole = store(&[1.0, 2.0]);
    let mut a = make();
    for g in &G {
        a.update(&mut whole, &grads(g));
    }
    let mut split = store(&[1.0, 2.0]);
    let mut b = make();
    for g in &G[..2] {
        b.update(&mut split, &grads(g));
    }
    let mut c = make();
    c.load_tensors(&b.to_tensors()).unwrap();
    for g in &G[2..] {
        c.update(&mut split, &grads(g));
    }
    assert_eq!(whole.param("w"), split.param("w"));
    assert_eq!(a.to_tensors(), c.to_tensors());
}

#[test]
fn state_round_trips_and_each_refuses_the_others() {
    round_trip(|| Box::new(Sgd::new(0.1, 0.9)));
    round_trip(|| Box::new(Adam::new(0.1)));
    let mut s = store(&[1.0, 2.0]);
    let (mut adam, mut sgd) = (Adam::<f64>::new(0.1), Sgd::<f64>::new(0.1, 0.9));
    adam.update(&mut s, &grads(&G[0]));
    sgd.update(&mut s, &grads(&G[0]));
    let err = Sgd::<f64>::new(0.1, 0.9).load_tensors(&adam.to_tensors()).unwrap_err();
    assert!(err.contains("Adam"), "{err}");
    let err = Adam::<f64>::new(0.1).load_tensors(&sgd.to_tensors()).unwrap_err();
    assert!(err.contains("SGD"), "{err}");
    let err = Adam::<f64>::new(0.1).load_tensors(&Default::default()).unwrap_err();
    assert!(err.contains("optimizer.step"), "{err}");
}

#[test]
fn optimizer_names_parse_with_clear_errors() {
    assert_eq!(Choice::parse("adam", None), Ok(Choice::Adam));
    assert_eq!(Choice::parse("sgd", None), Ok(Choice::Sgd { momentum: 0.9 }));
    assert_eq!(Choice::parse("sgd", Some(0.0)), Ok(Choice::Sgd { momentum: 0.0 }));
    let err = Choice::parse("rmsprop", None).unwrap_err();
    assert!(err.contains("--optimizer") && err.contains("rmsprop") && err.contains("sgd"), "{err}");
    let err = Choice::parse("adam", Some(0.9)).unwrap_err();
    assert!(err.contains("--momentum"), "{err}");
    let err = Choice::parse("sgd", Some(1.0)).unwrap_err();
    assert!(err.contains("--momentum") && err.contains('1'), "{err}");
    // through the options, as the command line and config.toml reach it
    let o = TrainOptions { optimizer: Some("adam".into()), momentum: Some(0.5), ..TrainOptions::default() };
    assert!(TrainConfig::resolve(o).err().unwrap().contains("--momentum"));
}

fn opts(out: &Path, epochs: usize) -> TrainOptions {
    TrainOptions {
        preset: Some("tiny".into()),
        maxdisp: Some(16),
        crop: Some("32x64".into()),
        synthetic_train: Some(4),
        synthetic_test: Some(2),
        batch_size: Some(2),
        epochs: Some(epochs),
        lr: Some(0.01),
        optimizer: Some("sgd".into()),
        momentum: Some(0.8),
        out: Some(out.to_path_buf()),
        ..TrainOptions::default()
    }
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("scve-optim-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn an_sgd_run_resumes_bit_for_bit_and_its_checkpoint_says_sgd() {
    let (a, b) = (dir("a"), dir("b"));
    use trainer::run::run;
    run(&TrainConfig::resolve(opts(&a, 2)).unwrap(), false, |_| Ok(())).unwrap();
    run(&TrainConfig::resolve(opts(&b, 1)).unwrap(), false, |_| Ok(())).unwrap();
    run(&TrainConfig::resolve(opts(&b, 2)).unwrap(), true, |_| Ok(())).unwrap();
    let fa = TensorFile::read(a.join("checkpoint_000002.safetensors")).unwrap();
    let fb = TensorFile::read(b.join("checkpoint_000002.safetensors")).unwrap();
    assert_eq!(fa.tensors, fb.tensors, "an SGD run resumed differs from one run");
    assert!(fa.tensors.keys().any(|k| k.starts_with("optimizer.momentum_buffer.")));
    assert!(!fa.tensors.keys().any(|k| k.starts_with("optimizer.exp_avg")));
    let config = &fa.metadata["config"];
    assert!(config.contains("\"optimizer\":\"sgd\"") && config.contains("\"momentum\":0.8"), "{config}");
    // resuming an SGD run as Adam is refused, naming what is wrong
    let mut o = opts(&b, 3);
    o.optimizer = None;
    o.momentum = None;
    let err = run(&TrainConfig::resolve(o).unwrap(), true, |_| Ok(())).err().expect("must refuse");
    assert!(err.contains("optimizer"), "{err}");
}
