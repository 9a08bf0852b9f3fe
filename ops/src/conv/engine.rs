//! The convolution kernels: forward, input gradient and weight gradient of a 3-D
//! convolution on contiguous NC(D)HW buffers, by im2col in tiles and GEMM.
//!
//! Work items are (image, tile of [`tile_len`] output positions). They are split into fixed
//! groups, one per thread; each group reuses one column buffer (memory stays bounded by
//! `threads * cin * kvol * tile`, never a full im2col). The GEMM shapes put the long
//! axis (tile positions) or the 27x longer `cin * kvol` first, where the kernel is fastest:
//! - forward:      `y^T[len, cout]     = col^T[len, ck] * w^T[ck, cout]`  (written into y)
//! - weight grad:  `dw[cout, ck]      += dy[cout, len] * col^T[len, ck]`
//! - input grad:   `dcol^T[len, ck]    = dy^T[len, cout] * w[cout, ck]`, then col2im.
//!
//! A transposed convolution is the adjoint of a convolution: its forward is this input
//! gradient and its input gradient is this forward (see `conv/mod.rs`).
//!
//! That general path is f64's (so f64 parity stays exact) and f32's without AVX2. In
//! f32 on AVX-512 or AVX2 (`simd/`) the passes skip im2col and col2im, on the kernel that
//! `plan.rs` picks (its table says which runs for which shape and pass): Winograd
//! (`winograd/`), dilated Winograd (`dilated.rs`), the stride-2
//! Winograd (`winograd/s2/`), the lane kernel (`lanes.rs`), the phase kernels
//! (`phase.rs`) or, for few output positions, whole-batch GEMMs (`gemm.rs`); the general path's tiles then still run on the tile kernel
//! (`kernel.rs`). This file matches on the plan.

use autograd::ndarray::{ArrayView2, ArrayViewMut2, ShapeBuilder};
use autograd::{gemm_serial, Float};

use super::geometry::{tile_len, transposed, Geom};
use super::im2col::{col2im, im2col};
use super::plan::{plan, Dtype, Isa, Pass, Plan, Route};
use crate::parallel::{for_groups, SharedMut};

/// (image, first position, length) of every tile.
fn tiles(g: &Geom, batch: usize, tile: usize) -> Vec<(usize, usize, usize)> {
    let p = g.pout();
    (0..batch).flat_map(|b| (0..p).step_by(tile).map(move |p0| (b, p0, tile.min(p - p0)))).collect()
}

/// `y [B, cout, out] = conv(x [B, cin, inp], w [cout, cin, k]) + bias`.
pub fn forward<T: Float>(g: &Geom, batch: usize, x: &[T], w: &[T], bias: Option<&[T]>) -> Vec<T> {
    #[cfg(target_arch = "x86_64")]
    if let Some(y) = forward_fast(g, batch, x, w, bias) {
        return y;
    }
    let (ck, pout, pin) = (g.ck(), g.pout(), g.pin());
    let mut y = vec![T::zero(); batch * g.cout * pout];
    let tile = tile_len(ck);
    let items = tiles(g, batch, tile);
    let yp = SharedMut(y.as_mut_ptr());
    let wt = ArrayView2::from_shape((ck, g.cout).strides((1, ck)), w).expect("w^T view");
    // f32 on AVX-512 or AVX2: the tile kernel, on the weight transposed once to [ck, cout]
    let fast = as_f32(w).filter(|_| super::kernel::enabled());
    let wt32: Option<Vec<f32>> = fast.map(|w| transposed(w, g.cout, ck));
    let bias32 = bias.and_then(as_f32);
    for_groups(items.len(), |_, range| {
        let mut col = vec![T::zero(); ck * tile];
        // the kernel's row offsets into `col`: only a partial last tile changes them
        let (mut offs, mut offs_len) = (Vec::new(), 0);
        for &(b, p0, len) in &items[range] {
            im2col(g, &x[b * g.cin * pin..(b + 1) * g.cin * pin], p0, len, &mut col);
            #[cfg(target_arch = "x86_64")]
            if let Some(wt32) = &wt32 {
                let col32 = as_f32(&col[..ck * len]).expect("T is f32");
                if offs_len != len {
                    (offs, offs_len) = (super::kernel::strided_rows(ck, len), len);
                }
                // SAFETY: the kernel is available (checked above); tiles cover disjoint
                // output positions of image b's [cout, pout] block.
                unsafe {
                    let out = (yp.get() as *mut f32).add(b * g.cout * pout + p0);
                    super::kernel::tile_gemm(len, col32.as_ptr(), &offs, g.cout, wt32, bias32, out, pout);
                }
                continue;
            }
            let a = ArrayView2::from_shape((len, ck).strides((1, len)), &col[..ck * len]).expect("col^T view");
            // SAFETY: tiles cover disjoint output positions, so no two threads write the
            // same element of y; the view stays within image b's [cout, pout] block.
            let mut c = unsafe {
                ArrayViewMut2::from_shape_ptr((len, g.cout).strides((1, pout)), yp.get().add(b * g.cout * pout + p0))
            };
            gemm_serial(T::one(), &a, &wt, T::zero(), &mut c);
            if let Some(bias) = bias {
                for (co, &bv) in bias.iter().enumerate() {
                    c.column_mut(co).mapv_inplace(|v| v + bv);
                }
            }
        }
    });
    y
}

