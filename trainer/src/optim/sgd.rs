//! SGD with momentum, exactly as `torch.optim.SGD(momentum=mu)` without dampening, weight
//! decay or Nesterov: `b = g` on a parameter's first update, then `b = mu b + g`;
//! `p -= lr b`. With `mu = 0` it is plain SGD and keeps no buffers.
//! State keys: `optimizer.step`, `optimizer.momentum_buffer.NAME`.

use std::collections::{BTreeMap, HashMap};

use autograd::ndarray::{ArrayD, Zip};
use autograd::{Float, ParamStore, TensorData};

use super::{check_shape, read_state, read_step, step_tensor, Optimizer};

/// SGD's hyper-parameters and per-parameter momentum buffers.
#[derive(Clone, Debug)]
pub struct Sgd<T: Float> {
    pub lr: f64,
    pub momentum: f64,
    /// Updates taken so far.
    pub step: u64,
    buf: BTreeMap<String, ArrayD<T>>,
}

impl<T: Float> Sgd<T> {
    pub fn new(lr: f64, momentum: f64) -> Self {
        Sgd { lr, momentum, step: 0, buf: BTreeMap::new() }
    }
}

impl<T: Float> Optimizer<T> for Sgd<T> {
    fn update(&mut self, store: &mut ParamStore<T>, grads: &HashMap<String, ArrayD<T>>) {
        self.step += 1;
        let (lr, mu) = (T::from_f64(self.lr), T::from_f64(self.momentum));
        for name in store.param_names() {
            let Some(g) = grads.get(&name) else { continue };
            let p = store.param_mut(&name);
            check_shape("SGD", &name, g, p);
            if self.momentum == 0.0 {
                Zip::from(p).and(g).for_each(|p, &g| *p -= lr * g);
                continue;
            }
            match self.buf.get_mut(&name) {
                // PyTorch starts the buffer at the first gradient, not at mu * 0 + g: the
                // same value, but said so that a state written here reads back there
                None => {
                    Zip::from(&mut *p).and(g).for_each(|p, &g| *p -= lr * g);
                    self.buf.insert(name, g.clone());
                }
                Some(b) => Zip::from(p).and(b).and(g).for_each(|p, b, &g| {
                    *b = mu * *b + g;
                    *p -= lr * *b;
                }),
            }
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
        for (k, b) in &self.buf {
            out.insert(format!("optimizer.momentum_buffer.{k}"), TensorData::from_float(b));
        }
        out
    }

    fn load_tensors(&mut self, tensors: &BTreeMap<String, TensorData>) -> Result<(), String> {
        if tensors.keys().any(|k| k.starts_with("optimizer.exp_avg")) {
            return Err("the optimiser state is Adam's (optimizer.exp_avg*), not SGD's".into());
        }
        self.step = read_step(tensors)?;
        self.buf = read_state(tensors, "optimizer.momentum_buffer.")?;
        Ok(())
    }
}
