//! A small regression fitted with the tape and Adam: an MLP `1 -> 32 -> 32 -> 1` (tanh)
//! learns `y = sin(3x) + 0.3x` on [-2, 2]. It shows the whole loop (parameters in a
//! store, a fresh graph per step, backward, update) in a few lines.

use std::collections::HashMap;

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Float, Graph, ParamStore, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use trainer::optim::{Adam, Optimizer};

/// The MLP's layer sizes.
const SIZES: [usize; 4] = [1, 32, 32, 1];

/// Fresh MLP parameters (`fc{i}.weight` [in,out] uniform(+-1/sqrt(in)), `fc{i}.bias` 0).
pub fn init<T: Float>(seed: u64) -> ParamStore<T> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut store = ParamStore::new();
    for (i, w) in SIZES.windows(2).enumerate() {
        let bound = 1.0 / (w[0] as f64).sqrt();
        let weight = ArrayD::from_shape_fn(IxDyn(&[w[0], w[1]]), |_| T::from_f64(rng.random_range(-bound..bound)));
        store.add_param(format!("fc{i}.weight"), weight);
        store.add_param(format!("fc{i}.bias"), ArrayD::zeros(IxDyn(&[w[1]])));
    }
    store
}

/// The training set: `n` points evenly spaced on [-2, 2], shape [n, 1] each.
pub fn data<T: Float>(n: usize) -> (ArrayD<T>, ArrayD<T>) {
    let x = ArrayD::from_shape_fn(IxDyn(&[n, 1]), |i| -2.0 + 4.0 * i[0] as f64 / (n - 1).max(1) as f64);
    let y = x.mapv(|v| (3.0 * v).sin() + 0.3 * v);
    (x.mapv(T::from_f64), y.mapv(T::from_f64))
}

/// Mean squared error of the MLP on (x, y).
pub fn loss<T: Float>(p: &HashMap<String, Var<T>>, x: &Var<T>, y: &Var<T>) -> Var<T> {
    let mut h = x.clone();
    for i in 0..SIZES.len() - 1 {
        h = h.matmul(&p[&format!("fc{i}.weight")]).add(&p[&format!("fc{i}.bias")]);
        if i + 2 < SIZES.len() {
            h = h.tanh();
        }
    }
    let d = h.sub(y);
    d.mul(&d).mean_all()
}

/// One training step; returns the loss before the update.
pub fn step<T: Float>(store: &mut ParamStore<T>, opt: &mut Adam<T>, x: &ArrayD<T>, y: &ArrayD<T>) -> f64 {
    let g = Graph::new();
    let leaves = store.leaves(&g);
    let l = loss(&leaves, &g.constant(x.clone()), &g.constant(y.clone()));
    let value = l.item().as_f64();
    let grads = l.backward();
    let by_name = grads.into_named(&leaves);
    drop(leaves);
    opt.update(store, &by_name);
    value
}

/// Trains for `steps` and returns the loss of every step.
pub fn run(steps: usize, seed: u64, mut report: impl FnMut(usize, f64)) -> Vec<f64> {
    let mut store = init::<f32>(seed);
    let mut opt = Adam::new(1e-2);
    let (x, y) = data::<f32>(256);
    (0..steps)
        .map(|i| {
            let l = step(&mut store, &mut opt, &x, &y);
            report(i, l);
            l
        })
        .collect()
}