/// [`forward`] through `relu`, every output as the tape's `relu` gives it (`y` where `y >
/// 0`, else `+0`): inside the Winograd output transforms where they run (f32 3x3(x3)
/// kernels of stride 1, and the stride-2 forward's), so no pass over the output is added;
/// else one pass after the forward.
pub fn forward_relu<T: Float>(g: &Geom, batch: usize, x: &[T], w: &[T], bias: Option<&[T]>) -> Vec<T> {
    #[cfg(target_arch = "x86_64")]
    if let (Some(x32), Some(w32)) = (as_f32(x), as_f32(w)) {
        let bias32 = bias.map(|b| as_f32(b).expect("bias has the input's type"));
        match plan(g, Pass::Forward, Dtype::F32, Isa::here()) {
            Plan::Run(Route::Winograd) => {
                return into_t(super::winograd::forward_relu(g, batch, x32, w32, bias32, true))
            }
            Plan::Run(Route::WinogradS2) => {
                return into_t(super::winograd::s2::forward(g, batch, x32, w32, bias32, true))
            }
            _ => {}
        }
    }
    let mut y = forward(g, batch, x, w, bias);
    let (n, yp) = (y.len(), SharedMut(y.as_mut_ptr()));
    const BLOCK: usize = 1 << 16;
    for_groups(n.div_ceil(BLOCK), |_, blocks| {
        for k in blocks {
            // SAFETY: block k of y, which no other group touches
            let block = unsafe { std::slice::from_raw_parts_mut(yp.get().add(k * BLOCK), BLOCK.min(n - k * BLOCK)) };
            block.iter_mut().for_each(|v| {
                if !(*v > T::zero()) {
                    *v = T::zero()
                }
            });
        }
    });
    y
}

/// The f32 forward on the route [`plan`] picks, `None` for the tiles.
#[cfg(target_arch = "x86_64")]
fn forward_fast<T: Float>(g: &Geom, batch: usize, x: &[T], w: &[T], bias: Option<&[T]>) -> Option<Vec<T>> {
    let (x32, w32) = (as_f32(x)?, as_f32(w)?);
    let bias32 = bias.map(|b| as_f32(b).expect("bias has the input's type"));
    let Plan::Run(route) = plan(g, Pass::Forward, Dtype::F32, Isa::here()) else { unreachable!("a forward runs") };
    forward_on(route, g, batch, x32, w32, bias32).map(into_t)
}

