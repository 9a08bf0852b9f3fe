//! Layers under PyTorch's names: convolutions (2-D/3-D, transposed), batch norm, and the
//! Sequential-style blocks of GwcNet and SpixelFCN (`convbn` = `[conv, bn]`, so its keys
//! are `{name}.0.weight` and `{name}.1.*`).

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::store::join;
use autograd::{Float, ParamStore, Var};
use rand_chacha::ChaCha8Rng;

use crate::ctx::Ctx;
use crate::init::{self, Init};

/// Batch-norm momentum and epsilon (PyTorch's defaults, used by every network here).
pub const BN_MOMENTUM: f64 = 0.1;
pub const BN_EPS: f64 = 1e-5;

/// A network's activation: ReLU everywhere but in PCW-Net, whose published default is Mish
/// (`x tanh(softplus(x))`, [`autograd::Var::mish`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Act {
    #[default]
    Relu,
    Mish,
}

impl Act {
    pub fn apply<T: Float>(self, x: &Var<T>) -> Var<T> {
        match self {
            Act::Relu => x.relu(),
            Act::Mish => x.mish(),
        }
    }

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Act::Relu => "relu",
            Act::Mish => "mish",
        }
    }
}

impl std::str::FromStr for Act {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "relu" => Ok(Act::Relu),
            "mish" => Ok(Act::Mish),
            other => Err(format!("activation '{other}' (mish or relu)")),
        }
    }
}

/// A convolution (or transposed convolution) over 2 or 3 spatial axes.
#[derive(Clone, Debug)]
pub struct Conv {
    pub name: String,
    pub dims: usize,
    pub stride: usize,
    pub pad: usize,
    pub dil: usize,
    pub bias: bool,
    /// Transposed, with this output padding.
    pub transpose: Option<usize>,
    /// Channel groups (PyTorch's `groups`; 1 for a plain convolution).
    pub groups: usize,
    /// Per-axis kernel, stride and padding of a 3-D convolution that is not the same on
    /// every axis (`stride` and `pad` are then unused).
    pub axes: Option<Axes>,
}

/// A 3-D convolution's kernel, stride and padding per axis (depth, height, width).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Axes {
    pub k: [usize; 3],
    pub stride: [usize; 3],
    pub pad: [usize; 3],
}

/// Everything that describes a convolution to build.
#[derive(Clone, Copy, Debug)]
pub struct ConvSpec {
    pub dims: usize,
    pub cin: usize,
    pub cout: usize,
    pub k: usize,
    pub stride: usize,
    pub pad: usize,
    pub dil: usize,
    pub bias: bool,
    pub transpose: Option<usize>,
    pub groups: usize,
    pub axes: Option<Axes>,
    pub init: Init,
}

impl ConvSpec {
    /// A plain convolution without bias, dilation 1.
    pub fn new(dims: usize, cin: usize, cout: usize, k: usize, stride: usize, pad: usize, init: Init) -> Self {
        ConvSpec { dims, cin, cout, k, stride, pad, dil: 1, bias: false, transpose: None, groups: 1, axes: None, init }
    }
    pub fn dilation(self, dil: usize) -> Self {
        ConvSpec { dil, ..self }
    }
    pub fn with_bias(self) -> Self {
        ConvSpec { bias: true, ..self }
    }
    pub fn transposed(self, output_padding: usize) -> Self {
        ConvSpec { transpose: Some(output_padding), ..self }
    }
    /// `groups` channel groups (`groups = cin`: depthwise); a 2-D convolution only.
    pub fn grouped(self, groups: usize) -> Self {
        assert!(
            self.dims == 2 && self.transpose.is_none() && self.cin % groups == 0 && self.cout % groups == 0,
            "grouped convolution: {groups} groups of a {}-D {} -> {} convolution",
            self.dims,
            self.cin,
            self.cout
        );
        ConvSpec { groups, ..self }
    }
    /// A 3-D convolution with kernel, stride and padding given per axis.
    pub fn anisotropic(self, axes: Axes) -> Self {
        assert!(self.dims == 3 && self.transpose.is_none(), "anisotropic kernels are for 3-D convolutions");
        ConvSpec { axes: Some(axes), ..self }
    }
}

