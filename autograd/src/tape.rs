//! The tape (Wengert list): a [`Graph`] records one node per op, [`Var`] handles index
//! into it, and [`Var::backward`] walks it in reverse.
//!
//! Values are not stored on the tape. A `Var` holds its value behind an `Rc`; an op's
//! backward closure captures exactly the values it needs (an input, its output, or
//! nothing), so everything else is freed as soon as the caller drops its handles. The
//! closures themselves are dropped as backward passes them, which frees what they saved.

use std::cell::RefCell;
use std::collections::HashMap;
use std::fmt;
use std::rc::Rc;

use ndarray::ArrayD;

use crate::Float;

/// An op's backward: receives the gradient of its output (owned, so it may be reused in
/// place) and which inputs need a gradient; returns one entry per input, `None` where no
/// gradient is needed or the input is not differentiable.
pub type BackwardFn<T> = Box<dyn FnOnce(ArrayD<T>, &[bool]) -> Vec<Option<ArrayD<T>>>>;

struct Node<T> {
    op: &'static str,
    inputs: Vec<usize>,
    shape: Vec<usize>,
    backward: Option<BackwardFn<T>>,
}

struct Tape<T> {
    nodes: Vec<Node<T>>,
    recording: bool,
}

/// Owner of one tape. Cheap to clone (shared handle); build a new one per training step.
pub struct Graph<T: Float> {
    tape: Rc<RefCell<Tape<T>>>,
    /// Piecewise ops' region records, when asked for ([`crate::kinks`]).
    kinks: Rc<RefCell<Option<Vec<crate::kinks::KinkEntry>>>>,
    /// Lowerings to ONNX, when tracing ([`crate::lower`]).
    trace: Rc<RefCell<Option<crate::lower::Trace<T>>>>,
}

impl<T: Float> Clone for Graph<T> {
    fn clone(&self) -> Self {
        Graph { tape: Rc::clone(&self.tape), kinks: Rc::clone(&self.kinks), trace: Rc::clone(&self.trace) }
    }
}

impl<T: Float> Default for Graph<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Float> fmt::Debug for Graph<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let t = self.tape.borrow();
        write!(f, "Graph({} nodes, recording: {})", t.nodes.len(), t.recording)
    }
}

/// A value on a tape: an n-d array plus its node id. Cloning shares the value.
pub struct Var<T: Float> {
    id: usize,
    requires_grad: bool,
    value: Rc<ArrayD<T>>,
    graph: Graph<T>,
}

impl<T: Float> Clone for Var<T> {
    fn clone(&self) -> Self {
        Var { id: self.id, requires_grad: self.requires_grad, value: Rc::clone(&self.value), graph: self.graph.clone() }
    }
}

impl<T: Float> fmt::Debug for Var<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Var(id {}, shape {:?}, requires_grad {})", self.id, self.value.shape(), self.requires_grad)
    }
}

/// Restores the recording flag when a `no_grad` scope ends, also on panic.
struct RecordingGuard<'a, T: Float> {
    graph: &'a Graph<T>,
    previous: bool,
}

impl<T: Float> Drop for RecordingGuard<'_, T> {
    fn drop(&mut self) {
        self.graph.tape.borrow_mut().recording = self.previous;
    }
}

impl<T: Float> Graph<T> {
    /// A new, empty, recording tape.
    pub fn new() -> Self {
        Graph {
            tape: Rc::new(RefCell::new(Tape { nodes: Vec::new(), recording: true })),
            kinks: Rc::new(RefCell::new(None)),
            trace: Rc::new(RefCell::new(None)),
        }
    }

    /// A tape that never records: every op runs forward only (evaluation).
    pub fn inference() -> Self {
        let g = Self::new();
        g.tape.borrow_mut().recording = false;
        g
    }

