//! Disparity regression from a volume over `D` disparities: soft-argmin of probabilities
//! (GwcNet) and top-k regression of logits (Eq. 4, CoEx style).

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Float, Var};

use crate::layout::{pixel_blocks, plane_start};
use crate::parallel::{for_groups, written, SharedMut};

fn dims<T: Float>(op: &str, x: &Var<T>) -> (usize, usize, usize) {
    assert_eq!(x.ndim(), 4, "{op}: input {:?} must be [B, D, H, W]", x.shape());
    let s = x.shape();
    (s[0], s[1], s[2] * s[3])
}

/// Soft-argmin: `prob [B, D, H, W]` -> `[B, H, W]`, `disp = sum_d d * p_d`, summed in
/// disparity order. Blocks of [`BLOCK`] pixels (each sweeping the `D` planes) go to the
/// threads, so the result does not depend on their number.
pub fn disparity_regression<T: Float>(prob: &Var<T>) -> Var<T> {
    let (b, d, p) = dims("disparity_regression", prob);
    let s = prob.shape().to_vec();
    let x = prob.value().as_standard_layout();
    let xs = x.as_slice().expect("standard layout");
    let blocks = pixel_blocks(b, p, BLOCK);
    // SAFETY: the blocks cover every pixel once, each writing its own
    let y = unsafe {
        written(b * p, |yp: SharedMut<T>| {
            for_groups(
                blocks.len(),
                #[inline(always)]
                |_, range| {
                    let mut acc = [T::zero(); BLOCK];
                    for &(bi, p0, len) in &blocks[range] {
                        let acc = &mut acc[..len];
                        acc.fill(T::zero());
                        for k in 0..d {
                            let dk = T::from_f64(k as f64);
                            let plane = &xs[plane_start(bi, k, d, p) + p0..][..len];
                            acc.iter_mut().zip(plane).for_each(|(o, &v)| *o += dk * v);
                        }
                        for (o, &v) in yp.uninit(bi * p + p0, len).iter_mut().zip(acc.iter()) {
                            o.write(v);
                        }
                    }
                },
            );
        })
    };
    let y = ArrayD::from_shape_vec(IxDyn(&[s[0], s[2], s[3]]), y).expect("shape");
    let out = prob.graph().op("disparity_regression", y, &[prob], move |g, _| {
        let gs = g.as_standard_layout();
        let gv = gs.as_slice().expect("standard layout");
        // dx[b, k, j] = k g[b, j], plane by plane
        // SAFETY: every plane (b, k) writes all of its p values, each plane its own
        let dx = unsafe {
            written(b * d * p, |dp: SharedMut<T>| {
                for_groups(
                    b * d,
                    #[inline(always)]
                    |_, planes| {
                        for pl in planes {
                            let dk = T::from_f64((pl % d) as f64);
                            let g = &gv[(pl / d) * p..][..p];
                            for (o, &v) in dp.uninit(pl * p, p).iter_mut().zip(g) {
                                o.write(dk * v);
                            }
                        }
                    },
                );
            })
        };
        vec![Some(ArrayD::from_shape_vec(IxDyn(&s), dx).expect("shape"))]
    });
    out.graph().lower(&out, |l| {
        let p = l.input(prob);
        let ds = autograd::ndarray::ArrayD::from_shape_fn(autograd::ndarray::IxDyn(&[1, d, 1, 1]), |i| i[1] as f32);
        let ds = l.floats(ds);
        let m = l.node("Mul", &[p, ds], vec![]);
        let axis = l.ints(&[1]);
        l.node("ReduceSum", &[m, axis], vec![("keepdims", autograd::lower::Attr::Int(0))])
    });
    out
}

/// Pixels processed together, so that each disparity plane is read in contiguous runs.
const BLOCK: usize = 256;