impl Conv {
    /// Registers `{name}.weight` (and `{name}.bias`) in `store`.
    pub fn new<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, name: &str, s: ConvSpec) -> Conv {
        let mut shape = if s.transpose.is_some() { vec![s.cin, s.cout] } else { vec![s.cout, s.cin / s.groups] };
        match s.axes {
            Some(a) => shape.extend(a.k),
            None => shape.extend(std::iter::repeat_n(s.k, s.dims)),
        }
        store.add_param(join(name, "weight"), init::weight::<T>(s.init, &shape, s.cout, rng));
        if s.bias {
            store.add_param(join(name, "bias"), init::bias::<T>(s.init, s.cout, &shape, rng));
        }
        Conv {
            name: name.to_string(),
            dims: s.dims,
            stride: s.stride,
            pad: s.pad,
            dil: s.dil,
            bias: s.bias,
            transpose: s.transpose,
            groups: s.groups,
            axes: s.axes,
        }
    }

    pub fn forward<T: Float>(&self, c: &Ctx<'_, T>, x: &Var<T>) -> Var<T> {
        let w = c.param(&join(&self.name, "weight"));
        let b = self.bias.then(|| c.param(&join(&self.name, "bias")));
        self.apply(x, w, b)
    }

    /// The convolution of `x` with weight `w` and bias `b` in this layer's geometry.
    pub fn apply<T: Float>(&self, x: &Var<T>, w: &Var<T>, b: Option<&Var<T>>) -> Var<T> {
        let (s, p, d) = (self.stride, self.pad, self.dil);
        if let Some(a) = self.axes {
            return ops::conv3d(x, w, b, a.stride, a.pad, [d; 3]);
        }
        match (self.dims, self.transpose) {
            (2, None) if self.groups > 1 => ops::conv2d_grouped(x, w, b, [s; 2], [p; 2], [d; 2], self.groups),
            (2, None) => ops::conv2d(x, w, b, [s; 2], [p; 2], [d; 2]),
            (3, None) => ops::conv3d(x, w, b, [s; 3], [p; 3], [d; 3]),
            (2, Some(op)) => ops::conv_transpose2d(x, w, b, [s; 2], [p; 2], [op; 2], [d; 2]),
            (3, Some(op)) => ops::conv_transpose3d(x, w, b, [s; 3], [p; 3], [op; 3], [d; 3]),
            (n, _) => panic!("{}: {n} spatial axes (2 or 3)", self.name),
        }
    }

    /// `relu(apply(x, w, b))`, one fused op where nothing records ([`ops::conv3d_relu`];
    /// a transposed convolution takes the two ops).
    pub fn apply_relu<T: Float>(&self, x: &Var<T>, w: &Var<T>, b: Option<&Var<T>>) -> Var<T> {
        let (s, p, d) = (self.stride, self.pad, self.dil);
        match (self.dims, self.transpose) {
            _ if self.groups > 1 || self.axes.is_some() => self.apply(x, w, b).relu(),
            (2, None) => ops::conv2d_relu(x, w, b, [s; 2], [p; 2], [d; 2]),
            (3, None) => ops::conv3d_relu(x, w, b, [s; 3], [p; 3], [d; 3]),
            _ => self.apply(x, w, b).relu(),
        }
    }
}

/// Batch norm over `c` channels: `{name}.weight`, `.bias`, `.running_mean`, `.running_var`,
/// `.num_batches_tracked`.
#[derive(Clone, Debug)]
pub struct BatchNorm {
    pub name: String,
}

