//! Elementwise maps over large arrays in parallel: the array's values in as many
//! contiguous chunks as the rayon pool has threads, each chunk in the vectorised frame
//! ([`crate::simd::vectorised`]). Every value is computed by the same function whatever
//! the split, so results do not depend on the thread count.

use std::mem::MaybeUninit;

use ndarray::ArrayD;
use rayon::prelude::*;

use crate::Float;

/// Fewest values worth splitting: below, one thread does it (a rayon job costs a few
/// microseconds).
const MIN_PARALLEL: usize = 1 << 15;

/// The chunk length for `n` values over the pool.
fn chunk(n: usize) -> usize {
    n.div_ceil(rayon::current_num_threads().max(1)).max(1)
}

/// A new vector of `n` values in parallel chunks, each chunk in the vectorised frame:
/// `fill(start, chunk)` writes every value of the chunk that begins at index `start`.
/// `fill` is inlined into that frame, so it should be a plain loop over slices (which the
/// compiler vectorises; indexing by position would check bounds and not be).
#[inline(always)]
fn collect_parallel<T: Float>(n: usize, fill: impl Fn(usize, &mut [MaybeUninit<T>]) + Sync) -> Vec<T> {
    let mut out: Vec<T> = Vec::with_capacity(n);
    let len = chunk(n);
    out.spare_capacity_mut()[..n].par_chunks_mut(len).enumerate().for_each(|(c, d)| {
        crate::simd::vectorised(
            #[inline(always)]
            || fill(c * len, d),
        )
    });
    // SAFETY: `fill` wrote every value of every chunk
    unsafe { out.set_len(n) };
    out
}

/// `f` of every value of `x`, into a new array of `x`'s shape (standard layout).
pub fn map<T: Float>(x: &ArrayD<T>, f: impl Fn(T) -> T + Sync) -> ArrayD<T> {
    let xs = x.as_standard_layout();
    let src = xs.as_slice().expect("standard layout");
    if src.len() < MIN_PARALLEL {
        return x.mapv(f);
    }
    let out = collect_parallel(
        src.len(),
        #[inline(always)]
        |start, d| {
            for (o, &v) in d.iter_mut().zip(&src[start..]) {
                o.write(f(v));
            }
        },
    );
    ArrayD::from_shape_vec(x.raw_dim(), out).expect("x's shape")
}

/// `x[i] = f(x[i])` in place, in parallel like [`map`] when `x` is in standard layout.
pub fn map_in_place<T: Float>(x: &mut ArrayD<T>, f: impl Fn(T) -> T + Sync) {
    match x.as_slice_mut() {
        Some(d) if d.len() >= MIN_PARALLEL => {
            let len = chunk(d.len());
            d.par_chunks_mut(len).for_each(|a| {
                crate::simd::vectorised(
                    #[inline(always)]
                    || a.iter_mut().for_each(|v| *v = f(*v)),
                )
            });
        }
        _ => x.mapv_inplace(f),
    }
}

/// `g[i] = f(g[i], s[i])` for arrays of one shape, `g` in place.
pub fn zip_in_place<T: Float>(g: &mut ArrayD<T>, s: &ArrayD<T>, f: impl Fn(T, T) -> T + Sync) {
    assert_eq!(g.shape(), s.shape(), "zip_in_place: shapes differ");
    let ss = s.as_standard_layout();
    match (g.as_slice_mut(), ss.as_slice()) {
        (Some(gd), Some(sd)) if gd.len() >= MIN_PARALLEL => {
            let len = chunk(gd.len());
            gd.par_chunks_mut(len).zip(sd.par_chunks(len)).for_each(|(a, b)| {
                crate::simd::vectorised(
                    #[inline(always)]
                    || {
                        for (x, &y) in a.iter_mut().zip(b) {
                            *x = f(*x, y);
                        }
                    },
                )
            });
        }
        _ => ndarray::Zip::from(g).and(s).for_each(|a, &b| *a = f(*a, b)),
    }
}

/// `f(a[i], b[i])` for arrays of one shape, into a new array of that shape: the binary
/// ops' common case, in parallel like [`map`] when both are in standard layout.
pub fn zip_map<T: Float>(a: &ArrayD<T>, b: &ArrayD<T>, f: impl Fn(T, T) -> T + Sync) -> ArrayD<T> {
    assert_eq!(a.shape(), b.shape(), "zip_map: shapes differ");
    // strided operands go through ndarray's zip as they lie (a standard-layout copy of each
    // would cost memory for the time of the op), and so do small ones
    match (a.as_slice(), b.as_slice()) {
        (Some(sa), Some(sb)) if sa.len() >= MIN_PARALLEL => {
            let out = collect_parallel(
                sa.len(),
                #[inline(always)]
                |start, d| {
                    for (o, (&x, &y)) in d.iter_mut().zip(sa[start..].iter().zip(&sb[start..])) {
                        o.write(f(x, y));
                    }
                },
            );
            ArrayD::from_shape_vec(a.raw_dim(), out).expect("a's shape")
        }
        _ => ndarray::Zip::from(a).and(b).map_collect(|&x, &y| f(x, y)),
    }
}
