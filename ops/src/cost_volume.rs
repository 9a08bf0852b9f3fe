//! Cost volumes over disparities `d = 0..maxdisp`: group-wise correlation (GwcNet) and
//! concatenation. Fused: one pass per (image, group or channel), no per-disparity tensors.
//! A disparity `d` pairs left column `x` with right column `x - d`; columns `x < d` are 0.

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Float, Var};

use crate::parallel::{map_indices, SharedMut};
use autograd::shape::standard_slice;

fn check<T: Float>(op: &str, l: &Var<T>, r: &Var<T>) -> [usize; 4] {
    assert!(
        l.ndim() == 4 && l.shape() == r.shape(),
        "{op}: left {:?} and right {:?} must be equal [B,C,H,W]",
        l.shape(),
        r.shape()
    );
    [l.shape()[0], l.shape()[1], l.shape()[2], l.shape()[3]]
}

/// The lowering of a cost volume to ONNX from standard operators, one disparity at a time
/// (opset 17): `L[.., d:]` and `R[.., :W-d]` by `Slice`; group-wise correlation (`groups`)
/// their `Mul`, `Reshape` to `[B, G, C/G, H, W-d]` and `ReduceMean` over the group's
/// channels, concatenation (`None`) their `Concat`; then `Pad` of `d` zeros on the left,
/// `Unsqueeze` of the disparity axis, and one `Concat` of all disparities. A disparity of
/// the whole width or more is zeros.
fn lower_volume<T: Float>(out: &Var<T>, left: &Var<T>, right: &Var<T>, maxdisp: usize, groups: Option<usize>) {
    use autograd::lower::Attr;
    let [b, c, h, w] = check("cost volume", left, right);
    let ch = out.shape()[1];
    out.graph().lower(out, |l| {
        let (lv, rv) = (l.input(left), l.input(right));
        let (axis3, axis2) = (l.ints(&[3]), l.ints(&[2]));
        let mut planes = Vec::with_capacity(maxdisp);
        for d in 0..maxdisp {
            if d >= w {
                let zeros = autograd::ndarray::ArrayD::zeros(autograd::ndarray::IxDyn(&[b, ch, 1, h, w]));
                planes.push(l.floats(zeros));
                continue;
            }
            let (from_d, to_end, zero, to_w_d) =
                (l.ints(&[d as i64]), l.ints(&[w as i64]), l.ints(&[0]), l.ints(&[(w - d) as i64]));
            let ls = l.node("Slice", &[lv, from_d, to_end, axis3], vec![]);
            let rs = l.node("Slice", &[rv, zero, to_w_d, axis3], vec![]);
            let v = match groups {
                Some(g) => {
                    let m = l.node("Mul", &[ls, rs], vec![]);
                    let shape = l.ints(&[b as i64, g as i64, (c / g) as i64, h as i64, (w - d) as i64]);
                    let m = l.node("Reshape", &[m, shape], vec![]);
                    l.node("ReduceMean", &[m], vec![("axes", Attr::Ints(vec![2])), ("keepdims", Attr::Int(0))])
                }
                None => l.node("Concat", &[ls, rs], vec![("axis", Attr::Int(1))]),
            };
            let v = if d > 0 {
                let pads = l.ints(&[0, 0, 0, d as i64, 0, 0, 0, 0]);
                l.node("Pad", &[v, pads], vec![])
            } else {
                v
            };
            planes.push(l.node("Unsqueeze", &[v, axis2], vec![]));
        }
        l.node("Concat", &planes, vec![("axis", Attr::Int(2))])
    });
}

