//! Convolutions and transposed convolutions, 2-D and 3-D, in PyTorch's layouts
//! (`x` NC(D)HW, conv weight `[cout, cin, k..]`, transposed-conv weight `[cin, cout, k..]`).
//!
//! Forward and backward share one engine (`engine.rs`): a convolution's backward is its
//! input gradient (col2im of `w^T dy`) and its weight gradient (`dy col^T`); a transposed
//! convolution is the adjoint of the convolution with the same weight, so its forward is
//! that input gradient and its input gradient is that forward (burn's derivation, once for
//! 2-D and 3-D).
//!
//! Which kernel runs a pass is decided in one place, `plan.rs` (its table lists every
//! route by shape, pass, dtype and CPU); `engine.rs` matches on the plan. The routes:
//! im2col tiles and GEMM (`engine.rs`, `im2col.rs`; f64 and CPUs without AVX2), and in f32
//! on AVX-512 or AVX2 (`simd/`): Winograd F(2x2x2, 3x3x3), F(2x4x4, 3x3x3), F(2x2, 3x3)
//! and F(4x4, 3x3) (`winograd/`; which of them by [`Accuracy`] and
//! shape), dilated Winograd on the input's phases (`dilated.rs`), the stride-2 Winograd
//! (`winograd/s2/`), the lane kernel (`lanes.rs`, `lane_kernel.rs`), the phase kernels
//! (`phase.rs`, on the tile kernel `kernel.rs`, the dot kernel `dot_kernel.rs` and the
//! outer-product kernel `outer_kernel.rs`) and whole-batch GEMMs for few output positions
//! (`gemm.rs`). The test switches (routes off, the broken
//! variants) are `knobs.rs`, behind the `test-hooks` feature.

mod depthwise;
#[cfg(target_arch = "x86_64")]
mod dilated;
mod dot_kernel;
mod engine;
#[cfg(target_arch = "x86_64")]
mod gemm;
pub mod geometry;
mod grouped;
mod im2col;
pub mod kernel;
pub mod knobs;
#[cfg(target_arch = "x86_64")]
mod lane_kernel;
pub mod lanes;
mod outer_kernel;
pub mod phase;
pub mod plan;
pub mod simd;
#[cfg(test)]
mod tests;
pub mod winograd;

use std::cell::Cell;

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Float, Var};

use autograd::shape::standard_slice;
pub use geometry::tile_len;
use geometry::{conv_out, conv_transpose_out, to3, Geom};

/// The signature the two weight-gradient kernels share, `dot_kernel::dot_gemm` and
/// `outer_kernel::outer_gemm` (see the first for the arguments), so that a caller picks one.
type GradKernel = unsafe fn(usize, usize, *const f32, usize, &[usize], *const f32, &[usize], &[usize], *mut f32, usize);

/// How f32 convolutions trade accuracy for speed. Both give the same bits for the same
/// input, threads and CPU kind; f64 always takes the direct convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Accuracy {
    /// The fastest kernels: 2-D 3x3 forwards (and input gradients) by Winograd F(4x4, 3x3),
    /// 3x3x3 ones by F(2x4x4, 3x3x3) where it pays. Their f32 error against the f64
    /// convolution is 2-7x PyTorch's direct f32 convolution's on the parity cases (2.2-3.1x
    /// at the outputs of whole networks), well inside the parity rule.
    #[default]
    Fast,
    /// F(2x2, 3x3) and F(2x2x2, 3x3x3) only (coefficients 0, +-1/2, +-1): the f32 error
    /// stays within 2x of PyTorch's on every op and network case (`tests/parity_*.rs`), at
    /// 10-20% more time for a GwcNet-GC step.
    Accurate,
}

static ACCURACY: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

thread_local! {
    /// This thread's choice over the process's ([`with_accuracy`]).
    static ACCURACY_HERE: Cell<Option<Accuracy>> = const { Cell::new(None) };
}

/// Sets the accuracy of every f32 convolution of the process (the CLI's `--conv`).
pub fn set_accuracy(a: Accuracy) {
    ACCURACY.store(a == Accuracy::Accurate, std::sync::atomic::Ordering::Relaxed);
}

/// Runs `f` with the convolutions called from this thread at accuracy `a` (tests that
/// compare the two settings side by side in one process).
pub fn with_accuracy<R>(a: Accuracy, f: impl FnOnce() -> R) -> R {
    let previous = ACCURACY_HERE.with(|c| c.replace(Some(a)));
    let r = f();
    ACCURACY_HERE.with(|c| c.set(previous));
    r
}

