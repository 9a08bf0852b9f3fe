//! Optimisers behind one trait, each exactly as its `torch.optim` namesake without weight
//! decay, with its state saved in checkpoints under keys that begin with `optimizer.`.
//!
//! A new optimiser is one file here implementing [`Optimizer`], plus its line in
//! [`Choice`] (the name `--optimizer` takes).

mod adam;
mod sgd;

use std::collections::{BTreeMap, HashMap};

use autograd::ndarray::ArrayD;
use autograd::{Float, ParamStore, TensorData};

pub use adam::Adam;
pub use sgd::Sgd;

/// What the training step needs of an optimiser.
pub trait Optimizer<T: Float> {
    /// One update of every parameter of `store` that has a gradient in `grads` (by name);
    /// parameters without one are left as they are.
    fn update(&mut self, store: &mut ParamStore<T>, grads: &HashMap<String, ArrayD<T>>);
    /// The learning rate of the next update.
    fn lr(&self) -> f64;
    fn set_lr(&mut self, lr: f64);
    /// The state as checkpoint tensors, every key beginning with `optimizer.`.
    fn to_tensors(&self) -> BTreeMap<String, TensorData>;
    /// Restores the state written by [`Optimizer::to_tensors`]; an error names the key.
    fn load_tensors(&mut self, tensors: &BTreeMap<String, TensorData>) -> Result<(), String>;
}

/// The optimisers a run can name (`--optimizer`), with their hyper-parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Choice {
    /// Adam with betas (0.9, 0.999), eps 1e-8: GwcNet's and the paper's.
    Adam,
    /// SGD with momentum (PyTorch's form: no dampening, not Nesterov).
    Sgd { momentum: f64 },
}

impl Choice {
    /// The names `--optimizer` takes.
    pub const NAMES: &'static str = "adam, sgd";

    /// `name` ("adam" or "sgd") with `momentum` (SGD only; default 0.9).
    pub fn parse(name: &str, momentum: Option<f64>) -> Result<Choice, String> {
        match (name, momentum) {
            ("adam", None) => Ok(Choice::Adam),
            ("adam", Some(_)) => Err("--momentum is a setting of --optimizer sgd, not of adam".into()),
            ("sgd", m) => {
                let momentum = m.unwrap_or(0.9);
                if !(0.0..1.0).contains(&momentum) {
                    return Err(format!("--momentum: {momentum} is not in [0, 1)"));
                }
                Ok(Choice::Sgd { momentum })
            }
            (other, _) => Err(format!("--optimizer: '{other}' is not one of {}", Choice::NAMES)),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Choice::Adam => "adam",
            Choice::Sgd { .. } => "sgd",
        }
    }

    /// A fresh optimiser of this kind at learning rate `lr`.
    pub fn build<T: Float + 'static>(self, lr: f64) -> Box<dyn Optimizer<T>> {
        match self {
            Choice::Adam => Box::new(Adam::new(lr)),
            Choice::Sgd { momentum } => Box::new(Sgd::new(lr, momentum)),
        }
    }
}

/// Reads `optimizer.step` (a scalar I64) of a checkpoint.
pub(crate) fn read_step(tensors: &BTreeMap<String, TensorData>) -> Result<u64, String> {
    let step = tensors.get("optimizer.step").and_then(|t| t.as_i64()).ok_or("optimizer.step missing or not I64")?;
    let v = *step.iter().next().ok_or("optimizer.step is empty")?;
    u64::try_from(v).map_err(|_| format!("optimizer.step is {v}, not a count"))
}

/// `optimizer.step` as a checkpoint tensor.
pub(crate) fn step_tensor(step: u64) -> TensorData {
    TensorData::I64(ArrayD::from_elem(autograd::ndarray::IxDyn(&[]), step as i64))
}

/// The tensors under `prefix` (`optimizer.exp_avg.` and so on), by parameter name.
pub(crate) fn read_state<T: Float>(
    tensors: &BTreeMap<String, TensorData>,
    prefix: &str,
) -> Result<BTreeMap<String, ArrayD<T>>, String> {
    let mut out = BTreeMap::new();
    for (k, t) in tensors {
        if let Some(name) = k.strip_prefix(prefix) {
            out.insert(name.to_string(), t.to_float::<T>().ok_or_else(|| format!("{k}: not a float tensor"))?);
        }
    }
    Ok(out)
}

/// `grad`'s shape against its parameter's, before any update.
pub(crate) fn check_shape<T: Float>(who: &str, name: &str, g: &ArrayD<T>, p: &ArrayD<T>) {
    assert_eq!(
        g.shape(),
        p.shape(),
        "{who}: gradient of '{name}' has shape {:?}, parameter {:?}",
        g.shape(),
        p.shape()
    );
}
