//! Lowerings to ONNX: while a graph traces ([`Graph::tracing`]), each op that can be
//! exported notes how its output is computed from its inputs in ONNX operators
//! ([`Graph::lower`], called by the op right after its forward, beside its backward). An
//! exporter walks these notes back from the outputs: values without a lowering are leaves
//! (the graph's inputs, or constants, which become initializers), and an op that noted
//! none is named in its error by the tape's own record ([`Graph::op_name`]). Nothing here
//! knows the ONNX wire format; the exporter writes it.

use std::collections::HashMap;
use std::rc::Rc;

use ndarray::ArrayD;

use crate::{Float, Graph, Var};

/// An attribute of an ONNX node.
#[derive(Clone, Debug, PartialEq)]
pub enum Attr {
    Int(i64),
    Ints(Vec<i64>),
    Float(f32),
    Str(&'static str),
}

/// A value a lowering's node reads: a value of the graph (by its id) or one of the
/// lowering's own (its nodes' outputs and constants, by index).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Val {
    Var(usize),
    Local(usize),
}

/// A constant of a lowering (an initializer of the exported graph).
#[derive(Clone, Debug, PartialEq)]
pub enum Const {
    F32(ArrayD<f32>),
    I64(ArrayD<i64>),
}

/// One ONNX node: its operator, inputs (`None`: an optional input left out), attributes
/// and the locals its outputs are.
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    pub op: &'static str,
    pub inputs: Vec<Option<Val>>,
    pub attrs: Vec<(&'static str, Attr)>,
    pub outputs: Vec<usize>,
}

/// How one value is computed: nodes in order, the value that is the result, and the
/// graph values it reads with their values (leaves among them become initializers).
#[derive(Clone, Debug)]
pub struct Lowering<T> {
    pub nodes: Vec<Node>,
    pub consts: Vec<(usize, Const)>,
    pub result: Val,
    pub reads: Vec<(usize, Rc<ArrayD<T>>)>,
}

/// What a tracing graph has noted.
#[derive(Debug)]
pub struct Trace<T> {
    /// The lowering of each value whose op noted one.
    pub lowered: HashMap<usize, Lowering<T>>,
}

/// The builder an op's lowering writes with.
pub struct Lower<T> {
    locals: usize,
    nodes: Vec<Node>,
    consts: Vec<(usize, Const)>,
    reads: Vec<(usize, Rc<ArrayD<T>>)>,
}

impl<T: Float> Lower<T> {
    fn local(&mut self) -> usize {
        self.locals += 1;
        self.locals - 1
    }

    /// A graph value read by the lowering.
    pub fn input(&mut self, v: &Var<T>) -> Val {
        if !self.reads.iter().any(|(id, _)| *id == v.id()) {
            self.reads.push((v.id(), v.shared()));
        }
        Val::Var(v.id())
    }

    /// An int64 constant of shape `[len]`.
    pub fn ints(&mut self, v: &[i64]) -> Val {
        let l = self.local();
        self.consts.push((l, Const::I64(ArrayD::from_shape_vec(ndarray::IxDyn(&[v.len()]), v.to_vec()).expect("1-D"))));
        Val::Local(l)
    }

    /// An f32 constant.
    pub fn floats(&mut self, a: ArrayD<f32>) -> Val {
        let l = self.local();
        self.consts.push((l, Const::F32(a)));
        Val::Local(l)
    }

    /// A node with one output.
    pub fn node(&mut self, op: &'static str, inputs: &[Val], attrs: Vec<(&'static str, Attr)>) -> Val {
        let ins = inputs.iter().map(|v| Some(*v)).collect();
        self.node_n(op, ins, attrs, 1)[0]
    }

    /// A node with `n` outputs and optional inputs.
    pub fn node_n(
        &mut self,
        op: &'static str,
        inputs: Vec<Option<Val>>,
        attrs: Vec<(&'static str, Attr)>,
        n: usize,
    ) -> Vec<Val> {
        let outputs: Vec<usize> = (0..n).map(|_| self.local()).collect();
        self.nodes.push(Node { op, inputs, attrs, outputs: outputs.clone() });
        outputs.into_iter().map(Val::Local).collect()
    }
}

impl<T: Float> Graph<T> {
    /// An inference graph that notes lowerings to ONNX as its ops run.
    pub fn tracing() -> Self {
        let g = Self::inference();
        *g.trace_log().borrow_mut() = Some(Trace { lowered: HashMap::new() });
        g
    }

    /// Whether this graph notes lowerings.
    pub fn is_tracing(&self) -> bool {
        self.trace_log().borrow().is_some()
    }

    /// Notes how `out` is computed in ONNX operators (`f` returns the value that is
    /// `out`); nothing happens unless the graph traces, so ops call it unconditionally.
    pub fn lower(&self, out: &Var<T>, f: impl FnOnce(&mut Lower<T>) -> Val) {
        if !self.is_tracing() {
            return;
        }
        let mut b = Lower { locals: 0, nodes: Vec::new(), consts: Vec::new(), reads: Vec::new() };
        let result = f(&mut b);
        let l = Lowering { nodes: b.nodes, consts: b.consts, result, reads: b.reads };
        if let Some(t) = self.trace_log().borrow_mut().as_mut() {
            t.lowered.insert(out.id(), l);
        }
    }

    /// Takes what the graph has noted (`None` unless it traces).
    pub fn take_trace(&self) -> Option<Trace<T>> {
        self.trace_log().borrow_mut().take()
    }
}

/// The ONNX pads of a convolution-like op: every axis's begin, then every axis's end.
pub fn pads(begin: &[usize], end: &[usize]) -> Vec<i64> {
    begin.iter().chain(end).map(|&p| p as i64).collect()
}

/// `usize`s as ONNX ints.
pub fn ints(v: &[usize]) -> Vec<i64> {
    v.iter().map(|&x| x as i64).collect()
}

/// The ONNX operator of an op that is exactly one operator of the same inputs, without
/// attributes (numpy broadcasting in both), by our op name.
pub fn simple(op: &str) -> Option<&'static str> {
    Some(match op {
        "add" => "Add",
        "sub" => "Sub",
        "mul" => "Mul",
        "div" => "Div",
        "relu" => "Relu",
        "sigmoid" => "Sigmoid",
        "exp" => "Exp",
        "neg" => "Neg",
        "abs" => "Abs",
        "tanh" => "Tanh",
        "softplus" => "Softplus",
        "sqrt" => "Sqrt",
        _ => return None,
    })
}