/// The accuracy in force for convolutions called from this thread.
pub fn accuracy() -> Accuracy {
    ACCURACY_HERE.with(|c| c.get()).unwrap_or(if ACCURACY.load(std::sync::atomic::Ordering::Relaxed) {
        Accuracy::Accurate
    } else {
        Accuracy::Fast
    })
}

thread_local! {
    /// Multiply-adds counted instead of computed, while [`count_macs`] runs.
    static COUNTING: Cell<Option<u64>> = const { Cell::new(None) };
}

/// Runs `f` with every convolution on this thread counting its multiply-adds instead of
/// computing them (outputs and gradients are zeros); returns `f`'s result and the count.
/// `scve info` measures a network's work this way, from its actual definition.
pub fn count_macs<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let previous = COUNTING.with(|c| c.replace(Some(0)));
    let r = f();
    let n = COUNTING.with(|c| c.replace(previous)).unwrap_or(0);
    (r, n)
}

/// In counting mode: adds `macs` and returns true (the caller skips the arithmetic).
fn counted(macs: usize) -> bool {
    COUNTING.with(|c| match c.get() {
        Some(n) => {
            c.set(Some(n + macs as u64));
            true
        }
        None => false,
    })
}

fn array<T: Float>(shape: &[usize], data: Vec<T>) -> ArrayD<T> {
    ArrayD::from_shape_vec(IxDyn(shape), data).expect("kernel output matches its shape")
}

/// Checks ranks and the bias, returns (batch, spatial rank).
fn check_ranks<T: Float>(op: &str, n: usize, x: &Var<T>, w: &Var<T>, b: Option<&Var<T>>, bias_len: usize) -> usize {
    assert!(
        x.ndim() == n + 2 && w.ndim() == n + 2,
        "{op}: input {:?} and weight {:?} must both have {} axes",
        x.shape(),
        w.shape(),
        n + 2
    );
    if let Some(b) = b {
        assert_eq!(b.shape(), [bias_len], "{op}: bias {:?} for {bias_len} output channels", b.shape());
    }
    x.shape()[0]
}