impl BatchNorm {
    pub fn new<T: Float>(store: &mut ParamStore<T>, name: &str, c: usize) -> BatchNorm {
        let v = |x: f64| ArrayD::from_elem(IxDyn(&[c]), T::from_f64(x));
        store.add_param(join(name, "weight"), v(1.0));
        store.add_param(join(name, "bias"), v(0.0));
        store.add_buffer(join(name, "running_mean"), v(0.0));
        store.add_buffer(join(name, "running_var"), v(1.0));
        store.add_int_buffer(join(name, "num_batches_tracked"), ArrayD::from_elem(IxDyn(&[]), 0));
        BatchNorm { name: name.to_string() }
    }

    /// Normalises `x [B, C, ...]`; in train mode updates the running statistics and counts
    /// the batch.
    pub fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>) -> Var<T> {
        self.apply(c, x, false)
    }

    /// `relu(forward(x))`, as one op ([`ops::batch_norm_relu`], equal to the two bit for
    /// bit); the two ops under `--reference-ops`.
    pub fn forward_relu<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>) -> Var<T> {
        // fused: the ReLU inside the batch norm; reference: the two ops
        let fused = |c: &mut Ctx<'_, T>| self.apply(c, x, true);
        let reference = |c: &mut Ctx<'_, T>| self.apply(c, x, false).relu();
        let f: &dyn Fn(&mut Ctx<'_, T>) -> Var<T> = c.kernels.pick(&fused, &reference);
        f(c)
    }

    fn apply<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>, relu: bool) -> Var<T> {
        let (mk, vk) = (join(&self.name, "running_mean"), join(&self.name, "running_var"));
        let (mut rm, mut rv) = (c.store.buffer(&mk).clone(), c.store.buffer(&vk).clone());
        let (w, b) = (c.param(&join(&self.name, "weight")).clone(), c.param(&join(&self.name, "bias")).clone());
        let bn = if relu { ops::batch_norm_relu } else { ops::batch_norm };
        let y = bn(x, Some(&w), Some(&b), &mut rm, &mut rv, c.train, BN_MOMENTUM, BN_EPS);
        if c.train {
            *c.store.buffer_mut(&mk) = rm;
            *c.store.buffer_mut(&vk) = rv;
            c.store.int_buffer_mut(&join(&self.name, "num_batches_tracked")).mapv_inplace(|n| n + 1);
        }
        y
    }
}

/// `[conv, bn]` under `{name}.0` and `{name}.1`.
#[derive(Clone, Debug)]
pub struct ConvBn {
    pub conv: Conv,
    pub bn: BatchNorm,
}

impl ConvBn {
    pub fn new<T: Float>(store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, name: &str, s: ConvSpec) -> ConvBn {
        let conv = Conv::new(store, rng, &join(name, "0"), s);
        ConvBn { conv, bn: BatchNorm::new(store, &join(name, "1"), s.cout) }
    }

    /// Conv then batch norm, under explicit names (`BasicConv2d` uses `conv` / `bn`).
    pub fn named<T: Float>(
        store: &mut ParamStore<T>,
        rng: &mut ChaCha8Rng,
        conv: &str,
        bn: &str,
        s: ConvSpec,
    ) -> ConvBn {
        ConvBn { conv: Conv::new(store, rng, conv, s), bn: BatchNorm::new(store, bn, s.cout) }
    }

