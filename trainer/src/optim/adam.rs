//! Adam (Kingma & Ba), exactly as `torch.optim.Adam` without weight decay:
//! `m = b1 m + (1-b1) g`, `v = b2 v + (1-b2) g^2`,
//! `p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)`.
//! State keys: `optimizer.step`, `optimizer.exp_avg.NAME`, `optimizer.exp_avg_sq.NAME`.

use std::collections::{BTreeMap, HashMap};

use autograd::ndarray::{ArrayD, Zip};
use autograd::{Float, ParamStore, TensorData};

use super::{check_shape, read_state, read_step, step_tensor, Optimizer};

/// Adam's hyper-parameters and per-parameter moments.
#[derive(Clone, Debug)]
pub struct Adam<T: Float> {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// Updates taken so far.
    pub step: u64,
    m: BTreeMap<String, ArrayD<T>>,
    v: BTreeMap<String, ArrayD<T>>,
}

impl<T: Float> Adam<T> {
    /// Adam with betas (0.9, 0.999) and eps 1e-8, as GwcNet trains.
    pub fn new(lr: f64) -> Self {
        Adam { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, step: 0, m: BTreeMap::new(), v: BTreeMap::new() }
    }
}

impl<T: Float> Optimizer<T> for Adam<T> {
    fn update(&mut self, store: &mut ParamStore<T>, grads: &HashMap<String, ArrayD<T>>) {
        self.step += 1;
        let t = self.step as i32;
        let (b1, b2) = (self.beta1, self.beta2);
        let step_size = T::from_f64(self.lr / (1.0 - b1.powi(t)));
        let bc2_sqrt = T::from_f64((1.0 - b2.powi(t)).sqrt());
        let (b1, b2, eps) = (T::from_f64(b1), T::from_f64(b2), T::from_f64(self.eps));
        let one = T::one();
        for name in store.param_names() {
            let Some(g) = grads.get(&name) else { continue };
            let p = store.param_mut(&name);
            check_shape("Adam", &name, g, p);
            let m = self.m.entry(name.clone()).or_insert_with(|| ArrayD::zeros(p.raw_dim()));
            let v = self.v.entry(name).or_insert_with(|| ArrayD::zeros(p.raw_dim()));
            Zip::from(p).and(m).and(v).and(g).for_each(|p, m, v, &g| {
                *m = b1 * *m + (one - b1) * g;
                *v = b2 * *v + (one - b2) * g * g;
                *p -= step_size * *m / (v.sqrt() / bc2_sqrt + eps);
            });
        }
    }

    fn lr(&self) -> f64 {
        self.lr
    }

    fn set_lr(&mut self, lr: f64) {
        self.lr = lr;
    }

    fn to_tensors(&self) -> BTreeMap<String, TensorData> {
        let mut out = BTreeMap::new();
        out.insert("optimizer.step".into(), step_tensor(self.step));
        for (k, m) in &self.m {
            out.insert(format!("optimizer.exp_avg.{k}"), TensorData::from_float(m));
        }
        for (k, v) in &self.v {
            out.insert(format!("optimizer.exp_avg_sq.{k}"), TensorData::from_float(v));
        }
        out
    }

    fn load_tensors(&mut self, tensors: &BTreeMap<String, TensorData>) -> Result<(), String> {
        if tensors.keys().any(|k| k.starts_with("optimizer.momentum_buffer.")) {
            return Err("the optimiser state is SGD's (optimizer.momentum_buffer.*), not Adam's".into());
        }
        self.step = read_step(tensors)?;
        self.m = read_state(tensors, "optimizer.exp_avg.")?;
        self.v = read_state(tensors, "optimizer.exp_avg_sq.")?;
        Ok(())
    }
}