    /// The name of the op that pushed value `id` (`"constant"` and `"leaf"` for leaves).
    pub fn op_name(&self, id: usize) -> &'static str {
        self.tape.borrow().nodes[id].op
    }

    pub(crate) fn trace_log(&self) -> &RefCell<Option<crate::lower::Trace<T>>> {
        &self.trace
    }

    pub(crate) fn kink_log(&self) -> &RefCell<Option<Vec<crate::kinks::KinkEntry>>> {
        &self.kinks
    }

    /// Whether ops on this graph currently record backward closures.
    pub fn is_recording(&self) -> bool {
        self.tape.borrow().recording
    }

    /// Runs `f` with recording switched off: ops inside produce constants.
    pub fn no_grad<R>(&self, f: impl FnOnce() -> R) -> R {
        let previous = std::mem::replace(&mut self.tape.borrow_mut().recording, false);
        let _guard = RecordingGuard { graph: self, previous };
        f()
    }

    /// Number of nodes recorded so far (leaves included).
    pub fn len(&self) -> usize {
        self.tape.borrow().nodes.len()
    }

    /// True when nothing has been recorded.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn push(
        &self,
        op: &'static str,
        value: Rc<ArrayD<T>>,
        inputs: Vec<usize>,
        backward: Option<BackwardFn<T>>,
        requires_grad: bool,
    ) -> Var<T> {
        let mut tape = self.tape.borrow_mut();
        let id = tape.nodes.len();
        tape.nodes.push(Node { op, inputs, shape: value.shape().to_vec(), backward });
        drop(tape);
        Var { id, requires_grad, value, graph: self.clone() }
    }

    /// A leaf that receives a gradient (a parameter or an input to differentiate).
    pub fn param(&self, value: ArrayD<T>) -> Var<T> {
        self.param_shared(Rc::new(value))
    }

    /// A gradient-receiving leaf around an already shared value (no copy).
    pub fn param_shared(&self, value: Rc<ArrayD<T>>) -> Var<T> {
        self.push("leaf", value, Vec::new(), None, true)
    }

    /// A leaf without gradient (data, labels, masks).
    pub fn constant(&self, value: ArrayD<T>) -> Var<T> {
        self.push("constant", Rc::new(value), Vec::new(), None, false)
    }

    /// A gradient-free leaf around an already shared value (no copy).
    pub fn constant_shared(&self, value: Rc<ArrayD<T>>) -> Var<T> {
        self.push("constant", value, Vec::new(), None, false)
    }

    /// A scalar constant, shape `[]`.
    pub fn scalar(&self, x: T) -> Var<T> {
        self.constant(ArrayD::from_elem(ndarray::IxDyn(&[]), x))
    }

    /// True when an op over `inputs` must record a backward (recording and some input
    /// needs a gradient). Ops use it to skip saving values in evaluation.
    pub fn needs_grad(&self, inputs: &[&Var<T>]) -> bool {
        self.is_recording() && inputs.iter().any(|v| v.requires_grad)
    }

    /// Records an op: `value` is its output; `backward` maps the output gradient to one
    /// gradient per input (see [`BackwardFn`]). Without recording, or when no input needs a
    /// gradient, the closure is dropped at once and the output is a constant.
    ///
    /// This is the extension point for new ops: compute the forward, capture what the
    /// backward needs, and call `op`.
    pub fn op<F>(&self, name: &'static str, value: ArrayD<T>, inputs: &[&Var<T>], backward: F) -> Var<T>
    where
        F: FnOnce(ArrayD<T>, &[bool]) -> Vec<Option<ArrayD<T>>> + 'static,
    {
        self.op_shared(name, Rc::new(value), inputs, backward)
    }

    /// [`Graph::op`] for a value the backward keeps too (its output): pass it already
    /// shared and capture a clone of the `Rc` instead of copying the array.
    pub fn op_shared<F>(&self, name: &'static str, value: Rc<ArrayD<T>>, inputs: &[&Var<T>], backward: F) -> Var<T>
    where
        F: FnOnce(ArrayD<T>, &[bool]) -> Vec<Option<ArrayD<T>>> + 'static,
    {
        for v in inputs {
            assert!(
                Rc::ptr_eq(&v.graph.tape, &self.tape),
                "{name}: an input belongs to another graph (Var id {})",
                v.id
            );
        }
        // the value exists, so the op's kernel has run: its forward ends here
        crate::profile::forward_done(name);
        let out = if self.needs_grad(inputs) {
            let ids = inputs.iter().map(|v| v.id).collect();
            self.push(name, value, ids, Some(Box::new(backward)), true)
        } else {
            self.push(name, value, Vec::new(), None, false)
        };
        // an op that is one ONNX operator of the same inputs is lowered here, for all
        if let Some(onnx) = self.is_tracing().then(|| crate::lower::simple(name)).flatten() {
            self.lower(&out, |l| {
                let ins: Vec<crate::lower::Val> = inputs.iter().map(|v| l.input(v)).collect();
                l.node(onnx, &ins, vec![])
            });
        }
        out
    }

    fn backward_from(&self, root: usize, seed: ArrayD<T>) -> Gradients<T> {
        let mut tape = self.tape.borrow_mut();
        let n = root + 1;
        assert!(
            tape.nodes[root].backward.is_some() || tape.nodes[root].op == "leaf",
            "backward: the output does not depend on any parameter (or its tape was already \
             consumed by an earlier backward)"
        );
        let mut grads: Vec<Option<ArrayD<T>>> = (0..n).map(|_| None).collect();
        grads[root] = Some(seed);
        let mut out = HashMap::new();
        for i in (0..n).rev() {
            let Some(g) = grads[i].take() else { continue };
            let node = &mut tape.nodes[i];
            let Some(backward) = node.backward.take() else {
                if node.op == "leaf" {
                    out.insert(i, g);
                }
                continue;
            };
            let inputs = std::mem::take(&mut node.inputs);
            let op = node.op;
            let started = crate::profile::active().then(std::time::Instant::now);
            // An input needs a gradient when it is a leaf parameter or an op that recorded.
            let needs: Vec<bool> =
                inputs.iter().map(|&j| tape.nodes[j].backward.is_some() || tape.nodes[j].op == "leaf").collect();
            let results = backward(g, &needs);
            assert_eq!(results.len(), inputs.len(), "{op}: backward returned a wrong number of gradients");
            for ((&j, r), &need) in inputs.iter().zip(results).zip(&needs) {
                let Some(r) = r else { continue };
                if !need {
                    continue;
                }
                assert_eq!(
                    r.shape(),
                    tape.nodes[j].shape.as_slice(),
                    "{op}: backward produced a gradient of shape {:?} for an input of shape {:?}",
                    r.shape(),
                    tape.nodes[j].shape
                );
                match &mut grads[j] {
                    Some(acc) => *acc += &r,
                    slot @ None => *slot = Some(r),
                }
            }
            if let Some(t) = started {
                crate::profile::backward_done(op, t.elapsed());
            }
        }
        Gradients { grads: out }
    }
}

impl<T: Float> Var<T> {
    /// The value (shape and data).
    pub fn value(&self) -> &ArrayD<T> {
        &self.value
    }

    /// The value to overwrite in place, when no gradient will be asked through it (its
    /// graph records nothing, or it needs none) and nothing else holds it: the in-place
    /// variant of the sum ([`Var::into_add`]) reuses such a buffer.
    pub(crate) fn unique_value_mut(&mut self) -> Option<&mut ArrayD<T>> {
        if self.graph.needs_grad(&[self]) || !self.value.is_standard_layout() {
            return None;
        }
        Rc::get_mut(&mut self.value)
    }

    /// This value as a new constant of its graph (the output of an op computed in place).
    pub(crate) fn into_constant(self) -> Var<T> {
        self.graph.constant_shared(self.value)
    }

    /// The value as a shared handle, for backward closures that must keep it.
    pub fn shared(&self) -> Rc<ArrayD<T>> {
        Rc::clone(&self.value)
    }

    /// Shape of the value.
    pub fn shape(&self) -> &[usize] {
        self.value.shape()
    }

    /// Number of dimensions.
    pub fn ndim(&self) -> usize {
        self.value.ndim()
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.value.len()
    }

    /// True for an empty tensor.
    pub fn is_empty(&self) -> bool {
        self.value.is_empty()
    }

    /// The node id on its tape (stable for the graph's lifetime).
    pub fn id(&self) -> usize {
        self.id
    }

    /// Whether a gradient flows back through this value.
    pub fn requires_grad(&self) -> bool {
        self.requires_grad
    }

    /// The graph that owns this value.
    pub fn graph(&self) -> &Graph<T> {
        &self.graph
    }

    /// The single element of a one-element tensor.
    pub fn item(&self) -> T {
        assert_eq!(self.len(), 1, "item: tensor of shape {:?} has more than one element", self.shape());
        *self.value.iter().next().expect("one element")
    }

    /// The same value cut off from the tape: no gradient flows through it.
    pub fn detach(&self) -> Var<T> {
        self.graph.push("constant", Rc::clone(&self.value), Vec::new(), None, false)
    }

    /// Reverse-mode sweep from a one-element output; returns the gradients of the leaves.
    /// Consumes the tape: each closure is dropped as soon as it has run.
    pub fn backward(&self) -> Gradients<T> {
        assert_eq!(self.len(), 1, "backward: output of shape {:?} is not a scalar; use backward_with", self.shape());
        let seed = ArrayD::from_elem(self.value.raw_dim(), T::one());
        self.backward_with(seed)
    }

    /// Reverse-mode sweep seeded with the upstream gradient `grad` (shape of this value).
    pub fn backward_with(&self, grad: ArrayD<T>) -> Gradients<T> {
        assert_eq!(grad.shape(), self.shape(), "backward_with: seed shape differs from the output's");
        self.graph.backward_from(self.id, grad)
    }
}

/// Gradients of the leaves reached by one backward sweep.
#[derive(Debug)]
pub struct Gradients<T> {
    grads: HashMap<usize, ArrayD<T>>,
}

impl<T: Float> Gradients<T> {
    /// The gradient of a leaf, or `None` if the output does not depend on it.
    pub fn get(&self, v: &Var<T>) -> Option<&ArrayD<T>> {
        self.grads.get(&v.id)
    }

    /// The gradient of a leaf, zeros if the output does not depend on it.
    pub fn get_or_zeros(&self, v: &Var<T>) -> ArrayD<T> {
        self.get(v).cloned().unwrap_or_else(|| ArrayD::zeros(v.value.raw_dim()))
    }

    /// Removes and returns the gradient of a leaf.
    pub fn take(&mut self, v: &Var<T>) -> Option<ArrayD<T>> {
        self.grads.remove(&v.id)
    }

    /// Moves the gradients of named leaves (as [`crate::ParamStore::leaves`] gives them) out,
    /// by name; leaves the output does not depend on are absent.
    pub fn into_named(mut self, leaves: &HashMap<String, Var<T>>) -> HashMap<String, ArrayD<T>> {
        leaves.iter().filter_map(|(k, v)| self.take(v).map(|g| (k.clone(), g))).collect()
    }

    /// How many leaves received a gradient.
    pub fn len(&self) -> usize {
        self.grads.len()
    }

    /// True when no leaf received a gradient.
    pub fn is_empty(&self) -> bool {
        self.grads.is_empty()
    }
}