    /// Conv then batch norm. In inference (eval mode on a graph that records nothing) the
    /// batch norm is folded into the convolution: `conv(x, w s) + (beta - mean s + bias s)`
    /// with `s = gamma / sqrt(var + eps)` per output channel is the same function with one
    /// pass over the output fewer. A recording graph keeps the two ops, so gradients in
    /// eval mode are those of the unfolded network.
    pub fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>) -> Var<T> {
        if c.train || x.graph().is_recording() {
            let y = self.conv.forward(c, x);
            return self.bn.forward(c, &y);
        }
        self.folded(c, x, false)
    }

    /// `relu(forward(x))`: batch norm and ReLU as one op when they are two
    /// ([`BatchNorm::forward_relu`]); in inference the ReLU fused into the folded
    /// convolution ([`Conv::apply_relu`]), the same values.
    pub fn forward_relu<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>) -> Var<T> {
        if c.train || x.graph().is_recording() {
            let y = self.conv.forward(c, x);
            return self.bn.forward_relu(c, &y);
        }
        self.folded(c, x, true)
    }

    /// `act(forward(x))`: [`ConvBn::forward_relu`] for ReLU (fused), the two ops for Mish.
    pub fn forward_act<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>, act: Act) -> Var<T> {
        match act {
            Act::Relu => self.forward_relu(c, x),
            Act::Mish => self.forward(c, x).mish(),
        }
    }

    /// The convolution with the batch norm folded in (eval mode, nothing recorded), through
    /// `relu` where set.
    fn folded<T: Float>(&self, c: &mut Ctx<'_, T>, x: &Var<T>, relu: bool) -> Var<T> {
        let (bn, conv) = (&self.bn.name, &self.conv.name);
        let f64s = |a: &ArrayD<T>| a.iter().map(|v| v.as_f64()).collect::<Vec<f64>>();
        let (gamma, beta) = (f64s(c.store.param(&join(bn, "weight"))), f64s(c.store.param(&join(bn, "bias"))));
        let (mean, var) =
            (f64s(c.store.buffer(&join(bn, "running_mean"))), f64s(c.store.buffer(&join(bn, "running_var"))));
        let scale: Vec<f64> = gamma.iter().zip(&var).map(|(g, v)| g / (v + BN_EPS).sqrt()).collect();
        let conv_bias = if self.conv.bias { f64s(c.store.param(&join(conv, "bias"))) } else { vec![0.0; scale.len()] };
        let shift: Vec<T> =
            (0..scale.len()).map(|o| T::from_f64(beta[o] + (conv_bias[o] - mean[o]) * scale[o])).collect();
        let mut w = c.store.param(&join(conv, "weight")).as_standard_layout().into_owned();
        // the output-channel axis: 0 of a convolution's weight, 1 of a transposed one's
        let axis = usize::from(self.conv.transpose.is_some());
        let (n, inner) = (w.shape()[axis], w.shape()[axis + 1..].iter().product::<usize>());
        for (i, v) in w.as_slice_mut().expect("standard layout").chunks_mut(inner).enumerate() {
            let sc = T::from_f64(scale[i % n]);
            v.iter_mut().for_each(|v| *v = *v * sc);
        }
        let g = x.graph();
        let shift = g.constant(ArrayD::from_shape_vec(IxDyn(&[n]), shift).expect("[cout]"));
        if relu {
            return self.conv.apply_relu(x, &g.constant(w), Some(&shift));
        }
        self.conv.apply(x, &g.constant(w), Some(&shift))
    }
}

/// GwcNet's `convbn`: padding `dil` when dilated, else `pad`.
pub fn convbn_2d<T: Float>(
    store: &mut ParamStore<T>,
    rng: &mut ChaCha8Rng,
    name: &str,
    (cin, cout, k, s, pad, dil): (usize, usize, usize, usize, usize, usize),
    init: Init,
) -> ConvBn {
    let p = if dil > 1 { dil } else { pad };
    ConvBn::new(store, rng, name, ConvSpec::new(2, cin, cout, k, s, p, init).dilation(dil))
}

/// GwcNet's `convbn_3d`.
pub fn convbn_3d<T: Float>(
    store: &mut ParamStore<T>,
    rng: &mut ChaCha8Rng,
    name: &str,
    (cin, cout, k, s, pad): (usize, usize, usize, usize, usize),
) -> ConvBn {
    ConvBn::new(store, rng, name, ConvSpec::new(3, cin, cout, k, s, pad, Init::Official))
}
