//! f32 against f64 for every fused loss, regression and softmax path at realistic sizes
//! (maxdisp 48 and 192, 1.6-2.4 million (pixel, disparity) terms, peaked and flat
//! distributions): each output's and input gradient's error `max |f32 - f64| / max |f64|`
//! stays within 2x of PyTorch's own f32 error on the same inputs (plus the floor of
//! `scve::parity::torch_f32`, a few roundings).
//!
//! PyTorch's errors are measured by `tools/f32_loss_errors.py` into
//! `tests/fixtures/f32_losses.json`, on inputs that this file rebuilds bit for bit (the same
//! SplitMix64 streams and IEEE arithmetic), so that every bound below stands beside the
//! PyTorch error of exactly these inputs.

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Float, Graph, Var};
use scve::parity::torch_f32::{FACTOR, FLOOR};
use serde_json::Value;

/// `n` uniforms in [0, 1): outputs 1..=n of SplitMix64 seeded with `stream`, `(z >> 11) / 2^53`.
fn uniform(stream: u64, n: usize) -> Vec<f64> {
    (1..=n as u64)
        .map(|i| {
            let mut z = stream.wrapping_add(i.wrapping_mul(0x9E37_79B9_7F4A_7C15));
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64
        })
        .collect()
}

/// One family of inputs (`families` of the fixture).
#[derive(Clone, Copy, Debug)]
struct Family {
    maxdisp: usize,
    b: usize,
    h: usize,
    w: usize,
    sharp: f64,
}

/// The case's inputs rounded to f32 (as f64 values), in the script's order and layout.
struct Inputs {
    logits: Vec<f64>,
    dgt: Vec<f64>,
    sigma: Vec<f64>,
    conf: Vec<f64>,
    pred: Vec<f64>,
    gout: Vec<f64>,
}

fn inputs(seed: u64, f: Family) -> Inputs {
    let st = |k: u64| seed.wrapping_mul(1000).wrapping_add(k);
    let (d, n) = (f.maxdisp, f.b * f.h * f.w);
    let plane = f.h * f.w;
    let centre: Vec<f64> = uniform(st(1), n).iter().map(|u| u * (d - 1) as f64).collect();
    let noise = uniform(st(2), n * d);
    let r32 = |v: f64| v as f32 as f64;
    let mut logits = vec![0.0; n * d];
    for bi in 0..f.b {
        for k in 0..d {
            for j in 0..plane {
                let i = (bi * d + k) * plane + j;
                let c = centre[bi * plane + j];
                logits[i] = r32(-f.sharp * (k as f64 - c).abs() + (2.0 * noise[i] - 1.0));
            }
        }
    }
    let invalid = uniform(st(3), n);
    let dgt = centre.iter().zip(&invalid).map(|(&c, &u)| r32(if u < 0.1 { 0.0 } else { c })).collect();
    let sigma = uniform(st(4), n).iter().map(|u| r32(0.5 + 3.0 * u)).collect();
    let conf = uniform(st(5), n).iter().map(|u| r32(0.02 + 0.96 * u)).collect();
    let pred = uniform(st(6), n).iter().zip(&centre).map(|(u, c)| r32(c + 3.0 * (2.0 * u - 1.0))).collect();
    let gout = uniform(st(7), n * d).iter().map(|u| r32(2.0 * u - 1.0)).collect();
    Inputs { logits, dgt, sigma, conf, pred, gout }
}

const CELL: usize = 16;
const TOP_K: usize = 6;

/// The ops of the fixture, by name.
const OPS: [&str; 9] = [
    "softmax",
    "log_softmax",
    "softmax_regression",
    "topk_regression",
    "laplace_gt",
    "pixel_ce",
    "superpixel_ce",
    "smooth_l1",
    "conf_nll",
];