/// Convolution over `n` spatial axes (2 or 3); through `relu` where that names the fused
/// op (on a graph that records, the convolution and then `relu`, two ops as before).
#[allow(clippy::too_many_arguments)]
fn conv_nd<T: Float>(
    op: &'static str,
    x: &Var<T>,
    w: &Var<T>,
    b: Option<&Var<T>>,
    stride: &[usize],
    padding: &[usize],
    dilation: &[usize],
    groups: usize,
    relu: Option<&'static str>,
) -> Var<T> {
    if relu.is_some() && (x.graph().is_recording() || groups > 1) {
        return conv_nd(op, x, w, b, stride, padding, dilation, groups, None).relu();
    }
    let n = stride.len();
    let batch = check_ranks(op, n, x, w, b, w.shape().first().copied().unwrap_or(0));
    let (xs, ws) = (x.shape(), w.shape());
    assert!(groups > 0, "{op}: groups must be positive");
    assert!(
        xs[1] % groups == 0 && ws[0] % groups == 0,
        "{op}: {groups} groups must divide the input's {} channels (input {xs:?}) and the weight's {} output \
         channels (weight {ws:?})",
        xs[1],
        ws[0]
    );
    assert_eq!(
        xs[1],
        ws[1] * groups,
        "{op}: input {xs:?} has {} channels, weight {ws:?} with {groups} groups expects {}",
        xs[1],
        ws[1] * groups
    );
    assert!(stride.iter().chain(dilation).all(|&v| v > 0), "{op}: stride and dilation must be positive");
    let cout = ws[0];
    // one group's geometry: the whole convolution when `groups` is 1
    let mut g = Geom {
        cin: ws[1],
        cout: cout / groups,
        inp: to3(op, "input size", &xs[2..], n, 1),
        out: [1; 3],
        k: to3(op, "kernel size", &ws[2..], n, 1),
        stride: to3(op, "stride", stride, n, 1),
        pad: to3(op, "padding", padding, n, 0),
        dil: to3(op, "dilation", dilation, n, 1),
    };
    for a in 0..3 {
        g.out[a] = conv_out(g.inp[a], g.k[a], g.stride[a], g.pad[a], g.dil[a]).unwrap_or_else(|| {
            panic!("{op}: kernel {ws:?} (dilation {dilation:?}) does not fit input {xs:?} with padding {padding:?}")
        });
    }
    let mut out_shape = vec![batch, cout];
    out_shape.extend_from_slice(&g.out[3 - n..]);
    let bias = b.map(|b| standard_slice(b.value()).into_owned());
    let macs = batch * groups * g.macs();
    let y = if counted(macs) {
        vec![T::zero(); batch * cout * g.pout()]
    } else {
        let (xs, ws) = (standard_slice(x.value()), standard_slice(w.value()));
        if groups > 1 {
            grouped::forward(&g, groups, batch, &xs, &ws, bias.as_deref())
        } else {
            let forward = if relu.is_some() { engine::forward_relu } else { engine::forward };
            forward(&g, batch, &xs, &ws, bias.as_deref())
        }
    };
    let inputs: Vec<&Var<T>> = [Some(x), Some(w), b].into_iter().flatten().collect();
    let attrs = || conv_attrs(w, stride, padding, dilation, ("group", autograd::lower::Attr::Int(groups as i64)));
    if let Some(name) = relu {
        // the regions the tape's `relu` would note from its input, read off its output
        // (`y > 0` exactly where the input is); nothing is recorded, so no backward exists
        x.graph().note_kink("relu", || y.iter().map(|&v| u32::from(v > T::zero())));
        let never = move |_: ArrayD<T>, _: &[bool]| -> Vec<Option<ArrayD<T>>> {
            unreachable!("{name}: fused only on a graph that records nothing")
        };
        let out = x.graph().op(name, array(&out_shape, y), &inputs, never);
        return lower_conv(out, &inputs, "Conv", attrs, true);
    }
    let (xv, wv) = (x.shared(), w.shared());
    let lowered = |out| lower_conv(out, &inputs, "Conv", attrs, false);
    lowered(x.graph().op(op, array(&out_shape, y), &inputs, move |dy, need| {
        let dy = standard_slice(&dy);
        let (dx, dw) = if counted(macs * (usize::from(need[0]) + usize::from(need[1]))) {
            let zeros = |n: usize, on: bool| on.then(|| vec![T::zero(); n]);
            (zeros(xv.len(), need[0]), zeros(wv.len(), need[1]))
        } else if groups > 1 {
            grouped::backward(&g, groups, batch, &standard_slice(&xv), &standard_slice(&wv), &dy, need[0], need[1])
        } else {
            engine::backward(&g, batch, Some(&standard_slice(&xv)), &standard_slice(&wv), &dy, need[0], need[1])
        };
        let mut grads = vec![dx.map(|d| array(xv.shape(), d)), dw.map(|d| array(wv.shape(), d))];
        if need.len() == 3 {
            grads.push(need[2].then(|| array(&[cout], engine::bias_grad(&dy, batch, cout, g.pout()))));
        }
        grads
    }))
}

