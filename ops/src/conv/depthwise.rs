//! Depthwise convolution (`groups` = input channels: each input channel convolved with its
//! own `m = cout / cin` filters, MobileNet's 3x3 layers), any dtype, by direct loops over
//! one plane at a time: a plane's taps move whole output lines at once (stride 1: a
//! contiguous `y += w x` over the line, which the compiler vectorises), and no im2col
//! matrix is built (it would hold `kvol` copies of the input for `kvol` multiplies per
//! output).
//!
//! Layouts: `x [B, cin, in]`, `w [cout, 1, k]`, `y [B, cout, out]`; output channel `co`
//! reads input channel `co / m`. `g` is the geometry of one group: `g.cin` 1, `g.cout` m.
//! Each output element, input-gradient element and weight-gradient element sums its terms
//! in one fixed order (taps in row-major order; for the weight gradient, images and then
//! positions in order), whatever the threads: the same bits for any thread count.

use autograd::Float;

use super::geometry::Geom;
use crate::parallel::{for_groups, SharedMut};

/// The output positions `o` of one axis whose input `o s + t d - p` lies in `[0, n)`, for
/// tap `t`: `lo..hi` (empty when none does), and the input of `o = 0` (may be negative).
fn span(n: usize, out: usize, s: usize, d: usize, p: usize, t: usize) -> (usize, usize, isize) {
    let off = (t * d) as isize - p as isize;
    // o s + off >= 0  <=>  o >= ceil(-off / s);  o s + off <= n - 1  <=>  o <= (n - 1 - off) / s
    let lo = if off >= 0 { 0 } else { ((-off) as usize).div_ceil(s) };
    let top = n as isize - 1 - off;
    let hi = if top < 0 { 0 } else { (top as usize / s + 1).min(out) };
    (lo.min(hi), hi, off)
}

/// Per axis, the spans of every tap: `spans[a][t]`.
fn spans(g: &Geom) -> [Vec<(usize, usize, isize)>; 3] {
    std::array::from_fn(|a| (0..g.k[a]).map(|t| span(g.inp[a], g.out[a], g.stride[a], g.dil[a], g.pad[a], t)).collect())
}

/// `y[o] += w x[o s + off]` over the output line `lo..hi`.
#[inline(always)]
fn axpy_line<T: Float>(y: &mut [T], x: &[T], w: T, (lo, hi, off): (usize, usize, isize), s: usize) {
    if s == 1 {
        let x0 = (lo as isize + off) as usize;
        for (yo, &xi) in y[lo..hi].iter_mut().zip(&x[x0..x0 + (hi - lo)]) {
            *yo += w * xi;
        }
    } else {
        for (o, yo) in y.iter_mut().enumerate().take(hi).skip(lo) {
            *yo += w * x[(o as isize * s as isize + off) as usize];
        }
    }
}

/// Calls `f(x line offset, y line offset, w tap index, column span)` for every tap of every
/// output line of one plane whose column span is not empty, taps in row-major order within
/// each line.
#[inline(always)]
fn for_taps(
    g: &Geom,
    sp: &[Vec<(usize, usize, isize)>; 3],
    mut f: impl FnMut(usize, usize, usize, (usize, usize, isize)),
) {
    let [_, hn, wn] = g.inp;
    let [od_n, oh_n, ow_n] = g.out;
    for od in 0..od_n {
        for oh in 0..oh_n {
            let yl = (od * oh_n + oh) * ow_n;
            for (kd, &(dlo, dhi, doff)) in sp[0].iter().enumerate() {
                if od < dlo || od >= dhi {
                    continue;
                }
                let id = (od as isize * g.stride[0] as isize + doff) as usize;
                for (kh, &(hlo, hhi, hoff)) in sp[1].iter().enumerate() {
                    if oh < hlo || oh >= hhi {
                        continue;
                    }
                    let ih = (oh as isize * g.stride[1] as isize + hoff) as usize;
                    let xl = (id * hn + ih) * wn;
                    for (kw, &col) in sp[2].iter().enumerate() {
                        // an empty span's first input may lie before the line
                        if col.0 < col.1 {
                            f(xl, yl, (kd * g.k[1] + kh) * g.k[2] + kw, col);
                        }
                    }
                }
            }
        }
    }
}

/// `y = conv(x, w) + bias`, depthwise.
pub fn forward<T: Float>(g: &Geom, batch: usize, cin: usize, x: &[T], w: &[T], bias: Option<&[T]>) -> Vec<T> {
    let (m, kvol, pin, pout) = (g.cout, g.kvol(), g.pin(), g.pout());
    let cout = cin * m;
    assert!(x.len() == batch * cin * pin && w.len() == cout * kvol && bias.is_none_or(|b| b.len() == cout));
    let mut y = vec![T::zero(); batch * cout * pout];
    let sp = spans(g);
    let yp = SharedMut(y.as_mut_ptr());
    for_groups(batch * cout, |_, planes| {
        for plane in planes {
            let (b, co) = (plane / cout, plane % cout);
            let xp = &x[(b * cin + co / m) * pin..][..pin];
            let wk = &w[co * kvol..][..kvol];
            // SAFETY: plane `plane` of y is this iteration's alone
            let yp = unsafe { std::slice::from_raw_parts_mut(yp.get().add(plane * pout), pout) };
            if let Some(bias) = bias {
                yp.fill(bias[co]);
            }
            let ow_n = g.out[2];
            for_taps(g, &sp, |xl, yl, t, col| axpy_line(&mut yp[yl..yl + ow_n], &xp[xl..], wk[t], col, g.stride[2]));
        }
    });
    y
}

