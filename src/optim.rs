//! Adam (Kingma & Ba), exactly as `torch.optim.Adam` without weight decay:
//! `m = b1 m + (1-b1) g`, `v = b2 v + (1-b2) g^2`,
//! `p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)`.
//! Its state is saved under keys that begin with `optimizer.`.

use std::collections::{BTreeMap, HashMap};

use autograd::ndarray::{ArrayD, IxDyn, Zip};
use autograd::{Float, ParamStore, TensorData};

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

    /// One update of every parameter that has a gradient in `grads` (by name).
    pub fn update(&mut self, store: &mut ParamStore<T>, grads: &HashMap<String, ArrayD<T>>) {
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
            assert_eq!(
                g.shape(),
                p.shape(),
                "Adam: gradient of '{name}' has shape {:?}, parameter {:?}",
                g.shape(),
                p.shape()
            );
            let m = self.m.entry(name.clone()).or_insert_with(|| ArrayD::zeros(p.raw_dim()));
            let v = self.v.entry(name).or_insert_with(|| ArrayD::zeros(p.raw_dim()));
            Zip::from(p).and(m).and(v).and(g).for_each(|p, m, v, &g| {
                *m = b1 * *m + (one - b1) * g;
                *v = b2 * *v + (one - b2) * g * g;
                *p -= step_size * *m / (v.sqrt() / bc2_sqrt + eps);
            });
        }
    }

    /// The state as file tensors: `optimizer.step`, `optimizer.exp_avg.NAME`,
    /// `optimizer.exp_avg_sq.NAME`.
    pub fn to_tensors(&self) -> BTreeMap<String, TensorData> {
        let mut out = BTreeMap::new();
        out.insert("optimizer.step".into(), TensorData::I64(ArrayD::from_elem(IxDyn(&[]), self.step as i64)));
        for (k, m) in &self.m {
            out.insert(format!("optimizer.exp_avg.{k}"), TensorData::from_float(m));
        }
        for (k, v) in &self.v {
            out.insert(format!("optimizer.exp_avg_sq.{k}"), TensorData::from_float(v));
        }
        out
    }

    /// Restores the state from file tensors written by [`Adam::to_tensors`].
    pub fn load_tensors(&mut self, tensors: &BTreeMap<String, TensorData>) -> Result<(), String> {
        let step = tensors.get("optimizer.step").and_then(|t| t.as_i64()).ok_or("optimizer.step missing or not I64")?;
        self.step = *step.iter().next().ok_or("optimizer.step is empty")? as u64;
        self.m.clear();
        self.v.clear();
        for (k, t) in tensors {
            let float = || t.to_float::<T>().ok_or_else(|| format!("{k}: not a float tensor"));
            if let Some(name) = k.strip_prefix("optimizer.exp_avg.") {
                self.m.insert(name.to_string(), float()?);
            } else if let Some(name) = k.strip_prefix("optimizer.exp_avg_sq.") {
                self.v.insert(name.to_string(), float()?);
            }
        }
        Ok(())
    }
}
