//! Grouped convolutions (`groups > 1`, PyTorch's `groups`): the input channels split into
//! `groups` equal blocks, each convolved with its own block of `cout / groups` filters of
//! `cin / groups` channels (`w [cout, cin / groups, k]`). Depthwise ones (one input
//! channel per group, MobileNet's) take the direct kernels of `depthwise.rs`; any other
//! grouping runs the ungrouped engine once per group on that group's channels, so every
//! route of `plan.rs` serves it.
//!
//! `g` is one group's geometry (`g.cin = cin / groups`, `g.cout = cout / groups`).

use autograd::Float;

use super::depthwise;
use super::engine;
use super::geometry::Geom;

/// Channel block `i` of `n`-channel blocks in a `[B, groups * n, p]` buffer, gathered into
/// `[B, n, p]`.
fn gather<T: Float>(v: &[T], batch: usize, groups: usize, n: usize, p: usize, i: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(batch * n * p);
    for b in 0..batch {
        out.extend_from_slice(&v[((b * groups + i) * n) * p..][..n * p]);
    }
    out
}

/// The inverse of [`gather`]: `[B, n, p]` into block `i` of `dst`.
fn scatter<T: Float>(dst: &mut [T], src: &[T], batch: usize, groups: usize, n: usize, p: usize, i: usize) {
    for b in 0..batch {
        dst[((b * groups + i) * n) * p..][..n * p].copy_from_slice(&src[b * n * p..][..n * p]);
    }
}

/// `y [B, cout, out] = conv(x [B, cin, inp], w, groups) + bias`.
pub fn forward<T: Float>(g: &Geom, groups: usize, batch: usize, x: &[T], w: &[T], bias: Option<&[T]>) -> Vec<T> {
    if g.cin == 1 {
        return depthwise::forward(g, batch, groups, x, w, bias);
    }
    let (wn, pout) = (g.cout * g.ck(), g.pout());
    let mut y = vec![T::zero(); batch * groups * g.cout * pout];
    for i in 0..groups {
        let xg = gather(x, batch, groups, g.cin, g.pin(), i);
        let bg = bias.map(|b| &b[i * g.cout..(i + 1) * g.cout]);
        let yg = engine::forward(g, batch, &xg, &w[i * wn..(i + 1) * wn], bg);
        scatter(&mut y, &yg, batch, groups, g.cout, pout, i);
    }
    y
}

/// The input and weight gradients of [`forward`] for `dy`, each where asked for.
#[allow(clippy::too_many_arguments)] // the engine's backward and the groups
pub fn backward<T: Float>(
    g: &Geom,
    groups: usize,
    batch: usize,
    x: &[T],
    w: &[T],
    dy: &[T],
    need_dx: bool,
    need_dw: bool,
) -> (Option<Vec<T>>, Option<Vec<T>>) {
    if g.cin == 1 {
        let dx = need_dx.then(|| depthwise::input_grad(g, batch, groups, w, dy));
        let dw = need_dw.then(|| depthwise::weight_grad(g, batch, groups, x, dy));
        return (dx, dw);
    }
    let (wn, pin, pout) = (g.cout * g.ck(), g.pin(), g.pout());
    let mut dx = need_dx.then(|| vec![T::zero(); batch * groups * g.cin * pin]);
    let mut dw = need_dw.then(|| Vec::with_capacity(groups * wn));
    for i in 0..groups {
        let xg = gather(x, batch, groups, g.cin, pin, i);
        let dyg = gather(dy, batch, groups, g.cout, pout, i);
        let (dxg, dwg) = engine::backward(g, batch, Some(&xg), &w[i * wn..(i + 1) * wn], &dyg, need_dx, need_dw);
        if let (Some(dx), Some(dxg)) = (dx.as_mut(), dxg) {
            scatter(dx, &dxg, batch, groups, g.cin, pin, i);
        }
        if let (Some(dw), Some(dwg)) = (dw.as_mut(), dwg) {
            dw.extend_from_slice(&dwg);
        }
    }
    (dx, dw)
}