/// The f32 forward on `route`, `None` for the tiles.
#[cfg(target_arch = "x86_64")]
fn forward_on(route: Route, g: &Geom, batch: usize, x: &[f32], w: &[f32], bias: Option<&[f32]>) -> Option<Vec<f32>> {
    Some(match route {
        Route::Winograd => super::winograd::forward(g, batch, x, w, bias),
        Route::Dilated => super::dilated::forward(g, batch, x, w, bias),
        Route::WinogradS2 => super::winograd::s2::forward(g, batch, x, w, bias, false),
        Route::Lanes => super::lanes::forward(g, batch, x, w, bias),
        Route::Phase => super::phase::forward(g, batch, x, w, bias),
        Route::Gemm => super::gemm::forward(g, batch, x, w, bias),
        Route::Tiles => return None,
    })
}

/// An f32 buffer handed over as `Vec<T>`; only called where `T` is f32 (checked by
/// [`as_f32`] on the inputs).
#[cfg(target_arch = "x86_64")]
fn into_t<T: Float>(y: Vec<f32>) -> Vec<T> {
    assert_eq!(std::any::TypeId::of::<T>(), std::any::TypeId::of::<f32>(), "T is f32");
    let mut y = std::mem::ManuallyDrop::new(y);
    // SAFETY: T is f32, so the same layout and allocation
    unsafe { Vec::from_raw_parts(y.as_mut_ptr() as *mut T, y.len(), y.capacity()) }
}

/// Gradients of a convolution from `dy [B, cout, out]`: the input gradient (needs `w`) and
/// the weight gradient (needs `x`), each only when asked for.
pub fn backward<T: Float>(
    g: &Geom,
    batch: usize,
    x: Option<&[T]>,
    w: &[T],
    dy: &[T],
    need_dx: bool,
    need_dw: bool,
) -> (Option<Vec<T>>, Option<Vec<T>>) {
    let (ck, pout, pin) = (g.ck(), g.pout(), g.pin());
    assert!(!need_dw || x.is_some(), "conv backward: the weight gradient needs the input");
    #[cfg(target_arch = "x86_64")]
    let direct_dx = if need_dx { input_grad_fast(g, batch, w, dy) } else { None };
    #[cfg(not(target_arch = "x86_64"))]
    let direct_dx: Option<Vec<T>> = None;
    // the tiles compute the input gradient only when the direct way does not apply, and
    // the weight gradient only when Winograd does not
    let need_dx = need_dx && direct_dx.is_none();
    #[cfg(target_arch = "x86_64")]
    let fast_dw = if need_dw { weight_grad_fast(g, batch, x.expect("checked"), dy) } else { None };
    #[cfg(not(target_arch = "x86_64"))]
    let fast_dw: Option<Vec<T>> = None;
    let need_dw = need_dw && fast_dw.is_none();
    if !need_dx && !need_dw {
        return (direct_dx, fast_dw);
    }
    let tile = tile_len(ck);
    let items = tiles(g, batch, tile);
    let wm = ArrayView2::from_shape((g.cout, ck), w).expect("w view");
    let fast = super::kernel::enabled();
    let dy_rows = super::kernel::strided_rows(g.cout, pout);
    let parts = for_groups(items.len(), |_, range| {
        let mut col = vec![T::zero(); if need_dw { ck * tile } else { 0 }];
        let mut dcol = vec![T::zero(); if need_dx { ck * tile } else { 0 }];
        let mut dx = if need_dx { vec![T::zero(); batch * g.cin * pin] } else { Vec::new() };
        let mut dw = if need_dw { vec![T::zero(); g.cout * ck] } else { Vec::new() };
        for &(b, p0, len) in &items[range] {
            let dyb = &dy[b * g.cout * pout..(b + 1) * g.cout * pout];
            if need_dw {
                let xb = &x.expect("checked")[b * g.cin * pin..(b + 1) * g.cin * pin];
                im2col(g, xb, p0, len, &mut col);
                let a = ArrayView2::from_shape((g.cout, len).strides((pout, 1)), &dyb[p0..]).expect("dy tile");
                let bt = ArrayView2::from_shape((len, ck).strides((1, len)), &col[..ck * len]).expect("col^T");
                let mut c = ArrayViewMut2::from_shape((g.cout, ck), &mut dw[..]).expect("dw");
                gemm_serial(T::one(), &a, &bt, T::one(), &mut c);
            }
            if need_dx {
                match (as_f32(dyb).filter(|_| fast), as_f32(w)) {
                    #[cfg(target_arch = "x86_64")]
                    (Some(dy32), Some(w32)) => {
                        // dcol[k, p] = sum_co w[co, k] dy[co, p0 + p]
                        let out = as_f32_mut(&mut dcol[..ck * len]).expect("T is f32").as_mut_ptr();
                        // SAFETY: the kernel is available; dcol is this group's own buffer
                        unsafe {
                            super::kernel::tile_gemm(len, dy32[p0..].as_ptr(), &dy_rows, ck, w32, None, out, len)
                        };
                    }
                    _ => {
                        let a = ArrayView2::from_shape((len, g.cout).strides((1, pout)), &dyb[p0..]).expect("dy^T");
                        let mut c = ArrayViewMut2::from_shape((len, ck).strides((1, len)), &mut dcol[..ck * len])
                            .expect("dcol^T");
                        gemm_serial(T::one(), &a, &wm, T::zero(), &mut c);
                    }
                }
                col2im(g, &dcol[..ck * len], p0, len, &mut dx[b * g.cin * pin..(b + 1) * g.cin * pin]);
            }
        }
        (dx, dw)
    });
    // Sum the groups' partial results in group order (deterministic for a thread count).
    let mut parts = parts.into_iter();
    let (mut dx, mut dw) = parts.next().expect("at least one group");
    for (px, pw) in parts {
        dx.iter_mut().zip(&px).for_each(|(a, &b)| *a += b);
        dw.iter_mut().zip(&pw).for_each(|(a, &b)| *a += b);
    }
    (direct_dx.or(need_dx.then_some(dx)), fast_dw.or(need_dw.then_some(dw)))
}