/// Notes `out`'s ONNX lowering ([`autograd::lower`]): `op` over x, w (and the bias) with
/// the attributes `attrs` builds, then a Relu where `relu`. Nothing is built unless the
/// graph traces, so training pays nothing for it.
fn lower_conv<T: Float>(
    out: Var<T>,
    inputs: &[&Var<T>],
    op: &'static str,
    attrs: impl FnOnce() -> Vec<(&'static str, autograd::lower::Attr)>,
    relu: bool,
) -> Var<T> {
    out.graph().lower(&out, |l| {
        let ins: Vec<autograd::lower::Val> = inputs.iter().map(|v| l.input(v)).collect();
        let y = l.node(op, &ins, attrs());
        if relu {
            l.node("Relu", &[y], vec![])
        } else {
            y
        }
    });
    out
}

/// The attributes Conv and ConvTranspose share, then `last` (Conv's `group`,
/// ConvTranspose's `output_padding`).
fn conv_attrs<T: Float>(
    w: &Var<T>,
    stride: &[usize],
    padding: &[usize],
    dilation: &[usize],
    last: (&'static str, autograd::lower::Attr),
) -> Vec<(&'static str, autograd::lower::Attr)> {
    use autograd::lower::{ints, pads, Attr};
    vec![
        ("kernel_shape", Attr::Ints(ints(&w.shape()[2..]))),
        ("strides", Attr::Ints(ints(stride))),
        ("pads", Attr::Ints(pads(padding, padding))),
        ("dilations", Attr::Ints(ints(dilation))),
        last,
    ]
}

/// Transposed convolution over `n` spatial axes: the adjoint of `conv_nd` with weight `w`.
#[allow(clippy::too_many_arguments)]
fn conv_transpose_nd<T: Float>(
    op: &'static str,
    x: &Var<T>,
    w: &Var<T>,
    b: Option<&Var<T>>,
    stride: &[usize],
    padding: &[usize],
    output_padding: &[usize],
    dilation: &[usize],
) -> Var<T> {
    let n = stride.len();
    let batch = check_ranks(op, n, x, w, b, w.shape().get(1).copied().unwrap_or(0));
    let (xs, ws) = (x.shape(), w.shape());
    assert_eq!(xs[1], ws[0], "{op}: input {xs:?} has {} channels, weight {ws:?} expects {}", xs[1], ws[0]);
    assert!(stride.iter().chain(dilation).all(|&v| v > 0), "{op}: stride and dilation must be positive");
    let op3 = to3(op, "output_padding", output_padding, n, 0);
    // The convolution whose adjoint this is maps y-shaped [B, cout_t, out] to x-shaped
    // [B, cin_t, in] with the same weight tensor [cin_t, cout_t, k].
    let mut g = Geom {
        cin: ws[1],
        cout: ws[0],
        inp: [1; 3],
        out: to3(op, "input size", &xs[2..], n, 1),
        k: to3(op, "kernel size", &ws[2..], n, 1),
        stride: to3(op, "stride", stride, n, 1),
        pad: to3(op, "padding", padding, n, 0),
        dil: to3(op, "dilation", dilation, n, 1),
    };
    #[allow(clippy::needless_range_loop)] // one index over four per-axis arrays
    for a in 0..3 {
        assert!(
            op3[a] < g.stride[a].max(g.dil[a]),
            "{op}: output_padding {output_padding:?} must be smaller than stride {stride:?} or dilation {dilation:?}"
        );
        g.inp[a] = conv_transpose_out(g.out[a], g.k[a], g.stride[a], g.pad[a], g.dil[a], op3[a])
            .unwrap_or_else(|| panic!("{op}: input {xs:?} with weight {ws:?} and padding {padding:?} gives no output"));
    }
    let mut out_shape = vec![batch, g.cin];
    out_shape.extend_from_slice(&g.inp[3 - n..]);
    let macs = batch * g.macs();
    let mut y = if counted(macs) {
        vec![T::zero(); batch * g.cin * g.pin()]
    } else {
        let (y, _) =
            engine::backward(&g, batch, None, &standard_slice(w.value()), &standard_slice(x.value()), true, false);
        y.expect("input gradient requested")
    };
    if let Some(b) = b {
        let bias = standard_slice(b.value());
        for (i, block) in y.chunks_mut(g.pin()).enumerate() {
            let b = bias[i % g.cin];
            block.iter_mut().for_each(|v| *v += b);
        }
    }
    let (xv, wv) = (x.shared(), w.shared());
    let inputs: Vec<&Var<T>> = [Some(x), Some(w), b].into_iter().flatten().collect();
    let attrs = || {
        let op = autograd::lower::Attr::Ints(autograd::lower::ints(output_padding));
        conv_attrs(w, stride, padding, dilation, ("output_padding", op))
    };
    let lowered = |out| lower_conv(out, &inputs, "ConvTranspose", attrs, false);
    lowered(x.graph().op(op, array(&out_shape, y), &inputs, move |dy, need| {
        let dy = standard_slice(&dy);
        let wc = standard_slice(&wv);
        let (dx, dw) = if counted(macs * (usize::from(need[0]) + usize::from(need[1]))) {
            (need[0].then(|| ArrayD::zeros(xv.raw_dim())), need[1].then(|| ArrayD::zeros(wv.raw_dim())))
        } else {
            // the input gradient is the convolution's forward of dy, the weight gradient
            // its weight gradient with dy as the input: one split of dy serves both
            let (dx, dw) = engine::forward_and_weight_grad(&g, batch, &dy, &wc, &standard_slice(&xv), need[0], need[1]);
            (dx.map(|d| array(xv.shape(), d)), dw.map(|d| array(wv.shape(), d)))
        };
        let mut grads = vec![dx, dw];
        if need.len() == 3 {
            grads.push(need[2].then(|| array(&[g.cin], engine::bias_grad(&dy, batch, g.cin, g.pin()))));
        }
        grads
    }))
}

/// 2-D convolution: `x [B, cin, H, W]`, `w [cout, cin, kh, kw]`, `b [cout]` ->
/// `[B, cout, H', W']`, `H' = (H + 2p - d(k-1) - 1) / s + 1`.
pub fn conv2d<T: Float>(
    x: &Var<T>,
    w: &Var<T>,
    b: Option<&Var<T>>,
    stride: [usize; 2],
    padding: [usize; 2],
    dilation: [usize; 2],
) -> Var<T> {
    conv_nd("conv2d", x, w, b, &stride, &padding, &dilation, 1, None)
}

/// Grouped 2-D convolution (PyTorch's `groups`): `x [B, cin, H, W]`,
/// `w [cout, cin / groups, kh, kw]`, `b [cout]` -> `[B, cout, H', W']`; output channels
/// `j cout/groups ..` see input channels `j cin/groups ..` alone. `groups = cin` (and
/// `cout` a multiple of it) is the depthwise convolution, on its own direct kernels.
/// `groups = 1` is [`conv2d`].
pub fn conv2d_grouped<T: Float>(
    x: &Var<T>,
    w: &Var<T>,
    b: Option<&Var<T>>,
    stride: [usize; 2],
    padding: [usize; 2],
    dilation: [usize; 2],
    groups: usize,
) -> Var<T> {
    conv_nd("conv2d", x, w, b, &stride, &padding, &dilation, groups, None)
}

/// `relu(conv2d(x, w, b, ..))`: on a graph that records nothing (inference), one op whose
/// ReLU runs inside the convolution's output transform where Winograd computes it (else
/// one pass over the output), the values the two ops give bit for bit; on a recording
/// graph, the two ops.
pub fn conv2d_relu<T: Float>(
    x: &Var<T>,
    w: &Var<T>,
    b: Option<&Var<T>>,
    stride: [usize; 2],
    padding: [usize; 2],
    dilation: [usize; 2],
) -> Var<T> {
    conv_nd("conv2d", x, w, b, &stride, &padding, &dilation, 1, Some("conv2d_relu"))
}

/// 3-D convolution: `x [B, cin, D, H, W]`, `w [cout, cin, kd, kh, kw]`, `b [cout]` ->
/// `[B, cout, D', H', W']`.
pub fn conv3d<T: Float>(
    x: &Var<T>,
    w: &Var<T>,
    b: Option<&Var<T>>,
    stride: [usize; 3],
    padding: [usize; 3],
    dilation: [usize; 3],
) -> Var<T> {
    conv_nd("conv3d", x, w, b, &stride, &padding, &dilation, 1, None)
}

/// `relu(conv3d(x, w, b, ..))`, fused where nothing records (see [`conv2d_relu`]).
pub fn conv3d_relu<T: Float>(
    x: &Var<T>,
    w: &Var<T>,
    b: Option<&Var<T>>,
    stride: [usize; 3],
    padding: [usize; 3],
    dilation: [usize; 3],
) -> Var<T> {
    conv_nd("conv3d", x, w, b, &stride, &padding, &dilation, 1, Some("conv3d_relu"))
}

/// 2-D transposed convolution: `x [B, cin, H, W]`, `w [cin, cout, kh, kw]`, `b [cout]` ->
/// `[B, cout, H', W']`, `H' = (H - 1) s - 2p + d(k-1) + output_padding + 1`.
pub fn conv_transpose2d<T: Float>(
    x: &Var<T>,
    w: &Var<T>,
    b: Option<&Var<T>>,
    stride: [usize; 2],
    padding: [usize; 2],
    output_padding: [usize; 2],
    dilation: [usize; 2],
) -> Var<T> {
    conv_transpose_nd("conv_transpose2d", x, w, b, &stride, &padding, &output_padding, &dilation)
}

/// 3-D transposed convolution: `x [B, cin, D, H, W]`, `w [cin, cout, kd, kh, kw]`,
/// `b [cout]` -> `[B, cout, D', H', W']`.
pub fn conv_transpose3d<T: Float>(
    x: &Var<T>,
    w: &Var<T>,
    b: Option<&Var<T>>,
    stride: [usize; 3],
    padding: [usize; 3],
    output_padding: [usize; 3],
    dilation: [usize; 3],
) -> Var<T> {
    conv_transpose_nd("conv_transpose3d", x, w, b, &stride, &padding, &output_padding, &dilation)
}
