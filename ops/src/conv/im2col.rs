//! im2col and its adjoint col2im over a tile of output positions.
//!
//! The column matrix of a tile is `[cin * kvol, len]`, row-major: row `ci * kvol + kidx`
//! holds, for the tile's output positions `p0..p0+len`, the input sample under kernel
//! offset `kidx` (0 where it falls in the padding). Output positions are walked in runs
//! along the last axis, so stride-1 rows are plain copies.

use autograd::Float;

use super::geometry::Geom;

/// One run of output positions: a fixed (od, oh) and `ow0..ow0+len`, at column `j`.
struct Run {
    od: usize,
    oh: usize,
    ow0: usize,
    len: usize,
    j: usize,
}

fn runs(g: &Geom, p0: usize, len: usize) -> Vec<Run> {
    let [_, oh_n, ow_n] = g.out;
    let mut out = Vec::new();
    let (mut p, mut j) = (p0, 0);
    while j < len {
        let ow0 = p % ow_n;
        let oh = (p / ow_n) % oh_n;
        let od = p / (ow_n * oh_n);
        let n = (len - j).min(ow_n - ow0);
        out.push(Run { od, oh, ow0, len: n, j });
        p += n;
        j += n;
    }
    out
}

/// Input coordinate of output coordinate `o` under kernel tap `t` (may be out of range).
#[inline]
fn src(o: usize, t: usize, s: usize, d: usize, p: usize) -> isize {
    (o * s + t * d) as isize - p as isize
}

/// For a run of output columns `ow0..ow0+n` and tap `kw`: the sub-range `lo..hi` of the
/// run whose input column `iw = (ow0 + j) * s + kw * d - p` lies in `0..w`.
#[inline]
fn valid_span(ow0: usize, n: usize, kw: usize, s: usize, d: usize, p: usize, w: usize) -> (usize, usize) {
    let first = src(ow0, kw, s, d, p);
    let s = s as isize;
    // smallest j with first + j s >= 0
    let lo = if first >= 0 { 0 } else { ((-first + s - 1) / s) as usize };
    // largest j with first + j s <= w - 1, plus one
    let last = w as isize - 1 - first;
    let hi = if last < 0 { 0 } else { (last / s + 1) as usize };
    (lo.min(n), hi.min(n).max(lo.min(n)))
}

/// Fills `col` ([ck, len]) from one image `x` ([cin, inp]).
pub fn im2col<T: Float>(g: &Geom, x: &[T], p0: usize, len: usize, col: &mut [T]) {
    let [id_n, ih_n, iw_n] = g.inp;
    let runs = runs(g, p0, len);
    let mut row = 0;
    for ci in 0..g.cin {
        let xc = &x[ci * g.pin()..(ci + 1) * g.pin()];
        for kd in 0..g.k[0] {
            for kh in 0..g.k[1] {
                for kw in 0..g.k[2] {
                    let dst = &mut col[row * len..(row + 1) * len];
                    for r in &runs {
                        let out = &mut dst[r.j..r.j + r.len];
                        let id = src(r.od, kd, g.stride[0], g.dil[0], g.pad[0]);
                        let ih = src(r.oh, kh, g.stride[1], g.dil[1], g.pad[1]);
                        if id < 0 || id >= id_n as isize || ih < 0 || ih >= ih_n as isize {
                            out.fill(T::zero());
                            continue;
                        }
                        let line = &xc[(id as usize * ih_n + ih as usize) * iw_n..][..iw_n];
                        let (lo, hi) = valid_span(r.ow0, r.len, kw, g.stride[2], g.dil[2], g.pad[2], iw_n);
                        out[..lo].fill(T::zero());
                        out[hi..].fill(T::zero());
                        if lo == hi {
                            continue;
                        }
                        let first = src(r.ow0 + lo, kw, g.stride[2], g.dil[2], g.pad[2]) as usize;
                        if g.stride[2] == 1 {
                            out[lo..hi].copy_from_slice(&line[first..first + hi - lo]);
                        } else {
                            for (o, v) in out[lo..hi].iter_mut().zip(line[first..].iter().step_by(g.stride[2])) {
                                *o = *v;
                            }
                        }
                    }
                    row += 1;
                }
            }
        }
    }
}

/// Adds the columns `col` ([ck, len]) back into one image `dx` ([cin, inp]): the adjoint
/// of [`im2col`].
pub fn col2im<T: Float>(g: &Geom, col: &[T], p0: usize, len: usize, dx: &mut [T]) {
    let [id_n, ih_n, iw_n] = g.inp;
    let runs = runs(g, p0, len);
    let pin = g.pin();
    let mut row = 0;
    for ci in 0..g.cin {
        let xc = &mut dx[ci * pin..(ci + 1) * pin];
        for kd in 0..g.k[0] {
            for kh in 0..g.k[1] {
                for kw in 0..g.k[2] {
                    let srcrow = &col[row * len..(row + 1) * len];
                    for r in &runs {
                        let id = src(r.od, kd, g.stride[0], g.dil[0], g.pad[0]);
                        let ih = src(r.oh, kh, g.stride[1], g.dil[1], g.pad[1]);
                        if id < 0 || id >= id_n as isize || ih < 0 || ih >= ih_n as isize {
                            continue;
                        }
                        let line = &mut xc[(id as usize * ih_n + ih as usize) * iw_n..][..iw_n];
                        let (lo, hi) = valid_span(r.ow0, r.len, kw, g.stride[2], g.dil[2], g.pad[2], iw_n);
                        if lo == hi {
                            continue;
                        }
                        let first = src(r.ow0 + lo, kw, g.stride[2], g.dil[2], g.pad[2]) as usize;
                        let vals = &srcrow[r.j + lo..r.j + hi];
                        if g.stride[2] == 1 {
                            for (o, &v) in line[first..first + vals.len()].iter_mut().zip(vals) {
                                *o += v;
                            }
                        } else {
                            for (o, &v) in line[first..].iter_mut().step_by(g.stride[2]).zip(vals) {
                                *o += v;
                            }
                        }
                    }
                    row += 1;
                }
            }
        }
    }
}