/// Top-k regression (Eq. 4): `cost [B, D, H, W]` logits -> `[B, H, W]`; per pixel the `k`
/// largest logits `v_i` at disparities `d_i` give `disp = sum_i softmax(v)_i d_i`. Equal
/// logits rank the lower disparity first. The gradient reaches only the selected logits:
/// `d disp / d v_i = w_i (d_i - disp)`.
pub fn topk_regression<T: Float>(cost: &Var<T>, k: usize) -> Var<T> {
    let (b, d, p) = dims("topk_regression", cost);
    assert!(k >= 1 && k <= d, "topk_regression: k = {k} for {d} disparities");
    let s = cost.shape().to_vec();
    let x = cost.value().as_standard_layout();
    let xs = x.as_slice().expect("standard layout");
    let n = b * p;
    let mut y = vec![T::zero(); n];
    // per pixel: the k selected disparities and their softmax weights
    let mut sel = vec![0u32; n * k];
    let mut wts = vec![T::zero(); n * k];
    let (yp, sp, wp) = (SharedMut(y.as_mut_ptr()), SharedMut(sel.as_mut_ptr()), SharedMut(wts.as_mut_ptr()));
    let blocks = pixel_blocks(b, p, BLOCK);
    for_groups(
        blocks.len(),
        #[inline(always)]
        |_, range| {
            // sorted (descending) top-k values and disparities of each pixel of a block,
            // rank-major (`vals[r * BLOCK + j]`: rank r of pixel j), so that the test
            // against the k-th runs over contiguous pixels
            let mut vals = vec![T::neg_infinity(); BLOCK * k];
            let mut idx = vec![0u32; BLOCK * k];
            let mut ex = vec![T::zero(); k];
            // inserts `v` of disparity `dd` into pixel j's list, which holds `f` entries
            // (rank `f` is free, or `f = k - 1` and the last one is dropped)
            let insert = |vals: &mut [T], idx: &mut [u32], j: usize, f: usize, v: T, dd: usize| {
                let mut pos = f;
                while pos > 0 && v > vals[(pos - 1) * BLOCK + j] {
                    vals[pos * BLOCK + j] = vals[(pos - 1) * BLOCK + j];
                    idx[pos * BLOCK + j] = idx[(pos - 1) * BLOCK + j];
                    pos -= 1;
                }
                vals[pos * BLOCK + j] = v;
                idx[pos * BLOCK + j] = dd as u32;
            };
            for &(bi, p0, len) in &blocks[range] {
                for dd in 0..d {
                    let plane = &xs[plane_start(bi, dd, d, p) + p0..][..len];
                    if dd < k {
                        // filling: every value enters, after the equal or greater ones
                        for (j, &v) in plane.iter().enumerate() {
                            insert(&mut vals, &mut idx, j, dd, v, dd);
                        }
                        continue;
                    }
                    // full: only a value strictly greater than the k-th enters (an equal
                    // later, higher disparity ranks after the earlier one; a NaN never
                    // enters). Most runs of pixels hold none, so they are tested at once.
                    const RUN: usize = 16;
                    for j0 in (0..len).step_by(RUN) {
                        let run_len = RUN.min(len - j0);
                        let kth = &vals[(k - 1) * BLOCK + j0..][..run_len];
                        let run = &plane[j0..j0 + run_len];
                        if !run.iter().zip(kth).fold(false, |any, (v, t)| any | (v > t)) {
                            continue;
                        }
                        for (jj, &v) in run.iter().enumerate() {
                            let j = j0 + jj;
                            if v > vals[(k - 1) * BLOCK + j] {
                                insert(&mut vals, &mut idx, j, k - 1, v, dd);
                            }
                        }
                    }
                }
                for j in 0..len {
                    let m = vals[j];
                    let mut z = T::zero();
                    for (i, e) in ex.iter_mut().enumerate() {
                        *e = (vals[i * BLOCK + j] - m).exp();
                        z += *e;
                    }
                    let pix = bi * p + p0 + j;
                    let mut disp = T::zero();
                    for i in 0..k {
                        let wgt = ex[i] / z;
                        let dd = idx[i * BLOCK + j];
                        disp += wgt * T::from_f64(dd as f64);
                        // SAFETY: each pixel belongs to exactly one block.
                        unsafe {
                            *wp.get().add(pix * k + i) = wgt;
                            *sp.get().add(pix * k + i) = dd;
                        }
                    }
                    unsafe { *yp.get().add(pix) = disp };
                }
            }
        },
    );
    let y = ArrayD::from_shape_vec(IxDyn(&[s[0], s[2], s[3]]), y).expect("shape");
    let disp: Vec<T> = y.iter().copied().collect();
    note_topk_sets(cost, "topk_regression", &sel, k);
    let out = cost.graph().op("topk_regression", y, &[cost], move |g, _| {
        let gs = g.as_standard_layout();
        let gv = gs.as_slice().expect("standard layout");
        // zeros, plane by plane, then each pixel's k selected logits, block by block
        // SAFETY: every plane writes all of its p values, each plane its own; then each
        // pixel writes its own column, at most once per disparity
        let dx = unsafe {
            written(b * d * p, |dp: SharedMut<T>| {
                for_groups(b * d, |_, planes| {
                    for pl in planes {
                        dp.uninit(pl * p, p).iter_mut().for_each(|o| {
                            o.write(T::zero());
                        });
                    }
                });
                let blocks = pixel_blocks(b, p, BLOCK);
                for_groups(blocks.len(), |_, range| {
                    for &(bi, p0, len) in &blocks[range] {
                        for pix in bi * p + p0..bi * p + p0 + len {
                            for i in 0..k {
                                let dd = sel[pix * k + i] as usize;
                                let v = gv[pix] * wts[pix * k + i] * (T::from_f64(dd as f64) - disp[pix]);
                                *dp.get().add(plane_start(bi, dd, d, p) + pix - bi * p) = v;
                            }
                        }
                    }
                });
            })
        };
        vec![Some(ArrayD::from_shape_vec(IxDyn(&s), dx).expect("shape"))]
    });
    // TopK ranks equal values by the lower index first, as the selection above
    out.graph().lower(&out, |l| {
        use autograd::lower::Attr;
        let x = l.input(cost);
        let kk = l.ints(&[k as i64]);
        let top = l.node_n(
            "TopK",
            vec![Some(x), Some(kk)],
            vec![("axis", Attr::Int(1)), ("largest", Attr::Int(1)), ("sorted", Attr::Int(1))],
            2,
        );
        let w = l.node("Softmax", &[top[0]], vec![("axis", Attr::Int(1))]);
        let d = l.node("Cast", &[top[1]], vec![("to", Attr::Int(1))]);
        let m = l.node("Mul", &[w, d], vec![]);
        let axis = l.ints(&[1]);
        l.node("ReduceSum", &[m, axis], vec![("keepdims", Attr::Int(0))])
    });
    out
}