/// The input gradient `dx [B, cin, in]` of [`forward`] for `dy [B, cout, out]`: each input
/// plane gathers its `m` output planes' taps, one after the other.
pub fn input_grad<T: Float>(g: &Geom, batch: usize, cin: usize, w: &[T], dy: &[T]) -> Vec<T> {
    let (m, kvol, pin, pout) = (g.cout, g.kvol(), g.pin(), g.pout());
    let cout = cin * m;
    assert!(dy.len() == batch * cout * pout && w.len() == cout * kvol);
    let mut dx = vec![T::zero(); batch * cin * pin];
    let sp = spans(g);
    let dxp = SharedMut(dx.as_mut_ptr());
    let (s, ow_n) = (g.stride[2], g.out[2]);
    for_groups(batch * cin, |_, planes| {
        for plane in planes {
            let (b, ci) = (plane / cin, plane % cin);
            // SAFETY: plane `plane` of dx is this iteration's alone
            let dxp = unsafe { std::slice::from_raw_parts_mut(dxp.get().add(plane * pin), pin) };
            for co in ci * m..(ci + 1) * m {
                let dyp = &dy[(b * cout + co) * pout..][..pout];
                let wk = &w[co * kvol..][..kvol];
                for_taps(g, &sp, |xl, yl, t, (lo, hi, off)| {
                    let (wv, dyl, dxl) = (wk[t], &dyp[yl..yl + ow_n], &mut dxp[xl..]);
                    if s == 1 {
                        let x0 = (lo as isize + off) as usize;
                        for (d, &v) in dxl[x0..x0 + (hi - lo)].iter_mut().zip(&dyl[lo..hi]) {
                            *d += wv * v;
                        }
                    } else {
                        for (o, &v) in dyl.iter().enumerate().take(hi).skip(lo) {
                            dxl[(o as isize * s as isize + off) as usize] += wv * v;
                        }
                    }
                });
            }
        }
    });
    dx
}

/// The weight gradient `dw [cout, 1, k]` of [`forward`]: per output channel and tap, the
/// sum over images and output positions of `dy x`.
pub fn weight_grad<T: Float>(g: &Geom, batch: usize, cin: usize, x: &[T], dy: &[T]) -> Vec<T> {
    let (m, kvol, pin, pout) = (g.cout, g.kvol(), g.pin(), g.pout());
    let cout = cin * m;
    assert!(x.len() == batch * cin * pin && dy.len() == batch * cout * pout);
    let sp = spans(g);
    let (s, ow_n) = (g.stride[2], g.out[2]);
    let parts = for_groups(cout, |_, chans| {
        let mut dw = vec![T::zero(); chans.len() * kvol];
        for co in chans.clone() {
            let dwk = &mut dw[(co - chans.start) * kvol..][..kvol];
            for b in 0..batch {
                let xp = &x[(b * cin + co / m) * pin..][..pin];
                let dyp = &dy[(b * cout + co) * pout..][..pout];
                for_taps(g, &sp, |xl, yl, t, (lo, hi, off)| {
                    let (dyl, xr) = (&dyp[yl..yl + ow_n], &xp[xl..]);
                    let mut acc = T::zero();
                    if s == 1 {
                        let x0 = (lo as isize + off) as usize;
                        for (&d, &v) in dyl[lo..hi].iter().zip(&xr[x0..x0 + (hi - lo)]) {
                            acc += d * v;
                        }
                    } else {
                        for (o, &d) in dyl.iter().enumerate().take(hi).skip(lo) {
                            acc += d * xr[(o as isize * s as isize + off) as usize];
                        }
                    }
                    dwk[t] += acc;
                });
            }
        }
        dw
    });
    parts.concat()
}

#[cfg(test)]
mod tests {
    use super::span;

    /// Every output position of a span reads inside the input, and the positions just
    /// outside it read outside.
    #[test]
    fn spans_are_exactly_the_positions_inside() {
        for n in 1..9 {
            for (s, d, p, k) in [(1, 1, 1, 3), (2, 1, 1, 3), (1, 2, 2, 3), (2, 2, 0, 2), (3, 1, 2, 4)] {
                let Some(out) = super::super::geometry::conv_out(n, k, s, p, d) else { continue };
                for t in 0..k {
                    let (lo, hi, off) = span(n, out, s, d, p, t);
                    let inside = |o: usize| (0..n as isize).contains(&(o as isize * s as isize + off));
                    for o in 0..out {
                        assert_eq!(inside(o), (lo..hi).contains(&o), "n {n} s {s} d {d} p {p} t {t} o {o}");
                    }
                }
            }
        }
    }
}