/// Runs `op` in `T` on `x`: the output and the gradients of the differentiated inputs
/// (named as in the fixture), all as f64.
fn run<T: Float>(op: &str, f: Family, x: &Inputs) -> (Vec<f64>, Vec<(&'static str, Vec<f64>)>) {
    let g = Graph::<T>::new();
    let (b, d, h, w) = (f.b, f.maxdisp, f.h, f.w);
    let arr = |v: &[f64], shape: &[usize]| {
        ArrayD::from_shape_vec(IxDyn(shape), v.iter().map(|&a| T::from_f64(a)).collect()).unwrap()
    };
    let vol = [b, d, h, w];
    let img = [b, h, w];
    let dgt_a = arr(&x.dgt, &img);
    let mask = losses::valid_mask(&dgt_a, d);
    let dgt = g.constant(dgt_a);
    let gout = arr(&x.gout, &vol);
    let gout_img = gout.index_axis(autograd::ndarray::Axis(1), 0).to_owned();
    let labels = ArrayD::from_shape_fn(IxDyn(&img), |i| ((i[1] / CELL) * (w / CELL) + i[2] / CELL) as i64);
    let segments = (h / CELL) * (w / CELL);
    let leaf = |name: &'static str| -> (&'static str, Var<T>) {
        let v = match name {
            "x" => &x.logits,
            "sigma" => &x.sigma,
            "pred" => &x.pred,
            _ => &x.conf,
        };
        (name, g.param(arr(v, if name == "x" { &vol } else { &img })))
    };
    let ce = |leaves: &[(&'static str, Var<T>)], pixel: bool| {
        let prob = leaves[0].1.softmax(1);
        let gt = ops::laplace_gt(&dgt, &leaves[1].1, d);
        if pixel {
            losses::pixel_ce(&prob, &gt, &mask)
        } else {
            losses::superpixel_ce(&prob, &gt, &mask, &labels, segments)
        }
    };
    let leaves: Vec<(&'static str, Var<T>)> = match op {
        "laplace_gt" => vec![leaf("sigma")],
        "pixel_ce" | "superpixel_ce" => vec![leaf("x"), leaf("sigma")],
        "smooth_l1" => vec![leaf("pred")],
        "conf_nll" => vec![leaf("conf")],
        _ => vec![leaf("x")],
    };
    let l0 = &leaves[0].1;
    let out = match op {
        "softmax" => l0.softmax(1),
        "log_softmax" => l0.log_softmax(1),
        "softmax_regression" => ops::regression::disparity_regression(&l0.softmax(1)),
        "topk_regression" => ops::regression::topk_regression(l0, TOP_K),
        "laplace_gt" => ops::laplace_gt(&dgt, l0, d),
        "pixel_ce" => ce(&leaves, true),
        "superpixel_ce" => ce(&leaves, false),
        "smooth_l1" => losses::smooth_l1(l0, &dgt, &mask),
        "conf_nll" => losses::conf_nll(l0, &mask),
        other => panic!("unknown op {other}"),
    };
    let total = match out.ndim() {
        0 => out.clone(),
        4 => out.mul(&g.constant(gout)).sum_all(),
        _ => out.mul(&g.constant(gout_img)).sum_all(),
    };
    let grads = total.backward();
    let f64s = |a: &ArrayD<T>| a.iter().map(|v| v.as_f64()).collect::<Vec<f64>>();
    let gs = leaves.iter().map(|(n, v)| (*n, f64s(&grads.get_or_zeros(v)))).collect();
    (f64s(out.value()), gs)
}

/// `max |got - want| / max |want|`, as the script measures it.
fn err(got: &[f64], want: &[f64]) -> f64 {
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let e = got
        .iter()
        .zip(want)
        .fold(0.0f64, |m, (g, w)| m.max(if (g - w).is_nan() { f64::INFINITY } else { (g - w).abs() }));
    if scale > 0.0 {
        e / scale
    } else {
        e
    }
}

#[test]
fn fused_losses_regressions_and_softmax_in_f32_within_2x_of_pytorch() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/f32_losses.json");
    let fixture: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(fixture["cell"], CELL as u64);
    assert_eq!(fixture["top_k"], TOP_K as u64);
    let errors = fixture["errors"].as_object().expect("errors");
    let mut rows = Vec::new();
    let mut worse = Vec::new();
    for fam in fixture["families"].as_array().unwrap() {
        let u = |k: &str| fam[k].as_u64().unwrap() as usize;
        let f = Family {
            maxdisp: u("maxdisp"),
            b: u("batch"),
            h: u("height"),
            w: u("width"),
            sharp: fam["sharpness"].as_f64().unwrap(),
        };
        let name = fam["name"].as_str().unwrap();
        assert!(f.b * f.maxdisp * f.h * f.w >= 1_500_000, "{name}: realistic sizes, millions of terms");
        for seed in fixture["seeds"].as_array().unwrap() {
            let seed = seed.as_u64().unwrap();
            let x = inputs(seed, f);
            for op in OPS {
                let key = format!("{op}/{name}/{seed}");
                let theirs = errors.get(&key).unwrap_or_else(|| panic!("{key} is not in {}", path.display()));
                let (want, want_g) = run::<f64>(op, f, &x);
                let (got, got_g) = run::<f32>(op, f, &x);
                let mut mine = vec![("output".to_string(), err(&got, &want))];
                for ((n, gg), (_, wg)) in got_g.iter().zip(&want_g) {
                    mine.push((format!("grad {n}"), err(gg, wg)));
                }
                assert_eq!(mine.len(), theirs.as_object().unwrap().len(), "{key}: the fixture's tensors");
                for (what, ours) in mine {
                    let t = theirs[&what].as_f64().unwrap_or_else(|| panic!("{key}: {what} missing"));
                    let row =
                        format!("{key:<36} {what:<12} ours {ours:.2e}  torch {t:.2e}  ({:.2}x)", ours / t.max(1e-300));
                    if ours > FACTOR * t + FLOOR {
                        worse.push(row.clone());
                    }
                    rows.push(row);
                }
            }
        }
    }
    for r in &rows {
        eprintln!("{r}");
    }
    assert!(worse.is_empty(), "worse than 2x PyTorch's f32 error:\n{}", worse.join("\n"));
}