/// The forward `y = conv(x, w)` (no bias) and the weight gradient `dw` from `dy`, each only
/// when asked for, of one convolution: a transposed convolution's backward, whose input
/// gradient is this forward and whose weight gradient is this weight gradient, both of
/// its `dy` (here `x`). On the stride-2 Winograd both come from one input transform of
/// `x`; on the lane path both read `x` where it lies, by one plan of calls; where both
/// take the phase kernels, `x` is split into its phases once for the two
/// (a pass over the largest tensor of the op; the hourglasses' `dy` is 12.6 MB).
pub fn forward_and_weight_grad<T: Float>(
    g: &Geom,
    batch: usize,
    x: &[T],
    w: &[T],
    dy: &[T],
    need_y: bool,
    need_dw: bool,
) -> (Option<Vec<T>>, Option<Vec<T>>) {
    #[cfg(target_arch = "x86_64")]
    if let (true, true, Some(x32), Some(w32), Some(dy32)) = (need_y, need_dw, as_f32(x), as_f32(w), as_f32(dy)) {
        let both = match plan(g, Pass::ForwardAndWeightGrad, Dtype::F32, Isa::here()) {
            // both from one input transform of x
            Plan::Run(Route::WinogradS2) => {
                Some(super::winograd::s2::forward_and_weight_grad(g, batch, x32, w32, dy32))
            }
            // both read x where it lies, by the same calls, each call's two together
            Plan::Run(Route::Lanes) => Some(super::lanes::forward_and_weight_grad(g, batch, x32, w32, dy32)),
            Plan::Run(Route::Phase) => {
                let split = super::phase::split_input(g, batch, x32);
                let y = super::phase::forward_split(g, batch, &split, w32, None);
                Some((y, super::phase::weight_grad_split(g, batch, &split, dy32)))
            }
            _ => None,
        };
        if let Some((y, dw)) = both {
            return (Some(into_t(y)), Some(into_t(dw)));
        }
    }
    let y = need_y.then(|| forward(g, batch, x, w, None));
    let dw = need_dw.then(|| backward(g, batch, Some(x), w, dy, false, true).1.expect("weight gradient requested"));
    (y, dw)
}