/// Group-wise correlation: `left, right [B, C, H, W]` -> `[B, G, D, H, W]`,
/// `V[b,g,d,y,x] = mean_{c in group g} L[b,c,y,x] R[b,c,y,x-d]` (0 where x < d).
pub fn gwc_volume<T: Float>(left: &Var<T>, right: &Var<T>, maxdisp: usize, groups: usize) -> Var<T> {
    let [b, c, h, w] = check("gwc_volume", left, right);
    assert!(groups > 0 && c % groups == 0, "gwc_volume: {groups} groups do not divide {c} channels");
    let cg = c / groups;
    let inv = T::from_f64(1.0 / cg as f64);
    let (ls, rs) = (standard_slice(left.value()), standard_slice(right.value()));
    let plane = h * w;
    let vol = groups * maxdisp * plane;
    let mut y = vec![T::zero(); b * vol];
    let yp = SharedMut(y.as_mut_ptr());
    map_indices(
        b * groups,
        #[inline(always)]
        |bg| {
            let (bi, g) = (bg / groups, bg % groups);
            for d in 0..maxdisp.min(w) {
                // SAFETY: each (image, group) writes its own [D, H, W] block.
                let out = unsafe {
                    std::slice::from_raw_parts_mut(yp.get().add(bi * vol + (g * maxdisp + d) * plane), plane)
                };
                for ch in g * cg..(g + 1) * cg {
                    let base = (bi * c + ch) * plane;
                    for row in 0..h {
                        let (lrow, rrow) = (&ls[base + row * w..][..w], &rs[base + row * w..][..w]);
                        let orow = &mut out[row * w..(row + 1) * w];
                        for ((o, &lv), &rv) in orow[d..].iter_mut().zip(&lrow[d..]).zip(&rrow[..w - d]) {
                            *o += lv * rv;
                        }
                    }
                }
                out.iter_mut().for_each(|v| *v *= inv);
            }
        },
    );
    let y = ArrayD::from_shape_vec(IxDyn(&[b, groups, maxdisp, h, w]), y).expect("shape");
    let (lv, rv) = (left.shared(), right.shared());
    let out = left.graph().op("gwc_volume", y, &[left, right], move |dy, need| {
        let dys = standard_slice(&dy);
        let (ls, rs) = (standard_slice(&lv), standard_slice(&rv));
        let mut dl = vec![T::zero(); if need[0] { b * c * plane } else { 0 }];
        let mut dr = vec![T::zero(); if need[1] { b * c * plane } else { 0 }];
        let (dlp, drp) = (SharedMut(dl.as_mut_ptr()), SharedMut(dr.as_mut_ptr()));
        map_indices(
            b * c,
            #[inline(always)]
            |bc| {
                let (bi, ch) = (bc / c, bc % c);
                let g = ch / cg;
                let base = bc * plane;
                for d in 0..maxdisp.min(w) {
                    let gv = &dys[bi * vol + (g * maxdisp + d) * plane..][..plane];
                    for row in 0..h {
                        let grow = &gv[row * w..(row + 1) * w];
                        let (lrow, rrow) = (&ls[base + row * w..][..w], &rs[base + row * w..][..w]);
                        if need[0] {
                            // SAFETY: each (image, channel) writes its own plane.
                            let o = unsafe { std::slice::from_raw_parts_mut(dlp.get().add(base + row * w), w) };
                            for ((o, &gg), &r) in o[d..].iter_mut().zip(&grow[d..]).zip(&rrow[..w - d]) {
                                *o += gg * r * inv;
                            }
                        }
                        if need[1] {
                            let o = unsafe { std::slice::from_raw_parts_mut(drp.get().add(base + row * w), w) };
                            for ((o, &gg), &l) in o[..w - d].iter_mut().zip(&grow[d..]).zip(&lrow[d..]) {
                                *o += gg * l * inv;
                            }
                        }
                    }
                }
            },
        );
        let shape = [b, c, h, w];
        let arr = |v: Vec<T>| ArrayD::from_shape_vec(IxDyn(&shape), v).expect("shape");
        vec![need[0].then(|| arr(dl)), need[1].then(|| arr(dr))]
    });
    lower_volume(&out, left, right, maxdisp, Some(groups));
    out
}

/// Concatenation volume: `left, right [B, C, H, W]` -> `[B, 2C, D, H, W]`; channels `0..C`
/// hold `L[x]`, channels `C..2C` hold `R[x - d]`, 0 where x < d.
pub fn concat_volume<T: Float>(left: &Var<T>, right: &Var<T>, maxdisp: usize) -> Var<T> {
    let [b, c, h, w] = check("concat_volume", left, right);
    let (ls, rs) = (standard_slice(left.value()), standard_slice(right.value()));
    let plane = h * w;
    let mut y = vec![T::zero(); b * 2 * c * maxdisp * plane];
    let yp = SharedMut(y.as_mut_ptr());
    map_indices(
        b * 2 * c,
        #[inline(always)]
        |bc| {
            let (bi, ch) = (bc / (2 * c), bc % (2 * c));
            let (src, sc, is_right) = if ch < c { (&ls, ch, false) } else { (&rs, ch - c, true) };
            let base = (bi * c + sc) * plane;
            for d in 0..maxdisp.min(w) {
                // SAFETY: each (image, output channel) writes its own [D, H, W] block.
                let out = unsafe { std::slice::from_raw_parts_mut(yp.get().add((bc * maxdisp + d) * plane), plane) };
                for row in 0..h {
                    let s = &src[base + row * w..][..w];
                    let o = &mut out[row * w..(row + 1) * w];
                    if is_right {
                        o[d..].copy_from_slice(&s[..w - d]);
                    } else {
                        o[d..].copy_from_slice(&s[d..]);
                    }
                }
            }
        },
    );
    let y = ArrayD::from_shape_vec(IxDyn(&[b, 2 * c, maxdisp, h, w]), y).expect("shape");
    let out = left.graph().op("concat_volume", y, &[left, right], move |dy, need| {
        let dys = standard_slice(&dy);
        let grads: Vec<Vec<T>> = map_indices(
            b * 2 * c,
            #[inline(always)]
            |bc| {
                let ch = bc % (2 * c);
                let mut g = vec![T::zero(); if need[usize::from(ch >= c)] { plane } else { 0 }];
                if g.is_empty() {
                    return g;
                }
                for d in 0..maxdisp.min(w) {
                    let gv = &dys[(bc * maxdisp + d) * plane..][..plane];
                    for row in 0..h {
                        let (gr, o) = (&gv[row * w..(row + 1) * w], &mut g[row * w..(row + 1) * w]);
                        if ch >= c {
                            o[..w - d].iter_mut().zip(&gr[d..]).for_each(|(o, &v)| *o += v);
                        } else {
                            o[d..].iter_mut().zip(&gr[d..]).for_each(|(o, &v)| *o += v);
                        }
                    }
                }
                g
            },
        );
        let collect = |right: bool| {
            let mut out = Vec::with_capacity(b * c * plane);
            for bi in 0..b {
                for ch in 0..c {
                    out.extend_from_slice(&grads[bi * 2 * c + ch + if right { c } else { 0 }]);
                }
            }
            ArrayD::from_shape_vec(IxDyn(&[b, c, h, w]), out).expect("shape")
        };
        vec![need[0].then(|| collect(false)), need[1].then(|| collect(true))]
    });
    lower_volume(&out, left, right, maxdisp, None);
    out
}