/// The disparities top-k regression selects per pixel of `cost [B, D, H, W]`, in rank
/// order (`[B * H * W * k]`); no gradient. The reference top-k regression gathers by it.
pub fn topk_selection<T: Float>(cost: &ArrayD<T>, k: usize) -> Vec<u32> {
    let s = cost.shape();
    assert!(s.len() == 4 && k >= 1 && k <= s[1], "topk_selection: cost {s:?} with k = {k}");
    let (b, d, p) = (s[0], s[1], s[2] * s[3]);
    let x = cost.as_standard_layout();
    let xs = x.as_slice().expect("standard layout");
    let mut out = Vec::with_capacity(b * p * k);
    let mut lane: Vec<(T, u32)> = Vec::with_capacity(d);
    for bi in 0..b {
        for j in 0..p {
            lane.clear();
            lane.extend((0..d).map(|dd| (xs[plane_start(bi, dd, d, p) + j], dd as u32)));
            // descending by value, ties by lower disparity (a stable sort keeps index order)
            lane.sort_by(|a, b| b.0.partial_cmp(&a.0).unwrap_or(std::cmp::Ordering::Equal));
            out.extend(lane[..k].iter().map(|e| e.1));
        }
    }
    out
}

/// Notes the kink of top-k regression ([`autograd::kinks`]): each pixel's selected set.
/// Only the set matters; an order change within it moves the value by rounding alone.
fn note_topk_sets<T: Float>(cost: &Var<T>, op: &'static str, sel: &[u32], k: usize) {
    cost.graph().note_kink(op, || {
        sel.chunks(k)
            .flat_map(|c| {
                let mut set = c.to_vec();
                set.sort_unstable();
                set
            })
            .collect::<Vec<_>>()
    });
}

/// `[1, D, 1, 1]` holding `0, 1, ..., D-1`.
fn disparities<T: Float>(d: usize) -> ArrayD<T> {
    ArrayD::from_shape_fn(IxDyn(&[1, d, 1, 1]), |i| T::from_f64(i[1] as f64))
}

/// Reference of [`disparity_regression`] from tape ops: `sum_d d p_d`.
pub fn disparity_regression_reference<T: Float>(prob: &Var<T>) -> Var<T> {
    let (_, d, _) = dims("disparity_regression_reference", prob);
    (prob * &prob.graph().constant(disparities(d))).sum_axes(&[1], false)
}

/// Reference of [`topk_regression`] from tape ops: the selection of [`topk_selection`]
/// (ties to the lower disparity) gathers the `k` logits, whose softmax weights their
/// disparities.
pub fn topk_regression_reference<T: Float>(cost: &Var<T>, k: usize) -> Var<T> {
    let (b, d, p) = dims("topk_regression_reference", cost);
    assert!(k >= 1 && k <= d, "topk_regression_reference: k = {k} for {d} disparities");
    let s = cost.shape();
    let sel = topk_selection(cost.value(), k);
    note_topk_sets(cost, "topk_regression_reference", &sel, k);
    // sel holds pixel-major rank lists; the index is [B, k, H, W]
    let idx =
        ArrayD::from_shape_fn(IxDyn(&[b, k, s[2], s[3]]), |i| sel[(i[0] * p + i[2] * s[3] + i[3]) * k + i[1]] as usize);
    let dvals = cost.graph().constant(idx.mapv(|v| T::from_f64(v as f64)));
    let w = cost.gather(1, &idx).softmax(1);
    (&w * &dvals).sum_axes(&[1], false)
}
