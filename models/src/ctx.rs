//! What a forward pass reads and writes: the graph, the parameters as leaves, the buffers
//! (batch-norm running statistics, updated in train mode) and the mode.

use std::collections::HashMap;

use autograd::{Float, Graph, ParamStore, Var};

/// The state of one forward pass.
pub struct Ctx<'a, T: Float> {
    pub graph: &'a Graph<T>,
    /// Every parameter of the store as a leaf on `graph`, by name.
    pub params: HashMap<String, Var<T>>,
    /// The store itself, for the buffers.
    pub store: &'a mut ParamStore<T>,
    /// Train mode: batch statistics in batch norm (and running-statistics updates).
    pub train: bool,
    /// Fused regression kernels or their tape-op references.
    pub kernels: crate::Kernels,
}

impl<'a, T: Float> Ctx<'a, T> {
    /// Leaves for every parameter of `store` on `graph`.
    pub fn new(graph: &'a Graph<T>, store: &'a mut ParamStore<T>, train: bool) -> Self {
        let params = store.leaves(graph);
        Ctx { graph, params, store, train, kernels: crate::Kernels::Fused }
    }

    /// The same context running the references of the fused ops.
    pub fn with_kernels(self, kernels: crate::Kernels) -> Self {
        Ctx { kernels, ..self }
    }

    /// A parameter by its full name; panics naming it when the network did not register it.
    pub fn param(&self, name: &str) -> &Var<T> {
        self.params.get(name).unwrap_or_else(|| panic!("network: parameter '{name}' is not registered"))
    }
}