/// The f32 weight gradient on the route [`plan`] picks, `None` for the tiles.
#[cfg(target_arch = "x86_64")]
fn weight_grad_fast<T: Float>(g: &Geom, batch: usize, x: &[T], dy: &[T]) -> Option<Vec<T>> {
    let (x32, dy32) = (as_f32(x)?, as_f32(dy)?);
    let Plan::Run(route) = plan(g, Pass::WeightGrad, Dtype::F32, Isa::here()) else { unreachable!("a pass runs") };
    Some(into_t(match route {
        Route::Winograd => super::winograd::weight_grad(g, batch, x32, dy32),
        Route::Dilated => super::dilated::weight_grad(g, batch, x32, dy32),
        Route::WinogradS2 => super::winograd::s2::weight_grad(g, batch, x32, dy32),
        Route::Lanes => super::lanes::weight_grad(g, batch, x32, dy32),
        Route::Phase => super::phase::weight_grad(g, batch, x32, dy32),
        Route::Gemm => super::gemm::weight_grad(g, batch, x32, dy32),
        Route::Tiles => return None,
    }))
}

/// The f32 input gradient without `dcol` and col2im, on the route [`plan`] picks (`None`
/// for the tiles). Of a stride-1 convolution, as a stride-1 convolution itself
/// ([`Plan::Flipped`]): `dx[ci, i] = sum_{co, t} w[co, ci, t] dy[co, i + pad - t dil]`,
/// that is `dy` convolved with the kernel flipped on every axis and its channel axes
/// swapped, under padding `dil (k - 1) - pad` (`plan::flipped`). Of a strided one by the
/// stride-2 Winograd or by phases.
#[cfg(target_arch = "x86_64")]
fn input_grad_fast<T: Float>(g: &Geom, batch: usize, w: &[T], dy: &[T]) -> Option<Vec<T>> {
    let (w32, dy32) = (as_f32(w)?, as_f32(dy)?);
    let route = match plan(g, Pass::InputGrad, Dtype::F32, Isa::here()) {
        Plan::Run(Route::WinogradS2) => return Some(into_t(super::winograd::s2::input_grad(g, batch, w32, dy32))),
        Plan::Run(Route::Phase) => return Some(into_t(super::phase::input_grad(g, batch, w32, dy32))),
        Plan::Run(Route::Gemm) => return Some(into_t(super::gemm::input_grad(g, batch, w32, dy32))),
        Plan::Flipped(route) => route,
        _ => return None,
    };
    let gt = super::plan::flipped(g).expect("the plan flips only where the padding allows");
    let kvol = g.kvol();
    // w'[ci, co, t] = w[co, ci, kvol - 1 - t]: reversing the flat tap index flips every axis
    // (a reversed copy of each kernel; computing every index by division cost more than
    // the 2-D convolutions' Winograd input gradient itself)
    let mut wf: Vec<f32> = Vec::with_capacity(g.cin * g.cout * kvol);
    for ci in 0..g.cin {
        for co in 0..g.cout {
            wf.extend(w32[(co * g.cin + ci) * kvol..][..kvol].iter().rev());
        }
    }
    forward_on(route, &gt, batch, dy32, &wf, None).map(into_t)
}

/// Per-channel sum of `dy [B, c, p]`: the bias gradient.
pub fn bias_grad<T: Float>(dy: &[T], batch: usize, c: usize, p: usize) -> Vec<T> {
    let mut out = vec![T::zero(); c];
    for b in 0..batch {
        for (ch, o) in out.iter_mut().enumerate() {
            *o += dy[(b * c + ch) * p..(b * c + ch + 1) * p].iter().copied().sum::<T>();
        }
    }
    out
}

/// `a` as f32 when `T` is f32 (the tile kernel's element type).
fn as_f32<T: Float>(a: &[T]) -> Option<&[f32]> {
    (std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>())
        // SAFETY: T is f32, so the slice is one of f32
        .then(|| unsafe { std::slice::from_raw_parts(a.as_ptr() as *const f32, a.len()) })
}

/// `a` as mutable f32 when `T` is f32.
fn as_f32_mut<T: Float>(a: &mut [T]) -> Option<&mut [f32]> {
    (std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>())
        // SAFETY: T is f32, so the slice is one of f32
        .then(|| unsafe { std::slice::from_raw_parts_mut(a.as_mut_ptr() as *mut f32, a.len()) })
}
